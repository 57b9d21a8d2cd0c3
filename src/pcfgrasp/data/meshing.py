"""Closed triangle meshes from closed forms: surfaces of revolution, lofts, rounded boxes, extrusions, SDFs.

Mesh primitives on plain NumPy arrays (metres), each returning a watertight, consistently oriented
:class:`trimesh.Trimesh` without any mesh boolean library: ring meshes with two poles, surfaces of
revolution of an (r, z) profile, rounded boxes, extruded simple polygons, and implicit surfaces (signed
distance functions, with the SDF primitives and a smooth union here) meshed by marching tetrahedra.
:mod:`pcfgrasp.data.objects` builds the procedural household objects from them.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import trimesh

__all__ = [
    "extrude_polygon",
    "loft",
    "marching_tetrahedra",
    "mesh_from_sdf",
    "revolve_profile",
    "ring_mesh",
    "rounded_box",
    "sd_capsule",
    "sd_ellipsoid",
    "sd_polygon",
    "sd_revolved",
    "smooth_min",
    "superellipse",
]


def _oriented(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A mesh with outward normals (faces flipped when the signed volume is negative)."""
    mesh = trimesh.Trimesh(
        np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False
    )
    if mesh.volume < 0:
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    return mesh


def ring_mesh(rings: np.ndarray, start: np.ndarray, end: np.ndarray) -> trimesh.Trimesh:
    """A closed sphere-topology mesh from rings of points between two pole points.

    Args:
        rings: (K, P, 3) points in metres; ring ``k`` is joined to ring ``k + 1`` by quads and each ring is a
            closed loop (P >= 3). Rings must not cross each other for the surface to be embedded.
        start: (3,) pole joined by a fan to ring 0.
        end: (3,) pole joined by a fan to ring K - 1.

    Returns:
        A watertight, outward-oriented mesh.
    """
    rings = np.asarray(rings, dtype=np.float64)
    if rings.ndim != 3 or rings.shape[2] != 3 or rings.shape[1] < 3 or rings.shape[0] < 1:
        raise ValueError(f"rings: expected shape (K, P, 3) with P >= 3, got {rings.shape}")
    k, p = rings.shape[:2]
    verts = np.concatenate(
        [np.asarray(start, float)[None], rings.reshape(-1, 3), np.asarray(end, float)[None]]
    )
    j = np.arange(p)
    jn = (j + 1) % p
    faces = [np.stack([np.zeros(p, int), 1 + jn, 1 + j], axis=1)]
    for r in range(k - 1):
        a = 1 + r * p + j
        b = 1 + r * p + jn
        faces.append(np.stack([a, b, b + p], axis=1))
        faces.append(np.stack([a, b + p, a + p], axis=1))
    last = 1 + (k - 1) * p
    faces.append(np.stack([np.full(p, len(verts) - 1), last + j, last + jn], axis=1))
    return _oriented(verts, np.concatenate(faces))


def revolve_profile(profile: np.ndarray, sections: int = 64) -> trimesh.Trimesh:
    """Surface of revolution about +z of a 2-D profile that starts and ends on the axis.

    Args:
        profile: (M, 2) points (r, z) in metres, M >= 3; ``r`` of the first and last point is 0 and ``r`` of
            the others is positive. The profile must not cross itself (a hollow vessel runs up the outside
            and back down the inside).
        sections: number of segments around the axis.

    Returns:
        A watertight, outward-oriented mesh.
    """
    prof = np.asarray(profile, dtype=np.float64)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 3:
        raise ValueError(f"profile: expected shape (M, 2) with M >= 3, got {prof.shape}")
    if abs(prof[0, 0]) > 1e-12 or abs(prof[-1, 0]) > 1e-12 or np.any(prof[1:-1, 0] <= 0):
        raise ValueError(
            "profile: the first and last points must lie on the axis (r = 0), the others at r > 0"
        )
    if int(sections) < 3:
        raise ValueError(f"sections: expected at least 3, got {sections}")
    phi = np.arange(int(sections)) * (2 * np.pi / int(sections))
    inner = prof[1:-1]
    rings = np.stack(
        [
            inner[:, :1] * np.cos(phi)[None],
            inner[:, :1] * np.sin(phi)[None],
            np.repeat(inner[:, 1:], len(phi), 1),
        ],
        axis=-1,
    )
    return ring_mesh(rings, (0.0, 0.0, prof[0, 1]), (0.0, 0.0, prof[-1, 1]))


