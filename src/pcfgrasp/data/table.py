"""Which label grasps a table-top scene allows: the open hand and its approach must stay above the table.

Grasp labels are verified on the free-floating object (:mod:`pcfgrasp.data.labels`, as ACRONYM), so an
object's label set holds grasps that are impossible once it rests on a table: a mug pinched between its
rim and its bottom, a box approached from below. Contact-GraspNet trains only on the grasps that are free
of the scene (its table-top scenes drop colliding grasps); :func:`table_free_grasps` is that test for our
single-object scenes, applied per scene when training samples are read
(:class:`pcfgrasp.training.dataset.ViewDataset`, ``TrainConfig.label_table_free``), so data written
without it needs no regeneration.

The table is the plane z = 0 of the world frame (z up, :mod:`pcfgrasp.data.scenes`); the test is exact
for it: the hand and finger collision meshes are convex, so a part dips below the plane exactly when one of
its convex-hull vertices does, and a straight approach sweeps no lower than its two end poses.
"""

from __future__ import annotations

import numpy as np

from pcfgrasp.geometry.grasp import GRIPPER_DEPTH, MAX_OPENING, grasp_poses
from pcfgrasp.gripper import PANDA, PandaGripper

__all__ = ["hand_above_table", "table_free_grasps"]


_HULLS: dict[tuple[int, float], tuple[PandaGripper, np.ndarray]] = {}


def _hull_vertices(gripper: PandaGripper, opening: float) -> np.ndarray:
    """(V, 3) convex-hull vertices of the hand and both fingers at ``opening``, gripper frame (cached)."""
    key = (id(gripper), opening)
    hit = _HULLS.get(key)
    if hit is None or hit[0] is not gripper:
        parts = gripper.parts(opening, kind="collision")
        verts = np.concatenate([np.asarray(p.convex_hull.vertices, np.float64) for p in parts])
        if len(_HULLS) > 16:
            _HULLS.clear()
        hit = _HULLS[key] = (gripper, verts)
    return hit[1]


def table_free_grasps(
    contact_points: np.ndarray,
    approach: np.ndarray,
    baseline: np.ndarray,
    width: np.ndarray,
    T_world_frame: np.ndarray,
    approach_distance: float = 0.1,
    clearance: float = 0.0,
    opening: float = MAX_OPENING,
    gripper: PandaGripper = PANDA,
) -> np.ndarray:
    """Which grasps keep the open gripper, at the grasp and along its approach, above the table.

    Args:
        contact_points: (K, 2, 3) the two finger contacts of each grasp in a frame F, metres (the
            gripper pose is built from contact 0, as the network decodes it:
            :func:`pcfgrasp.geometry.grasp.grasp_poses`).
        approach: (K, 3) approach directions (gripper +z) in F.
        baseline: (K, 3) closing directions from contact 0 toward contact 1 in F.
        width: (K,) contact widths, metres.
        T_world_frame: (4, 4) pose of F in the world frame whose plane z = 0 is the table top (z up).
        approach_distance: the hand moves in along +z over this many metres (the pre-grasp offset);
            0 checks the grasp pose only.
        clearance: the gripper must stay at least this high above the table, metres (may be negative
            to tolerate grazing).
        opening: finger opening during the approach, metres (default: fully open, as it approaches).
        gripper: the hand model.

    Returns:
        (K,) bool, True where no part of the open hand goes below ``z = clearance`` at the grasp or at
        the pre-grasp ``approach_distance`` behind it.
    """
    cp = np.asarray(contact_points, dtype=np.float64)
    if cp.ndim != 3 or cp.shape[1:] != (2, 3):
        raise ValueError(f"contact_points: expected shape (K, 2, 3), got {cp.shape}")
    k = len(cp)
    a = np.asarray(approach, dtype=np.float64)
    b = np.asarray(baseline, dtype=np.float64)
    w = np.asarray(width, dtype=np.float64)
    for name, v, shape in (("approach", a, (k, 3)), ("baseline", b, (k, 3)), ("width", w, (k,))):
        if v.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {v.shape}")
    T = np.asarray(T_world_frame, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"T_world_frame: expected a finite (4, 4) pose, got shape {T.shape}")
    if not np.isfinite(approach_distance) or approach_distance < 0:
        raise ValueError(
            f"approach_distance: expected a non-negative distance in metres, got {approach_distance}"
        )
    if not np.isfinite(clearance):
        raise ValueError(f"clearance: expected a finite distance in metres, got {clearance}")
    if k == 0:
        return np.zeros(0, dtype=bool)
    poses = grasp_poses(cp[:, 0], a, b, w, gripper_depth=GRIPPER_DEPTH)  # (K, 4, 4) in F
    return hand_above_table(T[None] @ poses, approach_distance, clearance, (opening,), gripper)


def hand_above_table(
    poses_world: np.ndarray,
    approach_distance: float = 0.1,
    clearance: float = 0.0,
    openings: tuple[float, ...] = (MAX_OPENING,),
    gripper: PandaGripper = PANDA,
) -> np.ndarray:
    """Which gripper poses keep the hand above the table plane z = 0, at the pose and along its approach.

    Exact for the plane: every collision part of the hand is convex, so it dips below the plane exactly
    when a convex-hull vertex does; a straight approach sweeps no lower than its two end poses, and the
    fingers moving between two openings no lower than at those openings.

    Args:
        poses_world: (K, 4, 4) gripper poses in the world frame (z up, table top at z = 0).
        approach_distance: the hand comes in along its +z over this many metres; 0 checks the pose only.
        clearance: the hand must stay at least this high, metres (negative tolerates grazing).
        openings: finger openings checked at the pose (e.g. fully open and the closing width: the closing
            sweep); the approach is checked with the first.
        gripper: the hand model.

    Returns:
        (K,) bool.
    """
    world = np.asarray(poses_world, dtype=np.float64)
    if world.ndim != 3 or world.shape[1:] != (4, 4):
        raise ValueError(f"poses_world: expected shape (K, 4, 4), got {world.shape}")
    if not openings:
        raise ValueError("openings: expected at least one finger opening")
    lows = []
    for opening in openings:
        verts = _hull_vertices(gripper, float(gripper.check_opening(opening)))  # (V, 3)
        # z of every hull vertex in the world: row 2 of R (K, 3) . v + t_z.
        lows.append((world[:, 2, :3] @ verts.T + world[:, 2, 3:4]).min(axis=1))
    low = np.min(lows, axis=0)
    if approach_distance > 0:  # the approach, with the hand at the first opening
        low = np.minimum(low, lows[0] - approach_distance * world[:, 2, 2])
    return low >= clearance
