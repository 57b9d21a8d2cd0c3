"""Collision shapes of rigid objects for PyBullet: thin convex surface plates and V-HACD decompositions.

:func:`surface_patches` turns a mesh surface into thin convex plates that follow it to about a millimetre
(PyBullet only allows concave triangle meshes on static bodies, and V-HACD at a usable resolution thickens
thin walls); :func:`convex_decomposition` runs PyBullet's V-HACD with an on-disk cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
from collections.abc import Iterator

import numpy as np
import trimesh

from pcfgrasp.physics.hand import new_client

__all__ = ["convex_decomposition", "default_cache_dir", "surface_patches"]


def _mesh_key(mesh: trimesh.Trimesh, extra: str = "") -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(extra.encode())
    return h.hexdigest()[:20]


def default_cache_dir() -> str:
    """Folder for cached convex decompositions (``$PCFGRASP_CACHE/vhacd`` or the system temp dir)."""
    root = os.environ.get("PCFGRASP_CACHE") or os.path.join(tempfile.gettempdir(), "pcfgrasp_cache")
    return os.path.join(root, "vhacd")


def _read_obj_objects(path: str) -> list[np.ndarray]:
    """Vertices of each ``o`` object of an OBJ file (V-HACD writes one object per convex part)."""
    objects: list[list[list[float]]] = []
    current: list[list[float]] | None = None
    with open(path) as f:
        for line in f:
            if line.startswith("o ") or (current is None and line.startswith("v ")):
                current = []
                objects.append(current)
            if line.startswith("v "):
                current.append([float(x) for x in line.split()[1:4]])  # type: ignore[union-attr]
    return [np.asarray(o, dtype=np.float64).reshape(-1, 3) for o in objects if o]


@contextlib.contextmanager
def _quiet_stdio() -> Iterator[None]:
    """Silence C-level stdout/stderr (V-HACD prints its progress there)."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def surface_patches(
    mesh: trimesh.Trimesh,
    flatness: float = 0.0005,
    max_angle: float = 0.6,
    thickness: float = 0.0015,
    max_size: float = 0.05,
    max_area_excess: float = 0.1,
) -> list[trimesh.Trimesh]:
    """The mesh surface as thin convex plates that follow it to within about ``2 * flatness``.

    Faces are grown into patches from the largest unassigned face over shared edges. A face joins when
    (a) its normal is within ``max_angle`` of the seed's, (b) its vertices lie within ``flatness`` of the
    seed face's plane and within ``max_size`` of the seed, and (c) the patch stays convex in that plane:
    the 2-D convex hull of its projected vertices exceeds the projected face area by at most
    ``max_area_excess`` (relative) -- without (c) a flat ring (a cup's rim) would become a disc over
    the opening. Each patch becomes the convex hull of its vertices and the same vertices moved inward by
    ``thickness`` along the face normals. As patch and surface both lie in the slab ``|distance to the
    seed plane| <= flatness`` and the patch is convex in it, a plate sticks out of the true surface by at
    most about ``2 * flatness``, also on concave regions, and thin walls (a mug's 3.5 mm) stay thin,
    which voxel-based decompositions (V-HACD) do not manage at a usable resolution.

    Args:
        mesh: triangle mesh, metres, outward face normals, shared vertices (faces grow over edges).
        flatness: slab half-width, metres.
        max_angle: largest angle between a face's normal and the seed's, radians.
        thickness: inward extrusion, metres.
        max_size: largest distance of a patch vertex from the seed face's centroid, metres.
        max_area_excess: allowed relative excess of a patch's in-plane hull area over its face area.

    Returns:
        List of convex :class:`trimesh.Trimesh` plates.
    """
    from scipy.spatial import ConvexHull, QhullError

    for name, v in (("flatness", flatness), ("thickness", thickness), ("max_size", max_size)):
        if not v > 0:
            raise ValueError(f"{name}: expected a positive length, got {v}")
    if not max_area_excess >= 0:
        raise ValueError(f"max_area_excess: expected >= 0, got {max_area_excess}")
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    tri = verts[faces]
    centroids = tri.mean(1)
    n_faces = len(faces)
    adj = np.asarray(mesh.face_adjacency)
    nbr_ptr = np.zeros(n_faces + 1, dtype=np.int64)
    if len(adj):
        both = np.concatenate([adj, adj[:, ::-1]])
        both = both[np.argsort(both[:, 0], kind="stable")]
        np.add.at(nbr_ptr, both[:, 0] + 1, 1)
        nbr_ptr = np.cumsum(nbr_ptr)
        nbrs = both[:, 1]
    else:
        nbrs = np.zeros(0, dtype=np.int64)
    label = np.full(n_faces, -1, dtype=np.int64)
    cos_max = math.cos(max_angle)
    groups: list[list[int]] = []

    def hull_area(pts2: np.ndarray) -> float:
        try:
            return float(ConvexHull(pts2).volume)  # the "volume" of a 2-D hull is its area
        except (QhullError, ValueError):
            return 0.0

    for seed in np.argsort(-np.asarray(mesh.area_faces)):
        if label[seed] >= 0:
            continue
        gid = len(groups)
        label[seed] = gid
        members = [int(seed)]
        n0 = normals[seed]
        p0 = centroids[seed]
        e1 = np.cross(n0, [1.0, 0.0, 0.0] if abs(n0[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n0, e1)
        basis = np.stack([e1, e2], axis=1)  # (3, 2) in-plane axes
        outline = (tri[seed] - p0) @ basis  # in-plane hull points of the patch so far
        area = hull_area(outline) if len(outline) >= 3 else 0.0
        stack = [int(seed)]
        while stack:
            f = stack.pop()
            for g in nbrs[nbr_ptr[f] : nbr_ptr[f + 1]]:
                if label[g] >= 0 or normals[g] @ n0 < cos_max:
                    continue
                d = tri[g] - p0
                if np.abs(d @ n0).max() > flatness or np.linalg.norm(d, axis=1).max() > max_size:
                    continue
                cand = np.concatenate([outline, d @ basis])
                e = np.diff(d @ basis, axis=0)
                face_area = 0.5 * abs(float(e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0]))
                new_area = hull_area(cand)
                if new_area > (1 + max_area_excess) * (area + face_area) + flatness * flatness:
                    continue
                area += face_area
                try:
                    outline = cand[ConvexHull(cand).vertices]
                except (QhullError, ValueError):
                    outline = cand
                label[g] = gid
                members.append(int(g))
                stack.append(int(g))
        groups.append(members)
    parts = []
    for members in groups:
        idx = np.asarray(members)
        outer = tri[idx].reshape(-1, 3)
        inner = (tri[idx] - thickness * normals[idx][:, None, :]).reshape(-1, 3)
        pts = np.unique(np.round(np.concatenate([outer, inner]), 9), axis=0)
        hull = _convex_plate(pts)
        if hull is not None:
            parts.append(hull)
    return parts or [mesh.convex_hull]


def _convex_plate(points: np.ndarray) -> trimesh.Trimesh | None:
    """The convex hull of (P, 3) points as a mesh with outward faces, or None when it has no volume.

    scipy's Qhull directly (hull vertices only, each facet turned to face along its outward plane
    normal): the same hull as ``trimesh.convex.convex_hull``, without its repair passes (why:
    ``docs/measurements.md``, section "Collision plates").
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):  # flat or degenerate
        return None
    if not hull.volume > 0:
        return None
    used = np.unique(hull.simplices)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices]
    v = points[used]
    tri = v[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(vertices=v, faces=faces, process=False)


def convex_decomposition(
    mesh: trimesh.Trimesh,
    resolution: int = 100_000,
    max_hulls: int = 64,
    cache_dir: str | None = None,
    client: object | None = None,
) -> list[trimesh.Trimesh]:
    """Convex parts of a mesh by PyBullet's built-in V-HACD, cached on disk by mesh content.

    Args:
        mesh: the mesh, in the frame the parts should be in (metres).
        resolution: V-HACD voxel resolution.
        max_hulls: keep at most this many parts (the largest by volume).
        cache_dir: cache folder (default :func:`default_cache_dir`).
        client: a PyBullet client to run V-HACD in (a temporary one when ``None``).

    Returns:
        List of convex :class:`trimesh.Trimesh` parts (at least one: the convex hull if V-HACD fails).
    """
    cache_dir = cache_dir or default_cache_dir()
    os.makedirs(cache_dir, exist_ok=True)
    key = _mesh_key(mesh, f"vhacd{int(resolution)}")
    out_path = os.path.join(cache_dir, f"{key}.obj")
    if not os.path.isfile(out_path):
        own = client is None
        c = new_client() if own else client
        try:
            fd, in_path = tempfile.mkstemp(suffix=".obj", dir=cache_dir)
            os.close(fd)
            tmp_out = f"{out_path}.{os.getpid()}.tmp.obj"
            log = os.path.join(cache_dir, f"{key}.{os.getpid()}.log")
            try:
                mesh.export(in_path)
                with _quiet_stdio():
                    c.vhacd(in_path, tmp_out, log, resolution=int(resolution), maxNumVerticesPerCH=64)
                if os.path.isfile(tmp_out) and os.path.getsize(tmp_out) > 0:
                    os.replace(tmp_out, out_path)
            finally:
                for p in (in_path, tmp_out, log):
                    if os.path.exists(p):
                        os.unlink(p)
        finally:
            if own:
                c.disconnect()
    parts: list[trimesh.Trimesh] = []
    if os.path.isfile(out_path):
        for verts in _read_obj_objects(out_path):
            if len(verts) >= 4:
                try:
                    hull = trimesh.convex.convex_hull(verts)
                except Exception:  # degenerate (flat) part
                    continue
                if hull.volume > 1e-12:
                    parts.append(hull)
    if not parts:
        return [mesh.convex_hull]
    parts.sort(key=lambda m: -m.volume)
    return parts[: int(max_hulls)]
