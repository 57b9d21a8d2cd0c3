from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from pcfgrasp.geometry import make_transform, random_rotation
from pcfgrasp.gripper import CONTROL_POINTS, PANDA, SYMMETRIC_CONTROL_POINTS, T_GRIPPER_HAND


def test_dimensions() -> None:
    assert PANDA.max_opening == pytest.approx(0.08)
    assert PANDA.gripper_depth == pytest.approx(0.1034)
    assert PANDA.finger_tip_z == pytest.approx(0.112204)
    np.testing.assert_allclose(PANDA.finger_pad_centers(), [[0.0399, 0, 0.1034], [-0.0399, 0, 0.1034]])


def test_control_points_and_symmetry() -> None:
    assert CONTROL_POINTS.shape == (5, 3)
    # the symmetric set is the gripper turned 180 degrees about its approach axis (z)
    rz = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(CONTROL_POINTS @ rz.T, SYMMETRIC_CONTROL_POINTS, atol=1e-12)
    T = make_transform(random_rotation(3, 0), np.zeros((3, 3)))
    a = PANDA.posed_control_points(T)
    b = PANDA.posed_control_points(T, symmetric=True)
    assert a.shape == (3, 5, 3)
    np.testing.assert_allclose(a[:, [0, 2, 1, 4, 3]], b, atol=1e-12)


@pytest.mark.parametrize("opening", [0.0, 0.03, 0.08])
def test_mesh_fingers_follow_opening(opening: float) -> None:
    hand, left, right = PANDA.parts(opening)
    # inner finger faces sit at x = -+opening/2 (URDF left finger at -x); fingers end at the tip height
    assert left.bounds[1, 0] == pytest.approx(-opening / 2, abs=2e-4)
    assert right.bounds[0, 0] == pytest.approx(opening / 2, abs=2e-4)
    assert left.bounds[1, 2] == pytest.approx(PANDA.finger_tip_z, abs=5e-4)
    # fingers are as wide (y) as the documented finger width
    assert left.extents[1] == pytest.approx(PANDA.finger_width, abs=5e-4)
    assert hand.bounds[1, 2] < PANDA.finger_joint_z + 0.01


def test_mesh_matches_acronym_collision_mesh(acronym_dir) -> None:
    ref = trimesh.load(acronym_dir / "franka_gripper_collision_mesh.stl")
    ours = PANDA.mesh(0.08, kind="collision")
    d_ref, _ = cKDTree(ours.vertices).query(ref.vertices)
    d_ours, _ = cKDTree(ref.vertices).query(ours.vertices)
    assert max(d_ref.max(), d_ours.max()) < 1e-5


def test_visual_mesh_and_bad_opening() -> None:
    m = PANDA.mesh(0.05, kind="visual")
    assert len(m.faces) > 1000
    with pytest.raises(ValueError, match="opening"):
        PANDA.mesh(0.1)
    with pytest.raises(ValueError, match="kind"):
        PANDA.mesh(0.05, kind="fancy")


def test_hand_and_tcp_frames_match_the_panda_urdf_forward_kinematics() -> None:
    import pybullet as pb

    from pcfgrasp.gripper import gripper_poses_from_tcp, hand_poses, panda_urdf_path, tcp_poses

    cid = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(panda_urdf_path(), useFixedBase=True, physicsClientId=cid)
        links = {pb.getJointInfo(robot, j, physicsClientId=cid)[12].decode(): j
                 for j in range(pb.getNumJoints(robot, physicsClientId=cid))}
        joints = {pb.getJointInfo(robot, j, physicsClientId=cid)[1].decode(): j
                  for j in range(pb.getNumJoints(robot, physicsClientId=cid))}
        rng = np.random.default_rng(0)

        def link_pose(name: str) -> np.ndarray:
            s = pb.getLinkState(robot, links[name], computeForwardKinematics=True, physicsClientId=cid)
            T = np.eye(4)
            T[:3, :3] = np.asarray(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
            T[:3, 3] = s[4]
            return T

        for _ in range(5):
            for k in range(1, 8):
                pb.resetJointState(robot, joints[f"panda_joint{k}"], rng.uniform(-1.5, 1.5),
                                   physicsClientId=cid)
            half = rng.uniform(0.0, 0.04)  # each finger's travel: the opening is twice it
            for k in (1, 2):
                pb.resetJointState(robot, joints[f"panda_finger_joint{k}"], half, physicsClientId=cid)
            T_hand = link_pose("panda_hand")
            gripper = T_hand @ np.linalg.inv(T_GRIPPER_HAND)  # what the planner would have returned
            assert np.allclose(hand_poses(gripper), T_hand, atol=1e-12)
            tcp = tcp_poses(gripper)
            left, right = link_pose("panda_leftfinger")[:3, 3], link_pose("panda_rightfinger")[:3, 3]
            # the fingers move along the gripper frame's x axis (the TCP's y), symmetric about the TCP axis
            assert np.allclose(left - right, 2 * half * gripper[:3, 0], atol=1e-6) or np.allclose(
                right - left, 2 * half * gripper[:3, 0], atol=1e-6)
            assert np.isclose(abs(tcp[:3, 1] @ gripper[:3, 0]), 1.0, atol=1e-12)  # hand y = -gripper x
            mid = (left + right) / 2  # on the hand's axis, where the finger joints sit (0.0584 m)
            assert np.allclose(tcp[:3, 3] - mid, (PANDA.gripper_depth - 0.0584) * T_hand[:3, 2], atol=1e-6)
            # the URDF's own grasp target (0.105 m along the hand's z) is 1.6 mm beyond Franka's 0.1034 m TCP
            target = link_pose("panda_grasptarget")[:3, 3]
            assert np.allclose(target - tcp[:3, 3], (0.105 - PANDA.gripper_depth) * T_hand[:3, 2], atol=1e-6)
            assert np.allclose(gripper_poses_from_tcp(tcp), gripper, atol=1e-12)
    finally:
        pb.disconnect(cid)
    with pytest.raises(ValueError, match=r"^poses: expected shape"):
        tcp_poses(np.eye(3))


def test_hand_meshes_from_a_pybullet_data_copy(tmp_path, monkeypatch) -> None:
    """PCFGRASP_PYBULLET_DATA: the hand's meshes from a folder laid out as pybullet_data (no pybullet)."""
    import shutil

    from pcfgrasp import gripper

    src = gripper.pybullet_data_dir()
    for kind in ("collision", "visual"):
        dst = tmp_path / "franka_panda" / "meshes" / kind
        dst.mkdir(parents=True)
        for part in ("hand", "finger"):
            shutil.copy(f"{src}/franka_panda/meshes/{kind}/{part}.obj", dst)
    expected = gripper._load_part("collision", "hand")
    monkeypatch.setenv("PCFGRASP_PYBULLET_DATA", str(tmp_path))
    gripper._load_part.cache_clear()
    try:
        assert gripper.pybullet_data_dir() == str(tmp_path)
        got = gripper._load_part("collision", "hand")
        np.testing.assert_array_equal(got.vertices, expected.vertices)
        monkeypatch.setenv("PCFGRASP_PYBULLET_DATA", str(tmp_path / "missing"))
        with pytest.raises(FileNotFoundError, match="PCFGRASP_PYBULLET_DATA"):
            gripper.pybullet_data_dir()
    finally:
        gripper._load_part.cache_clear()
