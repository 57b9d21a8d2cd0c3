"""Objects for training data: the :class:`ObjectSpec` record and a procedural household-object library.

Every procedural object is a watertight triangle mesh in metres, built directly in a closed form so that
no mesh boolean library is needed:

- surfaces of revolution of a 2-D (r, z) profile that starts and ends on the axis (bottle, wineglass,
  bowl, cup, can, jar, vase, pear, cylinder blocks; hollow vessels are one profile running up the outside
  and back down the inside);
- ring meshes with two poles, i.e. deformed spheres and lofts (apple, banana, computer mouse, soap bar,
  spray bottle, screwdriver);
- convex hulls of rounded boxes (box, book, closed laptop, cuboid blocks) and extruded simple polygons
  (half-open laptop, hammer, prism and arch blocks);
- implicit surfaces (a smooth union of signed distance functions) meshed by marching tetrahedra on a
  regular grid, for shapes that are unions (teddy bear, mug with handle). Marching tetrahedra always
  yields a closed, consistently oriented surface; these meshes are heavier (about 30k triangles for
  the bear, 60k-85k for the mug) than the others (under 11k).

Object frame: metres, +z is the object's natural up direction, origin at the centre of mass (uniform
density). Same ``(category, seed)`` gives byte-identical vertices and faces.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh

from pcfgrasp.data.meshing import (
    extrude_polygon,
    loft,
    mesh_from_sdf,
    revolve_profile,
    ring_mesh,
    rounded_box,
    sd_capsule,
    sd_ellipsoid,
    sd_revolved,
    smooth_min,
    superellipse,
)

__all__ = [
    "CATEGORIES",
    "CATEGORY_INFO",
    "SOURCES",
    "TEST_CATEGORIES",
    "TRAIN_CATEGORIES",
    "UNSEEN_CATEGORIES",
    "CategoryInfo",
    "ObjectSpec",
    "make_object",
    "object_rng",
]

#: Where an :class:`ObjectSpec` came from.
SOURCES = ("procedural", "pybullet_data", "folder", "acronym")


@dataclass(eq=False)
class ObjectSpec:
    """One graspable object: its mesh and the physical properties a simulator needs.

    Attributes:
        name: unique identifier, e.g. ``"mug_000017"`` or ``"pybullet_data/duck_vhacd"``.
        category: object category (``"mug"``, ``"Mug"`` for ACRONYM, ...).
        source: one of :data:`SOURCES`.
        mesh: the mesh in metres, already multiplied by ``scale``, in the object frame (procedural: origin at
            the centre of mass, +z up; files: the file's own frame; ACRONYM: the grasp frame).
        instance_seed: the seed a procedural instance was generated from (``None`` for files).
        scale: the factor that was applied to the raw mesh (procedural: the extra scale passed to
            :func:`make_object`, normally 1.0).
        density: kg/m^3; ``mass`` is derived from it and the mesh volume when not given.
        mass: kg; ``density`` is derived from it when not given.
        friction: Coulomb friction coefficient (dimensionless).
        mesh_file: path of the mesh file it was read from, if any.
        grasp_file: path of an ACRONYM grasp file, if any.
        urdf_file: path of a URDF it was described by, if any.
        params: the sampled dimensions (metres) and other generation details, for logs.
    """

    name: str
    category: str
    source: str
    mesh: trimesh.Trimesh
    instance_seed: int | None = None
    scale: float = 1.0
    density: float | None = None
    mass: float | None = None
    friction: float = 0.5
    mesh_file: str | None = None
    grasp_file: str | None = None
    urdf_file: str | None = None
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        if self.source not in SOURCES:
            raise ValueError(f"source: expected one of {SOURCES}, got {self.source!r}")
        if not isinstance(self.mesh, trimesh.Trimesh) or len(self.mesh.faces) == 0:
            raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
        if not np.isfinite(self.scale) or self.scale <= 0:
            raise ValueError(f"scale: expected a positive number, got {self.scale}")
        if not np.isfinite(self.friction) or self.friction < 0:
            raise ValueError(f"friction: expected a non-negative number, got {self.friction}")
        volume = float(self.mesh.volume) if self.mesh.is_watertight else 0.0
        if self.mass is None and self.density is None:
            raise ValueError("mass: give a mass (kg) or a density (kg/m^3)")
        if self.density is not None and (not np.isfinite(self.density) or self.density <= 0):
            raise ValueError(f"density: expected a positive number, got {self.density}")
        if self.mass is not None and (not np.isfinite(self.mass) or self.mass <= 0):
            raise ValueError(f"mass: expected a positive number, got {self.mass}")
        if self.mass is None:
            if volume <= 0:
                raise ValueError("mass: the mesh has no positive volume, so a mass must be given")
            self.mass = float(self.density) * volume
        elif self.density is None and volume > 0:
            self.density = float(self.mass) / volume

    @property
    def volume(self) -> float:
        """Enclosed volume in m^3 (0 for a mesh that is not watertight)."""
        return float(self.mesh.volume) if self.mesh.is_watertight else 0.0

    @property
    def extents(self) -> np.ndarray:
        """(3,) axis-aligned size of the mesh in metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)


@dataclass(frozen=True)
class CategoryInfo:
    """What a procedural category is and how its physical properties are drawn.

    Attributes:
        description: dimensions in words (metres or centimetres as written).
        density: (low, high) kg/m^3, drawn uniformly (for closed containers this is the filled density).
        friction: (low, high) Coulomb coefficient, drawn uniformly.
    """

    description: str
    density: tuple[float, float]
    friction: tuple[float, float]


