"""Non-learned grasp baselines on an observed partial point cloud: the antipodal floor.

:class:`AntipodalPlanner` is the geometric baseline of the simulation experiments, the floor that learned
planners must beat (in the spirit of the antipodal / GPD baselines of the VGN and GIGA papers). It samples
antipodal contact pairs on the points a depth camera actually saw, the way GPD (ten Pas, Gualtieri, Saenko
and Platt, "Grasp Pose Detection in Point Clouds", IJRR 2017) and Dex-Net (Mahler et al., RSS 2017) draw
their grasp candidates, but it ranks them by geometry alone: no learning, no shape completion.

Method (:func:`antipodal_cloud_grasps`; camera frame, metres):

1. **Subsample**: farthest point sampling of ``n_points`` points of the object cloud
   (:func:`pcfgrasp.ops.farthest_point_sample`).
2. **Normals** (:func:`estimate_normals`): PCA of the ``normal_k`` nearest neighbours (in the full cloud)
   of each sample, the eigenvector of the smallest eigenvalue, oriented toward the camera. On a depth
   image every observed surface faces the camera, so these are outward normals.
3. **Antipodal pairs**: every pair ``(p1, p2)`` of samples with ``min_width <= |p2 - p1| <= max_width``
   whose connecting line lies inside both Coulomb friction cones (half-angle ``atan(friction_coef)``): with
   ``b = (p2 - p1) / |p2 - p1|``, ``b . (-n1) >= cos`` and ``b . n2 >= cos``. Both contacts are observed
   points; there is no guess of the unseen back side. ``n_pairs`` of them are kept (a seeded random subset).
4. **Poses**: ``n_approach`` approach directions ``a`` evenly spaced around the closing axis ``b``, the
   first the one closest to the viewing direction ``v`` (from the camera to the contacts' midpoint);
   approaches more than ``max_view_angle`` from ``v`` are dropped (they would come from the unobserved
   side). The pose is :func:`pcfgrasp.geometry.grasp.grasp_poses` with contact ``p1``, baseline ``b`` and
   contact width ``|p2 - p1|``, which puts the finger-pad centre at the contacts' midpoint.
5. **Score** = antipodal quality ``min(b . (-n1), b . n2)`` (the cosine of the larger contact angle, in
   ``[cos(atan(mu)), 1]``) times a mild view preference ``1 - view_weight * (1 - a . v) / 2``.
6. **Collision**: best first, candidates are checked lazily against the observed scene with
   :func:`pcfgrasp.inference.filters.collision_counts` (the open hand, at the commanded opening, and its
   straight approach path); the first ``max_grasps`` collision-free ones are returned, at most
   ``max_per_pair`` per contact pair.

Known limits, by design of an honest observed-only baseline: a convex object with flat faces (a box) seen
from one viewpoint shows no pair of opposite faces, so it gets no grasp; curved objects get grasps on their
silhouette, where depth is least reliable. Pass ``normals`` (e.g. of a fused multi-view or completed cloud)
to :func:`antipodal_cloud_grasps` to lift this. Whether the hand ends below the table is the caller's check.

Frames: ``camera`` is the OpenCV camera frame (x right, y down, z forward; camera at the origin); gripper
frame as everywhere in pcfgrasp (ACRONYM Panda: origin at the hand base, +z approach, +x closing).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree

from pcfgrasp.camera import Intrinsics, check_K, depth_to_points
from pcfgrasp.geometry.grasp import (
    GRIPPER_DEPTH,
    MAX_OPENING,
    OPENING_MARGIN,
    grasp_poses,
    opening_from_width,
)
from pcfgrasp.gripper import PANDA
from pcfgrasp.inference.filters import check_rigid, collision_counts, gripper_boxes, score_filter
from pcfgrasp.inference.planner import PlanResult
from pcfgrasp.inference.preprocess import (
    PreprocessConfig,
    adaptive_outlier_mask,
    check_points,
    object_points_from_depth,
)

__all__ = [
    "AntipodalBaselineConfig",
    "AntipodalPlanner",
    "antipodal_cloud_grasps",
    "estimate_normals",
]

#: Candidates checked per call of :func:`~pcfgrasp.inference.filters.collision_counts`.
_COLLISION_BATCH = 64

#: The hypothesis generators :attr:`AntipodalBaselineConfig.mode` selects among.
MODES: tuple[str, ...] = ("antipodal", "region", "both")

#: Largest ``region_depths`` entry, metres: deeper, the observed surface point would sit at the hand body
#: (z = 0.066 in the gripper frame) rather than between the fingers (pad centre at z = 0.1034).
_MAX_REGION_DEPTH = 0.035

#: An unobserved contact side of a region hypothesis is accepted only where its boundary points face the
#: approach within this angle (degrees): the observed surface ends there, as at a box's top face whose far
#: side face is hidden. A slanted wedge (a large box's edge approached along the bisector) fails.
_BOUNDARY_ANGLE = 40.0

#: Gripper-frame kinds of the returned grasps (``info["grasp_kinds"]``).
KIND_NAMES: tuple[str, ...] = ("antipodal", "region")


# ------------------------------------------------------------------------------------------------ checks


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_number(value: object, name: str, lo: float, hi: float, what: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {what}, got {value!r}") from exc
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


def _check_tuple(
    value: object, name: str, lo: float, hi: float, what: str, open_lo: bool = False, open_hi: bool = False
) -> tuple[float, ...]:
    """A non-empty tuple of distinct finite numbers in ``[lo, hi]`` (ends excluded as asked), as floats."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list, np.ndarray)):
        raise ValueError(f"{name}: expected a non-empty sequence of {what}, got {value!r}")
    out = tuple(_check_number(v, name, lo, hi, f"a sequence of {what}") for v in value)
    if not out:
        raise ValueError(f"{name}: expected a non-empty sequence of {what}, got {value!r}")
    if (open_lo and min(out) <= lo) or (open_hi and max(out) >= hi):
        raise ValueError(f"{name}: expected a sequence of {what}, got {value!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: expected distinct values, got {value!r}")
    return out


def _as_float_array(x: object, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x)
    except Exception as exc:
        raise ValueError(f"{name}: expected an array of numbers") from exc
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def _check_direction(x: object, name: str) -> np.ndarray:
    v = _as_float_array(x, name)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name}: expected a finite (3,) direction, got shape {v.shape}")
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ValueError(f"{name}: expected a non-zero direction")
    return v / norm


