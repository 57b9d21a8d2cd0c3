"""Geometric grasp candidates on an observed partial point cloud: antipodal pairs and closing regions.

:func:`antipodal_cloud_grasps` is the candidate search of the geometric baseline planner
(:class:`pcfgrasp.inference.baseline.AntipodalPlanner`), the floor that learned planners must beat (in
the spirit of the antipodal / GPD baselines of the VGN and GIGA papers). It ranks grasp hypotheses by
geometry alone (no learning, no shape completion), from two generators
(:attr:`AntipodalBaselineConfig.mode`: ``"antipodal"``, ``"region"`` or ``"both"``, the default):

* **antipodal**: pairs of observed contacts inside each other's friction cones, the way Dex-Net (Mahler et
  al., RSS 2017) and GPD sample candidates. Both contacts must have been seen, so from one viewpoint a
  convex object with flat faces (a box) shows no pair of opposite faces and gets none.
* **region**: the closing-region test of GPD (ten Pas, Gualtieri, Saenko and Platt, "Grasp Pose
  Detection in Point Clouds", IJRR 2017), which needs only the points between the fingers: a hand placed
  at an observed point is kept when its closing region holds object points, narrower than the hand, and
  its fingers hold none. It works on a single partial view.

With ``"both"`` the two candidate lists are ranked together; region scores are scaled by ``region_weight``
(0.75) so that an antipodal pair, whose two contacts were both observed, outranks a region hypothesis of
equal geometric quality.

Antipodal generator (camera frame, metres):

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

Closing-region generator (GPD's hand search, vectorised over every hypothesis):

1. **Cloud**: one point per ``region_voxel`` cube of the object cloud (at most ``region_max_points``;
   denser than the farthest-point samples on large objects), with PCA normals and major tangent axes.
2. **Hypotheses**: at ``region_samples`` seeded random anchors ``p``, GPD's local frame: approach
   ``a = -n``, hand axis ``y`` along the major (least curved) tangent axis, closing axis ``b = y x a``;
   optionally the approach tilted by ``region_tilts`` about ``y`` (GPD's rotations; only 0 by default,
   tilted hands reach past an unseen side at an angle), then the closing axis turned by
   ``region_rotations`` angles evenly spaced over 180 degrees about ``a``; the hand slid along ``a`` so
   that its finger-pad centre lies each of ``region_depths`` past ``p``.
3. **Closing region** (Panda geometry of :data:`pcfgrasp.gripper.PANDA`, gripper frame): the points within
   the finger boxes' cross-section (``|y| <= 0.0105`` and the finger length in ``z``, plus the collision
   margin) between the open fingers (``|x| <= 0.04``), re-centred once on their own ``x`` extent. Kept
   when at least ``min_region_points`` lie in it, the observed object reaches down to the pads' centre
   line, it does not widen just past the fingertips (a wedge or a sphere above its equator would be
   pinched by the tips), and each finger has a plausible contact: observed (at least half of the region
   points within ``region_contact_tol`` of that extreme have normals inside the friction cone of the
   closing axis) or, on at most one side, unobserved (the observed surface ends there facing the approach,
   along an edge square to ``b`` within the friction cone: a box's top face whose far side face is
   hidden). An unobserved side is assumed to continue as a wall square to the observed surface, and the
   hand must clear it as well. The grasp is centred on the region (both fingers close symmetrically),
   its width the region's extent, at most ``max_width - region_margin``, with the pose of
   :func:`~pcfgrasp.geometry.grasp.grasp_poses` (origin at the hand base).
4. **Score** = ``region_weight`` x (the region's extent along the fingers / finger length) x the best
   contact normal's friction-cone cosine x the view preference above; in ``(0, region_weight]``.
5. Optionally (``region_shadow_tol``; camera at the origin) hands whose fingers reach into space hidden
   behind the observed surface (a z-buffer of the scene) are dropped: stricter, but from an oblique view
   it also drops the grasps whose far finger passes an unseen side face.

Both: **collision**, best first, candidates are checked lazily in batches: region hands are first
re-centred on a 1 mm voxel cloud of the object (the region cloud's voxels may end short of the object's
extremes), then every hand is checked against that cloud (vectorised) and against the observed scene with
:func:`pcfgrasp.inference.filters.collision_counts` (the open hand, at the commanded opening, and its
straight approach path); the first ``max_grasps`` collision-free ones are returned, at most
``max_per_pair`` per contact pair or region anchor.

Known limits, by design of an honest observed-only baseline: region hypotheses trust that the unseen side
of the object ends where its observed surface does, as a wall (GPD's classifier learns which such
hypotheses hold; here the tests above stand in for it); antipodal pairs on curved objects lie on the
silhouette, where depth is least reliable. Pass ``normals`` (e.g. of a fused multi-view or completed
cloud) to :func:`antipodal_cloud_grasps` to lift part of this. The table is an obstacle only through the
scene points (every valid depth pixel when a depth image is given); whether the hand ends below it is
otherwise the caller's check.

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

from pcfgrasp.geometry.grasp import (
    GRIPPER_DEPTH,
    MAX_OPENING,
    OPENING_MARGIN,
    grasp_poses,
    opening_from_width,
)
from pcfgrasp.gripper import PANDA
from pcfgrasp.inference.filters import collision_counts, gripper_boxes
from pcfgrasp.validation import (
    as_array,
    check_bool,
    check_choice,
    check_cloud,
    check_direction,
    check_int,
    check_number,
    check_numbers,
    check_points,
)

__all__ = [
    "KIND_NAMES",
    "MODES",
    "AntipodalBaselineConfig",
    "antipodal_cloud_grasps",
    "estimate_normals",
    "search_grasps",
]


def _floats(x: object, name: str) -> np.ndarray:
    return as_array(x, name, "fiu")


#: Candidates checked per call of :func:`~pcfgrasp.inference.filters.collision_counts`.
_COLLISION_BATCH = 64

#: The hypothesis generators :attr:`AntipodalBaselineConfig.mode` selects among.
MODES: tuple[str, ...] = ("antipodal", "region", "both")

_DISTANCE = "a non-negative distance in metres"

#: Largest ``region_depths`` entry, metres: deeper, the observed surface point would sit at the hand body
#: (z = 0.066 in the gripper frame) rather than between the fingers (pad centre at z = 0.1034).
_MAX_REGION_DEPTH = 0.035

#: An unobserved contact side of a region hypothesis is accepted only where its boundary points face the
#: approach within this angle (degrees): the observed surface ends there, as at a box's top face whose far
#: side face is hidden. A slanted wedge (a large box's edge approached along the bisector) fails.
_BOUNDARY_ANGLE = 40.0

#: An observed contact of a region hypothesis needs at least this many points inside the friction cone.
_MIN_CONTACT_POINTS = 3

#: Observed object points up to this far (metres) past the fingertips must not stick out of the closing
#: region: an object that widens past the tips (a wedge, a sphere above its equator) is touched by the
#: fingertips' corners only.
_BEYOND_TIP = 0.01

#: Names of the generators, indexed by the ``kinds`` codes of the search (``info["grasp_kinds"]``).
KIND_NAMES: tuple[str, ...] = ("antipodal", "region")


# ------------------------------------------------------------------------------------------------ config


@dataclass(frozen=True)
class AntipodalBaselineConfig:
    """Settings of the geometric baseline (validated; lengths in metres, angles in degrees).

    The ``region_*`` fields and ``min_region_points`` set the closing-region generator; ``friction_coef``,
    ``min_width``, ``max_width``, the view and collision settings apply to both generators.

    Contact pairs and shared geometry (antipodal generator; the friction, widths and view: both):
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

    Output:
        max_grasps: default number of grasps returned (>= 1).
        max_per_pair: at most this many grasps are returned per antipodal contact pair (approaches) or
            per region anchor (orientations and depths).

    Collision check (both generators):
        collision: check the open hand against the scene points (recommended; False for ablations).
        collision_margin: clearance added around the hand boxes, metres (except the fingers' inner faces).
        collision_approach: length of the straight approach path checked behind the hand, metres.
        collision_min_points: scene points inside the hand boxes that make a collision (> 1 tolerates
            isolated depth noise).
        collision_max_points: the scene cloud, cropped to the hand's reach around the object, is reduced
            to a seeded random subset of this many points.
        max_collision_checks: at most this many candidates are collision-checked per call.

    Randomness and generators:
        seed: seed of the pair subset, the region anchors and the scene subsampling (results are
            deterministic per seed).
        mode: the hypothesis generators: ``"antipodal"`` (observed contact pairs only, the original
            floor), ``"region"`` (GPD's closing-region test only) or ``"both"`` (one ranking).

    Closing-region generator (GPD's hand search, see the module docstring):
        region_samples: anchors (seeded random points of the region cloud) where hands are placed.
        region_depths: distances (metres, each in (0, 0.035]) past the anchor, along the approach, of the
            finger-pad centre; each is one hypothesis. Deeper, the surface point would meet the hand body.
        region_tilts: approach tilts (degrees, each in (-90, 90)) away from ``-normal`` about the hand's
            y axis (the anchor's major tangent axis); 0 approaches along the normal. GPD also tilts by
            +-30 degrees; without its classifier such hands reach past an unseen side face at an angle.
        region_rotations: closing axes per approach, evenly spaced over 180 degrees about it (the first
            across the major tangent axis).
        min_region_points: a closing region must hold at least this many points of the region cloud.
        region_margin: a region's extent along the closing axis must be at most ``max_width`` minus this
            clearance, metres.
        region_contact_tol: the points within this distance (metres) of the region's extreme along the
            closing axis are a finger's contact set, whose normals are tested.
        region_weight: factor in (0, 1] of every region score. Antipodal scores are at least
            ``cos(atan(mu)) * (1 - view_weight * (1 - cos(max_view_angle)) / 2)`` (0.80 by default), so
            with the default 0.75 every antipodal pair outranks every region hypothesis.
        region_shadow_tol: ``None`` (default) or a distance in metres: then a region hypothesis is dropped
            when its fingers' inner faces, moved out by this distance, reach into space hidden behind the
            observed surface (camera at the origin; no test for a given ``view_dir``). Stricter than the
            assumed walls of unobserved sides, and from an oblique view it drops most grasps whose far
            finger passes a hidden side face.
        region_voxel: voxel size (metres, in (0, 0.05]) of the region cloud, one object point per voxel.
        region_max_points: at most this many region cloud points (the voxel grows until they fit); the
            region search costs about ``region_samples * orientations * region_max_points``.
    """

    # -- contact pairs and shared geometry
    n_points: int = 1024
    normal_k: int = 20
    n_pairs: int = 2000
    friction_coef: float = 0.5
    min_width: float = 0.005
    max_width: float = MAX_OPENING
    n_approach: int = 8
    max_view_angle: float = 90.0
    view_weight: float = 0.2
    # -- output
    max_grasps: int = 50
    max_per_pair: int = 1
    # -- collision check (both generators)
    collision: bool = True
    collision_margin: float = 0.002
    collision_approach: float = 0.1
    collision_min_points: int = 3
    collision_max_points: int = 20_000
    max_collision_checks: int = 4000
    # -- randomness and generators
    seed: int = 0
    mode: str = "both"
    # -- closing-region generator
    region_samples: int = 128
    region_depths: tuple[float, ...] = (0.01, 0.02, 0.03)
    region_tilts: tuple[float, ...] = (0.0,)
    region_rotations: int = 4
    min_region_points: int = 10
    region_margin: float = 0.005
    region_contact_tol: float = 0.003
    region_weight: float = 0.75
    region_shadow_tol: float | None = None
    region_voxel: float = 0.003
    region_max_points: int = 2048

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name, lowest in (("n_points", 2), ("normal_k", 3), ("n_pairs", 1), ("n_approach", 1),
                             ("max_grasps", 1), ("max_per_pair", 1), ("collision_min_points", 1),
                             ("collision_max_points", 1), ("max_collision_checks", 1), ("seed", 0),
                             ("region_samples", 1), ("region_rotations", 1), ("min_region_points", 1),
                             ("region_max_points", 16)):
            check_int(getattr(self, name), name, lowest)
        tol_max = PANDA.max_opening
        for name, lo, hi, what, open_lo in (
            ("friction_coef", 0.0, math.inf, "a positive coefficient", True),
            ("max_width", 0.0, MAX_OPENING + 1e-12, f"a width in (0, {MAX_OPENING}] m", True),
            ("min_width", 0.0, math.inf, "a non-negative width in metres", False),
            ("max_view_angle", 0.0, 180.0, "an angle in (0, 180] degrees", True),
            ("view_weight", 0.0, 1.0, "a weight in [0, 1]", False),
            ("collision_margin", 0.0, math.inf, _DISTANCE, False),
            ("collision_approach", 0.0, math.inf, _DISTANCE, False),
            ("region_voxel", 0.0, 0.05, "a voxel size in (0, 0.05] m", True),
            ("region_margin", 0.0, math.inf, _DISTANCE, False),
            ("region_contact_tol", 0.0, tol_max, f"a distance in (0, {tol_max}] m", True),
            ("region_weight", 0.0, 1.0, "a weight in (0, 1]", True),
        ):
            put(self, name, check_number(getattr(self, name), name, lo, hi, what, open_lo=open_lo))
        if self.region_shadow_tol is not None:
            put(self, "region_shadow_tol", check_number(self.region_shadow_tol, "region_shadow_tol", 0.0,
                                                        what=f"None or {_DISTANCE}"))
        put(self, "region_depths", check_numbers(self.region_depths, "region_depths", 0.0, _MAX_REGION_DEPTH,
                                                 f"depths in (0, {_MAX_REGION_DEPTH}] m", open_lo=True))
        put(self, "region_tilts", check_numbers(self.region_tilts, "region_tilts", -90.0, 90.0,
                                                "angles in (-90, 90) degrees", open_lo=True, open_hi=True))
        check_bool(self.collision, "collision")
        check_choice(self.mode, "mode", MODES)
        # cross-field rules
        if self.min_width >= self.max_width:
            raise ValueError(f"min_width: expected min_width < max_width ({self.max_width}), "
                             f"got {self.min_width!r}")
        if self.region_margin >= self.max_width - self.min_width:
            raise ValueError(f"region_margin: expected less than max_width - min_width "
                             f"({self.max_width - self.min_width:.4f} m), got {self.region_margin!r}")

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
    k = check_int(k, "k", 3)
    pts = check_points(points, "points", min_points=k)
    v = None if view_dir is None else check_direction(view_dir, "view_dir")
    return _pca_normals(pts, pts, k, v)


# ------------------------------------------------------------------------------------------------ grasps


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    """(min(n, N),) farthest-point-sample indices of ``points`` (deterministic, starting at index 0)."""
    if len(points) <= n:
        return np.arange(len(points), dtype=np.int64)
    from pcfgrasp.ops import farthest_point_sample

    x = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))[None]
    return farthest_point_sample(x, n, mode="fast")[0].numpy().astype(np.int64)


def _voxel_subsample(points: np.ndarray, voxel: float, cap: int) -> np.ndarray:
    """Sorted indices of one point (the first) per occupied ``voxel`` cube; the voxel grows until at most
    ``cap`` points remain (deterministic)."""
    size = voxel
    while True:
        keys = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
        dims = keys.max(axis=0) + 1
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        _, idx = np.unique(flat, return_index=True)
        if len(idx) <= cap:
            return np.sort(idx)
        size *= 1.05 * math.sqrt(len(idx) / cap)  # a surface: the count falls with the voxel's area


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


#: Penalty that masks values out of the reductions below (all values are metres or cosines, |v| < 1e2).
_BIG = np.float32(1e3)


class _ZBuffer:
    """The nearest observed depth per viewing direction: a z-buffer of a camera-frame cloud (camera at the
    origin) on a grid of normalised image coordinates ``(x / z, y / z)``, its cells about a point spacing."""

    def __init__(self, points: np.ndarray) -> None:
        pts = points[points[:, 2] > 1e-6]
        self.empty = len(pts) < 2
        if self.empty:
            return
        q = pts if len(pts) <= 512 else pts[np.linspace(0, len(pts) - 1, 512).astype(np.int64)]
        dist = cKDTree(pts).query(q, k=4)[0][:, 1:]  # the nearest other point; duplicates do not count
        dist = np.where(dist > 1e-9, dist, np.inf).min(axis=1)
        spacing = float(np.median(dist[np.isfinite(dist)])) if np.isfinite(dist).any() else 0.0
        uv = pts[:, :2] / pts[:, 2:3]
        extent = float(np.max(uv.max(axis=0) - uv.min(axis=0)))
        # two nearest-neighbour distances (about one mean spacing) at the median depth; <= 1000^2 cells
        self.res = max(2.0 * spacing / float(np.median(pts[:, 2])), extent / 1000, 1e-6)
        cell = np.floor(uv / self.res).astype(np.int64)
        self.lo = cell.min(axis=0)
        self.shape = cell.max(axis=0) - self.lo + 1
        flat = (cell[:, 1] - self.lo[1]) * self.shape[0] + (cell[:, 0] - self.lo[0])
        depth = np.full(int(self.shape[0] * self.shape[1]), np.inf)
        np.minimum.at(depth, flat, pts[:, 2])
        # close the holes of a sparse cloud: an empty cell with at least 4 of its 8 neighbours occupied
        # takes their nearest depth (a straight silhouette's outside cells have 3 and stay empty)
        grid = depth.reshape(int(self.shape[1]), int(self.shape[0]))
        rows, cols = grid.shape
        for _ in range(2):
            padded = np.pad(grid, 1, constant_values=np.inf)
            around = np.stack([padded[1 + dv:1 + dv + rows, 1 + du:1 + du + cols]
                               for dv in (-1, 0, 1) for du in (-1, 0, 1) if dv or du])
            fill = ~np.isfinite(grid) & (np.isfinite(around).sum(axis=0) >= 4)
            grid = np.where(fill, around.min(axis=0), grid)
        self.depth = grid.reshape(-1)

    def observed_depth(self, q: np.ndarray) -> np.ndarray:
        """(...) the buffer's depth along the rays through ``q`` (..., 3) (``inf``: nothing observed)."""
        out = np.full(q.shape[:-1], np.inf)
        if self.empty:
            return out
        front = q[..., 2] > 1e-6
        cell = np.floor(q[front][:, :2] / q[front][:, 2:3] / self.res).astype(np.int64) - self.lo
        inside = np.all((cell >= 0) & (cell < self.shape), axis=1)
        vals = np.full(len(cell), np.inf)
        vals[inside] = self.depth[cell[inside, 1] * self.shape[0] + cell[inside, 0]]
        out[front] = vals
        return out

    def shadowed_fingers(
        self, pad: np.ndarray, a: np.ndarray, b: np.ndarray, width: np.ndarray, depth: np.ndarray, tol: float
    ) -> np.ndarray:
        """(M,) whether a finger of each hand reaches into space the observed surface hides.

        Probes: the two fingers' inner faces (at the commanded opening), moved out by ``tol`` along the
        closing axis, 3 across the finger width times 4 along its length from the surface level (the
        anchor, ``depth`` above the pad centre) to the tip. A probe more than 2 mm behind the buffer's
        depth lies in the shadow of an observed surface, which may be the unseen part of the object.
        """
        y = np.cross(a, b)
        half = np.minimum(width + OPENING_MARGIN, PANDA.max_opening) / 2 + tol
        side = np.array([-1.0, 1.0])[:, None, None]
        across = np.array([-1.0, 0.0, 1.0])[None, :, None] * (PANDA.finger_width / 2)
        frac = np.linspace(0.0, 1.0, 4)[None, None, :]
        m = len(pad)
        d = depth[:, None, None, None]
        along = -d + frac[None] * (PANDA.finger_tip_z - GRIPPER_DEPTH + d)  # gripper z - pad z
        q = (pad[:, None, None, None, :]
             + (side[None] * half[:, None, None, None])[..., None] * b[:, None, None, None, :]
             + across[None, ..., None] * y[:, None, None, None, :]
             + along[..., None] * a[:, None, None, None, :])
        q = np.broadcast_to(q, (m, 2, 3, 4, 3))
        behind = q[..., 2] > self.observed_depth(q) + 0.002
        return behind.reshape(m, -1).any(axis=1)


class _Segments:
    """Reductions over the runs of a sorted (S,) segment index: the hypotheses of a compacted search."""

    def __init__(self, seg: np.ndarray, n_seg: int) -> None:
        self.n = n_seg
        self.starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]]) if len(seg) else np.zeros(0, np.int64)
        self.ids = seg[self.starts]

    def max(self, mask: np.ndarray, values: np.ndarray) -> np.ndarray:
        """(n_seg,) max of ``values`` over ``mask`` per segment (below ``-_BIG / 2`` where empty)."""
        out = np.full(self.n, -_BIG, dtype=np.float32)
        if len(self.starts):
            out[self.ids] = np.maximum.reduceat(values - _BIG * ~mask, self.starts)
        return out

    def min(self, mask: np.ndarray, values: np.ndarray) -> np.ndarray:
        """(n_seg,) min of ``values`` over ``mask`` per segment (above ``_BIG / 2`` where empty)."""
        return -self.max(mask, -values)

    def count(self, mask: np.ndarray) -> np.ndarray:
        """(n_seg,) number of ``mask`` elements per segment."""
        out = np.zeros(self.n, dtype=np.int64)
        if len(self.starts):
            out[self.ids] = np.add.reduceat(mask.astype(np.int32), self.starts)
        return out


def _region_band(
    cloud: np.ndarray, nrm: np.ndarray, p: np.ndarray, a: np.ndarray, b: np.ndarray, y: np.ndarray,
    cfg: AntipodalBaselineConfig,
) -> dict[str, Any]:
    """The cloud points in the finger band of each of K hand frames (origin ``p``, axes ``b, y, a``),
    compacted: flat (S,) float32 coordinates sorted by frame, with their normals' ``n . b`` and ``n . -a``.

    The band is the finger boxes' cross-section (collision margin included, so that no point beside the
    closing region can touch a finger), ``|X| <= 0.08`` (both re-centring passes), and ``Z`` from the
    fingers' base at the shallowest depth to ``_BEYOND_TIP`` past their tips at the deepest.
    """
    f32 = np.float32
    finger = gripper_boxes(0.0, 0.0, cfg.collision_margin)[1]
    band = float(max(-finger[0, 1], finger[1, 1]))
    f_lo, f_hi = float(finger[0, 2]) - GRIPPER_DEPTH, float(finger[1, 2]) - GRIPPER_DEPTH  # pad centre at 0
    z_lo, z_hi = f_lo + min(cfg.region_depths), f_hi + max(cfg.region_depths) + _BEYOND_TIP
    ct = cloud.T.astype(f32)

    def dot(axis: np.ndarray, v: np.ndarray) -> np.ndarray:  # (K, N) float32: axis_k . v_n
        return np.einsum("kc,cn->kn", axis.astype(f32), v)

    X = dot(b, ct) - np.sum(b * p, axis=1).astype(f32)[:, None]
    Y = dot(y, ct) - np.sum(y * p, axis=1).astype(f32)[:, None]
    Z = dot(a, ct) - np.sum(a * p, axis=1).astype(f32)[:, None]
    keep = (np.abs(Y) <= band) & (np.abs(X) <= PANDA.max_opening) & (Z >= z_lo) & (Z <= z_hi)
    flat = np.flatnonzero(keep)
    seg = flat // len(cloud)
    out = {"seg": seg, "xs": X.reshape(-1)[flat], "ys": Y.reshape(-1)[flat], "zs": Z.reshape(-1)[flat],
           "segs": _Segments(seg, len(p)), "band": band, "f_lo": f_lo, "f_hi": f_hi}
    nt = nrm.T.astype(f32)
    out["nb"] = dot(b, nt).reshape(-1)[flat]  # n . b: an outward normal along +b faces the +x finger
    out["fa"] = -dot(a, nt).reshape(-1)[flat]  # n . (-a): the surface faces the approach
    out["ny"] = dot(y, nt).reshape(-1)[flat]
    return out


def _region_tests(
    bd: dict[str, Any], cfg: AntipodalBaselineConfig, spacing: float
) -> tuple[np.ndarray, ...]:
    """The closing-region tests of every frame of a :func:`_region_band` at every ``region_depths``.

    Returns:
        The accepted hypotheses as ``(frame, depth, centre, width, core score, extra)`` arrays; ``extra``
        (V, 2): how far an unobserved side's assumed wall reaches past the observed extreme, at -x and +x
        (the width and centre include it).
    """
    f32 = np.float32
    seg, xs, ys, zs, segs = bd["seg"], bd["xs"], bd["ys"], bd["zs"], bd["segs"]
    f_lo, f_hi, band = bd["f_lo"], bd["f_hi"], bd["band"]
    upper = ys >= 0
    lower = ~upper
    half_open = PANDA.max_opening / 2
    window = np.abs(xs) <= half_open  # the closing region of a hand centred on the anchor
    max_span = cfg.max_width - cfg.region_margin
    tol = cfg.region_contact_tol
    facing = bd["fa"] >= math.cos(math.radians(_BOUNDARY_ANGLE))
    edge_tol = band * cfg.friction_coef + spacing
    slack = 0.5 * spacing
    out: list[tuple[np.ndarray, ...]] = []
    for depth in cfg.region_depths:
        # the finger-pad centre line `depth` past the anchor: the fingers span Z in [f_lo, f_hi] + depth
        base = (zs >= f_lo + depth) & (zs <= f_hi + depth)
        # pass 1: the region of the hand centred on the anchor; pass 2: re-centred on those points
        reg = base & window
        x_lo, x_hi = segs.min(reg, xs), segs.max(reg, xs)
        centre = np.where(x_lo <= x_hi, (x_lo + x_hi) / 2, 0.0).astype(f32)
        near = np.abs(xs - centre[seg]) <= half_open
        reg = base & near
        hi_up, hi_dn = segs.max(reg & upper, xs), segs.max(reg & lower, xs)
        lo_up, lo_dn = segs.min(reg & upper, xs), segs.min(reg & lower, xs)
        x_hi, x_lo = np.maximum(hi_up, hi_dn), np.minimum(lo_up, lo_dn)
        width = x_hi - x_lo
        z_top, z_bottom = segs.min(reg, zs), segs.max(reg, zs)
        ok = (segs.count(reg) >= cfg.min_region_points) & (width >= cfg.min_width) & (width <= max_span)
        ok &= z_bottom >= depth  # the observed object reaches down to the pads' centre line
        # the object does not widen past the fingertips
        past = (zs > f_hi + depth) & (zs <= f_hi + depth + _BEYOND_TIP) & near
        ok &= (segs.max(past, xs) <= x_hi + slack) & (segs.min(past, xs) >= x_lo - slack)
        if not ok.any():
            continue
        # the contact sets: region points within `tol` of either extreme
        reg &= ok[seg]
        right = reg & (xs >= x_hi[seg] - tol)
        left = reg & (xs <= x_lo[seg] + tol)
        n_r, n_l = segs.count(right), segs.count(left)
        # an observed contact: most (at least half) of its points' normals inside the friction cone (a few
        # blended normals at an edge do not make one), the quality the best of them
        cone_r, cone_l = right & (bd["nb"] >= cfg.cone_cos), left & (-bd["nb"] >= cfg.cone_cos)
        c_r, c_l = segs.count(cone_r), segs.count(cone_l)
        good_r = (2 * c_r >= n_r) & (c_r >= _MIN_CONTACT_POINTS)
        good_l = (2 * c_l >= n_l) & (c_l >= _MIN_CONTACT_POINTS)
        q_r, q_l = segs.max(cone_r, bd["nb"]), segs.max(cone_l, -bd["nb"])
        # an unobserved side: the observed surface ends there, facing the approach, along an edge
        # perpendicular to the closing axis within the friction cone (equal extremes of both band halves)
        bound_r = (2 * segs.count(right & facing) >= n_r) & (np.abs(hi_up - hi_dn) <= edge_tol)
        bound_l = (2 * segs.count(left & facing) >= n_l) & (np.abs(lo_up - lo_dn) <= edge_tol)
        accept = ok & (good_r | good_l) & (good_r | bound_r) & (good_l | bound_l)
        if not accept.any():
            continue
        # an unobserved side's wall: its boundary points extruded into the object, square to the observed
        # surface (along -n), down to the fingertips or out of the finger band; the finger must clear it
        s_end = np.maximum(f_hi + depth - zs, 0.0) / np.maximum(bd["fa"], 1e-3)
        ny = bd["ny"]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_band = np.where(ny > 1e-6, (ys + band) / ny, np.where(ny < -1e-6, (band - ys) / -ny, np.inf))
        x_end = xs - np.clip(np.minimum(s_end, s_band), 0.0, None) * bd["nb"]
        wall_r, wall_l = bound_r & ~good_r, bound_l & ~good_l
        extra_r = np.where(wall_r, np.maximum(segs.max(right & facing, x_end) - x_hi, 0.0), 0.0)
        extra_l = np.where(wall_l, np.maximum(x_lo - segs.min(left & facing, x_end), 0.0), 0.0)
        hand_hi, hand_lo = x_hi + extra_r, x_lo - extra_l
        accept &= hand_hi - hand_lo <= max_span
        if not accept.any():
            continue
        fill = np.clip((z_bottom - z_top) / PANDA.finger_length, 1e-3, 1.0)
        quality = np.maximum(np.where(good_r, q_r, 0.0), np.where(good_l, q_l, 0.0))
        s = np.flatnonzero(accept)
        out.append((s, np.full(len(s), depth), ((hand_hi + hand_lo) / 2)[s].astype(np.float64),
                    (hand_hi - hand_lo)[s].astype(np.float64), (fill * quality)[s].astype(np.float64),
                    np.stack([extra_l, extra_r], axis=1)[s].astype(np.float64)))
    if not out:
        return (np.zeros(0, np.int64), *(np.zeros(0) for _ in range(4)), np.zeros((0, 2)))
    return tuple(np.concatenate(v) for v in zip(*out, strict=True))


def _spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance of a cloud, metres (0 for fewer than 2 points)."""
    return float(np.median(cKDTree(points).query(points, k=2)[0][:, 1])) if len(points) > 1 else 0.0


def _region_candidates(
    cloud: np.ndarray, n: np.ndarray, major: np.ndarray, cfg: AntipodalBaselineConfig,
    v_fixed: np.ndarray | None, rng: np.random.Generator,
) -> dict[str, Any]:
    """The closing-region generator (module docstring): accepted hand hypotheses at sampled anchors.

    A hypothesis is an anchor (a point of ``cloud``), an orientation (approach ``a``, closing axis ``b``,
    finger-width axis ``y = a x b``) and a depth.
    """
    m = len(cloud)
    n_anchor = min(cfg.region_samples, m)
    anchor = np.sort(rng.choice(m, size=n_anchor, replace=False)) if n_anchor < m else np.arange(m)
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
    a, b, y = (np.ascontiguousarray(v.reshape(n_anchor * n_orient, 3)) for v in (a, b, y))
    frame_anchor = np.repeat(np.arange(n_anchor), n_orient)
    p = cloud[anchor][frame_anchor]
    stats = {"n_groups": n_anchor, "n_hypotheses": len(p) * len(cfg.region_depths), "n_accepted": 0}

    s, depth, centre, width, core, extra = _region_tests(_region_band(cloud, n, p, a, b, y, cfg), cfg,
                                                         _spacing(cloud))
    if not len(s):
        return {"poses": np.zeros((0, 4, 4)), "widths": np.zeros(0), "scores": np.zeros(0),
                "contacts": np.zeros((0, 3)), "indices": np.zeros(0, np.int64),
                "groups": np.zeros(0, np.int64), "depths": np.zeros(0), "extra": np.zeros((0, 2)), **stats}
    ai, av, bv = frame_anchor[s], a[s], b[s]
    pad = p[s] + centre[:, None] * bv + depth[:, None] * av  # finger-pad centre (gripper z = 0.1034)
    if v_fixed is None:
        pn = np.linalg.norm(pad, axis=1, keepdims=True)
        v = np.where(pn > 1e-9, pad / np.maximum(pn, 1e-12), np.array([0.0, 0.0, 1.0]))
    else:
        v = np.broadcast_to(v_fixed, pad.shape)
    cos_view = np.sum(av * v, axis=1)
    keep = cos_view >= math.cos(math.radians(cfg.max_view_angle)) - 1e-9
    ai, av, bv, pad, width, core, cos_view, depth, extra = (
        x[keep] for x in (ai, av, bv, pad, width, core, cos_view, depth, extra)
    )
    stats["n_accepted"] = len(ai)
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
        "depths": depth,
        "extra": extra,
        **stats,
    }


def _hand_check(
    poses: np.ndarray, widths: np.ndarray, refine: np.ndarray, extra: np.ndarray, points: np.ndarray,
    cfg: AntipodalBaselineConfig, others: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Re-centre region hands on a fine cloud, then count the points inside every open hand.

    The region tests run on a voxel cloud whose extremes may fall up to a voxel short of the object's; the
    ``refine`` rows are re-centred on the closing region of ``points`` (a finer cloud of the object),
    widened by ``extra`` (M, 2) at -x and +x (an unobserved side's assumed wall), and their width set to
    that extent. The counts are those of :func:`~pcfgrasp.inference.filters.collision_counts` (the hand
    boxes, approach path and margin at the commanded opening) over ``points`` and ``others`` (e.g. the
    scene), vectorised over the hands (float32).

    Returns:
        ``(poses, widths, counts, ok)``: the (re-centred) poses and widths, (M,) point counts, and (M,)
        whether a refined region still fits (always True for the other rows).
    """
    f32 = np.float32
    poses, widths = poses.copy(), widths.copy()
    R = poses[:, :3, :3].astype(f32)

    def local(cloud: np.ndarray) -> np.ndarray:  # (M, N, 3): the cloud in each gripper frame
        return np.matmul(cloud.astype(f32)[None, :, :] - poses[:, None, :3, 3].astype(f32), R)

    q = local(points)
    ok = np.ones(len(poses), dtype=bool)
    if refine.any():
        finger = gripper_boxes(0.0, 0.0, cfg.collision_margin)[1]
        band = float(max(-finger[0, 1], finger[1, 1]))
        r = np.flatnonzero(refine)
        x, y, z = q[r, :, 0], q[r, :, 1], q[r, :, 2]
        reg = ((np.abs(y) <= band) & (z >= finger[0, 2]) & (z <= finger[1, 2])
               & (np.abs(x) <= PANDA.max_opening / 2))
        x_lo = (x + _BIG * ~reg).min(axis=1) - extra[r, 0]
        x_hi = (x - _BIG * ~reg).max(axis=1) + extra[r, 1]
        width = (x_hi - x_lo).astype(np.float64)
        fits = (x_lo <= x_hi) & (width >= cfg.min_width) & (width <= cfg.max_width - cfg.region_margin)
        shift = np.where(fits, (x_lo + x_hi) / 2, 0.0)
        q[r, :, 0] -= shift[:, None].astype(f32)
        poses[r, :3, 3] += shift[:, None] * poses[r, :3, 0]
        widths[r] = np.where(fits, width, widths[r])
        ok[r] = fits
    boxes = gripper_boxes(0.0, cfg.collision_approach, cfg.collision_margin)  # fingers at opening 0
    body, finger = boxes[0], boxes[1]
    half = (np.asarray(opening_from_width(widths), dtype=np.float64) / 2)[:, None]
    counts = np.zeros(len(poses), dtype=np.int64)
    for cloud in (q, None if others is None or not len(others) else local(others)):
        if cloud is None:
            continue
        gx, gy, gz = cloud[..., 0], cloud[..., 1], cloud[..., 2]
        ax = np.abs(gx)
        inside = ((gx >= body[0, 0]) & (gx <= body[1, 0]) & (gy >= body[0, 1]) & (gy <= body[1, 1])
                  & (gz >= body[0, 2]) & (gz <= body[1, 2]))
        inside |= ((gy >= finger[0, 1]) & (gy <= finger[1, 1]) & (gz >= finger[0, 2]) & (gz <= finger[1, 2])
                   & (ax >= half) & (ax <= half + (finger[1, 0] - finger[0, 0])))
        counts += inside.sum(axis=-1)
    return poses, widths, counts, ok


def search_grasps(
    points: object,
    config: AntipodalBaselineConfig | None,
    scene_points: object,
    view_dir: object,
    normals: object,
    max_grasps: int | None = None,
) -> dict[str, Any]:
    """The whole method (see :func:`antipodal_cloud_grasps`): the grasps and the intermediate counts.

    Returns:
        A dict of float64 arrays, best first: ``poses`` (M, 4, 4), ``widths`` / ``scores`` (M,),
        ``contacts`` (M, 3), ``kinds`` (M,) int (index into :data:`KIND_NAMES`), ``contact_indices``
        (M,) int64 into ``samples`` (S, 3), the farthest-point samples; ``timings`` (ms per stage) and
        ``stats`` (counts).
    """
    cfg = AntipodalBaselineConfig() if config is None else config
    if not isinstance(cfg, AntipodalBaselineConfig):
        raise ValueError(f"config: expected an AntipodalBaselineConfig, got {type(cfg).__name__}")
    k_max = cfg.max_grasps if max_grasps is None else check_int(max_grasps, "max_grasps", 1)
    pts = check_points(points, "points", min_points=cfg.normal_k)
    v_fixed = None if view_dir is None else check_direction(view_dir, "view_dir")
    given_normals = None
    if normals is not None:
        given_normals = _floats(normals, "normals")
        if given_normals.shape != pts.shape or not np.isfinite(given_normals).all():
            raise ValueError(
                f"normals: expected a finite array of shape {pts.shape}, got {given_normals.shape}"
            )
        nn = np.linalg.norm(given_normals, axis=1, keepdims=True)
        if (nn < 1e-12).any():
            raise ValueError("normals: contains zero vectors")
        given_normals = given_normals / nn
    scene = pts if scene_points is None else check_cloud(scene_points, "scene_points")
    rng = np.random.default_rng([cfg.seed, 0xA471])
    region_rng = np.random.default_rng([cfg.seed, 0x5E61])
    use_pairs, use_region = cfg.mode in ("antipodal", "both"), cfg.mode in ("region", "both")
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    sample_idx = _subsample(pts, cfg.n_points)
    samples = pts[sample_idx]
    t1 = time.perf_counter()
    tree = cKDTree(pts)
    n = _pca_axes(samples, pts, cfg.normal_k, v_fixed, tree)[0] if given_normals is None else (
        given_normals[sample_idx])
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
    obstacles = _obstacles(scene, samples, cfg, rng) if (cfg.collision or use_region) and len(scene) else None
    t_obs = time.perf_counter()
    region_stats = {"n_region_hypotheses": 0, "n_region_candidates": 0, "n_region_shadowed": 0}
    if use_region:
        # the closing-region test's own cloud: voxel-uniform and denser than the samples on large objects
        region_idx = _voxel_subsample(pts, cfg.region_voxel, cfg.region_max_points)
        region_pts = pts[region_idx]
        region_n, region_major = _pca_axes(region_pts, pts, cfg.normal_k, v_fixed, tree)
        if given_normals is not None:
            region_n = given_normals[region_idx]
        gen = _region_candidates(region_pts, region_n, region_major, cfg, v_fixed, region_rng)
        # a region grasp's index: the sample nearest to its anchor
        gen["indices"] = cKDTree(samples).query(region_pts[gen["indices"]])[1].astype(np.int64).reshape(-1)
        region_stats = {"n_region_hypotheses": gen["n_hypotheses"], "n_region_candidates": gen["n_accepted"],
                        "n_region_shadowed": 0}
        gens.append(gen)
        kinds.append(1)
    obstacles_all = obstacles
    if not cfg.collision:
        obstacles = None
    t4 = time.perf_counter()

    # one candidate list; contact pairs and region anchors are the groups that max_per_pair limits
    offsets = np.cumsum([0] + [g["n_groups"] for g in gens])
    poses = np.concatenate([g["poses"] for g in gens])
    widths = np.concatenate([g["widths"] for g in gens])
    score = np.concatenate([g["scores"] for g in gens])
    contacts = np.concatenate([g["contacts"] for g in gens])
    indices = np.concatenate([g["indices"] for g in gens])
    group = np.concatenate([g["groups"] + off for g, off in zip(gens, offsets[:-1], strict=True)])
    kind = np.concatenate([np.full(len(g["scores"]), k, np.int64) for g, k in zip(gens, kinds, strict=True)])
    depths = np.concatenate([g.get("depths", np.zeros(len(g["scores"]))) for g in gens])
    extra = np.concatenate([g.get("extra", np.zeros((len(g["scores"]), 2))) for g in gens])
    shadow = cfg.region_shadow_tol is not None and v_fixed is None and use_region
    zbuf: _ZBuffer | None = None
    order = np.argsort(-score, kind="stable")

    # best first, lazily collision-checked; the fine cloud: object points 1 mm apart (at most 16384)
    fine = pts[_voxel_subsample(pts, 0.001, 16384)]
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
        refine = kind[idx] == 1
        if refine.any() or (obstacles is not None and len(obstacles)):
            # region hands re-centred on the fine cloud; the object's and the scene's points (vectorised)
            poses[idx], widths[idx], counts, fits = _hand_check(poses[idx], widths[idx], refine, extra[idx],
                                                                fine, cfg, obstacles)
            openings[idx] = opening_from_width(widths[idx])
            contacts[idx[refine]] = (poses[idx[refine], :3, 3] + GRIPPER_DEPTH * poses[idx[refine], :3, 2]
                                     - (widths[idx[refine]] / 2)[:, None] * poses[idx[refine], :3, 0])
            free = fits & ((counts < cfg.collision_min_points) | (obstacles is None))
            check = idx[refine & free]
            if shadow and len(check):
                # a region hand's fingers must not reach into space the observed surface hides
                if zbuf is None:
                    zbuf = _ZBuffer(pts if obstacles_all is None else np.concatenate([obstacles_all, pts]))
                hidden = zbuf.shadowed_fingers(poses[check, :3, 3] + GRIPPER_DEPTH * poses[check, :3, 2],
                                               poses[check, :3, 2], poses[check, :3, 0], widths[check],
                                               depths[check], float(cfg.region_shadow_tol))
                region_stats["n_region_shadowed"] += int(hidden.sum())
                free[np.flatnonzero(refine & free)[hidden]] = False
        else:
            free = np.ones(len(idx), dtype=bool)
        if obstacles is not None and len(obstacles):
            if free.any():
                counts = collision_counts(poses[idx[free]], openings[idx[free]], obstacles,
                                          cfg.collision_approach, cfg.collision_margin)
                free[free] = counts < cfg.collision_min_points
            n_checked += len(idx)
            n_collisions += int((~free).sum())
        for c, ok in zip(idx.tolist(), free.tolist(), strict=True):
            if ok and used[group[c]] < cfg.max_per_pair and len(chosen) < k_max:
                used[group[c]] += 1
                chosen.append(c)
    sel = np.asarray(chosen, dtype=np.int64)
    t5 = time.perf_counter()
    timings.update(fps=(t1 - t0) * 1e3, normals=(t2 - t1) * 1e3, pairs=(t3 - t2) * 1e3,
                   region=(t4 - t_obs) * 1e3, collision=(t5 - t4 + t_obs - t3) * 1e3)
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
    return_kinds: bool = False,
) -> tuple[np.ndarray, ...]:
    """Panda grasps on an observed object cloud, best first (the method of the module docstring).

    ``config.mode`` picks the hypothesis generators: antipodal contact pairs, closing regions, or both
    (the default) in one ranking.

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
        return_kinds: also return which generator found each grasp.

    Returns:
        ``(poses, widths, scores, contacts)``: (M, 4, 4) gripper poses ``T_camera_gripper`` (ACRONYM Panda
        frame), (M,) contact widths in metres (antipodal: ``|p2 - p1|``; region: the closing region's
        extent along x; commanded opening: ``min(width + 0.005, 0.08)``), (M,) scores in (0, 1], (M, 3)
        the -x finger's contact (antipodal: the observed point ``p1``, the other is ``p1 + width * x``;
        region: the pad centre minus ``width / 2`` along x); float64, best first, M <=
        ``config.max_grasps`` (0 when nothing qualifies). With ``return_kinds``, a fifth (M,) string
        array: ``"antipodal"`` or ``"region"`` per grasp.

    Raises:
        ValueError: bad input, naming the argument (shapes, NaN / inf, too few points, a zero direction).
    """
    if not isinstance(return_kinds, bool):
        raise ValueError(f"return_kinds: expected True or False, got {return_kinds!r}")
    out = search_grasps(points, config, scene_points, view_dir, normals)
    result = (out["poses"], out["widths"], out["scores"], out["contacts"])
    if return_kinds:
        result += (np.asarray(KIND_NAMES)[out["kinds"]],)
    return result