CATEGORY_INFO: dict[str, CategoryInfo] = {
    "apple": CategoryInfo(
        "diameter 6-8 cm, overall height 0.75-0.85 x diameter, dimples, 5 faint lobes",
        (780.0, 880.0),
        (0.4, 0.6),
    ),
    "banana": CategoryInfo(
        "arc length 15-22 cm, bend 35-65 deg, thickness 3.2-4.0 cm, ridged, tapered stem",
        (900.0, 1000.0),
        (0.4, 0.6),
    ),
    "bear": CategoryInfo(
        "sitting teddy 12-20 cm tall: body, head, snout, ears, arms, legs (smooth union)",
        (200.0, 400.0),
        (0.8, 1.0),
    ),
    "bowl": CategoryInfo("rim diameter 12-18 cm, height 5-8 cm, wall 3-5 mm", (900.0, 2300.0), (0.4, 0.6)),
    "mouse": CategoryInfo(
        "computer mouse 9.5-12.5 x 5.5-6.8 x 3.3-4.3 cm, hump toward the back", (450.0, 700.0), (0.4, 0.7)
    ),
    "bottle": CategoryInfo(
        "height 18-30 cm, diameter 5-8 cm, neck 2.2-3.2 cm with cap (closed)", (500.0, 1000.0), (0.4, 0.6)
    ),
    "box": CategoryInfo(
        "rounded box, sides 3-7.5 / 6-15 / 8-22 cm, bevel 1-4 mm", (150.0, 600.0), (0.5, 0.7)
    ),
    "wineglass": CategoryInfo(
        "height 15-23 cm, bowl 6-9 cm, stem 0.7-1.2 cm, foot 6-8 cm, wall 2-3 mm",
        (2400.0, 2600.0),
        (0.3, 0.5),
    ),
    "laptop": CategoryInfo(
        "28-36 x 19-25 cm; closed 1.5-2.5 cm thick, or lid open 40-110 deg (base 1.0-1.6 cm, lid 5-8 mm)",
        (900.0, 1400.0),
        (0.4, 0.6),
    ),
    "book": CategoryInfo("17-26 x 12-19 x 1-5 cm, bevel 1-2 mm", (600.0, 900.0), (0.5, 0.7)),
    "mug": CategoryInfo(
        "outer diameter 7.2-9.2 cm, height 8.5-11.5 cm, wall 4.5-6.5 mm, ring handle",
        (2000.0, 2400.0),
        (0.4, 0.6),
    ),
    "can": CategoryInfo(
        "height 9-16 cm, diameter 5.2-7 cm, rim and recessed top", (900.0, 1050.0), (0.3, 0.5)
    ),
    "cup": CategoryInfo(
        "tapered cup, height 8-12 cm, top 6.4-8.4 cm, bottom 4.4-6 cm, wall 2-3 mm",
        (700.0, 1100.0),
        (0.4, 0.6),
    ),
    "jar": CategoryInfo("height 8-15 cm, diameter 6-7.8 cm, screw lid (closed)", (800.0, 1200.0), (0.4, 0.6)),
    "vase": CategoryInfo(
        "height 15-28 cm, base 6-8 cm, belly 7-10 cm, neck 3.6-6 cm, wall 4-6 mm",
        (2000.0, 2400.0),
        (0.4, 0.6),
    ),
    "spray_bottle": CategoryInfo(
        "body 12-17 cm, oval 6-8 x 4-5.6 cm, neck, sprayer head 3.5-5 cm (no trigger)",
        (600.0, 900.0),
        (0.4, 0.6),
    ),
    "tool_handle": CategoryInfo(
        "screwdriver: fluted handle 8.5-12 cm x 2.6-3.8 cm, shaft 6-14 cm", (1100.0, 1500.0), (0.6, 0.9)
    ),
    "toy_block": CategoryInfo(
        "cuboid, cylinder, triangular prism or arch, 3-7 cm", (500.0, 750.0), (0.4, 0.6)
    ),
    "hammer": CategoryInfo(
        "handle 24-33 cm x 2.2-3 cm, head 9-13 cm x 2.2-3 cm, thickness 2.2-3 cm",
        (1200.0, 2000.0),
        (0.5, 0.7),
    ),
    "pear": CategoryInfo(
        "height 8.5-12 cm (with stem), bulb diameter 6-8 cm, leaning", (950.0, 1050.0), (0.4, 0.6)
    ),
    "soap": CategoryInfo("superellipsoid bar 7-10 x 5-7 x 2.4-3.6 cm", (900.0, 1100.0), (0.2, 0.4)),
    "tumbler": CategoryInfo(
        "drinking glass, height 8-14 cm, top 6.4-8.4 cm, bottom 5-7 cm, wall 2-3.5 mm, base 4-12 mm",
        (2400.0, 2600.0),
        (0.3, 0.5),
    ),
    "flashlight": CategoryInfo(
        "barrel 12-22 cm x 2.4-4 cm, head 3-5 cm long, 1.1-1.5 x the barrel's diameter",
        (700.0, 1200.0),
        (0.5, 0.8),
    ),
    "remote": CategoryInfo(
        "remote control 15-21 x 4-5.5 x 1.8-2.6 cm, corners 3-6 mm", (600.0, 900.0), (0.5, 0.8)
    ),
    "marker": CategoryInfo(
        "marker pen 11-14 cm x 1.2-1.8 cm, cap 4-5.5 cm slightly wider, rounded ends",
        (700.0, 1000.0),
        (0.4, 0.6),
    ),
    "sponge": CategoryInfo("sponge 8.5-12 x 5.5-7.5 x 2.5-4.5 cm, corners 2-5 mm", (30.0, 80.0), (0.8, 1.0)),
    "stapler": CategoryInfo(
        "side profile 13-18 cm long, 4-6.5 cm high, arm wedge; width 3-4 cm", (800.0, 1300.0), (0.4, 0.6)
    ),
    "shampoo": CategoryInfo(
        "oval bottle, body 14-20 cm, 5-7 x 3-4.5 cm, tapered shoulder, cap 2.5-3.5 cm", (800.0, 1100.0),
        (0.3, 0.5),
    ),
    "pill_bottle": CategoryInfo(
        "height 6-10 cm, diameter 3.2-5.2 cm, cap 1.5-2.2 cm, slightly wider", (500.0, 800.0), (0.4, 0.6)
    ),
    "candle": CategoryInfo(
        "pillar candle, height 6-12 cm, diameter 5-8 cm, rounded edge", (850.0, 950.0), (0.3, 0.5)
    ),
}

