"""A fast grasp-quality score from finger-pad rays: closing width and the friction the contacts need.

The labeller of data v2 (``docs/labeller_agreement.md`` compares it with the physics shake test and with
ACRONYM's FleX labels). For each grasp the fully open Panda hand is posed on the mesh and a grid of
``rows x cols`` rays is cast from each finger pad inwards along the closing axis (gripper frame: +x
closing, +z approach; pads at ``x = +-max_opening / 2``, rows along z over the finger length, columns
across the pad's width). The first hit of each ray is where that point of the pad would touch.

- **Closing width** ``w``: the coupled fingers close until each pad touches, so the hand closes to
  ``max_opening - d_left - d_right`` (``d``: each pad's nearest hit). A pad that touches nothing within
  the opening gives no grasp.
- **Required friction** ``mu``: each pad's contact patch is its first contact with the grid neighbours that
  hit within ``contact_reach`` of it; a plane fitted to the patch (least squares over the pad) gives the
  surface normal, which the mesh normals of scanned or ShapeNet meshes do not reliably give. Two opposed
  pads resist any force in the plane across the closing axis when the closing axis lies inside both
  friction cones, i.e. for every friction coefficient above ``tan`` of the larger angle between the
  closing axis and a patch normal: this is the lowest coefficient of a friction sweep (GraspNet-1Billion's
  label) in closed form. A slope the patch cannot fix (a single point, or across a line contact) counts
  as 0.
- **Contact area** ``a``: the smaller of the two pads' shares of rays that touch within ``area_tol`` of
  the pad's first contact: about 1 when both pads lie flat on parallel faces, small for the edge, point
  and line contacts on curved, thin or slanted parts.
- **Quality** ``q = 1 - width_weight (1 - a) w / max_opening - friction_weight min(mu, max_friction)``,
  minus 1 when the contacts need more friction than ``friction`` (the object's coefficient: such a grasp
  slips whatever its width, so it ranks below every feasible one) and minus 1 when the object leaves less
  than ``clearance`` beside each open finger (``w > max_opening - 2 clearance``: a real approach pushes
  it); higher is better, and a grasp whose pads do not both touch gets ``q = -1``. A grasp is labelled a
  success when ``q >= threshold``.

Why width first: narrow grasps (rims, handles, legs, edges) are held in every simulator, wide ones across a
curved body are often squeezed out in FleX (less so in PyBullet and on a real Panda, hence
``width_weight`` 0.5); pads flat on parallel faces hold at any width that leaves room for the approach,
so the contact area discounts the width. The measurements are in ``docs/labeller_agreement.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from pcfgrasp.gripper import PANDA, PandaGripper
from pcfgrasp.validation import check_int, check_number, check_poses

__all__ = ["PadRayConfig", "PadRayQuality", "pad_ray_quality"]


@dataclass(frozen=True)
class PadRayConfig:
    """Settings of :func:`pad_ray_quality` (lengths in metres).

    Attributes:
        rows: rays along each finger (z), evenly from ``finger_joint_z + z_margin_joint`` to
            ``finger_tip_z - z_margin_tip``.
        cols: rays across each pad (y), evenly over ``[-half_width, half_width]``.
        half_width: |y| of the outer ray columns (the finger is 21 mm wide).
        z_margin_joint: distance of the first row from the finger joint.
        z_margin_tip: distance of the last row from the finger tip.
        area_tol: a pad ray touches when its hit lies within this depth of the pad's first contact.
        contact_reach: a pad's first contact and its 3 x 3 grid neighbours that hit within this depth of
            it form its contact patch.
        friction: the friction coefficient available between pads and object (ACRONYM's convention: 1.0);
            grasps that need more fail.
        clearance: grasps whose closing width leaves less than this beside each open finger fail.
        width_weight: how much of the width penalty a line or point contact pays (0: none, 1: the whole
            ``w / max_opening``). A departure from the fit to FleX: at 1 the score agrees best with FleX's
            labels (balanced accuracy 0.82 / 0.85 on the two ACRONYM files) but fails 91-100 % of the grasps
            across cans, bottles, books and apples that PyBullet holds (FleX's soft contacts squeeze wide
            grasps out, ``shared/design/LABELS.md``); at 0.5 it keeps 0.80 / 0.72 with the same ROC AUC
            and holds those objects (``docs/labeller_agreement.md``).
        friction_weight: weight of the required friction in the quality.
        max_friction: required friction is capped at this coefficient in the quality's friction term.
        threshold: a grasp is a success when its quality is at least this.
    """

    # -- the ray grid on each finger pad
    rows: int = 9
    cols: int = 5
    half_width: float = 0.008
    z_margin_joint: float = 0.004
    z_margin_tip: float = 0.002
    # -- the contact patch and the score
    area_tol: float = 0.002
    contact_reach: float = 0.01
    friction: float = 1.0
    clearance: float = 0.005
    width_weight: float = 0.5
    friction_weight: float = 0.1
    max_friction: float = 2.0
    threshold: float = 0.5

    def __post_init__(self) -> None:
        check_int(self.rows, "rows", 2)
        check_int(self.cols, "cols", 2)
        for name in ("half_width", "z_margin_joint", "z_margin_tip", "friction_weight", "max_friction",
                     "width_weight"):
            check_number(getattr(self, name), name, 0.0, what="a non-negative number")
        check_number(self.contact_reach, "contact_reach", 0.0, what="a positive distance in metres",
                     open_lo=True)
        check_number(self.friction, "friction", 0.0, what="a positive coefficient", open_lo=True)
        check_number(self.area_tol, "area_tol", 0.0, what="a non-negative distance in metres")
        check_number(self.clearance, "clearance", 0.0, what="a non-negative distance in metres")
        check_number(self.threshold, "threshold")

    def pad_points(self, gripper: PandaGripper = PANDA) -> np.ndarray:
        """(rows * cols, 2) ``(y, z)`` of the rays on a pad, gripper frame, row-major (z outer)."""
        z0 = gripper.finger_joint_z + self.z_margin_joint
        z1 = gripper.finger_tip_z - self.z_margin_tip
        if not z1 > z0:
            raise ValueError(f"z_margin_joint: the margins leave no pad length ({z0:.4f} >= {z1:.4f} m)")
        z, y = np.meshgrid(np.linspace(z0, z1, self.rows), np.linspace(-self.half_width, self.half_width,
                                                                       self.cols), indexing="ij")
        return np.stack([y.ravel(), z.ravel()], axis=1)


@dataclass
class PadRayQuality:
    """Per-grasp outputs of :func:`pad_ray_quality` (N grasps).

    Attributes:
        quality: (N,) float64 quality score (see the module docstring); -1 where a pad touches nothing.
        success: (N,) bool, ``quality >= config.threshold``.
        width: (N,) closing width at first contact, metres (NaN where a pad touches nothing).
        friction: (N,) friction coefficient the contacts need (inf where a pad touches nothing).
        area: (N,) contact area share of the pads (0 where a pad touches nothing).
        touch: (N, 2) bool, the -x pad (column 0) and the +x pad (column 1) touch the object.
        contacts: (N, 2, 3) first-contact points of the -x and +x pads in the mesh frame, metres (NaN
            where that pad touches nothing).
    """

    quality: np.ndarray
    success: np.ndarray
    width: np.ndarray
    friction: np.ndarray
    area: np.ndarray
    touch: np.ndarray
    contacts: np.ndarray


def _pad_distances(
    mesh: trimesh.Trimesh, transforms: np.ndarray, yz: np.ndarray, opening: float
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2, K) distance from each pad ray's origin to its first hit (inf: none) and (N, 2, 3, ...) origins.

    Pad 0 is the -x pad (rays along +x), pad 1 the +x pad (rays along -x).
    """
    n, k = len(transforms), len(yz)
    dist = np.full((n, 2, k), np.inf)
    local = np.zeros((2, k, 3))
    local[:, :, 1:] = yz
    local[0, :, 0], local[1, :, 0] = -opening / 2, opening / 2
    dirs_local = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    R, t = transforms[:, :3, :3], transforms[:, :3, 3]
    origins = np.einsum("nij,pkj->npki", R, local) + t[:, None, None]
    dirs = np.broadcast_to(np.einsum("nij,pj->npi", R, dirs_local)[:, :, None], origins.shape)
    o, d = origins.reshape(-1, 3), np.ascontiguousarray(dirs).reshape(-1, 3)
    if len(o):
        locs, ray, _ = mesh.ray.intersects_location(o, d, multiple_hits=False)
        if len(ray):
            along = np.einsum("ij,ij->i", locs - o[ray], d[ray])
            flat = dist.reshape(-1)
            np.minimum.at(flat, ray, along)
    return dist, origins


def _required_friction(
    dist: np.ndarray, yz: np.ndarray, grid: tuple[int, int], reach: float
) -> np.ndarray:
    """(M,) friction coefficient a pad's contact patch needs; ``dist`` (M, K) per ray of the pad.

    The patch (the first contact and its 3 x 3 grid neighbours that hit within ``reach`` of it) is fitted
    by a plane ``d = a + b y + c z`` over
    the pad (least squares, minimum norm: a slope the patch cannot fix, e.g. across a one-row line contact,
    is 0); the surface normal is then ``(1, -b, -c)`` in (closing, y, z), at ``atan(sqrt(b^2 + c^2))``
    from the closing axis.
    """
    rows, cols = grid
    k = dist.argmin(1)
    first = dist[np.arange(len(dist)), k]
    r, c = np.divmod(np.arange(rows * cols), cols)
    kr, kc = np.divmod(k, cols)
    near = (np.abs(r[None] - kr[:, None]) <= 1) & (np.abs(c[None] - kc[:, None]) <= 1)
    sel = near & (dist <= first[:, None] + reach)
    cnt = np.maximum(sel.sum(1), 1)[:, None]
    w = sel.astype(np.float64)
    d = np.where(sel, dist, 0.0)
    y = np.broadcast_to(yz[:, 0], dist.shape)
    z = np.broadcast_to(yz[:, 1], dist.shape)
    yc = (y - (w * y).sum(1, keepdims=True) / cnt) * w
    zc = (z - (w * z).sum(1, keepdims=True) / cnt) * w
    dc = (d - (w * d).sum(1, keepdims=True) / cnt) * w
    A = np.stack([yc, zc], axis=-1)  # (M, K, 2)
    normal = np.einsum("mki,mkj->mij", A, A)
    rhs = np.einsum("mki,mk->mi", A, dc)
    slope = np.einsum("mij,mj->mi", np.linalg.pinv(normal, rcond=1e-8, hermitian=True), rhs)
    return np.sqrt((slope**2).sum(1))


def pad_ray_quality(
    mesh: trimesh.Trimesh,
    transforms: object,
    config: PadRayConfig | None = None,
    gripper: PandaGripper = PANDA,
) -> PadRayQuality:
    """Score Panda grasps on a mesh by finger-pad rays (see the module docstring).

    Args:
        mesh: the object, metres, frame M (any mesh; embree ray casting when available).
        transforms: (N, 4, 4) gripper poses in M (ACRONYM / Contact-GraspNet gripper frame).
        config: grid and score settings (default :class:`PadRayConfig`).
        gripper: the hand model (pad positions, finger length).

    Returns:
        :class:`PadRayQuality`.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
    T = check_poses(transforms, "transforms")
    cfg = PadRayConfig() if config is None else config
    if not isinstance(cfg, PadRayConfig):
        raise ValueError(f"config: expected a PadRayConfig, got {type(cfg).__name__}")
    yz = cfg.pad_points(gripper)
    opening = float(gripper.max_opening)
    dist, origins = _pad_distances(mesh, T, yz, opening)
    first = dist.min(axis=2)  # (N, 2)
    touch = first <= opening
    both = touch.all(axis=1)
    n = len(T)
    width = np.where(both, opening - first.sum(axis=1), np.nan)
    mu = np.full(n, np.inf)
    if both.any():
        d = dist[both]
        grid = (cfg.rows, cfg.cols)
        per_pad = np.stack([_required_friction(d[:, p], yz, grid, cfg.contact_reach) for p in (0, 1)], 1)
        mu[both] = per_pad.max(axis=1)
    with np.errstate(invalid="ignore"):
        share = (dist <= first[..., None] + cfg.area_tol).mean(axis=2)  # (N, 2)
        area = np.where(both, share.min(axis=1), 0.0)
        quality = np.where(
            both,
            1.0 - cfg.width_weight * (1.0 - area) * width / opening
            - cfg.friction_weight * np.minimum(mu, cfg.max_friction)
            - (mu > cfg.friction) - (width > opening - 2 * cfg.clearance),
            -1.0,
        )
    # first-contact points: the ray of each pad with the nearest hit
    k_first = dist.argmin(axis=2)  # (N, 2)
    o = np.take_along_axis(origins, k_first[:, :, None, None], axis=2)[:, :, 0]  # (N, 2, 3)
    axis = T[:, :3, 0]
    sign = np.array([1.0, -1.0])
    with np.errstate(invalid="ignore"):
        contacts = o + np.where(touch, first, np.nan)[..., None] * sign[None, :, None] * axis[:, None]
    return PadRayQuality(
        quality=quality.astype(np.float64),
        success=quality >= cfg.threshold,
        width=width,
        friction=mu,
        area=area,
        touch=touch,
        contacts=contacts,
    )