def rounded_box(extents: np.ndarray, radius: float, subdivisions: int = 2) -> trimesh.Trimesh:
    """Convex box with rounded edges and corners, centred at the origin.

    Args:
        extents: (3,) full side lengths in metres.
        radius: edge rounding radius in metres, ``0 < radius < min(extents) / 2``.
        subdivisions: icosphere subdivisions of the corner spheres (2 gives 162 points per corner).

    Returns:
        The convex hull of the eight corner spheres (watertight).
    """
    e = np.asarray(extents, dtype=np.float64).reshape(3)
    if np.any(e <= 0):
        raise ValueError(f"extents: expected positive side lengths, got {e}")
    if not 0 < radius < e.min() / 2:
        raise ValueError(f"radius: expected 0 < radius < {e.min() / 2}, got {radius}")
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius).vertices
    corners = np.array(list(itertools.product((-1, 1), repeat=3)), dtype=np.float64) * (e / 2 - radius)
    pts = (corners[:, None, :] + sphere[None]).reshape(-1, 3)
    hull = trimesh.convex.convex_hull(pts)
    return trimesh.Trimesh(hull.vertices, hull.faces, process=True)


def _triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple counter-clockwise polygon (M, 2) -> (M - 2, 3) indices."""
    idx = list(range(len(poly)))
    tris = []
    while len(idx) > 3:
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = poly[i0], poly[i1], poly[i2]
            cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            if cross <= 1e-14:
                continue
            others = [poly[i] for i in idx if i not in (i0, i1, i2)]
            inside = False
            for q in others:
                d1 = (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
                d2 = (c[0] - b[0]) * (q[1] - b[1]) - (c[1] - b[1]) * (q[0] - b[0])
                d3 = (a[0] - c[0]) * (q[1] - c[1]) - (a[1] - c[1]) * (q[0] - c[0])
                if d1 >= 0 and d2 >= 0 and d3 >= 0:
                    inside = True
                    break
            if inside:
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:
            raise ValueError("polygon: not a simple polygon (no ear found)")
    tris.append(tuple(idx))
    return np.asarray(tris, dtype=np.int64)


def extrude_polygon(polygon: np.ndarray, width: float) -> trimesh.Trimesh:
    """Prism from a simple 2-D polygon in the (x, z) plane, extruded along y, centred on y = 0.

    Args:
        polygon: (M, 2) vertices (x, z) in metres of a simple polygon (either orientation, not closed).
        width: extrusion length along y in metres.

    Returns:
        A watertight, outward-oriented mesh.
    """
    poly = np.asarray(polygon, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        raise ValueError(f"polygon: expected shape (M, 2) with M >= 3, got {poly.shape}")
    if not np.isfinite(width) or width <= 0:
        raise ValueError(f"width: expected a positive length, got {width}")
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area2 < 0:
        poly = poly[::-1]
    m = len(poly)
    tris = _triangulate_polygon(poly)
    y = width / 2
    verts = np.concatenate(
        [
            np.stack([poly[:, 0], np.full(m, -y), poly[:, 1]], axis=1),
            np.stack([poly[:, 0], np.full(m, y), poly[:, 1]], axis=1),
        ]
    )
    i = np.arange(m)
    j = (i + 1) % m
    faces = np.concatenate(
        [tris, tris[:, ::-1] + m, np.stack([j, i, i + m], 1), np.stack([j, i + m, j + m], 1)]
    )
    return _oriented(verts, faces)


_KUHN_TETS = np.array(
    [
        np.cumsum([[0, 0, 0]] + [np.eye(3, dtype=int)[a] for a in perm], axis=0)
        for perm in itertools.permutations(range(3))
    ]
)  # (6 tetrahedra, 4 corners, 3): the Kuhn subdivision of the unit cube, consistent between neighbours


def _tet_cases() -> list[list[list[tuple[int, int]]]]:
    """For each 4-bit inside mask of a tetrahedron, its triangles as triples of (corner, corner) edges."""
    cases: list[list[list[tuple[int, int]]]] = []
    for code in range(16):
        ins = [c for c in range(4) if code >> c & 1]
        outs = [c for c in range(4) if not code >> c & 1]
        if len(ins) in (0, 4):
            cases.append([])
        elif len(ins) == 1 or len(outs) == 1:
            lone = ins[0] if len(ins) == 1 else outs[0]
            cases.append([[(lone, o) for o in range(4) if o != lone]])
        else:
            a, b = ins
            c, d = outs
            cases.append([[(a, c), (a, d), (b, d)], [(a, c), (b, d), (b, c)]])
    return cases


_TET_CASES = _tet_cases()


def marching_tetrahedra(
    values: np.ndarray, origin: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Zero level set of a sampled implicit function, as a closed triangle surface.

    Each grid cube is split into six tetrahedra (Kuhn subdivision, consistent across cube faces); the
    piecewise-linear zero set is extracted per tetrahedron. Edge crossings are shared through a global edge
    key, so the output is watertight and, with every triangle oriented from the inside (negative values)
    to the outside, consistently wound. Crossings are clamped to 2-98 % along each edge so that no two
    output vertices coincide.

    Args:
        values: (NX, NY, NZ) function samples, negative inside; the outermost layer should be positive.
        origin: (3,) position in metres of sample ``[0, 0, 0]``.
        spacing: grid step in metres.

    Returns:
        ``(vertices (V, 3) float64 metres, faces (F, 3) int64)``, outward-oriented.
    """
    f = np.asarray(values, dtype=np.float64)
    if f.ndim != 3 or min(f.shape) < 2:
        raise ValueError(f"values: expected a 3-D grid of at least 2x2x2 samples, got shape {f.shape}")
    if not np.isfinite(spacing) or spacing <= 0:
        raise ValueError(f"spacing: expected a positive grid step, got {spacing}")
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    nx, ny, nz = f.shape
    inside = f < 0
    any_in = np.zeros((nx - 1, ny - 1, nz - 1), dtype=bool)
    all_in = np.ones_like(any_in)
    for dx, dy, dz in itertools.product((0, 1), repeat=3):
        s = inside[dx : nx - 1 + dx, dy : ny - 1 + dy, dz : nz - 1 + dz]
        any_in |= s
        all_in &= s
    cubes = np.argwhere(any_in & ~all_in)
    if len(cubes) == 0:
        raise ValueError("values: the zero level set is empty (no sign change on the grid)")
    flat_f = f.ravel()
    flat_in = inside.ravel()
    strides = np.array([ny * nz, nz, 1])
    ea_list, eb_list = [], []
    for tet in _KUHN_TETS:
        vid = (cubes[:, None, :] + tet[None]) @ strides  # (C, 4) flat grid indices
        code = (flat_in[vid] * (1 << np.arange(4))).sum(axis=1)
        for cd in range(1, 15):
            sel = np.nonzero(code == cd)[0]
            if sel.size == 0:
                continue
            for tri in _TET_CASES[cd]:
                ea_list.append(np.stack([vid[sel, e[0]] for e in tri], axis=1))
                eb_list.append(np.stack([vid[sel, e[1]] for e in tri], axis=1))
    ea = np.concatenate(ea_list)
    eb = np.concatenate(eb_list)
    lo = np.minimum(ea, eb).astype(np.int64)
    hi = np.maximum(ea, eb).astype(np.int64)
    keys, faces = np.unique((lo * f.size + hi).ravel(), return_inverse=True)
    faces = faces.reshape(-1, 3).astype(np.int64)
    kl, kh = keys // f.size, keys % f.size

    def pos(flat: np.ndarray) -> np.ndarray:
        return origin + np.stack(np.unravel_index(flat, f.shape), axis=-1) * spacing

    fl, fh = flat_f[kl], flat_f[kh]
    t = np.clip(fl / (fl - fh), 0.02, 0.98)
    pl = pos(kl)
    verts = pl + t[:, None] * (pos(kh) - pl)
    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a_in = flat_in[ea]
    outward = (pos(np.where(a_in, eb, ea)) - pos(np.where(a_in, ea, eb))).sum(axis=1)
    flip = np.einsum("ij,ij->i", normal, outward) < 0
    faces[flip] = faces[flip][:, ::-1]
    return verts, faces


