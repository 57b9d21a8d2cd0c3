"""Conversion between pcfgrasp poses and GraspNet-API ``GraspGroup`` arrays (17 numbers per grasp).

Frames: pcfgrasp's gripper frame is ACRONYM's (origin at the hand base, +z approach, +x closing);
GraspNet's has x along the approach and y along the closing axis. Units: metres.
"""

from __future__ import annotations

import numpy as np

from pcfgrasp.gripper import PANDA

__all__ = [
    "GRASPNET_DEPTH",
    "GRASPNET_DEPTH_BASE",
    "GRASPNET_HEIGHT",
    "graspnet_to_poses",
    "poses_to_graspnet",
]


#: GraspNet-API's gripper height (its gripper frame's z extent, our y), metres.
GRASPNET_HEIGHT: float = 0.02
#: GraspNet-API's distance from the grasp point back to the inner palm face ("depth_base"), metres.
GRASPNET_DEPTH_BASE: float = 0.02
#: Default GraspNet depth (grasp point to finger tips) that makes GraspNet's gripper model span the
#: Panda's finger length: palm face at finger_joint_z (0.0584), tips at finger_tip_z (0.112204), i.e.
#: 0.112204 - 0.0584 - 0.02 = 0.033804 m.
GRASPNET_DEPTH: float = PANDA.finger_tip_z - PANDA.finger_joint_z - GRASPNET_DEPTH_BASE
#: (3, 3) permutation with R_graspnet = R_ours @ P: columns (approach, closing, approach x closing) =
#: our (z, x, y).
_P_GRASPNET = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def poses_to_graspnet(
    poses: np.ndarray,
    openings: np.ndarray,
    scores: np.ndarray,
    depth: float = GRASPNET_DEPTH,
    height: float = GRASPNET_HEIGHT,
    object_ids: int | np.ndarray = -1,
) -> np.ndarray:
    """Convert our gripper poses to a GraspNet-API ``GraspGroup`` array.

    Layout per row (graspnetAPI ``Grasp``): ``[score, width, height, depth, rotation (9, row-major),
    translation (3), object_id]``. GraspNet's gripper frame has x = approach, y = closing direction, z
    = x cross y; its translation is the grasp point with the finger tips ``depth`` ahead along x and
    the inner palm face ``0.02`` (depth_base) behind it; ``width`` is the finger opening.

    From our frame (+z approach, +x closing, origin at the hand base; tips at z = 0.112204)::

        R_gn = [R[:, 2], R[:, 0], R[:, 1]]            (= R @ P, a proper rotation)
        t_gn = t + (finger_tip_z - depth) * R[:, 2]   (the tips coincide)
        width = opening

    With the default depth 0.033804, GraspNet's palm face (t_gn - 0.02 x) lands on the Panda's finger
    base (z = 0.0584) as well; ``depth = 0.112204 - 0.1034 = 0.0088`` instead puts ``t_gn`` at the
    centre between the finger pads (our contact-line centre).

    Args:
        poses: (M, 4, 4) gripper poses (ours) in some frame F (GraspNet uses the camera frame).
        openings: (M,) finger openings in metres (``opening_from_width(width)``).
        scores: (M,) scores.
        depth: GraspNet depth in metres (grasp point to finger tips).
        height: GraspNet gripper height in metres.
        object_ids: an int for all rows or (M,) ints.

    Returns:
        (M, 17) float64 array, loadable by ``graspnetAPI.GraspGroup(array)`` or from ``np.save``'s file
        by ``GraspGroup().from_npy(path)``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (M, 4, 4), got {poses.shape}")
    m = len(poses)
    op = np.asarray(openings, dtype=np.float64).reshape(-1)
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    if op.shape != (m,):
        raise ValueError(f"openings: expected shape ({m},), got {op.shape}")
    if sc.shape != (m,):
        raise ValueError(f"scores: expected shape ({m},), got {sc.shape}")
    ids = np.broadcast_to(np.asarray(object_ids, dtype=np.float64), (m,))
    R = poses[:, :3, :3]
    a = R[:, :, 2]
    out = np.zeros((m, 17))
    out[:, 0] = sc
    out[:, 1] = op
    out[:, 2] = height
    out[:, 3] = depth
    out[:, 4:13] = (R @ _P_GRASPNET).reshape(m, 9)
    out[:, 13:16] = poses[:, :3, 3] + (PANDA.finger_tip_z - depth) * a
    out[:, 16] = ids
    return out


def graspnet_to_poses(array: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`poses_to_graspnet` (each row's own depth).

    Args:
        array: (M, 17) GraspNet-API grasp array.

    Returns:
        ``(poses, openings, scores)``: (M, 4, 4) our gripper poses, (M,) openings, (M,) scores.
    """
    g = np.asarray(array, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 17:
        raise ValueError(f"array: expected shape (M, 17), got {g.shape}")
    m = len(g)
    R = g[:, 4:13].reshape(m, 3, 3) @ _P_GRASPNET.T
    poses = np.tile(np.eye(4), (m, 1, 1))
    poses[:, :3, :3] = R
    poses[:, :3, 3] = g[:, 13:16] - (PANDA.finger_tip_z - g[:, 3:4]) * R[:, :, 2]
    return poses, g[:, 1].copy(), g[:, 0].copy()
