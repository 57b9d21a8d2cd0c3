"""Table-free label grasps: analytic cases and a brute-force check against the posed gripper mesh."""

from __future__ import annotations

import numpy as np
import pytest

from pcfgrasp.data.table import table_free_grasps
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH, grasp_poses
from pcfgrasp.gripper import PANDA


def _grasp(centre, approach, baseline, width=0.04):
    """One grasp as contacts + directions around a centre point, world frame."""
    c = np.asarray(centre, float)
    b = np.asarray(baseline, float) / np.linalg.norm(baseline)
    pts = np.stack([c - b * width / 2, c + b * width / 2])[None]
    return pts, np.asarray(approach, float)[None], b[None], np.array([width])


def test_analytic_cases() -> None:
    eye = np.eye(4)
    # From above, 5 cm up: free. The same grasp approached from below the table: not free.
    assert table_free_grasps(*_grasp([0, 0, 0.05], [0, 0, -1], [1, 0, 0]), eye).all()
    assert not table_free_grasps(*_grasp([0, 0, 0.05], [0, 0, 1], [1, 0, 0]), eye).any()
    # From the side, closing vertically at 5 cm: the lower finger (and the 20 cm wide hand) hit the table.
    assert not table_free_grasps(*_grasp([0, 0, 0.05], [1, 0, 0], [0, 0, 1]), eye).any()
    # From the side, closing horizontally: free when the hand's half depth (3.2 cm) clears the table.
    assert table_free_grasps(*_grasp([0, 0, 0.05], [1, 0, 0], [0, 1, 0]), eye).all()
    assert not table_free_grasps(*_grasp([0, 0, 0.02], [1, 0, 0], [0, 1, 0]), eye).any()
    # Slightly upward approach: the grasp pose clears the table but the pre-grasp 10 cm back does not.
    a = np.array([1.0, 0.0, 0.8])
    g = _grasp([0, 0, 0.12], a / np.linalg.norm(a), [0, 1, 0])
    assert table_free_grasps(*g, eye, approach_distance=0.0).all()
    assert not table_free_grasps(*g, eye, approach_distance=0.1).any()
    # The table frame may differ from the contacts' frame: lift the world by 10 cm.
    lift = np.eye(4)
    lift[2, 3] = 0.1
    assert table_free_grasps(*_grasp([0, 0, 0.02], [1, 0, 0], [0, 1, 0]), lift).all()


def test_matches_brute_force_on_the_posed_mesh() -> None:
    rng = np.random.default_rng(0)
    k = 200
    centre = rng.uniform([-0.05, -0.05, 0.0], [0.05, 0.05, 0.12], size=(k, 3))
    b = rng.normal(size=(k, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    a = rng.normal(size=(k, 3))
    a -= (a * b).sum(1, keepdims=True) * b
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    w = rng.uniform(0.01, 0.08, size=k)
    pts = np.stack([centre - b * w[:, None] / 2, centre + b * w[:, None] / 2], axis=1)
    T = np.eye(4)
    T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if np.linalg.det(T[:3, :3]) < 0:
        T[:3, 0] *= -1
    # Contacts given in a frame F = T^-1 (world): the function must move them to the world itself.
    Tinv = np.linalg.inv(T)
    pts_f = pts @ Tinv[:3, :3].T + Tinv[:3, 3]
    got = table_free_grasps(pts_f, a @ Tinv[:3, :3].T, b @ Tinv[:3, :3].T, w, T)
    verts = PANDA.mesh(0.08).vertices  # all mesh vertices, not the hull
    poses = grasp_poses(pts[:, 0], a, b, w, gripper_depth=GRIPPER_DEPTH)
    want = np.empty(k, bool)
    for i in range(k):
        pre = poses[i].copy()
        pre[:3, 3] -= 0.1 * pre[:3, 2]  # the pre-grasp 10 cm back along the approach
        z_final = (verts @ poses[i][:3, :3].T + poses[i][:3, 3])[:, 2].min()
        z_pre = (verts @ pre[:3, :3].T + pre[:3, 3])[:, 2].min()
        want[i] = min(z_final, z_pre) >= 0.0
    assert 0 < want.sum() < k  # both outcomes occur
    np.testing.assert_array_equal(got, want)


def test_validation() -> None:
    pts, a, b, w = _grasp([0, 0, 0.05], [0, 0, -1], [1, 0, 0])
    with pytest.raises(ValueError, match="contact_points"):
        table_free_grasps(pts[0], a, b, w, np.eye(4))
    with pytest.raises(ValueError, match="approach"):
        table_free_grasps(pts, a[0], b, w, np.eye(4))
    with pytest.raises(ValueError, match="T_world_frame"):
        table_free_grasps(pts, a, b, w, np.eye(3))
    with pytest.raises(ValueError, match="approach_distance"):
        table_free_grasps(pts, a, b, w, np.eye(4), approach_distance=-1.0)
    assert table_free_grasps(np.zeros((0, 2, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                             np.eye(4)).shape == (0,)
