"""Tests of pcfgrasp.inference.preprocess: back-projection, outlier removal, FPS sampling and centring."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pcfgrasp.camera import REALSENSE_D435
from pcfgrasp.inference.preprocess import (
    PreprocessConfig,
    adaptive_outlier_mask,
    object_points_from_depth,
    prepare_points,
    remove_radius_outliers,
    uncenter_poses,
)
from pcfgrasp.validation import check_points


def _sphere(n: int, radius: float = 0.05, centre=(0.0, 0.0, 0.7), seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return (v / np.linalg.norm(v, axis=1, keepdims=True)) * radius + np.asarray(centre)


def _disc_depth(z: float = 0.6, r_px: int = 60) -> tuple[np.ndarray, np.ndarray]:
    h, w = REALSENSE_D435.shape
    v, u = np.mgrid[:h, :w]
    mask = (u - 320) ** 2 + (v - 240) ** 2 < r_px**2
    depth = np.where(mask, z, 1.5).astype(np.float32)
    return depth, mask


# ---------------------------------------------------------------------------------------------- config


def test_config_defaults_follow_the_spec():
    c = PreprocessConfig()
    assert c.z_range == (0.2, 1.8)
    assert c.n_points == 1024
    assert c.outlier_radius == 0.01 and c.outlier_min_neighbors == 180
    assert c.outliers_enabled
    assert not PreprocessConfig(outlier_radius=None).outliers_enabled
    assert not PreprocessConfig(outlier_min_neighbors=0).outliers_enabled


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"z_range": (1.0, 0.5)}, "z_range"),
        ({"z_range": (-1.0, 0.5)}, "z_range"),
        ({"z_range": "near"}, "z_range"),
        ({"n_points": 0}, "n_points"),
        ({"max_points": 100}, "max_points"),
        ({"outlier_radius": -0.01}, "outlier_radius"),
        ({"outlier_min_neighbors": -1}, "outlier_min_neighbors"),
        ({"outlier_max_fraction": 1.0}, "outlier_max_fraction"),
        ({"fps_mode": "slow"}, "fps_mode"),
        ({"depth_scale": 0.0}, "depth_scale"),
    ],
)
def test_config_rejects_bad_values(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PreprocessConfig(**kwargs)


# ----------------------------------------------------------------------------------------- depth input


def test_object_points_from_depth_backprojects_the_mask():
    depth, mask = _disc_depth()
    pts = object_points_from_depth(depth, REALSENSE_D435.K, mask)
    assert pts.dtype == np.float32 and pts.shape == (int(mask.sum()), 3)
    np.testing.assert_allclose(pts[:, 2], 0.6, atol=1e-6)
    # pixel (320, 240) -> x = (320 - cx) z / fx
    K = REALSENSE_D435.K
    expected_x = (320 - K[0, 2]) * 0.6 / K[0, 0]
    assert np.min(np.abs(pts[:, 0] - expected_x)) < 1e-6


def test_object_points_from_depth_applies_z_range_and_scale():
    depth, mask = _disc_depth(z=0.6)
    depth_mm = (depth * 1000).astype(np.uint16)
    pts = object_points_from_depth(depth_mm, REALSENSE_D435, mask, PreprocessConfig(depth_scale=0.001))
    np.testing.assert_allclose(pts[:, 2], 0.6, atol=1e-6)
    with pytest.raises(ValueError, match="depth"):
        object_points_from_depth(depth, REALSENSE_D435, mask, PreprocessConfig(z_range=(0.8, 1.8)))


def test_object_points_from_depth_errors_name_the_argument():
    depth, mask = _disc_depth()
    with pytest.raises(ValueError, match="mask"):
        object_points_from_depth(depth, REALSENSE_D435.K, mask[:-1])
    with pytest.raises(ValueError, match="mask"):
        object_points_from_depth(depth, REALSENSE_D435.K, np.zeros_like(mask))
    with pytest.raises(ValueError, match="K"):
        object_points_from_depth(depth, np.eye(2), mask)
    small = np.zeros_like(mask)
    small[240, 320:330] = True  # 10 pixels < 64
    with pytest.raises(ValueError, match="depth"):
        object_points_from_depth(depth, REALSENSE_D435.K, small)


# ---------------------------------------------------------------------------------------- outliers


def test_remove_radius_outliers_fixed_rule():
    rng = np.random.default_rng(0)
    dense = rng.uniform(-0.01, 0.01, size=(500, 3))
    far = np.array([[0.5, 0.5, 0.5], [-0.5, 0.2, 0.1]])
    pts = np.concatenate([dense, far])
    kept, keep = remove_radius_outliers(pts, radius=0.01, min_neighbors=5, return_mask=True)
    assert keep[:500].all() and not keep[500:].any()
    assert len(kept) == 500
    with pytest.raises(ValueError, match="radius"):
        remove_radius_outliers(pts, radius=0.0)
    with pytest.raises(ValueError, match="min_neighbors"):
        remove_radius_outliers(pts, min_neighbors=-2)


def test_adaptive_outliers_skip_small_clouds():
    pts = _sphere(1000)  # < outlier_min_cloud_points
    assert adaptive_outlier_mask(pts, PreprocessConfig()).all()


def test_adaptive_outliers_remove_isolated_points_of_a_sparse_cloud():
    # a D435-like object at ~1.2 m: far fewer than 180 neighbours within 1 cm, so the fixed rule would
    # delete every point; the adaptive rule keeps the object and drops the isolated points
    obj = _sphere(5000, radius=0.06)
    rng = np.random.default_rng(3)
    noise = rng.uniform(-0.3, 0.3, size=(30, 3)) + np.array([0.0, 0.0, 0.7])
    pts = np.concatenate([obj, noise])
    fixed = remove_radius_outliers(pts, 0.01, 180, return_mask=True)[1]
    assert fixed.sum() < 64
    keep = adaptive_outlier_mask(pts, PreprocessConfig())
    assert keep[:5000].mean() > 0.97
    assert keep[5000:].sum() <= 2


def test_adaptive_outliers_never_remove_more_than_the_cap():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, size=(3000, 3))  # uniformly sparse: nearly everything "isolated"
    cfg = PreprocessConfig(outlier_relative_density=10.0, outlier_max_fraction=0.2)
    keep = adaptive_outlier_mask(pts, cfg)
    assert (~keep).sum() <= int(0.2 * len(pts))


# ------------------------------------------------------------------------------------- prepare_points


def test_prepare_points_samples_and_centres():
    pts = _sphere(5000)
    sampled, mean = prepare_points(pts, seed=0)
    assert sampled.shape == (1024, 3) and sampled.dtype == np.float32
    assert mean.shape == (3,)
    np.testing.assert_allclose(sampled.mean(axis=0), 0.0, atol=1e-5)
    # the samples are points of the cloud
    cloud = {tuple(np.round(p, 5)) for p in pts}
    assert all(tuple(np.round(p, 5)) in cloud for p in (sampled + mean)[:50])
    # FPS spreads: the minimum pairwise spacing is much larger than for the first 1024 raw points
    d = np.linalg.norm(sampled[:, None] - sampled[None], axis=-1) + np.eye(1024)
    raw = pts[:1024]
    d_raw = np.linalg.norm(raw[:, None] - raw[None], axis=-1) + np.eye(1024)
    assert d.min() > 2 * d_raw.min()


def test_prepare_points_repeats_small_clouds():
    pts = _sphere(100)
    sampled, _ = prepare_points(pts)
    assert sampled.shape == (1024, 3)
    assert len(np.unique(np.round(sampled, 6), axis=0)) == 100


def test_prepare_points_downsamples_huge_clouds_quickly():
    # 10 million points: a random subset first, so neither memory nor time explodes
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(10_000_000, 3)).astype(np.float32) * 0.05 + np.float32(0.7)
    t0 = time.perf_counter()
    sampled, mean = prepare_points(pts, PreprocessConfig(max_points=20_000), seed=0)
    assert time.perf_counter() - t0 < 15
    assert sampled.shape == (1024, 3)
    np.testing.assert_allclose(mean, 0.7, atol=0.01)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((100, 2)), r"points: expected shape \(N, 3\)"),
        (np.zeros((5, 100, 3)), r"points: expected shape \(N, 3\)"),
        (np.zeros((10, 3)), "at least 64"),
        (np.array([["a", "b", "c"]] * 100), "numeric"),
    ],
)
def test_prepare_points_rejects_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        prepare_points(bad)


def test_prepare_points_rejects_nan_and_inf():
    pts = _sphere(200)
    for v in (np.nan, np.inf):
        bad = pts.copy()
        bad[7, 1] = v
        with pytest.raises(ValueError, match="points: 1 of 200 points contain NaN or inf"):
            prepare_points(bad)


def test_check_points_accepts_torch():
    import torch

    out = check_points(torch.zeros(70, 3))
    assert out.shape == (70, 3) and out.dtype == np.float64


def test_uncenter_poses_inverts_centring():
    pts = _sphere(2000)
    sampled, mean = prepare_points(pts)
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, 3] = sampled[:3]
    back = uncenter_poses(poses, mean)
    np.testing.assert_allclose(back[:, :3, 3], sampled[:3] + mean, atol=1e-6)
    np.testing.assert_array_equal(back[:, :3, :3], poses[:, :3, :3])
    with pytest.raises(ValueError, match="mean"):
        uncenter_poses(poses, np.zeros(2))


# the close-pairs path and the ball-query path (the 5000-point case takes ~3 s: slow)
@pytest.mark.parametrize("n", [500, pytest.param(5000, marks=pytest.mark.slow)])
def test_radius_neighbor_counts_match_brute_force(n: int) -> None:
    from pcfgrasp.inference.preprocess import _PAIR_COUNT_MAX_POINTS, radius_neighbor_counts

    assert (n <= _PAIR_COUNT_MAX_POINTS) == (n == 500)
    rng = np.random.default_rng(n)
    pts = rng.uniform(-0.05, 0.05, size=(n, 3))
    pts[1] = pts[0]  # a duplicate counts as a neighbour (distance 0)
    r = 0.012
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    ref = (d <= r).sum(1) - 1
    got = radius_neighbor_counts(pts, r)
    assert got.dtype == np.int64 and got.shape == (n,)
    np.testing.assert_array_equal(got, ref)
    assert got[0] >= 1
