"""Exact gripper-vs-object collision tests with FCL, batched over many gripper poses.

The Panda hand at a fixed opening (:meth:`pcfgrasp.gripper.PandaGripper.mesh`, PyBullet's collision
meshes, gripper frame) and the object mesh are turned into FCL BVH models once; each pose is then one
triangle-exact FCL query (``fcl.collide``). Two cheap additions around it:

- a bounding-sphere / box pre-test skips FCL for poses whose hand cannot reach the object;
- a containment test (for watertight objects) catches the case FCL cannot see: the hand entirely inside
  the object, with no triangle crossing (a few hand points are tested with ``mesh.contains``).
"""

from __future__ import annotations

import fcl
import numpy as np
import trimesh

from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.gripper import PANDA, PandaGripper

__all__ = ["GripperCollisionChecker", "gripper_in_collision", "mesh_to_bvh", "swept_hand_mesh"]


def mesh_to_bvh(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """An FCL OBBRSS BVH model of a triangle mesh (vertices in its own frame, metres)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(num_tris_=len(mesh.faces), num_vertices_=len(mesh.vertices))
    bvh.addSubModel(verts=np.asarray(mesh.vertices, dtype=np.float64), triangles=np.asarray(mesh.faces))
    bvh.endModel()
    return bvh


def swept_hand_mesh(gripper: PandaGripper, opening: float, approach_distance: float = 0.0) -> trimesh.Trimesh:
    """The hand's collision mesh at ``opening`` swept ``approach_distance`` metres back along -z.

    Gripper frame, metres. With ``approach_distance`` 0 it is the hand itself
    (:meth:`~pcfgrasp.gripper.PandaGripper.mesh`); otherwise the convex hull of each (convex) collision
    part at both ends of the straight approach, which is exactly the volume the part sweeps.
    """
    if approach_distance <= 0:
        return gripper.mesh(opening, "collision")
    back = np.array([0.0, 0.0, -float(approach_distance)])
    hulls = []
    for part in gripper.parts(opening, "collision"):
        v = np.asarray(part.convex_hull.vertices, dtype=np.float64)
        hulls.append(trimesh.convex.convex_hull(np.concatenate([v, v + back])))
    return trimesh.util.concatenate(hulls)


class GripperCollisionChecker:
    """Collision of the Panda hand at one opening with one object, for many hand poses.

    Args:
        mesh: the object mesh, metres, in a frame F (the frame of the poses).
        opening: finger opening of the hand, metres, in [0, 0.08].
        gripper: the gripper model.
        check_containment: also report a collision when hand points lie inside the object (only used
            when ``mesh`` is watertight).
        approach_distance: also test the straight approach: the hand swept this many metres back along
            its -z (0: the hand at the pose only). Each collision part of the hand is convex, so its swept
            volume is exactly the convex hull of the part at both ends of the path.

    The object and hand BVHs are built once; :meth:`in_collision` may be called many times.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        opening: float = MAX_OPENING,
        gripper: PandaGripper = PANDA,
        check_containment: bool = True,
        approach_distance: float = 0.0,
    ) -> None:
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
        self.opening = gripper.check_opening(opening)
        self.mesh = mesh
        if not np.isfinite(approach_distance) or approach_distance < 0:
            raise ValueError(
                f"approach_distance: expected a non-negative distance in metres, got {approach_distance}"
            )
        self.approach_distance = float(approach_distance)
        self.hand_mesh = swept_hand_mesh(gripper, self.opening, self.approach_distance)
        self._obj = fcl.CollisionObject(mesh_to_bvh(mesh), fcl.Transform())
        self._hand = fcl.CollisionObject(mesh_to_bvh(self.hand_mesh), fcl.Transform())
        self._request = fcl.CollisionRequest()
        # Bounding sphere of the hand (gripper frame) and box of the object (frame F) for the pre-test.
        hv = np.asarray(self.hand_mesh.vertices)
        self._hand_center = (hv.min(0) + hv.max(0)) / 2
        self._hand_radius = float(np.linalg.norm(hv - self._hand_center, axis=1).max())
        self._obj_lo, self._obj_hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
        self.check_containment = bool(check_containment) and bool(mesh.is_watertight)
        # Points well inside each hand part (hand body centre, finger centres): if one is inside the
        # object, the hand overlaps it even when no triangles cross.
        parts = gripper.parts(self.opening, "collision")
        self._probe_points = np.array([(p.bounds[0] + p.bounds[1]) / 2 for p in parts])

    def in_collision(self, poses: np.ndarray) -> np.ndarray:
        """Whether the hand at each pose touches or penetrates the object.

        Args:
            poses: (N, 4, 4) (or (4, 4)) gripper poses ``T_F_gripper``.

        Returns:
            (N,) bool (a 0-d bool for a single (4, 4) pose).
        """
        poses = np.asarray(poses, dtype=np.float64)
        single = poses.shape == (4, 4)
        if single:
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"poses: expected shape (N, 4, 4), got {poses.shape}")
        rot = poses[:, :3, :3]
        centers = np.einsum("nij,j->ni", rot, self._hand_center) + poses[:, :3, 3]
        gap = np.maximum(np.maximum(self._obj_lo - centers, centers - self._obj_hi), 0.0)
        near = np.linalg.norm(gap, axis=1) <= self._hand_radius
        out = np.zeros(len(poses), dtype=bool)
        result = fcl.CollisionResult()
        for i in np.flatnonzero(near):
            self._hand.setTransform(fcl.Transform(rot[i], poses[i, :3, 3]))
            result = fcl.CollisionResult()
            out[i] = fcl.collide(self._hand, self._obj, self._request, result) > 0
        if self.check_containment:
            todo = np.flatnonzero(near & ~out)
            if len(todo):
                pts = np.einsum("nij,kj->nki", rot[todo], self._probe_points) + poses[todo, None, :3, 3]
                inside = self.mesh.contains(pts.reshape(-1, 3)).reshape(len(todo), -1).any(1)
                out[todo] |= inside
        return out[0] if single else out


def gripper_in_collision(
    mesh: trimesh.Trimesh, poses: np.ndarray, opening: float = MAX_OPENING, gripper: PandaGripper = PANDA
) -> np.ndarray:
    """One-shot form of :meth:`GripperCollisionChecker.in_collision` (builds the BVHs each call).

    Args:
        mesh: object mesh in frame F, metres.
        poses: (N, 4, 4) gripper poses in F.
        opening: finger opening, metres.
        gripper: the gripper model.

    Returns:
        (N,) bool, True where the hand at that pose collides with the object.
    """
    return GripperCollisionChecker(mesh, opening, gripper).in_collision(poses)
