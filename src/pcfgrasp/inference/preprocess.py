"""Object point clouds for the network: back-projection, cleaning, farthest point sampling, centring.

The steps of METHOD.md section 1.2-1.3:

1. :func:`object_points_from_depth` back-projects the masked pixels of a depth image into the camera frame
   (OpenCV: x right, y down, z forward, metres) and drops invalid depth (0, NaN, inf, outside ``z_range``).
2. :func:`prepare_points` validates an (N, 3) camera-frame cloud, subsamples huge clouds cheaply
   (uniform random subset of ``max_points``), removes sparse outliers (:func:`remove_radius_outliers`,
   adaptive, see :class:`PreprocessConfig`), takes ``n_points`` (1024) points by farthest point sampling
   and centres them on their mean. The network works in that centred frame; :func:`uncenter_poses` moves
   its grasp poses back into the camera frame.

Input point clouds must be in the camera frame of the view they were captured from: the network was trained
on single camera views, centred but not rotated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from pcfgrasp.camera import Intrinsics
from pcfgrasp.observation import Observation
from pcfgrasp.validation import check_int, check_number, check_points

#: The fewest valid points :func:`prepare_points` accepts (FPS of 1024 from fewer repeats points cyclically).
MIN_POINTS: int = 64


@dataclass(frozen=True)
class PreprocessConfig:
    """Settings of the object-cloud preprocessing (metres, camera frame).

    Attributes:
        z_range: (z_min, z_max) depth window in metres for back-projection, or ``None`` for none. Default
            (0.2, 1.8) as Contact-GraspNet and the authors' robot code.
        depth_scale: factor from depth-image units to metres (1.0 for metres, 0.001 for millimetres);
            ``None`` (default): float depth is metres and integer depth must say its unit
            (:class:`~pcfgrasp.observation.Observation`).
        n_points: points sampled by FPS for the network (1024).
        max_points: clouds with more points are first reduced to a uniformly random subset of this size
            (cheap, O(N)), so that e.g. a 10-million-point input needs neither a huge KD-tree nor a huge FPS.
            Default 50 000 (why: ``docs/measurements.md``, section "Preprocessing").
        outlier_radius: radius of the radius-outlier removal in metres (0.01, the authors' value), or
            ``None`` to disable it.
        outlier_min_neighbors: neighbours (other points) a point needs within ``outlier_radius`` to be
            kept (180, the authors' value for a full 640x480 RealSense D435 cloud); 0 disables the removal.
        outlier_min_cloud_points: the removal runs only on clouds with at least this many points (after
            the ``max_points`` subsampling); smaller clouds are too sparse for a neighbour count to mean
            anything (a D435 object at 1 m has ~1.6 mm pixel spacing, a 2000-point cloud is an object of a
            few centimetres).
        outlier_relative_density: the threshold actually used is
            ``min(outlier_min_neighbors * keep_ratio, outlier_relative_density * median_count)``, where
            ``keep_ratio`` is the fraction kept by the ``max_points`` subsampling and ``median_count`` the
            cloud's median neighbour count. The first term is the authors' rule (scaled to the subsampled
            density); the second keeps the rule meaningful for sparser clouds (farther objects, other
            cameras), where a fixed 180 would delete the whole object: a point is an outlier when it has
            fewer than this fraction of the typical neighbour count.
        outlier_max_fraction: the removal never deletes more than this fraction of the points; if the
            threshold would, only the ``outlier_max_fraction`` sparsest points (fewest neighbours) are
            removed.
        min_points: clouds with fewer valid points are rejected (ValueError); if the outlier removal would
            leave fewer, it is skipped.
        fps_mode: ``"fast"`` or ``"exact"``, passed to :func:`pcfgrasp.ops.farthest_point_sample`.
    """

    z_range: tuple[float, float] | None = (0.2, 1.8)
    depth_scale: float | None = None
    n_points: int = 1024
    max_points: int = 50_000
    outlier_radius: float | None = 0.01
    outlier_min_neighbors: int = 180
    outlier_min_cloud_points: int = 2000
    outlier_relative_density: float = 0.25
    outlier_max_fraction: float = 0.2
    min_points: int = MIN_POINTS
    fps_mode: str = "fast"

    def __post_init__(self) -> None:
        if self.z_range is not None:
            try:
                lo, hi = (float(v) for v in self.z_range)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"z_range: expected (z_min, z_max) in metres, got {self.z_range!r}") from exc
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or lo >= hi:
                raise ValueError(f"z_range: expected 0 <= z_min < z_max (metres), got {self.z_range!r}")
            object.__setattr__(self, "z_range", (lo, hi))
        if self.depth_scale is not None:
            _positive(self.depth_scale, "depth_scale")
        check_int(self.n_points, "n_points")
        check_int(self.max_points, "max_points")
        check_int(self.min_points, "min_points")
        if self.max_points < self.n_points:
            raise ValueError(f"max_points: must be >= n_points ({self.n_points}), got {self.max_points}")
        if self.outlier_radius is not None:
            _positive(self.outlier_radius, "outlier_radius")
        if isinstance(self.outlier_min_neighbors, bool) or not isinstance(self.outlier_min_neighbors, int):
            raise ValueError(
                f"outlier_min_neighbors: expected an integer, got {self.outlier_min_neighbors!r}"
            )
        if self.outlier_min_neighbors < 0:
            raise ValueError(f"outlier_min_neighbors: expected >= 0, got {self.outlier_min_neighbors}")
        check_int(self.outlier_min_cloud_points, "outlier_min_cloud_points")
        _positive(self.outlier_relative_density, "outlier_relative_density")
        f = float(self.outlier_max_fraction)
        if not (0.0 <= f < 1.0):
            raise ValueError(
                f"outlier_max_fraction: expected a fraction in [0, 1), got {self.outlier_max_fraction}"
            )
        if self.fps_mode not in ("fast", "exact"):
            raise ValueError(f"fps_mode: expected 'fast' or 'exact', got {self.fps_mode!r}")

    @property
    def outliers_enabled(self) -> bool:
        """True when the radius-outlier removal is switched on."""
        return self.outlier_radius is not None and self.outlier_min_neighbors > 0


def _positive(value: object, name: str) -> None:
    check_number(value, name, 0.0, what="a positive number", open_lo=True)


def object_points_from_depth(
    depth: np.ndarray,
    K: np.ndarray | Intrinsics,
    mask: np.ndarray | None = None,
    config: PreprocessConfig | None = None,
) -> np.ndarray:
    """Back-project the object pixels of a depth image to camera-frame points.

    Uses :func:`pcfgrasp.camera.depth_to_points` (OpenCV pinhole model) with ``config.z_range`` and
    ``config.depth_scale``. No subsampling or outlier removal here (see :func:`prepare_points`).

    Args:
        depth: (H, W) depth image; metres times ``1 / config.depth_scale``. 0, NaN and inf are invalid.
        K: (3, 3) camera matrix or :class:`~pcfgrasp.camera.Intrinsics`.
        mask: optional (H, W) boolean mask of the target object; ``None`` keeps every valid pixel.
        config: preprocessing settings (defaults if ``None``).

    Returns:
        (N, 3) float32 points in metres, camera frame.

    Raises:
        ValueError: bad shapes, an empty mask, no valid depth left, or fewer than ``config.min_points``
            valid points (the message names the argument).
    """
    config = config or PreprocessConfig()
    obs = Observation(depth=depth, K=K, mask=mask, depth_scale=config.depth_scale)
    return obs.object_points(config.z_range, config.min_points)


#: Up to this many points, neighbours are counted from the list of close pairs (at most N(N-1)/2 pairs,
#: 134 MB for 4096 points; why: ``docs/measurements.md``, section "Preprocessing").
_PAIR_COUNT_MAX_POINTS = 4096


def radius_neighbor_counts(points: np.ndarray, radius: float) -> np.ndarray:
    """(N,) number of OTHER points within ``radius`` (metres, distance <= radius) of each point.

    scipy's cKDTree: the close pairs of small clouds (:data:`_PAIR_COUNT_MAX_POINTS`), else a ball query
    per point; both count the same points.
    """
    tree = cKDTree(points)
    if len(points) <= _PAIR_COUNT_MAX_POINTS:
        pairs = tree.query_pairs(r=radius, output_type="ndarray")
        return np.bincount(pairs.ravel(), minlength=len(points)).astype(np.int64)
    counts = tree.query_ball_point(points, r=radius, return_length=True, workers=-1)
    return np.asarray(counts, dtype=np.int64) - 1


def remove_radius_outliers(
    points: np.ndarray,
    radius: float = 0.01,
    min_neighbors: int = 180,
    return_mask: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Plain radius outlier removal: keep points with at least ``min_neighbors`` others within ``radius``.

    This is the fixed rule of the authors' robot code (0.01 m, 180 neighbours). :func:`prepare_points`
    applies an adaptive version of it (see :class:`PreprocessConfig`).

    Args:
        points: (N, 3) points in metres, any frame.
        radius: neighbourhood radius in metres (> 0).
        min_neighbors: neighbours required (>= 0; the point itself does not count).
        return_mask: also return the (N,) boolean keep mask.

    Returns:
        (K, 3) kept points (same dtype as the input), and the mask with ``return_mask``.
    """
    pts = check_points(points, "points", min_points=1)
    _positive(radius, "radius")
    if isinstance(min_neighbors, bool) or int(min_neighbors) != min_neighbors or min_neighbors < 0:
        raise ValueError(f"min_neighbors: expected a non-negative integer, got {min_neighbors!r}")
    keep = radius_neighbor_counts(pts, float(radius)) >= int(min_neighbors)
    out = np.asarray(points)[keep]
    return (out, keep) if return_mask else out


def adaptive_outlier_mask(
    points: np.ndarray, config: PreprocessConfig, keep_ratio: float = 1.0
) -> np.ndarray:
    """(N,) keep mask of the adaptive radius-outlier rule of :class:`PreprocessConfig`.

    Rule: skip (keep everything) if the removal is disabled or the cloud has fewer than
    ``outlier_min_cloud_points`` points. Otherwise count each point's neighbours within
    ``outlier_radius``; threshold ``min(outlier_min_neighbors * keep_ratio, outlier_relative_density *
    median count)``; if more than ``outlier_max_fraction`` of the points would go, remove only that
    fraction of the sparsest ones; if fewer than ``min_points`` would remain, keep everything.

    Args:
        points: (N, 3) finite points, metres.
        config: the settings.
        keep_ratio: fraction of the original cloud that ``points`` is (after random subsampling), which
            scales the authors' neighbour count to the thinner density.
    """
    n = len(points)
    keep = np.ones(n, dtype=bool)
    if not config.outliers_enabled or n < config.outlier_min_cloud_points:
        return keep
    counts = radius_neighbor_counts(points, float(config.outlier_radius))  # type: ignore[arg-type]
    threshold = min(
        config.outlier_min_neighbors * keep_ratio, config.outlier_relative_density * float(np.median(counts))
    )
    keep = counts >= threshold
    max_remove = math.floor(config.outlier_max_fraction * n)
    if (~keep).sum() > max_remove:
        keep = np.ones(n, dtype=bool)
        keep[np.argsort(counts, kind="stable")[:max_remove]] = False
    if keep.sum() < config.min_points:
        return np.ones(n, dtype=bool)
    return keep


def _fps_indices(points: np.ndarray, n: int, mode: str) -> np.ndarray:
    """(n,) indices of farthest point sampling over (N, 3) points (cyclic repeats when N < n)."""
    try:
        from pcfgrasp.ops import farthest_point_sample
    except ImportError:  # pcfgrasp.ops not built yet: same algorithm in NumPy (start at index 0)
        return _fps_numpy(points, n)
    x = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))[None]
    out = farthest_point_sample(x, n, mode=mode)
    if isinstance(out, tuple):
        out = out[0]
    out = out.detach().cpu()
    if out.is_floating_point():  # an implementation returning points: map back to indices
        tree = cKDTree(points)
        _, idx = tree.query(out.reshape(-1, 3).numpy().astype(np.float64))
        return np.asarray(idx, dtype=np.int64)
    return out.reshape(-1).numpy().astype(np.int64)


