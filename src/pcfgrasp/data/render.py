"""Depth and segmentation rendering by ray casting, with Embree (``embreex``).

One ray per pixel through the pixel centre (integer pixel coordinates, OpenCV pinhole model). A ray's
direction in the camera frame is ``((u - cx) / fx, (v - cy) / fy, 1)``, not normalised, so the hit
distance Embree reports along it *is* the depth ``z`` in the camera frame (the quantity a depth camera
measures), not the Euclidean ray length. The first hit along each ray wins, so self-occlusion and
occlusion by other meshes (the table) are exact.

Frames: meshes are given in the world frame; ``T_world_camera`` is an OpenCV camera pose (+z forward,
+y down, +x right), e.g. from :func:`pcfgrasp.camera.look_at`. Units are metres. Embree works in float32,
which limits depth precision to about 1e-7 relative (0.1 um at 1 m).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from pcfgrasp.camera import REALSENSE_D435, Intrinsics
from pcfgrasp.validation import check_rigid

__all__ = ["Renderer", "camera_rays", "render_depth"]

#: Segmentation value of pixels whose ray hits nothing.
BACKGROUND = -1


def camera_rays(intrinsics: Intrinsics) -> np.ndarray:
    """Per-pixel ray directions in the camera frame, scaled to unit depth.

    Args:
        intrinsics: the camera.

    Returns:
        (H * W, 3) float64 directions ``((u - cx) / fx, (v - cy) / fy, 1)`` in row-major pixel order
        (index = v * W + u).
    """
    if not isinstance(intrinsics, Intrinsics):
        raise ValueError(
            f"intrinsics: expected a pcfgrasp.camera.Intrinsics, got {type(intrinsics).__name__}"
        )
    h, w = intrinsics.shape
    u = (np.arange(w, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    rays = np.empty((h, w, 3), dtype=np.float64)
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays.reshape(-1, 3)


class Renderer:
    """A static scene of triangle meshes, built once and rendered from many cameras.

    Args:
        meshes: the meshes in the world frame (metres). Each needs at least one face.
        ids: segmentation value of each mesh (int32, need not be unique; e.g. table = 0, objects 1..k);
            default ``0, 1, ..., len(meshes) - 1``. Pixels that hit nothing get ``-1``.

    Example:
        >>> r = Renderer([table, obj], ids=[0, 1])
        >>> depth, seg = r.render(T_world_camera, REALSENSE_D435)
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh], ids: Sequence[int] | None = None) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        meshes = list(meshes)
        if not meshes:
            raise ValueError("meshes: expected at least one mesh")
        for i, m in enumerate(meshes):
            if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
                raise ValueError(f"meshes[{i}]: expected a trimesh.Trimesh with at least one face")
            if not np.all(np.isfinite(m.vertices)):
                raise ValueError(f"meshes[{i}]: vertices contain NaN or inf")
        if ids is None:
            ids = list(range(len(meshes)))
        ids_arr = np.asarray(list(ids), dtype=np.int64)
        if ids_arr.shape != (len(meshes),):
            raise ValueError(f"ids: expected {len(meshes)} segmentation ids, got {ids_arr.shape[0]}")
        if np.any(ids_arr == BACKGROUND) or np.any(np.abs(ids_arr) >= 2**31):
            raise ValueError(f"ids: must be int32 values other than the background {BACKGROUND}")
        # One Embree geometry for the whole scene: the INTERSECT query then returns a global triangle index,
        # from which the mesh (via face_mesh) and the exact hit distance (via the triangle's plane, in
        # float64) follow, instead of asking embreex for its full hit records (why: docs/measurements.md,
        # section "Depth rendering").
        self._vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in meshes])
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
        faces = np.concatenate(
            [np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(meshes, offsets, strict=False)]
        )
        self._face_start = np.cumsum([0] + [len(m.faces) for m in meshes])[:-1].astype(np.int64)
        self._face_mesh = np.repeat(np.arange(len(meshes), dtype=np.int64), [len(m.faces) for m in meshes])
        tri = self._vertices[faces]
        self._normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self._offset = np.einsum("ij,ij->i", self._normal, tri[:, 0])  # plane of face f: n_f . x = offset_f
        self._scene = rtcore_scene.EmbreeScene()
        self._geometry = TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(self._vertices, dtype=np.float32),
            indices=np.ascontiguousarray(faces, dtype=np.int32),
        )
        self._ids = ids_arr.astype(np.int32)
        self._rays: dict[Intrinsics, np.ndarray] = {}
        self.n_meshes = len(meshes)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cast rays against the scene and return the first hits.

        Args:
            origins: (N, 3) ray origins in metres, world frame, or (3,) shared by all rays.
            directions: (N, 3) ray directions (need not be unit length).

        Returns:
            ``(t, mesh_index, face_index)``: (N,) float64 hit parameter (hit = origin + t * direction;
            ``inf`` where nothing is hit), (N,) int64 index into ``meshes`` (-1 for a miss) and (N,) int64
            index of the hit triangle in that mesh's ``faces`` (-1 for a miss).
        """
        d = np.asarray(directions)
        if d.ndim != 2 or d.shape[1] != 3:
            raise ValueError(f"directions: expected shape (N, 3), got {d.shape}")
        o = np.asarray(origins, dtype=np.float64)
        if o.shape != (3,) and o.shape != d.shape:
            raise ValueError(f"origins: expected shape (3,) or {d.shape}, got {o.shape}")
        o32 = np.ascontiguousarray(np.broadcast_to(o.astype(np.float32), d.shape))
        face = self._scene.run(o32, np.ascontiguousarray(d, dtype=np.float32)).astype(np.int64)
        hit = face >= 0
        t = np.full(len(d), np.inf)
        fh = face[hit]
        n = self._normal[fh]
        if o.shape == (3,):
            num = (self._offset - np.einsum("ij,j->i", self._normal, o))[fh]
        else:
            num = self._offset[fh] - np.einsum("ij,ij->i", n, o[hit])
        t[hit] = num / np.einsum("ij,ij->i", n, d[hit].astype(np.float64))
        mesh = np.full(len(d), -1, dtype=np.int64)
        mesh[hit] = self._face_mesh[fh]
        face[hit] -= self._face_start[mesh[hit]]
        return t, mesh, face

    def render(
        self, T_world_camera: np.ndarray, intrinsics: Intrinsics = REALSENSE_D435
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render depth and segmentation from one camera.

        Args:
            T_world_camera: (4, 4) OpenCV camera pose in the world frame.
            intrinsics: the camera (default: RealSense D435 at 640x480).

        Returns:
            ``(depth, segmentation)``: (H, W) float32 depth ``z`` in metres in the camera frame, 0 where
            the ray hits nothing; (H, W) int32 id of the mesh seen at each pixel, -1 for background.
        """
        T = check_rigid(T_world_camera, "T_world_camera", tol=1e-5)
        if not isinstance(intrinsics, Intrinsics):
            raise ValueError(
                f"intrinsics: expected a pcfgrasp.camera.Intrinsics, got {type(intrinsics).__name__}"
            )
        cam = self._rays.get(intrinsics)
        if cam is None:
            cam = self._rays.setdefault(intrinsics, camera_rays(intrinsics))
        # einsum, not ``cam @ R.T``: OpenBLAS is pathologically slow on (N, 3) x (3, 3) products here.
        t, mesh, _ = self.cast(T[:3, 3], np.einsum("nj,ij->ni", cam, T[:3, :3]))
        h, w = intrinsics.shape
        depth = np.where(mesh >= 0, t, 0.0).astype(np.float32).reshape(h, w)
        seg = np.where(mesh >= 0, self._ids[np.maximum(mesh, 0)], BACKGROUND).astype(np.int32).reshape(h, w)
        return depth, seg


def render_depth(
    scene_meshes: Sequence[trimesh.Trimesh],
    T_world_camera: np.ndarray,
    intrinsics: Intrinsics = REALSENSE_D435,
    ids: Sequence[int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render one view of a list of world-frame meshes (builds a :class:`Renderer` each call).

    Args:
        scene_meshes: meshes in the world frame, metres.
        T_world_camera: (4, 4) OpenCV camera pose.
        intrinsics: the camera.
        ids: segmentation id per mesh (default 0..k-1).

    Returns:
        (H, W) float32 depth in metres (0 = no hit) and (H, W) int32 segmentation (-1 = background).
    """
    return Renderer(scene_meshes, ids).render(T_world_camera, intrinsics)