#: Every procedural category.
CATEGORIES: tuple[str, ...] = tuple(CATEGORY_INFO)
#: The paper's ten test categories.
TEST_CATEGORIES: tuple[str, ...] = (
    "apple",
    "banana",
    "bear",
    "bowl",
    "mouse",
    "bottle",
    "box",
    "wineglass",
    "laptop",
    "book",
)
#: Test categories that never appear in training or validation (the paper's unseen set).
UNSEEN_CATEGORIES: tuple[str, ...] = ("apple", "banana", "bear", "bowl", "mouse")
#: Categories allowed in training and validation.
TRAIN_CATEGORIES: tuple[str, ...] = tuple(c for c in CATEGORIES if c not in UNSEEN_CATEGORIES)


def object_rng(category: str, seed: int) -> np.random.Generator:
    """The NumPy Generator that instance ``seed`` of ``category`` is drawn from (independent per category)."""
    return np.random.default_rng([int(seed), zlib.crc32(category.encode("utf-8"))])


# ----------------------------------------------------------------------------------------------------------
# Mesh construction helpers (plain arrays in, trimesh out)
# ----------------------------------------------------------------------------------------------------------


_SECTIONS = 64


def _apple(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    d = rng.uniform(0.060, 0.080)
    h = d * rng.uniform(0.85, 1.0)
    top, bottom = h * rng.uniform(0.08, 0.15), h * rng.uniform(0.04, 0.08)
    lobes, lobe_phase = rng.uniform(0.01, 0.035), rng.uniform(0, 2 * np.pi)
    skew, skew_phase = rng.uniform(0.0, 0.04), rng.uniform(0, 2 * np.pi)
    widen = rng.uniform(0.0, 0.12)
    theta = np.linspace(0, np.pi, 42)[1:-1]
    phi = np.arange(_SECTIONS) * (2 * np.pi / _SECTIONS)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    c = np.cos(th)
    rho = (d / 2) * np.sin(th) * (1 + widen * c) / (1 + widen / 2)
    rho = rho * (1 + lobes * np.cos(5 * ph + lobe_phase) * np.sin(th) ** 2 + skew * np.cos(ph - skew_phase))
    z = (h / 2) * c - top * np.exp(-((th / 0.45) ** 2)) + bottom * np.exp(-(((np.pi - th) / 0.45) ** 2))
    rings = np.stack([rho * np.cos(ph), rho * np.sin(ph), z], axis=-1)
    mesh = ring_mesh(rings, (0, 0, h / 2 - top), (0, 0, -h / 2 + bottom))
    return mesh, {"diameter": d, "height": h, "top_dimple": top, "bottom_dimple": bottom}


def _banana(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    length = rng.uniform(0.15, 0.22)
    bend = np.radians(rng.uniform(35, 65))
    thick = rng.uniform(0.032, 0.040)
    ridge = rng.uniform(0.03, 0.07)
    flat = rng.uniform(0.85, 1.0)
    rc = length / bend
    s = np.linspace(0, 1, 56)[1:-1]
    phi = np.arange(40) * (2 * np.pi / 40)
    ang = bend * (s - 0.5)
    centre = np.stack([rc * np.sin(ang), rc * (1 - np.cos(ang)), np.zeros_like(s)], axis=1)
    normal = np.stack(
        [-np.sin(ang), np.cos(ang), np.zeros_like(s)], axis=1
    )  # in-plane, toward the bend centre
    radius = (thick / 2) * (4 * s * (1 - s)) ** 0.45 * (1 - 0.55 * np.exp(-((s / 0.09) ** 2)))
    rr = radius[:, None] * (1 + ridge * np.cos(5 * phi))[None]
    rings = centre[:, None, :] + rr[..., None] * (
        np.cos(phi)[None, :, None] * normal[:, None, :]
        + flat * np.sin(phi)[None, :, None] * np.array([0.0, 0.0, 1.0])
    )
    ends = [
        np.array([rc * np.sin(bend * (e - 0.5)), rc * (1 - np.cos(bend * (e - 0.5))), 0.0]) for e in (0, 1)
    ]
    mesh = ring_mesh(rings, ends[0], ends[1])
    return mesh, {"arc_length": length, "bend_rad": bend, "thickness": thick}


def _bear(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    u = rng.uniform(0.12, 0.20)

    def j(n: int = 3) -> np.ndarray:
        return rng.uniform(0.9, 1.1, size=n)

    body_c, body_r = np.array([0.0, 0.0, 0.33]) * u, np.array([0.15, 0.19, 0.24]) * u * j()
    head_c, head_r = np.array([0.02, 0.0, 0.72]) * u, 0.16 * u * j(1)[0]
    snout_c, snout_r = np.array([0.16, 0.0, 0.68]) * u, np.array([0.06, 0.07, 0.055]) * u * j()
    ear_r = np.array([0.03, 0.055, 0.055]) * u * j(1)[0]
    arm_r, leg_r = 0.05 * u * j(1)[0], 0.07 * u * j(1)[0]
    arm_drop, leg_spread = rng.uniform(0.22, 0.32), rng.uniform(0.12, 0.17)
    k = 0.025 * u

    def sdf(p: np.ndarray) -> np.ndarray:
        d = sd_ellipsoid(p, body_c, body_r)
        d = smooth_min(d, np.linalg.norm(p - head_c, axis=1) - head_r, k)
        d = smooth_min(d, sd_ellipsoid(p, snout_c, snout_r), k * 0.5)
        for side in (-1.0, 1.0):
            d = smooth_min(d, sd_ellipsoid(p, np.array([-0.01, 0.12 * side, 0.86]) * u, ear_r), k * 0.5)
            d = smooth_min(
                d,
                sd_capsule(
                    p,
                    np.array([0.02, 0.15 * side, 0.50]) * u,
                    np.array([0.12, 0.24 * side, arm_drop]) * u,
                    arm_r,
                ),
                k,
            )
            d = smooth_min(
                d,
                sd_capsule(
                    p,
                    np.array([0.04, 0.10 * side, 0.09]) * u,
                    np.array([0.22, leg_spread * side, leg_r / u]) * u,
                    leg_r,
                ),
                k,
            )
        return d

    mesh = mesh_from_sdf(sdf, np.array([-0.2, -0.35, -0.02]) * u, np.array([0.32, 0.35, 0.92]) * u, u / 55)
    return mesh, {"height": u, "head_diameter": 2 * head_r}


def _bowl(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    r = rng.uniform(0.06, 0.09)
    h = rng.uniform(0.05, 0.08)
    t = rng.uniform(0.003, 0.005)
    q = rng.uniform(2.0, 3.5)
    u = np.linspace(0, np.pi / 2, 28)
    outer = np.stack([r * np.sin(u) ** (2 / q), h * (1 - np.cos(u) ** (2 / q))], axis=1)
    inner = np.stack([(r - t) * np.sin(u) ** (2 / q), t + (h - t) * (1 - np.cos(u) ** (2 / q))], axis=1)
    profile = np.concatenate([outer, inner[::-1]])
    return revolve_profile(profile, _SECTIONS), {"rim_diameter": 2 * r, "height": h, "wall": t}


def _mouse(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    length, width, height = rng.uniform(0.095, 0.125), rng.uniform(0.055, 0.068), rng.uniform(0.033, 0.043)
    e = rng.uniform(0.55, 0.8)
    hump = rng.uniform(-0.45, -0.1)
    taper = rng.uniform(0.05, 0.2)
    theta = np.linspace(0, np.pi, 44)[1:-1]
    phi = np.arange(56) * (2 * np.pi / 56)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    x = np.cos(th)
    y, z = np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph)

    def spow(v: np.ndarray) -> np.ndarray:
        return np.sign(v) * np.abs(v) ** e

    xs = spow(x)
    top = height * (0.62 + 0.26 * np.exp(-(((xs - hump) / 0.7) ** 2)))
    bottom = 0.12 * height
    xx = (length / 2) * xs
    yy = (width / 2) * spow(y) * (1 - taper * (xs + 1) / 2)
    zz = np.where(z >= 0, top, bottom) * spow(z)
    rings = np.stack([xx, yy, zz], axis=-1)
    mesh = ring_mesh(rings, (length / 2, 0, 0), (-length / 2, 0, 0))
    return mesh, {"length": length, "width": width, "height": height}


def _bottle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h = rng.uniform(0.18, 0.30)
    r = rng.uniform(0.025, 0.040)
    rn = rng.uniform(0.011, 0.016)
    cap_h = rng.uniform(0.015, 0.025)
    neck = rng.uniform(0.02, 0.06)
    z_sh = h * rng.uniform(0.50, 0.68)
    z_neck = min(h - cap_h - neck, z_sh + rng.uniform(0.03, 0.07))
    fb = 0.004
    zs = np.linspace(z_sh, z_neck, 16)
    shoulder = np.stack([rn + (r - rn) * (1 + np.cos(np.pi * (zs - z_sh) / (z_neck - z_sh))) / 2, zs], axis=1)
    rc = rn + 0.0015
    profile = np.concatenate(
        [
            [[0.0, 0.002], [r - fb, 0.0], [r, fb]],
            shoulder,
            [[rn, h - cap_h], [rc, h - cap_h], [rc, h - 0.002], [rc - 0.002, h], [0.0, h]],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {"height": h, "diameter": 2 * r, "neck_diameter": 2 * rn}


def _box(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    small = rng.uniform(0.03, 0.075)
    mid = rng.uniform(max(small, 0.06), 0.15)
    large = rng.uniform(max(mid, 0.08), 0.22)
    ext = np.array([large, mid, small])
    mesh = rounded_box(ext, rng.uniform(0.001, 0.004))
    return mesh, {"extents": ext.tolist()}


def _wineglass(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h = rng.uniform(0.15, 0.23)
    rmax = rng.uniform(0.030, 0.045)
    rim = rmax * rng.uniform(0.82, 0.97)
    rs = rng.uniform(0.0035, 0.006)
    rf = rng.uniform(0.030, 0.040)
    tf = rng.uniform(0.003, 0.005)
    t = rng.uniform(0.002, 0.003)
    hb = h * rng.uniform(0.40, 0.55)
    wm = rng.uniform(0.55, 0.75)
    z0 = h - hb
    w = np.linspace(0, 1, 30)
    r_out = np.where(
        w < wm,
        rs + (rmax - rs) * np.sin(np.pi * w / (2 * wm)),
        rmax - (rmax - rim) * ((w - wm) / (1 - wm)) ** 2,
    )
    outer = np.stack([r_out, z0 + w * hb], axis=1)
    tb = 0.006
    keep = w * hb >= tb
    inner = np.stack([r_out[keep] - t, z0 + w[keep] * hb], axis=1)[::-1]
    profile = np.concatenate(
        [
            [
                [0.0, 0.0],
                [rf, 0.0],
                [rf, tf * 0.6],
                [rf - 0.002, tf],
                [rs * 1.8, tf + 0.004],
                [rs, tf + 0.012],
            ],
            outer,
            inner,
            [[0.0, inner[-1, 1]]],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {
        "height": h,
        "bowl_diameter": 2 * rmax,
        "stem_diameter": 2 * rs,
    }


def _laptop(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    width, depth = rng.uniform(0.28, 0.36), rng.uniform(0.19, 0.25)
    if rng.uniform() < 0.5:
        thick = rng.uniform(0.015, 0.025)
        mesh = rounded_box(np.array([depth, width, thick]), rng.uniform(0.003, 0.006))
        return mesh, {"width": width, "depth": depth, "thickness": thick, "open_deg": 0.0}
    tb, tl = rng.uniform(0.010, 0.016), rng.uniform(0.005, 0.008)
    beta = np.radians(rng.uniform(40, 110))
    u = np.array([np.cos(beta), np.sin(beta)])
    n = np.array([-np.sin(beta), np.cos(beta)])
    hinge = np.array([0.0, tb])
    poly = np.array(
        [
            [0.0, 0.0],
            [depth, 0.0],
            [depth, tb],
            hinge,
            hinge + depth * u,
            hinge + depth * u + tl * n,
            hinge + tl * n,
        ]
    )
    mesh = extrude_polygon(poly, width)
    return mesh, {"width": width, "depth": depth, "base": tb, "lid": tl, "open_deg": float(np.degrees(beta))}


def _book(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    ext = np.array([rng.uniform(0.17, 0.26), rng.uniform(0.12, 0.19), rng.uniform(0.01, 0.05)])
    mesh = rounded_box(ext, min(rng.uniform(0.001, 0.002), ext[2] / 2.5))
    return mesh, {"extents": ext.tolist()}


def _mug(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    r = rng.uniform(0.036, 0.046)
    h = rng.uniform(0.085, 0.115)
    t = rng.uniform(0.0045, 0.0065)
    tb = rng.uniform(0.006, 0.009)
    profile = np.array([[0.0, 0.0], [r - 0.003, 0.0], [r, 0.003], [r, h], [r - t, h], [r - t, tb], [0.0, tb]])
    ha, hb = rng.uniform(0.017, 0.022), rng.uniform(0.024, 0.032)
    hr = rng.uniform(0.005, 0.007)
    hb = min(hb, h / 2 - hr - 0.008)
    xc = r + rng.uniform(0.0, 0.005)
    zc = h * rng.uniform(0.47, 0.55)

    def sdf(p: np.ndarray) -> np.ndarray:
        body = sd_revolved(p, profile)
        dx, dz = p[:, 0] - xc, p[:, 2] - zc
        g = np.sqrt((dx / ha**2) ** 2 + (dz / hb**2) ** 2)
        de = ((dx / ha) ** 2 + (dz / hb) ** 2 - 1) / np.maximum(2 * g, 1e-9)
        handle = np.maximum(np.sqrt(de**2 + p[:, 1] ** 2) - hr, (r - t / 2) - p[:, 0])
        return smooth_min(body, handle, 0.003)

    ext = xc + ha + hr
    mesh = mesh_from_sdf(sdf, np.array([-r, -r, 0.0]), np.array([ext, r, h]), 0.0026)
    return mesh, {"diameter": 2 * r, "height": h, "wall": t, "handle_reach": ext - r}


def _can(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h, r = rng.uniform(0.09, 0.16), rng.uniform(0.026, 0.035)
    profile = np.array(
        [
            [0.0, 0.004],
            [r - 0.007, 0.004],
            [r - 0.006, 0.0],
            [r - 0.004, 0.0],
            [r, 0.008],
            [r, h - 0.012],
            [r - 0.005, h - 0.003],
            [r - 0.0045, h],
            [r - 0.0065, h],
            [r - 0.0065, h - 0.003],
            [0.0, h - 0.003],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {"height": h, "diameter": 2 * r}


def _cup(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h = rng.uniform(0.08, 0.12)
    rt, rb = rng.uniform(0.032, 0.042), rng.uniform(0.022, 0.030)
    t = rng.uniform(0.002, 0.003)
    tb = 0.004
    rbi = rb - t + (rt - rb) * tb / h
    profile = np.array([[0.0, 0.0], [rb, 0.0], [rt, h], [rt - t, h], [rbi, tb], [0.0, tb]])
    return revolve_profile(profile, _SECTIONS), {
        "height": h,
        "top_diameter": 2 * rt,
        "bottom_diameter": 2 * rb,
    }


def _jar(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h, r = rng.uniform(0.08, 0.15), rng.uniform(0.030, 0.039)
    rn = r * rng.uniform(0.80, 0.92)
    lid_h = rng.uniform(0.012, 0.02)
    sh = rng.uniform(0.008, 0.015)
    z_body = h - lid_h - sh - 0.004
    a = np.linspace(0, np.pi / 2, 8)
    shoulder = np.stack([rn + (r - rn) * np.cos(a), z_body + sh * np.sin(a)], axis=1)
    rl = rn + 0.002
    profile = np.concatenate(
        [
            [[0.0, 0.0], [r - 0.005, 0.0], [r, 0.005]],
            shoulder,
            [[rn, h - lid_h], [rl, h - lid_h], [rl, h - 0.002], [rl - 0.002, h], [0.0, h]],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {"height": h, "diameter": 2 * r, "lid_diameter": 2 * rl}


def _vase(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    from scipy.interpolate import PchipInterpolator

    h = rng.uniform(0.15, 0.28)
    r0, rb = rng.uniform(0.03, 0.04), rng.uniform(0.035, 0.05)
    rn, rl = rng.uniform(0.018, 0.03), rng.uniform(0.022, 0.04)
    zb, zn = h * rng.uniform(0.25, 0.45), h * rng.uniform(0.70, 0.85)
    t, tb = rng.uniform(0.004, 0.006), 0.008
    rz = PchipInterpolator([0.0, zb, zn, h], [r0, max(rb, r0), min(rn, rb - 0.005), max(rl, rn)])
    z = np.linspace(0, h, 40)
    outer = np.stack([rz(z), z], axis=1)
    zi = np.linspace(h, tb, 40)
    inner = np.stack([rz(zi) - t, zi], axis=1)
    profile = np.concatenate([[[0.0, 0.0]], outer, inner, [[0.0, tb]]])
    return revolve_profile(profile, _SECTIONS), {
        "height": h,
        "belly_diameter": 2 * max(rb, r0),
        "neck_diameter": 2 * min(rn, rb - 0.005),
    }


def _spray_bottle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    hb = rng.uniform(0.12, 0.17)
    a, b = rng.uniform(0.030, 0.040), rng.uniform(0.020, 0.028)
    rn = rng.uniform(0.013, 0.016)
    hh = rng.uniform(0.035, 0.05)
    ax, by = rng.uniform(0.030, 0.040), rng.uniform(0.013, 0.017)
    dx = rng.uniform(0.012, 0.022)
    phi = np.arange(_SECTIONS) * (2 * np.pi / _SECTIONS)
    sec, zs = [], []

    def add(z: float, cx: float, aa: float, bb: float, n: float) -> None:
        zs.append(z)
        sec.append(superellipse(phi, aa, bb, n) + np.array([cx, 0.0]))

    for z, f in ((0.0005, 0.85), (0.002, 0.96), (0.006, 1.0)):
        add(z, 0.0, a * f, b * f, 3.0)
    add(hb * 0.8, 0.0, a, b, 3.0)
    for s in np.linspace(0.2, 1.0, 5):
        add(hb * 0.8 + s * hb * 0.2, 0.0, a + (rn - a) * s, b + (rn - b) * s, 3.0 + (2.0 - 3.0) * s)
    add(hb + 0.015, 0.0, rn, rn, 2.0)
    add(hb + 0.017, dx, ax, by, 2.5)
    add(hb + 0.015 + hh * 0.8, dx, ax, by, 2.5)
    add(hb + 0.015 + hh, dx, ax * 0.85, by * 0.85, 2.5)
    top = np.array([dx, 0.0, hb + 0.015 + hh + 0.001])
    mesh = loft(np.array(zs), sec, top, np.array([0.0, 0.0, 0.0]))
    return mesh, {"body_height": hb, "body_width": 2 * a, "body_depth": 2 * b, "head_height": hh}


def _tool_handle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    lh, rh = rng.uniform(0.085, 0.12), rng.uniform(0.013, 0.019)
    rs, ls = rng.uniform(0.0025, 0.004), rng.uniform(0.06, 0.14)
    flutes, depth = int(rng.integers(5, 9)), rng.uniform(0.04, 0.09)
    phi = np.arange(96) * (2 * np.pi / 96)
    sec, zs = [], []
    fl = 1 - depth * np.clip(np.cos(flutes * phi), 0, None) ** 2
    for z in np.linspace(0.004, lh, 14):
        end = np.sqrt(max(0.0, 1 - ((min(z, 0.012) - 0.012) / 0.012) ** 2)) if z < 0.012 else 1.0
        r = rh * max(end, 0.35) * (1 - 0.12 * (z / lh) ** 2)
        zs.append(z)
        sec.append(np.stack([r * fl * np.cos(phi), r * fl * np.sin(phi)], axis=1))
    for z, r in ((lh + 0.006, rh * 0.55), (lh + 0.014, rs * 1.6), (lh + 0.016, rs)):
        zs.append(z)
        sec.append(np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1))
    tip = lh + 0.016 + ls
    for z, wx, wy in ((tip - 0.012, rs, rs), (tip - 0.001, rs * 1.2, rs * 0.35)):
        zs.append(z)
        sec.append(np.stack([wx * np.cos(phi), wy * np.sin(phi)], axis=1))
    mesh = loft(np.array(zs), sec, np.array([0.0, 0.0, tip]), np.array([0.0, 0.0, 0.0]))
    return mesh, {
        "handle_length": lh,
        "handle_diameter": 2 * rh,
        "shaft_length": ls,
        "shaft_diameter": 2 * rs,
    }


def _toy_block(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    shape = ("cuboid", "cylinder", "prism", "arch")[int(rng.integers(4))]
    e = rng.uniform(0.03, 0.07, size=3)
    if shape == "cuboid":
        mesh = rounded_box(e, rng.uniform(0.001, 0.003))
    elif shape == "cylinder":
        r, h = e[0] / 2, e[2]
        mesh = revolve_profile(
            np.array([[0, 0], [r - 0.002, 0], [r, 0.002], [r, h - 0.002], [r - 0.002, h], [0, h]]), 48
        )
    elif shape == "prism":
        mesh = extrude_polygon(np.array([[-e[0] / 2, 0.0], [e[0] / 2, 0.0], [0.0, e[2]]]), e[1])
    else:
        w, hgt = max(e[0], 0.04), max(e[2], 0.03)
        rr = min(w * rng.uniform(0.22, 0.32), hgt - 0.008)
        a = np.linspace(np.pi, 0, 13)
        arc = np.stack([rr * np.cos(a), rr * np.sin(a)], axis=1)
        poly = np.concatenate([[[w / 2, 0.0], [w / 2, hgt], [-w / 2, hgt], [-w / 2, 0.0]], arc])
        mesh = extrude_polygon(poly, e[1])
    return mesh, {"shape": shape, "extents": [float(v) for v in e]}


def _hammer(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    lh, wh = rng.uniform(0.24, 0.33), rng.uniform(0.022, 0.030)
    hl, hh = rng.uniform(0.09, 0.13), rng.uniform(0.022, 0.030)
    off = rng.uniform(-0.015, 0.015)
    thick = rng.uniform(0.022, 0.030)
    x0, x1 = -hl / 2 + off, hl / 2 + off
    poly = np.array(
        [
            [-wh / 2, 0.0],
            [wh / 2, 0.0],
            [wh / 2, lh - hh],
            [x1, lh - hh],
            [x1, lh],
            [x0, lh],
            [x0, lh - hh],
            [-wh / 2, lh - hh],
        ]
    )
    return extrude_polygon(poly, thick), {"handle_length": lh, "head_length": hl, "thickness": thick}


def _pear(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    rb = rng.uniform(0.030, 0.040)
    rt = rb * rng.uniform(0.5, 0.65)
    body_h = rng.uniform(0.075, 0.10)
    stem_r, stem_l = rng.uniform(0.0018, 0.0028), rng.uniform(0.008, 0.018)
    lean = rng.uniform(-0.01, 0.01)
    z1, z2 = rb, body_h - rt
    z = np.linspace(0, body_h, 60)
    r1 = np.clip(rb**2 - (z - z1) ** 2, 0, None)
    r2 = np.clip(rt**2 - (z - z2) ** 2, 0, None)
    k = rb**2 * 0.15
    r_sq = np.logaddexp(r1 / k, r2 / k) * k - k * np.log(2.0)
    r = np.sqrt(np.clip(r_sq, 0, None))
    keep = r > stem_r
    zi, ri = z[keep], r[keep]
    profile = np.concatenate(
        [
            [[0.0, zi[0] - 0.001]],
            np.stack([ri, zi], axis=1),
            [[stem_r, zi[-1] + 0.001], [stem_r, zi[-1] + stem_l], [0.0, zi[-1] + stem_l]],
        ]
    )
    mesh = revolve_profile(profile, _SECTIONS)
    v = mesh.vertices.copy()
    v[:, 0] += lean * (v[:, 2] / body_h) ** 2
    mesh = trimesh.Trimesh(v, mesh.faces, process=False)
    return mesh, {"height": float(zi[-1] + stem_l), "bulb_diameter": 2 * rb}


def _soap(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    a, b, c = rng.uniform(0.035, 0.05), rng.uniform(0.025, 0.035), rng.uniform(0.012, 0.018)
    e1, e2 = rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.6)
    theta = np.linspace(0, np.pi, 34)[1:-1]
    phi = np.arange(_SECTIONS) * (2 * np.pi / _SECTIONS)
    th, ph = np.meshgrid(theta, phi, indexing="ij")

    def spow(v: np.ndarray, e: float) -> np.ndarray:
        return np.sign(v) * np.abs(v) ** e

    rings = np.stack(
        [
            a * spow(np.sin(th), e1) * spow(np.cos(ph), e2),
            b * spow(np.sin(th), e1) * spow(np.sin(ph), e2),
            c * spow(np.cos(th), e1),
        ],
        axis=-1,
    )
    return ring_mesh(rings, (0, 0, c), (0, 0, -c)), {"extents": [2 * a, 2 * b, 2 * c]}


def _tumbler(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h = rng.uniform(0.08, 0.14)
    rt, rb = rng.uniform(0.032, 0.042), rng.uniform(0.025, 0.035)
    rb = min(rb, rt)
    t = rng.uniform(0.002, 0.0035)
    tb = rng.uniform(0.004, 0.012)
    rbi = rb - t + (rt - rb) * tb / h
    profile = np.array(
        [[0.0, 0.0], [rb - 0.002, 0.0], [rb, 0.002], [rt, h], [rt - t, h], [rbi, tb], [0.0, tb]]
    )
    params = {"height": h, "top_diameter": 2 * rt, "bottom_diameter": 2 * rb}
    return revolve_profile(profile, _SECTIONS), params


def _flashlight(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    length, r = rng.uniform(0.12, 0.22), rng.uniform(0.012, 0.020)
    head, rh = rng.uniform(0.03, 0.05), r * rng.uniform(1.1, 1.5)
    z0 = length - head
    profile = np.array(
        [
            [0.0, 0.0], [r - 0.002, 0.0], [r, 0.002], [r, z0 - 0.01], [rh, z0],
            [rh, length - 0.002], [rh - 0.002, length], [0.0, length],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {"length": length, "diameter": 2 * r, "head_diameter": 2 * rh}


def _remote(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    ext = np.array([rng.uniform(0.15, 0.21), rng.uniform(0.04, 0.055), rng.uniform(0.018, 0.026)])
    return rounded_box(ext, rng.uniform(0.003, 0.006)), {"extents": ext.tolist()}


def _marker(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    length, r = rng.uniform(0.11, 0.14), rng.uniform(0.006, 0.009)
    cap, rc = rng.uniform(0.04, 0.055), r + rng.uniform(0.0005, 0.0015)
    a = np.linspace(0.0, np.pi / 2, 6)
    bottom = np.stack([r * np.sin(a), r * 0.6 * (1 - np.cos(a))], axis=1)  # rounded end
    top = np.stack([rc * np.cos(a), length - rc * 0.6 * (1 - np.cos(a[::-1]))], axis=1)
    top = top[np.argsort(top[:, 1])]
    profile = np.concatenate(
        [[[0.0, 0.0]], bottom[1:], [[r, length - cap], [rc, length - cap]], top[top[:, 0] > 1e-9],
         [[0.0, length]]]
    )
    return revolve_profile(profile, 32), {"length": length, "diameter": 2 * r, "cap_length": cap}


def _sponge(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    ext = np.array([rng.uniform(0.085, 0.12), rng.uniform(0.055, 0.075), rng.uniform(0.025, 0.045)])
    return rounded_box(ext, rng.uniform(0.002, 0.005)), {"extents": ext.tolist()}


def _stapler(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    length, height = rng.uniform(0.13, 0.18), rng.uniform(0.04, 0.065)
    width = rng.uniform(0.03, 0.04)
    base = height * rng.uniform(0.3, 0.4)
    poly = np.array(
        [
            [0.0, 0.0], [length, 0.0], [length, base], [length * 0.97, height * 0.8],
            [length * 0.1, height], [0.0, height * 0.85],
        ]
    )
    return extrude_polygon(poly, width), {"length": length, "height": height, "width": width}


def _shampoo(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    hb = rng.uniform(0.14, 0.20)
    a, b = rng.uniform(0.025, 0.035), rng.uniform(0.015, 0.0225)
    rc, hc = rng.uniform(0.0125, 0.0175), rng.uniform(0.015, 0.025)
    phi = np.arange(_SECTIONS) * (2 * np.pi / _SECTIONS)
    zs, sec = [], []
    for z, f in ((0.0005, 0.85), (0.002, 0.96), (0.006, 1.0), (hb * 0.75, 1.0)):
        zs.append(z)
        sec.append(superellipse(phi, a * f, b * f, 2.6))
    for s in np.linspace(0.25, 1.0, 4):  # the shoulder, oval to the round cap
        zs.append(hb * 0.75 + s * hb * 0.25)
        sec.append(superellipse(phi, a + (rc - a) * s, b + (rc - b) * s, 2.6 - 0.6 * s))
    zs.append(hb + hc)
    sec.append(superellipse(phi, rc, rc, 2.0))
    mesh = loft(np.array(zs), sec, np.array([0.0, 0.0, hb + hc + 0.001]), np.array([0.0, 0.0, 0.0]))
    return mesh, {"body_height": hb, "width": 2 * a, "depth": 2 * b, "cap_height": hc}


def _pill_bottle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h, r = rng.uniform(0.06, 0.10), rng.uniform(0.016, 0.026)
    cap, rc = rng.uniform(0.015, 0.022), r + rng.uniform(0.001, 0.003)
    profile = np.array(
        [
            [0.0, 0.0], [r - 0.002, 0.0], [r, 0.002], [r, h - cap], [rc, h - cap],
            [rc, h - 0.002], [rc - 0.002, h], [0.0, h],
        ]
    )
    return revolve_profile(profile, _SECTIONS), {"height": h, "diameter": 2 * r, "cap_height": cap}


def _candle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    h, r = rng.uniform(0.06, 0.12), rng.uniform(0.025, 0.04)
    e = rng.uniform(0.002, 0.005)
    a = np.linspace(0.0, np.pi / 2, 5)
    edge = np.stack([r - e + e * np.sin(a), h - e + e * np.cos(a)], axis=1)[::-1]
    profile = np.concatenate([[[0.0, 0.0], [r - 0.002, 0.0], [r, 0.002]], edge, [[0.0, h - 0.003]]])
    return revolve_profile(profile, _SECTIONS), {"height": h, "diameter": 2 * r}


_BUILDERS: dict[str, Callable[[np.random.Generator], tuple[trimesh.Trimesh, dict]]] = {
    "apple": _apple,
    "banana": _banana,
    "bear": _bear,
    "bowl": _bowl,
    "mouse": _mouse,
    "bottle": _bottle,
    "box": _box,
    "wineglass": _wineglass,
    "laptop": _laptop,
    "book": _book,
    "mug": _mug,
    "can": _can,
    "cup": _cup,
    "jar": _jar,
    "vase": _vase,
    "spray_bottle": _spray_bottle,
    "tool_handle": _tool_handle,
    "toy_block": _toy_block,
    "hammer": _hammer,
    "pear": _pear,
    "soap": _soap,
    "tumbler": _tumbler,
    "flashlight": _flashlight,
    "remote": _remote,
    "marker": _marker,
    "sponge": _sponge,
    "stapler": _stapler,
    "shampoo": _shampoo,
    "pill_bottle": _pill_bottle,
    "candle": _candle,
}


def make_object(category: str, seed: int, scale: float = 1.0) -> ObjectSpec:
    """Generate instance ``seed`` of a procedural category.

    Args:
        category: one of :data:`CATEGORIES`.
        seed: non-negative instance seed; the same ``(category, seed, scale)`` gives byte-identical meshes and
            properties.
        scale: extra uniform factor applied to the generated mesh (1.0 keeps the realistic dimensions of
            :data:`CATEGORY_INFO`).

    Returns:
        An :class:`ObjectSpec` with a watertight mesh (metres, +z up, origin at the centre of mass), density
        and friction drawn from the category's ranges, and ``mass = density * volume``.
    """
    if category not in _BUILDERS:
        raise ValueError(f"category: unknown procedural category {category!r}; expected one of {CATEGORIES}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale: expected a positive number, got {scale}")
    rng = object_rng(category, int(seed))
    mesh, params = _BUILDERS[category](rng)
    info = CATEGORY_INFO[category]
    density = float(rng.uniform(*info.density))
    friction = float(rng.uniform(*info.friction))
    verts = np.asarray(mesh.vertices, dtype=np.float64) * float(scale)
    mesh = trimesh.Trimesh(verts, np.asarray(mesh.faces, dtype=np.int64), process=False)
    if not mesh.is_watertight or mesh.volume <= 0:  # a builder bug, never expected
        raise RuntimeError(f"{category} seed {seed}: generated mesh is not a closed positive-volume surface")
    centre = np.asarray(mesh.center_mass, dtype=np.float64)
    mesh = trimesh.Trimesh(verts - centre, mesh.faces, process=False)
    params = dict(params, centre_offset=(-centre).tolist())
    return ObjectSpec(
        name=f"{category}_{int(seed):06d}",
        category=category,
        source="procedural",
        mesh=mesh,
        instance_seed=int(seed),
        scale=float(scale),
        density=density,
        friction=friction,
        params=params,
    )