def _fps_numpy(points: np.ndarray, n: int) -> np.ndarray:
    m = len(points)
    if m <= n:
        return np.arange(n, dtype=np.int64) % m
    idx = np.empty(n, dtype=np.int64)
    idx[0] = 0
    d = np.sum((points - points[0]) ** 2, axis=1)
    for i in range(1, n):
        idx[i] = int(np.argmax(d))
        d = np.minimum(d, np.sum((points - points[idx[i]]) ** 2, axis=1))
    return idx


def prepare_points(
    points: np.ndarray,
    config: PreprocessConfig | None = None,
    seed: int | np.random.Generator | None = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The network input: ``n_points`` FPS samples of an object cloud, centred on their mean.

    Steps: validate; if N > ``max_points`` take a uniformly random subset of ``max_points`` (seeded);
    adaptive radius-outlier removal (:func:`adaptive_outlier_mask`); farthest point sampling of
    ``n_points`` (``pcfgrasp.ops.farthest_point_sample``, cyclic repeats when fewer points remain);
    centre on the mean of the samples.

    Args:
        points: (N, 3) object points in metres, camera frame (N >= ``config.min_points``).
        config: preprocessing settings (defaults if ``None``).
        seed: seed or Generator of the random subsampling (only used when N > ``max_points``).

    Returns:
        ``(sampled, mean)``: (n_points, 3) float32 centred points (``camera = sampled + mean``) and the
        (3,) float64 mean in the camera frame.

    Raises:
        ValueError: ``points`` not (N, 3), containing NaN or inf, or with fewer than ``min_points`` points.
    """
    config = config or PreprocessConfig()
    raw = points.detach().cpu().numpy() if isinstance(points, torch.Tensor) else np.asarray(points)
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"points: expected a numeric (N, 3) array, got dtype {raw.dtype}")
    if raw.ndim != 2 or raw.shape[-1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {raw.shape}")
    if raw.dtype.kind == "f":
        bad = int((~np.isfinite(raw).all(axis=1)).sum())
        if bad:
            raise ValueError(f"points: {bad} of {len(raw)} points contain NaN or inf; drop them first")
    n_total = len(raw)
    keep_ratio = 1.0
    if n_total > config.max_points:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        sel = np.sort(rng.choice(n_total, size=config.max_points, replace=False))
        raw = raw[sel]
        keep_ratio = config.max_points / n_total
    pts = check_points(raw, "points", min_points=config.min_points)
    pts = pts[adaptive_outlier_mask(pts, config, keep_ratio)]
    idx = _fps_indices(pts, config.n_points, config.fps_mode)
    sampled = pts[idx]
    mean = sampled.mean(axis=0)
    return (sampled - mean).astype(np.float32), mean


def uncenter_poses(poses: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Move poses from the network's mean-centred frame back to the camera frame.

    Args:
        poses: (..., 4, 4) gripper poses in the centred camera frame.
        mean: (3,) the mean returned by :func:`prepare_points` (camera frame, metres).

    Returns:
        (..., 4, 4) float64 poses in the camera frame (translation + mean, rotation unchanged).
    """
    poses = np.array(poses, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    if poses.shape[-2:] != (4, 4):
        raise ValueError(f"poses: expected shape (..., 4, 4), got {poses.shape}")
    if mean.shape != (3,) or not np.isfinite(mean).all():
        raise ValueError(f"mean: expected a finite (3,) vector, got shape {mean.shape}")
    poses[..., :3, 3] += mean
    return poses