def _check_cloud(x: object, name: str, allow_empty: bool = True) -> np.ndarray:
    arr = _as_float_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (P, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    if not allow_empty and len(arr) == 0:
        raise ValueError(f"{name}: expected at least one point")
    return arr


# ------------------------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class AntipodalBaselineConfig:
    """Settings of the antipodal baseline (validated; lengths in metres, angles in degrees).

    Attributes:
        n_points: farthest-point samples of the object cloud among which contact pairs are searched
            (all points when the cloud is smaller). The pair search is O(n_points^2).
        normal_k: neighbours (the point itself included) of the PCA normal of each sample, taken from the
            full cloud (>= 3).
        n_pairs: at most this many antipodal contact pairs are kept (a seeded random subset of all of
            them) and turned into ``n_approach`` candidate poses each.
        friction_coef: Coulomb friction coefficient ``mu``; the friction cone half-angle is ``atan(mu)``
            (0.5: 26.6 degrees, as the mesh sampler :mod:`pcfgrasp.data.antipodal`).
        min_width: smallest contact distance ``|p2 - p1|``, metres (rejects neighbouring points on one
            noisy surface).
        max_width: largest contact distance, metres, at most the hand's 0.08 m opening.
        n_approach: approach directions tried around each pair's closing axis (evenly spaced, the first
            the one closest to the viewing direction).
        max_view_angle: approaches more than this angle (degrees, in (0, 180]) away from the viewing
            direction are dropped; 90 keeps every approach that does not come from behind the observed
            surface, 180 keeps all.
        view_weight: strength of the view preference in [0, 1]: the score is multiplied by
            ``1 - view_weight * (1 - cos(angle to the view direction)) / 2`` (0: no preference).
        max_grasps: default number of grasps returned (>= 1).
        max_per_pair: at most this many grasps (approaches) per contact pair are returned.
        collision: check the open hand against the scene points (recommended; False for ablations).
        collision_margin: clearance added around the hand boxes, metres (except the fingers' inner faces).
        collision_approach: length of the straight approach path checked behind the hand, metres.
        collision_min_points: scene points inside the hand boxes that make a collision (> 1 tolerates
            isolated depth noise).
        collision_max_points: the scene cloud, cropped to the hand's reach around the object, is reduced
            to a seeded random subset of this many points.
        max_collision_checks: at most this many candidates are collision-checked per call.
        seed: seed of the pair subset and the scene subsampling (results are deterministic per seed).
    """

    n_points: int = 1024
    normal_k: int = 20
    n_pairs: int = 2000
    friction_coef: float = 0.5
    min_width: float = 0.005
    max_width: float = MAX_OPENING
    n_approach: int = 8
    max_view_angle: float = 90.0
    view_weight: float = 0.2
    max_grasps: int = 50
    max_per_pair: int = 1
    collision: bool = True
    collision_margin: float = 0.002
    collision_approach: float = 0.1
    collision_min_points: int = 3
    collision_max_points: int = 20_000
    max_collision_checks: int = 4000
    seed: int = 0
    mode: str = "both"
    region_samples: int = 128
    region_depths: tuple[float, ...] = (0.01, 0.02, 0.03)
    region_tilts: tuple[float, ...] = (0.0, 30.0, -30.0)
    region_rotations: int = 6
    min_region_points: int = 10
    region_margin: float = 0.005
    region_contact_tol: float = 0.004
    region_weight: float = 0.75

    def __post_init__(self) -> None:
        _check_int(self.n_points, "n_points", 2)
        _check_int(self.normal_k, "normal_k", 3)
        _check_int(self.n_pairs, "n_pairs", 1)
        _check_int(self.n_approach, "n_approach", 1)
        _check_int(self.max_grasps, "max_grasps", 1)
        _check_int(self.max_per_pair, "max_per_pair", 1)
        _check_int(self.collision_min_points, "collision_min_points", 1)
        _check_int(self.collision_max_points, "collision_max_points", 1)
        _check_int(self.max_collision_checks, "max_collision_checks", 1)
        _check_int(self.seed, "seed", 0)
        mu = _check_number(self.friction_coef, "friction_coef", 0.0, math.inf, "a positive coefficient")
        if mu <= 0:
            raise ValueError(f"friction_coef: expected a positive coefficient, got {self.friction_coef!r}")
        hi = _check_number(self.max_width, "max_width", 0.0, MAX_OPENING + 1e-12,
                           f"a width in (0, {MAX_OPENING}] m")
        if hi <= 0:
            raise ValueError(f"max_width: expected a width in (0, {MAX_OPENING}] m, got {self.max_width!r}")
        lo = _check_number(self.min_width, "min_width", 0.0, math.inf, "a non-negative width in metres")
        if lo >= hi:
            raise ValueError(f"min_width: expected min_width < max_width ({hi}), got {self.min_width!r}")
        ang = _check_number(self.max_view_angle, "max_view_angle", 0.0, 180.0, "an angle in (0, 180] degrees")
        if ang <= 0:
            raise ValueError(f"max_view_angle: expected an angle in (0, 180] degrees, got {ang!r}")
        vw = _check_number(self.view_weight, "view_weight", 0.0, 1.0, "a weight in [0, 1]")
        if not isinstance(self.collision, bool):
            raise ValueError(f"collision: expected True or False, got {self.collision!r}")
        margin = _check_number(self.collision_margin, "collision_margin", 0.0, math.inf,
                               "a non-negative distance in metres")
        approach = _check_number(self.collision_approach, "collision_approach", 0.0, math.inf,
                                 "a non-negative distance in metres")
        if not isinstance(self.mode, str) or self.mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(map(repr, MODES))}, got {self.mode!r}")
        _check_int(self.region_samples, "region_samples", 1)
        _check_int(self.region_rotations, "region_rotations", 1)
        _check_int(self.min_region_points, "min_region_points", 1)
        depths = _check_tuple(self.region_depths, "region_depths", 0.0, _MAX_REGION_DEPTH,
                              f"depths in (0, {_MAX_REGION_DEPTH}] m", open_lo=True)
        tilts = _check_tuple(self.region_tilts, "region_tilts", -90.0, 90.0,
                             "angles in (-90, 90) degrees", open_lo=True, open_hi=True)
        rmargin = _check_number(self.region_margin, "region_margin", 0.0, math.inf,
                                "a non-negative distance in metres")
        if rmargin >= hi - lo:
            raise ValueError(
                f"region_margin: expected less than max_width - min_width ({hi - lo:.4f} m), got {rmargin!r}"
            )
        tol = _check_number(self.region_contact_tol, "region_contact_tol", 0.0, PANDA.max_opening,
                            f"a distance in (0, {PANDA.max_opening}] m")
        if tol <= 0:
            raise ValueError(f"region_contact_tol: expected a distance in (0, {PANDA.max_opening}] m, "
                             f"got {self.region_contact_tol!r}")
        rw = _check_number(self.region_weight, "region_weight", 0.0, 1.0, "a weight in (0, 1]")
        if rw <= 0:
            raise ValueError(f"region_weight: expected a weight in (0, 1], got {self.region_weight!r}")
        for name, v in (("friction_coef", mu), ("max_width", hi), ("min_width", lo), ("max_view_angle", ang),
                        ("view_weight", vw), ("collision_margin", margin),
                        ("collision_approach", approach), ("region_depths", depths), ("region_tilts", tilts),
                        ("region_margin", rmargin), ("region_contact_tol", tol), ("region_weight", rw)):
            object.__setattr__(self, name, v)

    @property
    def cone_cos(self) -> float:
        """Cosine of the friction cone half-angle, ``cos(atan(mu)) = 1 / sqrt(1 + mu^2)``."""
        return 1.0 / math.sqrt(1.0 + self.friction_coef**2)

    def replace(self, **changes: Any) -> AntipodalBaselineConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------------------------ normals


