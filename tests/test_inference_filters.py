"""Tests of pcfgrasp.inference.filters: the score filter, Panda IK reachability and the collision check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcfgrasp.arm import PandaIK, pregrasp_poses
from pcfgrasp.geometry.transforms import make_transform, random_rotation
from pcfgrasp.gripper import PANDA
from pcfgrasp.inference.filters import (
    closing_filter,
    closing_region,
    closing_region_counts,
    collision_counts,
    collision_filter,
    direction_scores,
    gripper_boxes,
    reachability_filter,
    score_filter,
)


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def pose(approach, position) -> np.ndarray:
    """A gripper pose with the given approach (+z) and translation; any orthogonal closing axis."""
    a = np.asarray(approach, dtype=np.float64)
    a = a / np.linalg.norm(a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, a)
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(a, x), a], axis=1), np.asarray(position, dtype=np.float64))


# Camera 1 m in front of the robot (x = 1) and 0.5 m up, looking back at it (optical axis = robot -x),
# image "down" = robot -z. Columns of R_rc are the camera axes in robot coordinates:
#   x_cam = (0, 1, 0), y_cam = (0, 0, -1), z_cam = (-1, 0, 0)
#   => R_rc = [[0, 0, -1], [1, 0, 0], [0, -1, 0]],  t_rc = (1, 0, 0.5).
# R_rc is not symmetric (R_rc^T != R_rc), so applying the transpose gives different numbers.
R_RC = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_RC = make_transform(R_RC, np.array([1.0, 0.0, 0.5]))


def test_camera_rotation_is_proper_and_not_symmetric():
    assert np.allclose(R_RC.T @ R_RC, np.eye(3)) and np.isclose(np.linalg.det(R_RC), 1.0)
    assert not np.allclose(R_RC, R_RC.T)


def test_score_filter_hand_worked_example():
    # A grasp 0.5 m in front of the camera: p_c = (0, 0, 0.5)
    #   p_r = R_rc p_c + t_rc = 0.5 * z_cam + t = (-0.5, 0, 0) + (1, 0, 0.5) = (0.5, 0, 0.5)
    #   A = normalize(xy(p_r) - (0, 0)) = (1, 0): the robot-to-grasp direction is +x.
    # Camera-frame approaches a_c = R_rc^T a_r for the wanted robot-frame approaches a_r:
    #   away from the robot  a_r = (+1, 0, 0) -> a_c = row 0 of R_rc = (0, 0, -1)   A.a = 1  -> sigmoid(1)
    #   toward the robot     a_r = (-1, 0, 0) -> a_c = (0, 0, 1)                    A.a = -1 -> sigmoid(-1)
    #   sideways             a_r = (0, 1, 0)  -> a_c = row 1 of R_rc = (1, 0, 0)    A.a = 0  -> 0.5
    #   straight down        a_r = (0, 0, -1) -> a_c = -row 2 = (0, 1, 0)    xy(a_r) = 0 -> 0.5
    p_c = [0.0, 0.0, 0.5]
    poses = np.stack([pose(a, p_c) for a in ([0, 0, -1], [0, 0, 1], [1, 0, 0], [0, 1, 0])])
    s = np.array([0.9, 0.8, 0.6, 0.5])
    out = score_filter(poses, s, T_RC)
    expected = s * np.array([sigmoid(1.0), sigmoid(-1.0), 0.5, 0.5])
    np.testing.assert_allclose(out, expected, atol=1e-12)
    np.testing.assert_allclose(out[:2], [0.9 * 0.7310586, 0.8 * 0.2689414], atol=1e-6)
    # the score filter prefers the grasp approaching away from the robot
    assert out[0] > out[2] > out[1]


def test_score_filter_catches_transposed_rotation_bug():
    # The authors' bug: p_bug = R_rc^T p_c + t_rc. For p_c = (0, 0, 0.5):
    #   R_rc^T p_c = 0.5 * (row 2 of R_rc) = (0, -0.5, 0) -> p_bug = (1, -0.5, 0.5),
    #   A_bug = (1, -0.5) / sqrt(1.25) = (0.894, -0.447).
    # For the sideways grasp (a_r = (0, 1, 0)): correct A.a = 0 -> 0.5; buggy A.a = -0.447 -> 0.390.
    p = pose([1, 0, 0], [0, 0, 0.5])[None]
    correct = score_filter(p, np.ones(1), T_RC)[0]
    assert correct == pytest.approx(0.5, abs=1e-12)
    buggy = sigmoid(-0.5 / math.sqrt(1.25))
    assert buggy == pytest.approx(0.3901, abs=1e-4)
    assert abs(correct - buggy) > 0.1
    # the buggy math, written out, indeed gives the buggy value
    pos_bug = R_RC.T @ np.array([0, 0, 0.5]) + T_RC[:3, 3]
    A_bug = pos_bug[:2] / np.linalg.norm(pos_bug[:2])
    a_r = R_RC @ np.array([1.0, 0, 0])
    assert sigmoid(A_bug @ a_r[:2]) == pytest.approx(buggy)


def test_score_filter_catches_mean_centred_positions_bug():
    # Grasp at p_c = (0.4, 0, 0.5), approach away from the robot (a_c = (0, 0, -1), a_r = (1, 0, 0)).
    #   p_r = 0.4 * x_cam + 0.5 * z_cam + t = (0, 0.4, 0) + (-0.5, 0, 0) + (1, 0, 0.5) = (0.5, 0.4, 0.5)
    #   A = (0.5, 0.4) / sqrt(0.41) = (0.7809, 0.6247);  A.a = 0.7809 -> sigmoid = 0.6859.
    # With mean-centred positions (the cloud's mean is the grasp itself here) p_c - mean = 0 -> p_r = t_rc
    #   -> A = (1, 0) -> sigmoid(1) = 0.7311, a different answer.
    p_c = np.array([0.4, 0.0, 0.5])
    p = pose([0, 0, -1], p_c)[None]
    correct = score_filter(p, np.ones(1), T_RC)[0]
    assert correct == pytest.approx(sigmoid(0.5 / math.sqrt(0.41)), abs=1e-12)
    assert correct == pytest.approx(0.6859, abs=1e-4)
    centred = p.copy()
    centred[:, :3, 3] -= p_c
    assert score_filter(centred, np.ones(1), T_RC)[0] == pytest.approx(sigmoid(1.0))
    assert abs(correct - sigmoid(1.0)) > 0.04


def test_score_filter_robot_base_offset_and_position_choice():
    # robot base at xy (2, 0): A = normalize((0.5, 0) - (2, 0)) = (-1, 0), so "approach +x" now points
    # toward the robot: sigmoid(-1).
    p = pose([0, 0, -1], [0, 0, 0.5])[None]
    assert score_filter(p, np.ones(1), T_RC, robot_base_xy=(2.0, 0.0))[0] == pytest.approx(sigmoid(-1.0))
    # position="contact" moves p along the approach by 0.1034; for a grasp on the x axis nothing changes
    assert direction_scores(p, T_RC, position="contact")[0] == pytest.approx(sigmoid(1.0))
    # for a sideways-offset grasp the contact position changes A slightly
    q = pose([1, 0, 0], [0.0, 0.0, 0.5])[None]  # a_r = (0, 1, 0); contact at p_r + 0.1034 * (0, 1, 0)
    s_c = direction_scores(q, T_RC, position="contact")[0]
    d = 0.1034
    assert s_c == pytest.approx(sigmoid(d / math.hypot(0.5, d)), abs=1e-9)


def test_score_filter_rejects_bad_arguments():
    p = pose([0, 0, 1], [0, 0, 0.5])[None]
    with pytest.raises(ValueError, match="T_robot_camera"):
        score_filter(p, np.ones(1), np.eye(3))
    with pytest.raises(ValueError, match="T_robot_camera"):
        score_filter(p, np.ones(1), np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="scores"):
        score_filter(p, np.ones(2), T_RC)
    with pytest.raises(ValueError, match="poses"):
        score_filter(np.eye(4), np.ones(1), T_RC)
    bad = p.copy()
    bad[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="poses"):
        score_filter(bad, np.ones(1), T_RC)
    with pytest.raises(ValueError, match="position"):
        score_filter(p, np.ones(1), T_RC, position="tip")


# ---------------------------------------------------------------------------------------- reachability


@pytest.fixture(scope="module")
def ik():
    solver = PandaIK(seed=0)
    yield solver
    solver.close()


def test_ik_reaches_poses_of_random_configurations(ik):
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = ik.random_joints(rng)
        target = ik.forward(q)
        sol = ik.solve(target)
        assert sol.ok, sol
        assert sol.position_error < 1e-3 and sol.orientation_error < math.radians(0.5)
        assert ik.within_limits(sol.joints)
        reached = ik.forward(sol.joints)
        np.testing.assert_allclose(reached, target, atol=2e-3)


def test_ik_gripper_frame_is_the_hand_turned_about_z(ik):
    # the gripper and panda_hand frames share origin and z axis; T_GRIPPER_HAND is +90 deg about z, so
    # x_hand = y_gripper and y_hand = -x_gripper
    T = ik.forward(ik.rest_pose)
    import pybullet as p

    s = p.getLinkState(ik._robot, ik.hand_link, computeForwardKinematics=True, physicsClientId=ik._client)
    R_hand = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
    np.testing.assert_allclose(T[:3, 3], s[4], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], R_hand[:, 2], atol=1e-9)
    np.testing.assert_allclose(T[:3, 0], -R_hand[:, 1], atol=1e-9)
    np.testing.assert_allclose(T[:3, 1], R_hand[:, 0], atol=1e-9)


def test_ik_rejects_a_pose_two_metres_away(ik):
    far = make_transform(np.eye(3), np.array([2.0, 0.0, 0.5]))
    sol = ik.solve(far)
    assert not sol.ok
    assert sol.position_error > 0.5


def test_reachability_filter(ik):
    # top-down grasp at (0.5, 0, 0.2): approach (0, 0, -1), closing along y
    R = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    good = make_transform(R, np.array([0.5, 0.0, 0.2]))
    far = make_transform(R, np.array([2.0, 0.0, 0.2]))
    reachable, info = reachability_filter(np.stack([good, far]), pregrasp_offset=0.1, ik=ik)
    assert reachable.tolist() == [True, False]
    assert info["ok"].shape == (2, 2) and info["joints_grasp"].shape == (2, 7)
    assert info["position_error"][0].max() < 0.005
    np.testing.assert_allclose(ik.forward(info["joints_pregrasp"][0])[:3, 3], [0.5, 0.0, 0.3], atol=0.005)
    with pytest.raises(ValueError, match="pregrasp_offset"):
        reachability_filter(good[None], pregrasp_offset=-1, ik=ik)


def test_pregrasp_poses_move_back_along_the_approach():
    T = pose([0, 0, -1], [0.5, 0.0, 0.2])[None]
    np.testing.assert_allclose(pregrasp_poses(T, 0.1)[0, :3, 3], [0.5, 0.0, 0.3])


# ------------------------------------------------------------------------------------------- collision


def _box_points(lo, hi, step=0.004) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_gripper_boxes_geometry():
    boxes = gripper_boxes(0.06, approach_distance=0.1, margin=0.0)
    hand, right, left = boxes
    assert right[0, 0] == pytest.approx(0.03) and left[1, 0] == pytest.approx(-0.03)
    assert right[1, 0] - right[0, 0] == pytest.approx(PANDA.finger_thickness, abs=1e-3)
    assert right[1, 2] == pytest.approx(PANDA.finger_tip_z, abs=1e-3)
    assert right[0, 2] == pytest.approx(PANDA.finger_joint_z - 0.1, abs=1e-3)
    assert hand[1, 2] < PANDA.finger_tip_z
    # the margin never moves the inner finger faces
    m = gripper_boxes(0.06, margin=0.005)
    assert m[1, 0, 0] == pytest.approx(0.03) and m[2, 1, 0] == pytest.approx(-0.03)


def test_object_between_the_fingers_is_free():
    # a 6 cm wide box spanning the pad line, grasped with an 8 cm opening
    obj = _box_points([-0.03, -0.03, 0.07], [0.03, 0.03, 0.16])
    T = np.eye(4)[None]
    assert collision_filter(T, [0.08], obj).tolist() == [True]
    assert collision_counts(T, [0.08], obj)[0] == 0
    # too wide for the opening: the fingers land inside it
    wide = _box_points([-0.05, -0.03, 0.07], [0.05, 0.03, 0.16])
    assert collision_filter(T, [0.08], wide).tolist() == [False]


def test_wall_behind_the_hand_collides_only_with_the_approach_path():
    wall = _box_points([-0.2, -0.2, -0.06], [0.2, 0.2, -0.06], step=0.005)
    T = np.eye(4)[None]
    assert collision_filter(T, [0.08], wall, approach_distance=0.1).tolist() == [False]
    assert collision_filter(T, [0.08], wall, approach_distance=0.0).tolist() == [True]


def test_collision_is_frame_independent_and_counts_noise():
    rng = np.random.default_rng(2)
    obj = _box_points([-0.03, -0.03, 0.07], [0.03, 0.03, 0.16])
    wall = _box_points([-0.2, -0.2, -0.06], [0.2, 0.2, -0.06], step=0.005)
    noise = np.array([[0.0, 0.0, 0.02], [0.01, 0.0, 0.03]])  # two stray points inside the hand body
    scene = np.concatenate([obj, wall, noise])
    poses = np.stack([np.eye(4), np.eye(4)])
    G = make_transform(random_rotation(rng=rng), rng.normal(size=3))
    moved_scene = scene @ G[:3, :3].T + G[:3, 3]
    moved_poses = G @ poses
    ad = [0.1, 0.0]
    for dist, expect in zip(ad, ([False], [True]), strict=True):
        a = collision_filter(poses[:1], [0.08], scene, approach_distance=dist)
        b = collision_filter(moved_poses[:1], [0.08], moved_scene, approach_distance=dist)
        assert a.tolist() == b.tolist() == expect
    # the two stray points alone: tolerated with min_points=3, a collision with min_points=1
    assert collision_filter(poses[:1], [0.08], noise, approach_distance=0.0).tolist() == [True]
    assert collision_filter(poses[:1], [0.08], noise, approach_distance=0.0, min_points=1).tolist() == [False]


def test_collision_filter_validates():
    T = np.eye(4)[None]
    with pytest.raises(ValueError, match="openings"):
        collision_filter(T, [0.08, 0.02], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="scene_points"):
        collision_filter(T, [0.08], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="min_points"):
        collision_filter(T, [0.08], np.zeros((3, 3)), min_points=0)
    assert collision_filter(T, [0.08], np.zeros((0, 3))).tolist() == [True]


def test_closing_region_is_the_volume_between_the_pads():
    lo, hi = closing_region(0.06)
    assert lo[0] == pytest.approx(-0.03) and hi[0] == pytest.approx(0.03)
    assert hi[1] - lo[1] == pytest.approx(PANDA.finger_width, abs=1e-3)
    assert lo[2] == pytest.approx(PANDA.finger_joint_z, abs=1e-3)
    assert hi[2] == pytest.approx(PANDA.finger_tip_z, abs=1e-3)
    T = np.eye(4)[None]
    centre = np.array([[0.0, 0.0, 0.1034]])  # on the line between the pad centres
    assert closing_filter(T, [0.08], centre).tolist() == [True]
    assert closing_filter(T, [0.02], [[0.015, 0.0, 0.1034]]).tolist() == [False]  # beyond a 2 cm opening
    assert closing_filter(T, [0.08], [[0.0, 0.02, 0.1034]]).tolist() == [False]  # beside the fingers
    assert closing_filter(T, [0.08], [[0.0, 0.0, 0.03]]).tolist() == [False]  # in the palm, not between
    obj = _box_points([-0.03, -0.03, 0.07], [0.03, 0.03, 0.16])
    assert closing_filter(T, [0.08], obj, min_points=10).tolist() == [True]
    assert closing_filter(T, [0.08], obj, min_points=10**6).tolist() == [False]


def test_closing_counts_equal_a_mesh_containment_reference():
    import trimesh

    rng = np.random.default_rng(5)
    poses = np.stack(
        [make_transform(random_rotation(rng=rng), rng.normal(scale=0.03, size=3)) for _ in range(6)]
    )
    openings = rng.uniform(0.0, 0.08, size=6)
    pts = rng.uniform(-0.15, 0.15, size=(20000, 3))
    counts = closing_region_counts(poses, openings, pts)
    for T, o, c in zip(poses, openings, counts, strict=True):
        lo, hi = closing_region(o)
        box = trimesh.creation.box(extents=hi - lo, transform=T @ make_transform(np.eye(3), (lo + hi) / 2))
        assert c == int(box.contains(pts).sum())
    assert counts.sum() > 0


def test_closing_filter_validates():
    T = np.eye(4)[None]
    with pytest.raises(ValueError, match="openings"):
        closing_filter(T, [0.08, 0.02], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="points"):
        closing_filter(T, [0.08], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="min_points"):
        closing_filter(T, [0.08], np.zeros((3, 3)), min_points=0)
    assert closing_filter(T, [0.08], np.zeros((0, 3))).tolist() == [False]


def test_hull_hand_is_tighter_than_the_box_and_equals_mesh_containment():
    hull = PANDA.parts(0.0, kind="collision")[0].convex_hull
    T = np.eye(4)[None]
    # inside the hand's bounding box near its upper edge, but outside the tapering hand itself
    corner = np.array([[0.0, 0.028, 0.06]] * 3)
    assert not hull.contains(corner).any()
    tight = dict(approach_distance=0.0, margin=0.0)
    assert collision_filter(T, [0.08], corner, **tight).tolist() == [False]
    assert collision_filter(T, [0.08], corner, **tight, hand_model="hull").tolist() == [True]
    # random points: hull counts (no margin, no approach) equal trimesh's containment in the hull plus the
    # finger boxes
    rng = np.random.default_rng(3)
    pts = rng.uniform([-0.12, -0.05, -0.05], [0.12, 0.05, 0.13], size=(20000, 3))
    counts = collision_counts(T, [0.05], pts, approach_distance=0.0, margin=0.0, hand_model="hull")
    fingers = gripper_boxes(0.05)[1:]
    in_fingers = np.zeros(len(pts), bool)
    for lo, hi in fingers:
        in_fingers |= np.all((pts >= lo) & (pts <= hi), axis=1)
    assert counts[0] == int((hull.contains(pts) | in_fingers).sum())
    # the approach sweep: a point 5 cm behind the hand's base is inside the swept hull only
    behind = np.array([[0.0, 0.0, -0.07]] * 3)
    assert collision_filter(T, [0.08], behind, approach_distance=0.0, hand_model="hull").tolist() == [True]
    assert collision_filter(T, [0.08], behind, approach_distance=0.1, hand_model="hull").tolist() == [False]
    with pytest.raises(ValueError, match="hand_model"):
        collision_counts(T, [0.08], pts, hand_model="sphere")