def mesh_from_sdf(
    sdf: Callable[[np.ndarray], np.ndarray], lower: np.ndarray, upper: np.ndarray, spacing: float
) -> trimesh.Trimesh:
    """Mesh the zero level set of an implicit function inside a box (see :func:`marching_tetrahedra`).

    Args:
        sdf: maps (N, 3) points in metres to (N,) values, negative inside (a signed distance is best).
        lower, upper: (3,) corners of a box that contains the whole surface; two grid steps of margin are
            added on every side.
        spacing: grid step in metres (features thinner than about 1.5 steps may break up).

    Returns:
        A watertight, outward-oriented mesh.
    """
    lo = np.asarray(lower, dtype=np.float64) - 2 * spacing
    hi = np.asarray(upper, dtype=np.float64) + 2 * spacing
    n = np.ceil((hi - lo) / spacing).astype(int) + 1
    if np.prod(n) > 8_000_000:
        raise ValueError(f"spacing: {spacing} m gives a grid of {tuple(n)} samples; use a coarser step")
    axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.asarray(sdf(grid), dtype=np.float64).reshape(tuple(n))
    verts, faces = marching_tetrahedra(values, lo, spacing)
    return trimesh.Trimesh(verts, faces, process=False)


# --- signed distance helpers (points (N, 3) -> (N,)) -------------------------------------------------------