def _pca_axes(
    query: np.ndarray, cloud: np.ndarray, k: int, view_dir: np.ndarray | None, tree: cKDTree | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """PCA of the ``k`` nearest ``cloud`` points of each query: (Q, 3) normals (smallest-variance axis,
    facing the camera) and (Q, 3) major axes (largest-variance axis, in the tangent plane)."""
    tree = cKDTree(cloud) if tree is None else tree
    _, idx = tree.query(query, k=k)
    nb = cloud[np.asarray(idx).reshape(len(query), k)]
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("qki,qkj->qij", centred, centred) / k
    _, vecs = np.linalg.eigh(cov)  # eigenvalues ascending: column 0 is the surface normal
    n = vecs[:, :, 0]
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    toward = -query if view_dir is None else -np.broadcast_to(view_dir, query.shape)
    flip = np.sum(n * toward, axis=1) < 0
    n[flip] = -n[flip]
    return n, vecs[:, :, 2]


def _pca_normals(
    query: np.ndarray, cloud: np.ndarray, k: int, view_dir: np.ndarray | None, tree: cKDTree | None = None
) -> np.ndarray:
    """(Q, 3) unit PCA normals at ``query`` from their ``k`` nearest ``cloud`` points, facing the camera."""
    return _pca_axes(query, cloud, k, view_dir, tree)[0]


def estimate_normals(points: object, k: int = 20, view_dir: object = None) -> np.ndarray:
    """Unit surface normals by PCA of each point's ``k`` nearest neighbours, oriented toward the camera.

    The normal is the eigenvector of the smallest eigenvalue of the neighbourhood's covariance (scipy
    kd-tree neighbours, the point itself included). Orientation: toward a camera at the origin
    (``n . (0 - p) >= 0``), or against a fixed viewing direction (``n . view_dir <= 0``) when one is given.

    Args:
        points: (N, 3) points in metres, camera frame (camera at the origin), N >= ``k``.
        k: neighbours per point (>= 3).
        view_dir: optional (3,) viewing direction (from the camera into the scene) in the frame of
            ``points``, for clouds not captured from the origin; ``None`` uses ``p / |p|`` per point.

    Returns:
        (N, 3) float64 unit normals, same frame as ``points``.

    Raises:
        ValueError: ``points`` not a finite (N, 3) array with N >= k, a bad ``k`` or ``view_dir``.
    """
    k = _check_int(k, "k", 3)
    pts = check_points(points, "points", min_points=k)
    v = None if view_dir is None else _check_direction(view_dir, "view_dir")
    return _pca_normals(pts, pts, k, v)


# ------------------------------------------------------------------------------------------------ grasps


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    """(min(n, N),) farthest-point-sample indices of ``points`` (deterministic, starting at index 0)."""
    if len(points) <= n:
        return np.arange(len(points), dtype=np.int64)
    from pcfgrasp.ops import farthest_point_sample

    x = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))[None]
    return farthest_point_sample(x, n, mode="fast")[0].numpy().astype(np.int64)


