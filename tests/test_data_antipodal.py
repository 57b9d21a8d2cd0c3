from __future__ import annotations

import math
import time

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.antipodal import AntipodalConfig, sample_antipodal_grasps, sample_surface
from pcfgrasp.data.collision import gripper_in_collision
from pcfgrasp.data.contacts import finger_contacts
from pcfgrasp.gripper import PANDA


@pytest.fixture(scope="module")
def mug_like() -> trimesh.Trimesh:
    """An open cup with 4 mm walls (a revolved profile): concave, watertight, 7 cm wide, 9 cm tall."""
    profile = np.array([[0, 0], [0.035, 0], [0.035, 0.09], [0.031, 0.09], [0.031, 0.006], [0, 0.006]])
    return trimesh.creation.revolve(profile, sections=48)


@pytest.mark.slow
def test_at_least_2000_collision_free_candidates_fast(mug_like: trimesh.Trimesh) -> None:
    t0 = time.perf_counter()
    cand = sample_antipodal_grasps(mug_like, 2000, rng=0)
    dt = time.perf_counter() - t0
    print(
        f"\n{len(cand)} candidates in {dt:.2f} s = {len(cand) / dt:.0f} candidates/s "
        f"({cand.n_poses} poses collision-checked)"
    )
    assert len(cand) == 2000
    assert dt < 10.0
    tr = cand.transforms
    # Proper rigid transforms, x = the closing axis from contact 0 to contact 1.
    r = tr[:, :3, :3]
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    axis = cand.contacts[:, 1] - cand.contacts[:, 0]
    np.testing.assert_allclose(axis / np.linalg.norm(axis, axis=1, keepdims=True), r[:, :, 0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), cand.widths)
    assert (cand.widths <= 0.08).all()
    # The pad line goes through the contacts' midpoint.
    mid = cand.contacts.mean(1)
    np.testing.assert_allclose(tr[:, :3, 3] + PANDA.gripper_depth * r[:, :, 2], mid, atol=1e-12)
    # Contacts on the surface, antipodal within the cone.
    _, dist, tri = mug_like.nearest.on_surface(cand.contacts.reshape(-1, 3))
    assert dist.max() < 1e-6
    normals = mug_like.face_normals[tri].reshape(-1, 2, 3)
    cos = math.cos(math.atan(AntipodalConfig().friction)) - 1e-6
    assert (np.einsum("ni,ni->n", r[:, :, 0], -normals[:, 0]) >= cos).mean() > 0.99
    assert (np.einsum("ni,ni->n", r[:, :, 0], normals[:, 1]) >= cos).mean() > 0.99
    # Collision-free at the open width (independent re-check).
    assert not gripper_in_collision(mug_like, tr).any()
    # Most candidates give finger-pad contacts.
    assert finger_contacts(mug_like, tr).valid.mean() > 0.9


def test_deterministic_and_config_checks() -> None:
    box = trimesh.creation.box([0.05, 0.06, 0.07])
    a = sample_antipodal_grasps(box, 100, rng=3)
    b = sample_antipodal_grasps(box, 100, rng=3)
    np.testing.assert_array_equal(a.transforms, b.transforms)
    c = sample_antipodal_grasps(box, 100, rng=4)
    assert not np.array_equal(a.transforms, c.transforms)
    # A box wider than the hand everywhere has no candidates.
    big = trimesh.creation.box([0.2, 0.2, 0.2])
    none = sample_antipodal_grasps(big, 10, AntipodalConfig(max_rounds=2, batch_size=200), rng=0)
    assert len(none) == 0 and none.transforms.shape == (0, 4, 4)
    with pytest.raises(ValueError, match="friction"):
        AntipodalConfig(friction=0)
    with pytest.raises(ValueError, match="max_width"):
        AntipodalConfig(max_width=0.2)
    with pytest.raises(ValueError, match="n"):
        sample_antipodal_grasps(box, 0)


def test_surface_sampling_is_area_uniform() -> None:
    box = trimesh.creation.box([0.1, 0.01, 0.01])
    pts, normals = sample_surface(box, 20000, np.random.default_rng(0))
    big_faces = np.abs(normals[:, 0]) < 0.5  # the four long faces hold 40/42 of the area
    assert abs(big_faces.mean() - 40 / 42) < 0.01
    np.testing.assert_allclose(np.abs(pts).max(0), [0.05, 0.005, 0.005], atol=1e-9)