def sd_ellipsoid(p: np.ndarray, centre: np.ndarray, radii: np.ndarray) -> np.ndarray:
    q = (p - centre) / radii
    return (np.linalg.norm(q, axis=1) - 1.0) * np.min(radii)


def sd_capsule(p: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    a = np.asarray(a, float)
    ab = np.asarray(b, float) - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - radius


def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def sd_polygon(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance of 2-D points (N, 2) to a closed simple polygon (M, 2); negative inside."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    ap = q[:, None, :] - a[None]
    t = np.clip(np.einsum("nmk,mk->nm", ap, ab) / np.einsum("mk,mk->m", ab, ab), 0.0, 1.0)
    d = np.linalg.norm(ap - t[..., None] * ab[None], axis=2).min(axis=1)
    y = q[:, 1:2]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = a[None, :, 0] + (y - a[None, :, 1]) * ab[None, :, 0] / ab[None, :, 1]
    inside = (np.count_nonzero(crosses & (q[:, 0:1] < xi), axis=1) % 2) == 1
    return np.where(inside, -d, d)


def sd_revolved(p: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """Signed distance to the solid of revolution of an axis-to-axis (r, z) profile."""
    full = np.concatenate([profile, profile[-2:0:-1] * np.array([-1.0, 1.0])])
    q = np.stack([np.linalg.norm(p[:, :2], axis=1), p[:, 2]], axis=1)
    return sd_polygon(q, full)


def superellipse(phi: np.ndarray, a: float, b: float, n: float) -> np.ndarray:
    """(P, 2) points of a superellipse |x/a|^n + |y/b|^n = 1 at parameters ``phi``."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([a * np.sign(c) * np.abs(c) ** (2 / n), b * np.sign(s) * np.abs(s) ** (2 / n)], axis=1)


# ----------------------------------------------------------------------------------------------------------
# Category builders: rng -> (mesh, params). Dimensions in metres.
# ----------------------------------------------------------------------------------------------------------

def loft(zs: np.ndarray, sections: list[np.ndarray], top: np.ndarray, bottom: np.ndarray) -> trimesh.Trimesh:
    rings = np.stack(
        [np.concatenate([s, np.full((len(s), 1), z)], axis=1) for z, s in zip(zs, sections, strict=True)]
    )
    return ring_mesh(rings, bottom, top)