def _antipodal_pairs(
    p: np.ndarray, n: np.ndarray, min_w: float, max_w: float, cos_cone: float, rows: int = 256
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All antipodal pairs ``i < j`` of the samples: ``(i, j, quality)``, quality ``min(cos1, cos2)``."""
    m = len(p)
    out_i, out_j, out_q = [], [], []
    cols = np.arange(m)
    for s in range(0, m, rows):
        e = min(m, s + rows)
        d = p[None, :, :] - p[s:e, None, :]  # (r, m, 3) from p_i to p_j
        dist = np.linalg.norm(d, axis=-1)
        ok = (dist >= min_w) & (dist <= max_w) & (cols[None, :] > np.arange(s, e)[:, None])
        u = d / np.maximum(dist, 1e-12)[..., None]
        c1 = -np.einsum("rmk,rk->rm", u, n[s:e])  # b . (-n_i): the line enters the object at p_i
        c2 = np.einsum("rmk,mk->rm", u, n)  # b . n_j: and leaves it at p_j
        ok &= (c1 >= cos_cone) & (c2 >= cos_cone)
        ii, jj = np.nonzero(ok)
        out_i.append(ii + s)
        out_j.append(jj)
        out_q.append(np.minimum(c1[ii, jj], c2[ii, jj]))
    if not out_i:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_q)


def _perpendicular(b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(P, 3) unit vectors orthogonal to ``b``: the part of ``v`` orthogonal to ``b`` (any one if none)."""
    u = v - np.sum(v * b, axis=1, keepdims=True) * b
    norm = np.linalg.norm(u, axis=1)
    bad = norm < 1e-6
    if bad.any():
        axis = np.eye(3)[np.argmin(np.abs(b[bad]), axis=1)]
        alt = np.cross(b[bad], axis)
        u[bad] = alt
        norm[bad] = np.linalg.norm(alt, axis=1)
    return u / norm[:, None]


def _reach(cfg: AntipodalBaselineConfig) -> float:
    """Largest distance from the finger-pad centre of any point of the hand boxes and approach path."""
    boxes = gripper_boxes(PANDA.max_opening, cfg.collision_approach, cfg.collision_margin)
    centre = np.array([0.0, 0.0, GRIPPER_DEPTH])
    ext = np.maximum(np.abs(boxes[:, 0] - centre), np.abs(boxes[:, 1] - centre))
    return float(np.linalg.norm(ext, axis=1).max())


def _obstacles(
    scene: np.ndarray, samples: np.ndarray, cfg: AntipodalBaselineConfig, rng: np.random.Generator
) -> np.ndarray:
    """The scene points the hand can touch (cropped to its reach around the object), subsampled."""
    centre = samples.mean(axis=0)
    radius = float(np.linalg.norm(samples - centre, axis=1).max()) + _reach(cfg) + 1e-3
    scene = scene[np.sum((scene - centre) ** 2, axis=1) <= radius**2]
    if len(scene) > cfg.collision_max_points:
        scene = scene[np.sort(rng.choice(len(scene), size=cfg.collision_max_points, replace=False))]
    return scene


def _antipodal_candidates(
    samples: np.ndarray, n: np.ndarray, cfg: AntipodalBaselineConfig, v_fixed: np.ndarray | None,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """Steps 3-5 of the antipodal generator: candidate poses of the (subset of) antipodal sample pairs."""
    ii, jj, quality = _antipodal_pairs(samples, n, cfg.min_width, cfg.max_width, cfg.cone_cos)
    n_found = len(ii)
    if n_found > cfg.n_pairs:
        keep = np.sort(rng.choice(n_found, size=cfg.n_pairs, replace=False))
        ii, jj, quality = ii[keep], jj[keep], quality[keep]

    # candidate poses: n_approach approaches per pair, the first closest to the view direction
    p1, p2 = samples[ii], samples[jj]
    diff = p2 - p1
    width = np.linalg.norm(diff, axis=1)
    b = diff / np.maximum(width, 1e-12)[:, None]
    if v_fixed is None:
        mid = (p1 + p2) / 2
        mid_norm = np.linalg.norm(mid, axis=1, keepdims=True)
        v = np.where(mid_norm > 1e-9, mid / np.maximum(mid_norm, 1e-12), np.array([0.0, 0.0, 1.0]))
    else:
        v = np.broadcast_to(v_fixed, b.shape).copy()
    u = _perpendicular(b, v)
    w = np.cross(b, u)
    phi = 2 * np.pi * np.arange(cfg.n_approach) / cfg.n_approach
    a = np.cos(phi)[None, :, None] * u[:, None] + np.sin(phi)[None, :, None] * w[:, None]  # (P, A, 3)
    cos_view = np.einsum("pak,pk->pa", a, v)
    view_ok = cos_view >= math.cos(math.radians(cfg.max_view_angle)) - 1e-9
    pair_of, ang_of = np.nonzero(view_ok)
    a = a[pair_of, ang_of]
    score = quality[pair_of] * (1.0 - cfg.view_weight * (1.0 - cos_view[pair_of, ang_of]) / 2.0)
    poses = np.asarray(grasp_poses(p1[pair_of], a, b[pair_of], width[pair_of]), dtype=np.float64)
    return {
        "poses": poses.reshape(-1, 4, 4),
        "widths": width[pair_of],
        "scores": score,
        "contacts": p1[pair_of].reshape(-1, 3),
        "indices": ii[pair_of].astype(np.int64),
        "groups": pair_of.astype(np.int64),
        "n_groups": len(ii),
        "n_found": n_found,
    }


def _masked_max(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Max of ``values`` over ``mask`` along the last axis (``-inf`` where the mask is empty)."""
    return np.where(mask, values, -np.inf).max(axis=-1)


def _masked_min(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Min of ``values`` over ``mask`` along the last axis (``+inf`` where the mask is empty)."""
    return np.where(mask, values, np.inf).min(axis=-1)


def _region_candidates(
    samples: np.ndarray, n: np.ndarray, major: np.ndarray, cfg: AntipodalBaselineConfig,
    v_fixed: np.ndarray | None, rng: np.random.Generator,
) -> dict[str, Any]:
    """The closing-region generator (module docstring): accepted hand hypotheses at sampled anchors.

    Every array of the search is (anchors, orientations, samples), float32, in the hand frame of each
    hypothesis (origin at the anchor): ``X`` along the closing axis, ``Y`` along the finger width, ``Z``
    along the approach.
    """
    f32 = np.float32
    m_samples = len(samples)
    n_anchor = min(cfg.region_samples, m_samples)
    anchor = (np.sort(rng.choice(m_samples, size=n_anchor, replace=False)) if n_anchor < m_samples
              else np.arange(m_samples))
    p = samples[anchor]
    a0 = -n[anchor]
    y0 = _perpendicular(a0, major[anchor])  # the hand's y axis along the major (least curved) tangent axis
    b0 = np.cross(y0, a0)  # the closing axis across it; (b0, y0, a0) is right-handed
    psi = np.radians(np.asarray(cfg.region_tilts))  # approach tilts about y0
    cp, sp = np.cos(psi)[None, :, None], np.sin(psi)[None, :, None]
    a_j = cp * a0[:, None] + sp * b0[:, None]  # (A, J, 3)
    b_j = cp * b0[:, None] - sp * a0[:, None]
    theta = np.pi * np.arange(cfg.region_rotations) / cfg.region_rotations  # closing axes about a
    ct, st = np.cos(theta)[None, None, :, None], np.sin(theta)[None, None, :, None]
    y_j = np.broadcast_to(y0[:, None, None], (n_anchor, len(psi), 1, 3))
    b = ct * b_j[:, :, None] + st * y_j
    y = ct * y_j - st * b_j[:, :, None]
    a = np.broadcast_to(a_j[:, :, None], b.shape)
    n_orient = len(psi) * len(theta)
    a, b, y = (v.reshape(n_anchor, n_orient, 3) for v in (a, b, y))

    d = (samples[None, :, :] - p[:, None, :]).astype(f32).transpose(0, 2, 1)  # (A, 3, N)
    X = np.matmul(b.astype(f32), d)
    Y = np.matmul(y.astype(f32), d)
    Z = np.matmul(a.astype(f32), d)
    del d
    nt = n.T.astype(f32)
    NB = np.matmul(b.astype(f32), nt)  # n . b: the +x finger's contact normal alignment
    FA = -np.matmul(a.astype(f32), nt)  # n . (-a): the surface faces the approach
    strip = np.abs(Y) <= PANDA.finger_width / 2
    upper = Y >= 0
    Yf = Y
    # the open hand's boxes at opening 0 (the fingers then move out by half the opening)
    boxes = gripper_boxes(0.0, cfg.collision_approach, cfg.collision_margin)
    body = boxes[0]
    body_y = max(-body[0, 1], body[1, 1])
    finger_y = max(-boxes[1, 0, 1], boxes[1, 1, 1])
    finger_z = boxes[1, :, 2]
    finger_x = boxes[1, 1, 0] - boxes[1, 0, 0]

    half_open = PANDA.max_opening / 2
    max_span = cfg.max_width - cfg.region_margin
    tol = cfg.region_contact_tol
    cos_boundary = math.cos(math.radians(_BOUNDARY_ANGLE))
    if m_samples > 1:
        spacing = float(np.median(cKDTree(samples).query(samples, k=2)[0][:, 1]))
    else:
        spacing = 0.0
    edge_tol = PANDA.finger_width / 2 * cfg.friction_coef + spacing
    out_ai, out_oi, out_d, out_c, out_w, out_core = [], [], [], [], [], []
    for depth in cfg.region_depths:
        # the finger pads' centre line `depth` past the anchor: the finger spans z0 in [lo, hi]
        lo = PANDA.finger_joint_z - GRIPPER_DEPTH + depth
        hi = PANDA.finger_tip_z - GRIPPER_DEPTH + depth
        base = strip & (Z >= lo) & (Z <= hi)
        # pass 1: the closing region of the hand centred on the anchor; pass 2: re-centred on its points
        reg = base & (np.abs(X) <= half_open)
        x_lo1, x_hi1 = _masked_min(reg, X), _masked_max(reg, X)
        centre1 = np.where(np.isfinite(x_lo1), (x_lo1 + x_hi1) / 2, 0.0).astype(f32)
        reg = base & (np.abs(X - centre1[..., None]) <= half_open)
        count = reg.sum(axis=-1)
        hi_up, hi_dn = _masked_max(reg & upper, X), _masked_max(reg & ~upper, X)
        lo_up, lo_dn = _masked_min(reg & upper, X), _masked_min(reg & ~upper, X)
        x_hi, x_lo = np.maximum(hi_up, hi_dn), np.minimum(lo_up, lo_dn)
        width = x_hi - x_lo
        ok = (count >= cfg.min_region_points) & (width >= cfg.min_width) & (width <= max_span)
        ai, oi = np.nonzero(ok)
        if not len(ai):
            continue
        r, x, yy, z = reg[ai, oi], X[ai, oi], Yf[ai, oi], Z[ai, oi]
        centre, w = ((x_hi + x_lo) / 2)[ai, oi], width[ai, oi]
        if cfg.collision:
            # the object's own samples inside the open hand (the boxes of the final collision check)
            half = (np.minimum(w + OPENING_MARGIN, PANDA.max_opening) / 2)[:, None]
            gx, gz = x - centre[:, None], z + (GRIPPER_DEPTH - depth)
            ay = np.abs(yy)
            inside = (gx >= body[0, 0]) & (gx <= body[1, 0]) & (ay <= body_y) & (gz >= body[0, 2]) & (
                gz <= body[1, 2])
            inside |= (ay <= finger_y) & (gz >= finger_z[0]) & (gz <= finger_z[1]) & (
                np.abs(gx) >= half) & (np.abs(gx) <= half + finger_x)
            free = inside.sum(axis=-1) < cfg.collision_min_points
            ai, oi, r, x, z, centre, w = (v[free] for v in (ai, oi, r, x, z, centre, w))
            if not len(ai):
                continue
        # the contact sets: region points within `tol` of either extreme
        right = r & (x >= x_hi[ai, oi, None] - tol)
        left = r & (x <= x_lo[ai, oi, None] + tol)
        nb, fa = NB[ai, oi], FA[ai, oi]
        q_r, q_l = _masked_max(right, nb), _masked_max(left, -nb)
        f_r, f_l = _masked_max(right, fa), _masked_max(left, fa)
        good_r, good_l = q_r >= cfg.cone_cos, q_l >= cfg.cone_cos
        # an unobserved side: the observed surface ends there, facing the approach, along an edge
        # perpendicular to the closing axis within the friction cone (equal extremes of both band halves)
        bound_r = (f_r >= cos_boundary) & (np.abs(hi_up[ai, oi] - hi_dn[ai, oi]) <= edge_tol)
        bound_l = (f_l >= cos_boundary) & (np.abs(lo_up[ai, oi] - lo_dn[ai, oi]) <= edge_tol)
        accept = (good_r | good_l) & (good_r | bound_r) & (good_l | bound_l)
        if not accept.any():
            continue
        fill = np.clip((_masked_max(r, z) - _masked_min(r, z)) / PANDA.finger_length, 0.0, 1.0)
        quality = np.maximum(np.where(good_r, q_r, 0.0), np.where(good_l, q_l, 0.0))
        out_ai.append(ai[accept])
        out_oi.append(oi[accept])
        out_d.append(np.full(int(accept.sum()), depth))
        out_c.append(centre[accept].astype(np.float64))
        out_w.append(w[accept].astype(np.float64))
        out_core.append((fill * quality)[accept].astype(np.float64))
    n_hyp = n_anchor * n_orient * len(cfg.region_depths)
    if not out_ai:
        empty = np.zeros(0)
        return {"poses": np.zeros((0, 4, 4)), "widths": empty, "scores": empty, "contacts": np.zeros((0, 3)),
                "indices": np.zeros(0, np.int64), "groups": np.zeros(0, np.int64), "n_groups": n_anchor,
                "n_hypotheses": n_hyp, "n_accepted": 0}
    ai, oi = np.concatenate(out_ai), np.concatenate(out_oi)
    depth, centre, width, core = (np.concatenate(v) for v in (out_d, out_c, out_w, out_core))
    av, bv = a[ai, oi], b[ai, oi]
    pad = p[ai] + centre[:, None] * bv + depth[:, None] * av  # finger-pad centre (gripper z = 0.1034)
    if v_fixed is None:
        pn = np.linalg.norm(pad, axis=1, keepdims=True)
        v = np.where(pn > 1e-9, pad / np.maximum(pn, 1e-12), np.array([0.0, 0.0, 1.0]))
    else:
        v = np.broadcast_to(v_fixed, pad.shape)
    cos_view = np.sum(av * v, axis=1)
    keep = cos_view >= math.cos(math.radians(cfg.max_view_angle)) - 1e-9
    ai, av, bv, pad, width, core, cos_view = (x[keep] for x in (ai, av, bv, pad, width, core, cos_view))
    score = cfg.region_weight * core * (1.0 - cfg.view_weight * (1.0 - cos_view) / 2.0)
    contacts = pad - (width / 2)[:, None] * bv  # the -x finger's side of the closing line
    poses = np.asarray(grasp_poses(contacts, av, bv, width), dtype=np.float64)
    return {
        "poses": poses.reshape(-1, 4, 4),
        "widths": width,
        "scores": score,
        "contacts": contacts.reshape(-1, 3),
        "indices": anchor[ai].astype(np.int64),
        "groups": ai.astype(np.int64),
        "n_groups": n_anchor,
        "n_hypotheses": n_hyp,
        "n_accepted": len(ai),
    }


def _search(
    points: object,
    config: AntipodalBaselineConfig | None,
    scene_points: object,
    view_dir: object,
    normals: object,
    max_grasps: int | None = None,
) -> dict[str, Any]:
    """The whole method (see :func:`antipodal_cloud_grasps`): the grasps and the intermediate counts."""
    cfg = AntipodalBaselineConfig() if config is None else config
    if not isinstance(cfg, AntipodalBaselineConfig):
        raise ValueError(f"config: expected an AntipodalBaselineConfig, got {type(cfg).__name__}")
    k_max = cfg.max_grasps if max_grasps is None else _check_int(max_grasps, "max_grasps", 1)
    pts = check_points(points, "points", min_points=cfg.normal_k)
    v_fixed = None if view_dir is None else _check_direction(view_dir, "view_dir")
    given_normals = None
    if normals is not None:
        given_normals = _as_float_array(normals, "normals")
        if given_normals.shape != pts.shape or not np.isfinite(given_normals).all():
            raise ValueError(
                f"normals: expected a finite array of shape {pts.shape}, got {given_normals.shape}"
            )
        nn = np.linalg.norm(given_normals, axis=1, keepdims=True)
        if (nn < 1e-12).any():
            raise ValueError("normals: contains zero vectors")
        given_normals = given_normals / nn
    scene = pts if scene_points is None else _check_cloud(scene_points, "scene_points")
    rng = np.random.default_rng([cfg.seed, 0xA471])
    region_rng = np.random.default_rng([cfg.seed, 0x5E61])
    use_pairs, use_region = cfg.mode in ("antipodal", "both"), cfg.mode in ("region", "both")
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    sample_idx = _subsample(pts, cfg.n_points)
    samples = pts[sample_idx]
    t1 = time.perf_counter()
    n, major = _pca_axes(samples, pts, cfg.normal_k, v_fixed)
    if given_normals is not None:
        n = given_normals[sample_idx]
    t2 = time.perf_counter()
    gens: list[dict[str, Any]] = []
    kinds: list[int] = []
    n_found = n_pairs = 0
    if use_pairs:
        gen = _antipodal_candidates(samples, n, cfg, v_fixed, rng)
        n_found, n_pairs = gen["n_found"], gen["n_groups"]
        gens.append(gen)
        kinds.append(0)
    t3 = time.perf_counter()
    region_stats = {"n_region_hypotheses": 0, "n_region_candidates": 0}
    if use_region:
        gen = _region_candidates(samples, n, major, cfg, v_fixed, region_rng)
        region_stats = {"n_region_hypotheses": gen["n_hypotheses"], "n_region_candidates": gen["n_accepted"]}
        gens.append(gen)
        kinds.append(1)
    t4 = time.perf_counter()

    # one candidate list; contact pairs and region anchors are the groups that max_per_pair limits
    offsets = np.cumsum([0] + [g["n_groups"] for g in gens])
    poses = np.concatenate([g["poses"] for g in gens]) if gens else np.zeros((0, 4, 4))
    widths = np.concatenate([g["widths"] for g in gens])
    score = np.concatenate([g["scores"] for g in gens])
    contacts = np.concatenate([g["contacts"] for g in gens])
    indices = np.concatenate([g["indices"] for g in gens])
    group = np.concatenate([g["groups"] + off for g, off in zip(gens, offsets[:-1], strict=True)])
    kind = np.concatenate([np.full(len(g["scores"]), k, np.int64) for g, k in zip(gens, kinds, strict=True)])
    order = np.argsort(-score, kind="stable")

    # best first, lazily collision-checked
    obstacles = _obstacles(scene, samples, cfg, rng) if cfg.collision and len(scene) else None
    openings = np.asarray(opening_from_width(widths), dtype=np.float64)
    used = np.zeros(int(offsets[-1]), dtype=np.int64)
    chosen: list[int] = []
    n_checked = n_collisions = 0
    pos = 0
    while pos < len(order) and len(chosen) < k_max and n_checked < cfg.max_collision_checks:
        batch: list[int] = []
        while pos < len(order) and len(batch) < min(_COLLISION_BATCH, cfg.max_collision_checks - n_checked):
            c = int(order[pos])
            pos += 1
            if used[group[c]] < cfg.max_per_pair:
                batch.append(c)
        if not batch:
            break
        idx = np.asarray(batch, dtype=np.int64)
        if obstacles is not None and len(obstacles):
            counts = collision_counts(poses[idx], openings[idx], obstacles, cfg.collision_approach,
                                      cfg.collision_margin)
            free = counts < cfg.collision_min_points
            n_checked += len(idx)
            n_collisions += int((~free).sum())
        else:
            free = np.ones(len(idx), dtype=bool)
        for c, ok in zip(idx.tolist(), free.tolist(), strict=True):
            if ok and used[group[c]] < cfg.max_per_pair and len(chosen) < k_max:
                used[group[c]] += 1
                chosen.append(c)
    sel = np.asarray(chosen, dtype=np.int64)
    t5 = time.perf_counter()
    timings.update(fps=(t1 - t0) * 1e3, normals=(t2 - t1) * 1e3, pairs=(t3 - t2) * 1e3,
                   region=(t4 - t3) * 1e3, collision=(t5 - t4) * 1e3)
    return {
        "poses": poses[sel].reshape(-1, 4, 4),
        "widths": widths[sel],
        "scores": score[sel],
        "contacts": contacts[sel].reshape(-1, 3),
        "contact_indices": indices[sel].astype(np.int64),
        "kinds": kind[sel],
        "samples": samples,
        "timings": timings,
        "stats": {
            "mode": cfg.mode,
            "n_antipodal_pairs": n_found,
            "n_pairs": n_pairs,
            **region_stats,
            "n_candidates": len(score),
            "n_checked": n_checked,
            "n_collisions": n_collisions,
            "n_antipodal_grasps": int(np.sum(kind[sel] == 0)),
            "n_region_grasps": int(np.sum(kind[sel] == 1)),
        },
    }


def antipodal_cloud_grasps(
    points: object,
    config: AntipodalBaselineConfig | None = None,
    scene_points: object = None,
    view_dir: object = None,
    normals: object = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Antipodal Panda grasps on an observed object cloud, best first (the method of the module docstring).

    Args:
        points: (N, 3) object points in metres, camera frame (camera at the origin), N >= ``normal_k``;
            a single view as a depth camera saw it.
        config: the settings (defaults if ``None``).
        scene_points: (P, 3) obstacle cloud in the same frame for the collision check, normally the whole
            depth image (which contains the object); ``None`` uses ``points``.
        view_dir: optional (3,) viewing direction (camera into the scene) in the frame of ``points``, for
            clouds not captured from the origin; ``None``: the direction from the origin to each pair's
            midpoint (and to each point, for the normals' orientation).
        normals: optional (N, 3) outward surface normals of ``points`` (e.g. of a fused or completed
            cloud, whose normals cannot be oriented toward one camera); ``None`` estimates them
            (:func:`estimate_normals`).

    Returns:
        ``(poses, widths, scores, contacts)``: (M, 4, 4) gripper poses ``T_camera_gripper`` (ACRONYM Panda
        frame), (M,) contact widths ``|p2 - p1|`` in metres (commanded opening: ``min(width + 0.005,
        0.08)``), (M,) scores in (0, 1], (M, 3) the contacts ``p1`` (the -x finger's; the other is
        ``p1 + width * x``); float64, best first, M <= ``config.max_grasps`` (0 when nothing qualifies).

    Raises:
        ValueError: bad input, naming the argument (shapes, NaN / inf, too few points, a zero direction).
    """
    out = _search(points, config, scene_points, view_dir, normals)
    return out["poses"], out["widths"], out["scores"], out["contacts"]


# ------------------------------------------------------------------------------------------------ planner


class AntipodalPlanner:
    """Drop-in stand-in for :class:`pcfgrasp.inference.planner.GraspPlanner` that plans antipodal grasps.

    The input handling mirrors :meth:`GraspPlanner.plan`: a given object cloud, or depth + K + mask /
    segmap back-projected with the same :class:`~pcfgrasp.inference.preprocess.PreprocessConfig`
    (``z_range``, ``depth_scale``, ``min_points``), then the same random subsampling of huge clouds and
    adaptive radius-outlier removal. The preprocessing's ``n_points`` is not used: the baseline's own
    ``config.n_points`` sets the farthest-point samples. The collision check uses ``scene_points`` if
    given, else every valid depth pixel (depth input), else the object points.

    Args:
        config: the baseline's settings (defaults if ``None``).
        score_filter: apply PCF-Grasp's score filter (:func:`pcfgrasp.inference.filters.score_filter`,
            robot base at the robot frame's origin) when a ``T_robot_camera`` is given; it re-ranks the
            ``max_grasps`` grasps found. Off by default: the baseline's final scores are its scores.
        preprocess: depth back-projection and cleaning settings (the planner's defaults if ``None``).
    """

    def __init__(
        self,
        config: AntipodalBaselineConfig | None = None,
        score_filter: bool = False,
        preprocess: PreprocessConfig | None = None,
    ) -> None:
        config = AntipodalBaselineConfig() if config is None else config
        if not isinstance(config, AntipodalBaselineConfig):
            raise ValueError(f"config: expected an AntipodalBaselineConfig, got {type(config).__name__}")
        if not isinstance(score_filter, bool):
            raise ValueError(f"score_filter: expected True or False, got {score_filter!r}")
        preprocess = PreprocessConfig() if preprocess is None else preprocess
        if not isinstance(preprocess, PreprocessConfig):
            raise ValueError(f"preprocess: expected a PreprocessConfig, got {type(preprocess).__name__}")
        self.config = config
        self.score_filter = score_filter
        self.preprocess = preprocess

    def __repr__(self) -> str:
        return f"AntipodalPlanner(config={self.config!r}, score_filter={self.score_filter})"

    # -- inputs

    def object_points(
        self,
        points: object = None,
        *,
        depth: np.ndarray | None = None,
        K: np.ndarray | Intrinsics | None = None,
        mask: np.ndarray | None = None,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The object's camera-frame points from either input form (see :meth:`plan`).

        Returns:
            ``(object_points (N, 3), scene_points (P, 3) or None)`` in the camera frame, metres: the given
            cloud as it is, or the back-projected masked pixels (float32) and every valid depth pixel in
            ``z_range`` (``None`` for point-cloud input).
        """
        pre = self.preprocess
        if points is not None:
            if any(v is not None for v in (depth, K, mask, segmap, segment_id)):
                raise ValueError("points: give either points or depth + K + mask/segmap, not both")
            arr = _as_float_array(points, "points")
            if arr.ndim != 2 or arr.shape[1] != 3:
                raise ValueError(f"points: expected shape (N, 3), got {arr.shape}")
            return arr, None
        if depth is None:
            raise ValueError("points: give an object point cloud (N, 3) or depth (H, W) with K and a mask")
        if K is None:
            raise ValueError("K: the camera matrix (3, 3) is required with depth")
        Km = K if isinstance(K, Intrinsics) else check_K(K, "K")
        d = np.asarray(depth)
        if d.ndim != 2 or d.dtype.kind not in "fiub":
            raise ValueError(f"depth: expected an (H, W) numeric image, got shape {d.shape} dtype {d.dtype}")
        if mask is not None and segmap is not None:
            raise ValueError("mask: give either mask or segmap + segment_id, not both")
        if segmap is not None:
            seg = np.asarray(segmap)
            if seg.shape != d.shape:
                raise ValueError(f"segmap: shape {seg.shape} differs from the depth image shape {d.shape}")
            if segment_id is None:
                labels = np.unique(seg[seg != 0])
                if len(labels) != 1:
                    raise ValueError(
                        f"segment_id: the segmap has labels {labels.tolist()}; pass the target's id"
                    )
                segment_id = int(labels[0])
            if isinstance(segment_id, bool) or int(segment_id) != segment_id:
                raise ValueError(f"segment_id: expected an integer label, got {segment_id!r}")
            m = seg == segment_id
            if not m.any():
                raise ValueError(f"segment_id: label {segment_id} does not occur in the segmap")
        elif segment_id is not None:
            raise ValueError("segment_id: needs a segmap")
        else:
            m = None if mask is None else np.asarray(mask)
            if m is not None:
                if m.shape != d.shape:
                    raise ValueError(f"mask: shape {m.shape} differs from the depth image shape {d.shape}")
                if m.dtype.kind not in "biu":
                    raise ValueError(f"mask: expected a boolean or 0/1 mask, got dtype {m.dtype}")
                m = m.astype(bool)
        obj = object_points_from_depth(d, Km, m, pre)
        scene = depth_to_points(d, Km, None, z_range=pre.z_range, depth_scale=pre.depth_scale)
        return obj, scene

    def _clean(self, obj: np.ndarray) -> np.ndarray:
        """Validate, subsample huge clouds and remove sparse outliers, as :func:`prepare_points` does."""
        pre = self.preprocess
        pts = check_points(obj, "points", min_points=max(pre.min_points, self.config.normal_k))
        keep_ratio = 1.0
        if len(pts) > pre.max_points:
            rng = np.random.default_rng(self.config.seed)
            pts = pts[np.sort(rng.choice(len(pts), size=pre.max_points, replace=False))]
            keep_ratio = pre.max_points / len(obj)
        return pts[adaptive_outlier_mask(pts, pre, keep_ratio)]

    # -- planning

    def plan(
        self,
        points: object = None,
        *,
        depth: np.ndarray | None = None,
        K: np.ndarray | Intrinsics | None = None,
        mask: np.ndarray | None = None,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
        T_robot_camera: np.ndarray | None = None,
        scene_points: np.ndarray | None = None,
        max_grasps: int | None = None,
    ) -> PlanResult:
        """Plan antipodal grasps on one object (arguments as :meth:`GraspPlanner.plan`).

        Give either ``points`` or ``depth`` + ``K`` + (``mask`` or ``segmap`` [+ ``segment_id``]).

        Args:
            points: (N, 3) object points in metres, camera frame of the view they were captured from
                (N >= 64).
            depth: (H, W) depth image, metres times ``1 / preprocess.depth_scale``; 0 / NaN / inf invalid.
            K: (3, 3) camera matrix (or :class:`~pcfgrasp.camera.Intrinsics`).
            mask: (H, W) boolean mask of the target object (``None``: every valid pixel).
            segmap: (H, W) integer segmentation labels, with ``segment_id`` the target's label (optional
                when the segmap has a single non-zero label).
            segment_id: the target's label in ``segmap``.
            T_robot_camera: (4, 4) camera pose in the robot base frame (``p_r = R p_c + t``): adds the
                robot-frame poses (and the score filter when the planner has ``score_filter=True``).
            scene_points: (P, 3) camera-frame scene cloud for the collision check (default: every valid
                depth pixel for depth input, the object points for point-cloud input).
            max_grasps: overrides ``config.max_grasps`` for this call.

        Returns:
            A :class:`~pcfgrasp.inference.planner.PlanResult`, best first: camera-frame poses, contact
            widths, openings ``min(width + 0.005, 0.08)``, scores, final scores (the scores, or the score
            filter's), contacts, ``points`` (the farthest-point samples the pairs were searched among),
            ``completion=None``, ``mean`` (of ``points``), ``indices`` (each grasp's first contact's index
            into ``points``), ``poses_robot`` with ``T_robot_camera``, timings (ms) and ``info``
            (``method="antipodal_baseline"``, ``trained=False``, counts).

        Raises:
            ValueError: bad or unusable input (the message names the argument).
        """
        cfg = self.config
        k = cfg.max_grasps if max_grasps is None else _check_int(max_grasps, "max_grasps", 1)
        T = None if T_robot_camera is None else check_rigid(T_robot_camera, "T_robot_camera")
        timings: dict[str, float] = {}
        t_start = time.perf_counter()
        obj, scene = self.object_points(
            points, depth=depth, K=K, mask=mask, segmap=segmap, segment_id=segment_id
        )
        if scene_points is not None:
            scene = _check_cloud(scene_points, "scene_points")
        clean = self._clean(obj)
        t_in = time.perf_counter()
        timings["input"] = (t_in - t_start) * 1e3
        out = _search(clean, cfg, clean if scene is None else scene, None, None, max_grasps=k)
        timings.update(out["timings"])
        t_f = time.perf_counter()
        poses, scores = out["poses"], out["scores"]
        final = scores.copy()
        order = np.arange(len(scores))
        if self.score_filter and T is not None and len(poses):
            final = score_filter(poses, scores, T)
            order = np.argsort(-final, kind="stable")
        poses, final = poses[order], final[order]
        widths = out["widths"][order]
        samples = out["samples"]
        timings["filters"] = (time.perf_counter() - t_f) * 1e3
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return PlanResult(
            poses=poses,
            widths=widths,
            openings=np.asarray(opening_from_width(widths), dtype=np.float64),
            scores=scores[order],
            final_scores=final,
            contacts=out["contacts"][order],
            points=samples,
            completion=None,
            mean=samples.mean(axis=0),
            indices=out["contact_indices"][order],
            poses_robot=None if T is None else T @ poses,
            T_robot_camera=T,
            joints=None,
            timings=timings,
            info={
                "method": "antipodal_baseline",
                "trained": False,
                "weights": None,
                "network": "antipodal_baseline",
                "n_input_points": len(obj),
                "n_clean_points": len(clean),
                **out["stats"],
                "n_unreachable": 0,
                "score_filter": bool(self.score_filter and T is not None),
                "config": dataclasses.asdict(cfg),
            },
        )
