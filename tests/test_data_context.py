"""Labels in context: resting poses against trimesh's stable poses, candidates free of the table and the
object, every candidate labelled."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.context import ContextLabelConfig, label_in_context, label_pose
from pcfgrasp.data.scenes import resting_poses
from pcfgrasp.data.table import hand_above_table
from pcfgrasp.gripper import PANDA


def test_resting_poses_are_trimesh_stable_poses_most_likely_first() -> None:
    box = trimesh.creation.box((0.04, 0.06, 0.10))
    poses, probs = resting_poses(box, coverage=0.95, merge_tolerance=None)
    ref_T, ref_p = trimesh.poses.compute_stable_poses(box.convex_hull, center_mass=box.center_mass)
    ref_p = np.asarray(ref_p) / np.sum(ref_p)
    order = np.argsort(-ref_p, kind="stable")
    n = int(np.searchsorted(np.cumsum(ref_p[order]), 0.95 - 1e-12) + 1)
    assert len(poses) == n and np.allclose(probs, ref_p[order][:n])
    assert probs.sum() >= 0.95 and np.all(np.diff(probs) <= 0)
    for T, k in zip(poses, order[:n], strict=True):
        assert np.allclose(T[:3, :3], ref_T[k][:3, :3])  # the same rotations ...
        v = box.vertices @ T[:3, :3].T + T[:3, 3]
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # ... resting on the table top
        com = T[:3, :3] @ box.center_mass + T[:3, 3]
        assert np.allclose(com[:2], 0.0, atol=1e-12)
    # a box rests on a face: one of its axes is vertical in every pose
    assert np.allclose(np.abs(poses[:, 2, :3]).max(axis=1), 1.0)
    with pytest.raises(ValueError, match=r"^coverage:"):
        resting_poses(box, coverage=0.0)
    with pytest.raises(ValueError, match=r"^max_poses:"):
        resting_poses(box, max_poses=0)
    with pytest.raises(ValueError, match=r"^merge_tolerance:"):
        resting_poses(box, merge_tolerance=-1.0)
    capped, _ = resting_poses(box, coverage=1.0, max_poses=2, merge_tolerance=None)
    assert len(capped) == 2


def test_resting_poses_that_show_the_table_the_same_shape_are_one_pose() -> None:
    # a box's opposite faces give the same resting shape (a half turn): six stable poses, three distinct
    box = trimesh.creation.box((0.04, 0.06, 0.10))
    _, raw = resting_poses(box, coverage=1.0, merge_tolerance=None)
    poses, probs = resting_poses(box, coverage=1.0)
    assert len(raw) == 6 and len(poses) == 3
    assert probs.sum() == pytest.approx(1.0) and np.all(np.diff(probs) <= 0)
    heights = sorted(float(np.ptp((box.vertices @ T[:3, :3].T)[:, 2])) for T in poses)
    assert np.allclose(heights, [0.04, 0.06, 0.10])  # one pose per face pair, each resting on that face
    # a cylinder's hull has one stable pose per side facet: all of them are "lying on its side"
    can = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)
    T_raw, p_raw = resting_poses(can, coverage=0.95, max_poses=100, merge_tolerance=None)
    T_m, p_m = resting_poses(can, coverage=0.95, max_poses=100)
    assert len(T_raw) > 40 and len(T_m) <= 2 and p_m.sum() >= 0.95
    lying = np.abs(T_m[0][2, :3] @ np.array([0.0, 0.0, 1.0])) < 1e-6  # the cylinder's axis is horizontal
    assert lying and p_m[0] == pytest.approx(p_raw[np.abs(T_raw[:, 2, 2]) < 1e-6].sum(), abs=1e-9)
    # without symmetry nothing merges: the hull of an L with legs of 10 and 8 cm (equal legs would make it
    # mirror-symmetric, and lying on its top and on its bottom face would be the same pose)
    ell = trimesh.util.concatenate([trimesh.creation.box((0.10, 0.03, 0.02)),
                                    trimesh.creation.box((0.03, 0.05, 0.02), trimesh.transformations.
                                                         translation_matrix((0.035, 0.04, 0.0)))]).convex_hull
    T_raw, p_raw = resting_poses(ell, coverage=1.0, max_poses=100, merge_tolerance=None)
    T_m, p_m = resting_poses(ell, coverage=1.0, max_poses=100)
    assert len(T_m) == len(T_raw) and np.allclose(p_m, p_raw)


def _brute_force_lowest_z(world: np.ndarray, opening: float, approach: float) -> np.ndarray:
    """(N,) lowest z of the hand's collision mesh vertices at the pose and ``approach`` metres back."""
    v = np.asarray(PANDA.mesh(opening, "collision").vertices)
    low = []
    for T in world:
        for back in (0.0, approach):
            p = v @ T[:3, :3].T + T[:3, 3] - back * T[:3, 2]
            low.append(p[:, 2].min())
    return np.asarray(low).reshape(len(world), 2).min(axis=1)


def test_candidates_never_go_through_the_table_or_the_object() -> None:
    box = trimesh.creation.box((0.03, 0.05, 0.06))
    box.apply_translation((0.0, 0.0, 0.03))  # standing on the table top z = 0
    cfg = ContextLabelConfig(n_candidates=300)
    lab = label_pose(box, cfg, rng=1)
    assert len(lab) > 100 and lab.success.any()
    world = lab.transforms
    assert np.all(_brute_force_lowest_z(world, 0.08, 0.1) >= -1e-9)
    # the closing fingers stop at the closing width, still above the table
    for T, w in zip(world[:50], lab.width[:50], strict=True):
        v = np.asarray(PANDA.mesh(float(np.clip(w, 0, 0.08)), "collision").vertices)
        assert (v @ T[:3, :3].T + T[:3, 3])[:, 2].min() >= -1e-6
    manager = trimesh.collision.CollisionManager()
    manager.add_object("box", box)
    hand = PANDA.mesh(0.08, "collision")
    for T in world[:40]:  # the open hand does not touch the object (independent FCL via trimesh)
        assert not manager.in_collision_single(hand, transform=T)
    assert np.all(np.diff(lab.quality) <= 0)  # best first
    assert np.array_equal(lab.success, lab.quality >= cfg.quality.threshold)
    # a pose whose fingers reach below the table is what the filter rejects
    below = world[:1].copy()
    below[:, 2, 3] -= 0.2
    assert not hand_above_table(below, 0.1)[0]


def test_label_in_context_covers_every_resting_pose() -> None:
    box = trimesh.creation.box((0.03, 0.04, 0.07))
    lab = label_in_context(box, ContextLabelConfig(n_candidates=60, max_poses=3), rng=0)
    assert len(lab.poses) == 3 and set(np.unique(lab.pose_index)) <= {0, 1, 2}
    for p, T in enumerate(lab.poses):  # grasps are stored in the mesh frame; posed, they clear the table
        sel = lab.for_pose(p)
        assert np.all(_brute_force_lowest_z(T[None] @ lab.transforms[sel], 0.08, 0.1) >= -1e-9)
    with pytest.raises(ValueError, match=r"^mesh:"):
        label_in_context("box")
    with pytest.raises(ValueError, match=r"^coverage:"):
        ContextLabelConfig(coverage=1.5)
