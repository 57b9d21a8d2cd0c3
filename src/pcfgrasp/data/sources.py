"""One interface over the mesh sources: procedural objects, pybullet_data, folders of mesh files, ACRONYM.

A source is listed cheaply as :class:`SourceItem` records (no mesh is read), and each item is loaded on
demand into an :class:`~pcfgrasp.data.objects.ObjectSpec` by :func:`load_object`. A mesh that cannot be
used raises :class:`BadObjectError` with a short machine-readable ``reason``; :func:`iter_objects` skips
and counts those, so a data pipeline can run over thousands of files.

Mesh cleaning (:func:`clean_mesh`), in order: drop non-finite or empty meshes; merge duplicate vertices
(also across texture seams), drop degenerate and duplicate faces, fill holes and fix the winding; then
handle several bodies (``multi_body``); then, if still not watertight, optionally replace the mesh by its
convex hull (``convex_hull_fallback``); finally check a positive volume and a size within
``size_range``. Cleaning never moves the mesh frame (ACRONYM grasps stay valid).

``multi_body`` policies for a mesh made of several connected components (typical of pybullet_data's
convex decompositions, e.g. ``teddy2_VHACD_CHs.obj`` and every ``random_urdfs`` object):

- ``"union"`` (default): remesh the union of the (watertight) bodies as one watertight surface by marching
  tetrahedra on a grid with ``union_resolution`` cells along the largest side; exact signed distances for
  convex bodies, inside tests plus surface-sample distances for the others. Overlapping shells would
  otherwise leave interior surfaces (wrong surface samples, wrong volume).
- ``"largest"``: keep the body with the largest volume.
- ``"hull"``: the convex hull of all bodies.
- ``"keep"``: keep the overlapping closed shells as they are (trimesh calls that watertight).
- ``"reject"``: raise :class:`BadObjectError`.

The pybullet_data meshes are read from the installed package (``pybullet_data.getDataPath()``), never
copied.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from pcfgrasp.data.meshing import marching_tetrahedra
from pcfgrasp.data.objects import ObjectSpec, make_object
from pcfgrasp.errors import InputError

__all__ = [
    "MESH_EXTENSIONS",
    "MULTI_BODY_POLICIES",
    "BadObjectError",
    "SourceItem",
    "clean_mesh",
    "iter_objects",
    "list_acronym",
    "list_folder",
    "list_procedural",
    "list_pybullet_data",
    "load_mesh_file",
    "load_object",
    "pybullet_data_root",
]

#: File name endings read by :func:`list_folder`.
MESH_EXTENSIONS = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
MULTI_BODY_POLICIES = ("union", "largest", "hull", "keep", "reject")
_DEFAULT_DENSITY = 500.0  # kg/m^3 when a file gives neither mass nor density
_DEFAULT_FRICTION = 0.5


class BadObjectError(InputError):
    """A mesh that cannot be used as a training object.

    Attributes:
        reason: a short tag: ``"unreadable"``, ``"empty"``, ``"non_finite"``, ``"not_watertight"``,
            ``"multi_body"``, ``"no_volume"``, ``"too_small"``, ``"too_large"``.
        path: the file concerned, if any.
        detail: a human-readable explanation.
    """

    def __init__(self, reason: str, detail: str = "", path: str | os.PathLike | None = None) -> None:
        self.reason = reason
        self.detail = detail
        self.path = None if path is None else str(path)
        where = f"{self.path}: " if self.path else ""
        super().__init__(f"{where}{reason}" + (f" ({detail})" if detail else ""))


@dataclass(frozen=True)
class SourceItem:
    """A loadable object of some source (nothing is read until :func:`load_object`).

    Attributes:
        source: ``"procedural"``, ``"pybullet_data"``, ``"folder"`` or ``"acronym"``.
        name: unique name of the object.
        category: category label.
        path: the mesh file (folder), URDF (pybullet_data) or grasp file (acronym); ``None`` for procedural.
        scale: factor applied to the raw mesh (a URDF's scale times any extra scale).
        seed: instance seed (procedural).
        mesh_root: ACRONYM dataset root that ``object/file`` is relative to.
        extra: source-specific details (URDF mesh files, origin, mass, friction).
    """

    source: str
    name: str
    category: str
    path: str | None = None
    scale: float = 1.0
    seed: int | None = None
    mesh_root: str | None = None
    extra: dict = field(default_factory=dict, hash=False, compare=False)


# ----------------------------------------------------------------------------------------------------------
# Cleaning
# ----------------------------------------------------------------------------------------------------------


def _convex_sdf(body: trimesh.Trimesh, pts: np.ndarray, chunk: int = 20000) -> np.ndarray:
    normals = np.asarray(body.face_normals)
    offsets = np.einsum("ij,ij->i", normals, body.triangles[:, 0])
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk]
        d = p[:, 0:1] * normals[:, 0] + p[:, 1:2] * normals[:, 1] + p[:, 2:3] * normals[:, 2]
        out[s : s + chunk] = (d - offsets).max(axis=1)
    return out


def _general_sdf(body: trimesh.Trimesh, pts: np.ndarray, spacing: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    n = int(min(200_000, max(5_000, 4 * body.area / spacing**2)))
    samples, _ = trimesh.sample.sample_surface(body, n, seed=0)
    dist, _ = cKDTree(samples).query(pts)
    inside = body.contains(pts)
    return np.where(inside, -dist, dist)


def _union_remesh(bodies: list[trimesh.Trimesh], resolution: int) -> trimesh.Trimesh:
    lo = np.min([b.bounds[0] for b in bodies], axis=0)
    hi = np.max([b.bounds[1] for b in bodies], axis=0)
    spacing = float(np.max(hi - lo)) / resolution
    lo = lo - 2 * spacing
    n = np.ceil((hi + 2 * spacing - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.full(len(grid), 10 * spacing)
    for b in bodies:
        sel = np.nonzero(
            np.all((grid >= b.bounds[0] - 2 * spacing) & (grid <= b.bounds[1] + 2 * spacing), axis=1)
        )[0]
        if sel.size == 0:
            continue
        d = _convex_sdf(b, grid[sel]) if b.is_convex else _general_sdf(b, grid[sel], spacing)
        values[sel] = np.minimum(values[sel], d)
    verts, faces = marching_tetrahedra(values.reshape(tuple(n)), lo, spacing)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:  # drop inner voids (gaps enclosed between pieces): negative-volume shells
        mesh = trimesh.util.concatenate([p for p in parts if p.volume > 0])
    return mesh


def _cap_boundary_loops(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Close every simple boundary loop with a fan around a new vertex at the loop's centroid.

    Caps tube ends and open bottoms (e.g. a mug handle whose open ends sit inside the mug wall). A loop is
    followed along the boundary edges' own direction, and each cap triangle uses its edge reversed, so the
    winding stays consistent. Mesh edges used by more than two faces, or boundary vertices where several
    loops meet, are left alone (the mesh then stays open and is rejected later).
    """
    edges = mesh.edges_sorted
    single = np.asarray(trimesh.grouping.group_rows(edges, require_count=1), dtype=np.int64).reshape(-1)
    if single.size == 0:
        return mesh
    directed = mesh.edges[single]
    nxt: dict[int, int] = {}
    for a, b in directed:
        if int(a) in nxt:
            return mesh  # a pinched boundary; give up
        nxt[int(a)] = int(b)
    verts = [np.asarray(mesh.vertices)]
    faces = [np.asarray(mesh.faces)]
    count = len(mesh.vertices)
    seen: set[int] = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        cur = nxt.get(start)
        while cur is not None and cur != start and cur not in seen:
            loop.append(cur)
            seen.add(cur)
            cur = nxt.get(cur)
        if cur != start or len(loop) < 3:
            return mesh
        ring = np.asarray(loop)
        verts.append(mesh.vertices[ring].mean(axis=0)[None])
        faces.append(np.stack([np.roll(ring, -1), ring, np.full(len(ring), count)], axis=1))
        count += 1
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


def _basic_repair(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        mesh = _cap_boundary_loops(mesh)
    trimesh.repair.fix_normals(mesh)
    return mesh


def clean_mesh(
    mesh: trimesh.Trimesh,
    *,
    repair: bool = True,
    multi_body: str = "union",
    convex_hull_fallback: bool = False,
    union_resolution: int = 48,
    max_bodies: int = 64,
    size_range: tuple[float, float] = (0.01, 0.5),
    path: str | os.PathLike | None = None,
) -> tuple[trimesh.Trimesh, list[str]]:
    """Make a mesh usable as a training object, or raise :class:`BadObjectError`.

    Args:
        mesh: the mesh in metres.
        repair: merge vertices, drop degenerate/duplicate faces, fill holes, fix winding.
        multi_body: what to do with several connected components (see the module docs):
            ``"union"``, ``"largest"``, ``"hull"``, ``"keep"`` or ``"reject"``.
        convex_hull_fallback: replace a mesh that is still not watertight by its convex hull.
        union_resolution: grid cells along the largest side for ``multi_body="union"``.
        max_bodies: meshes with more connected components are rejected (``"multi_body"``).
        size_range: (min, max) allowed largest side in metres.
        path: the file the mesh came from, for error messages.

    Returns:
        ``(mesh, steps)``: a watertight, outward-oriented mesh with positive volume in the input's frame,
        and the list of repair steps taken (e.g. ``["repair", "union"]``).

    Raises:
        BadObjectError: with ``reason`` as listed in the class.
        ValueError: bad arguments.
    """
    if multi_body not in MULTI_BODY_POLICIES:
        raise ValueError(f"multi_body: expected one of {MULTI_BODY_POLICIES}, got {multi_body!r}")
    lo_size, hi_size = (float(v) for v in size_range)
    if not 0 <= lo_size < hi_size:
        raise ValueError(f"size_range: expected 0 <= min < max, got {size_range!r}")
    if isinstance(union_resolution, bool) or int(union_resolution) < 8:
        raise ValueError(f"union_resolution: expected an integer >= 8, got {union_resolution!r}")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise BadObjectError("empty", "no triangles", path)
    if not np.all(np.isfinite(mesh.vertices)):
        raise BadObjectError("non_finite", "vertices contain NaN or inf", path)
    with np.errstate(divide="ignore", invalid="ignore"):  # trimesh warns on zero-volume components
        return _clean(
            mesh,
            repair,
            multi_body,
            convex_hull_fallback,
            int(union_resolution),
            int(max_bodies),
            lo_size,
            hi_size,
            path,
        )


def _clean(
    mesh: trimesh.Trimesh,
    repair: bool,
    multi_body: str,
    convex_hull_fallback: bool,
    union_resolution: int,
    max_bodies: int,
    lo_size: float,
    hi_size: float,
    path: str | os.PathLike | None,
) -> tuple[trimesh.Trimesh, list[str]]:
    size = float(np.max(mesh.extents))
    if size > hi_size:  # cheap early exit before any repair work
        raise BadObjectError("too_large", f"largest side {size:.4g} m > {hi_size} m", path)
    steps: list[str] = []
    if repair:
        mesh = _basic_repair(mesh)
        steps.append("repair")
        if len(mesh.faces) == 0:
            raise BadObjectError("empty", "no triangles left after removing degenerate faces", path)
    bodies = mesh.split(only_watertight=False)
    if len(bodies) > 1:
        if multi_body == "reject" or len(bodies) > max_bodies:
            raise BadObjectError("multi_body", f"{len(bodies)} connected components", path)
        if repair:
            bodies = [b if b.is_watertight else _basic_repair(b) for b in bodies]
        closed = [b for b in bodies if b.is_watertight and b.volume > 0]
        step = multi_body
        if multi_body == "hull":
            mesh = mesh.convex_hull
        elif multi_body == "largest" and closed:
            mesh = max(closed, key=lambda b: b.volume)
        elif multi_body == "keep" and len(closed) == len(bodies):
            mesh = trimesh.util.concatenate(closed)
        elif multi_body == "union" and len(closed) == len(bodies):
            mesh = _union_remesh(closed, int(union_resolution))
        elif convex_hull_fallback:
            mesh, step = mesh.convex_hull, "convex_hull"
        else:
            raise BadObjectError(
                "not_watertight", f"{len(bodies) - len(closed)} of {len(bodies)} components are open", path
            )
        steps.append(step)
    if not mesh.is_watertight:
        if not convex_hull_fallback:
            raise BadObjectError("not_watertight", "open boundary edges remain after repair", path)
        mesh = mesh.convex_hull
        steps.append("convex_hull")
    if not mesh.is_winding_consistent or mesh.volume <= 0:
        trimesh.repair.fix_normals(mesh)
    if mesh.volume <= 1e-12:
        raise BadObjectError("no_volume", f"volume {mesh.volume:.3g} m^3", path)
    size = float(np.max(mesh.extents))
    if size < lo_size:
        raise BadObjectError("too_small", f"largest side {size:.4g} m < {lo_size} m", path)
    if size > hi_size:
        raise BadObjectError("too_large", f"largest side {size:.4g} m > {hi_size} m", path)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False), steps


def _read_mesh(path: Path) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise BadObjectError("unreadable", f"{type(exc).__name__}: {exc}"[:200], path) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise BadObjectError("empty", "the file holds no triangles", path)
    return loaded


# ----------------------------------------------------------------------------------------------------------
# Listing
# ----------------------------------------------------------------------------------------------------------


def list_procedural(entries: Iterable[tuple[str, int]], scale: float = 1.0) -> list[SourceItem]:
    """Items for procedural ``(category, instance_seed)`` pairs (e.g. a split from :mod:`.splits`)."""
    items = []
    for category, seed in entries:
        items.append(
            SourceItem("procedural", f"{category}_{int(seed):06d}", category, None, float(scale), int(seed))
        )
    return items


def pybullet_data_root() -> Path:
    """The installed ``pybullet_data`` folder."""
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    if not text:
        return np.full(n, default)
    vals = np.array([float(v) for v in text.split()])
    return np.full(n, vals[0]) if vals.size == 1 else vals[:n]


def _parse_urdf(path: Path) -> dict | None:
    """Mesh geometry of a single-link, joint-free URDF, or ``None`` if it is not such an object."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None
    links = root.findall("link")
    if len(links) != 1 or root.findall("joint"):
        return None
    link = links[0]
    out: dict = {"robot": root.get("name", "")}
    for kind in ("visual", "collision"):
        el = link.find(kind)
        mesh = el.find("geometry/mesh") if el is not None else None
        if mesh is None or not mesh.get("filename"):
            continue
        origin = el.find("origin")
        out[kind] = {
            "file": str((path.parent / mesh.get("filename")).resolve()),
            "scale": _floats(mesh.get("scale"), 3, 1.0).tolist(),
            "xyz": _floats(origin.get("xyz") if origin is not None else None, 3, 0.0).tolist(),
            "rpy": _floats(origin.get("rpy") if origin is not None else None, 3, 0.0).tolist(),
        }
    if "visual" not in out and "collision" not in out:
        return None
    mass = link.find("inertial/mass")
    if mass is not None and mass.get("value"):
        out["mass"] = float(mass.get("value"))
    friction = link.find("contact/lateral_friction")
    if friction is not None and friction.get("value"):
        out["friction"] = float(friction.get("value"))
    return out


def list_pybullet_data(
    include_random: bool = True, include_loose: bool = False, root: str | os.PathLike | None = None
) -> list[SourceItem]:
    """Objects of the installed ``pybullet_data`` package.

    Scans for single-link URDFs without joints whose link has a mesh (duck, teddy, mug, lego, jenga,
    domino, the 1000 ``random_urdfs``, ...), using the URDF's mesh scale, origin, mass and friction.
    Planes and scenery are listed too; :func:`load_object` rejects them by size or shape.

    Args:
        include_random: include ``random_urdfs/*`` (category ``"random_urdf"``).
        include_loose: also list ``.obj`` files that no such URDF references (scale 1; mostly robot parts).
        root: the package folder (default: the installed one).

    Returns:
        Items sorted by name; names are ``"pybullet_data/<path without extension>"``.
    """
    base = Path(root) if root is not None else pybullet_data_root()
    items: list[SourceItem] = []
    referenced: set[str] = set()
    for urdf in sorted(base.rglob("*.urdf")):
        rel = urdf.relative_to(base).with_suffix("").as_posix()
        is_random = rel.startswith("random_urdfs/")
        if is_random and not include_random:
            continue
        info = _parse_urdf(urdf)
        if info is None:
            continue
        for kind in ("visual", "collision"):
            if kind in info:
                referenced.add(info[kind]["file"])
        stem = urdf.stem.removesuffix("_vhacd")
        category = "random_urdf" if is_random else stem
        geo = info.get("visual") or info["collision"]
        items.append(
            SourceItem(
                "pybullet_data",
                f"pybullet_data/{rel}",
                category,
                str(urdf),
                float(np.mean(geo["scale"])),
                extra=info,
            )
        )
    if include_loose:
        for obj in sorted(base.rglob("*.obj")):
            if str(obj.resolve()) in referenced:
                continue
            rel = obj.relative_to(base).with_suffix("").as_posix()
            items.append(
                SourceItem(
                    "pybullet_data", f"pybullet_data/{rel}", obj.stem, str(obj), 1.0, extra={"loose": True}
                )
            )
    return sorted(items, key=lambda it: it.name)


def list_folder(
    root: str | os.PathLike,
    scale: float = 1.0,
    recursive: bool = True,
    extensions: Iterable[str] = MESH_EXTENSIONS,
) -> list[SourceItem]:
    """Mesh files in a folder.

    Args:
        root: the folder.
        scale: factor from file units to metres (e.g. 0.001 for millimetres).
        recursive: descend into sub-folders.
        extensions: file name endings to accept (case-insensitive).

    Returns:
        Items sorted by relative path; ``category`` is the file's parent folder name relative to ``root``
        (the file stem for files directly in ``root``), ``name`` is ``"folder/<relative path>"``.
    """
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"root: not a folder: {base}")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale: expected a positive number, got {scale}")
    exts = tuple(e.lower() if e.startswith(".") else "." + e.lower() for e in extensions)
    files = base.rglob("*") if recursive else base.glob("*")
    items = []
    for f in sorted(p for p in files if p.is_file() and p.suffix.lower() in exts):
        rel = f.relative_to(base)
        category = rel.parent.name if rel.parent != Path(".") else f.stem
        items.append(SourceItem("folder", f"folder/{rel.as_posix()}", category, str(f), float(scale)))
    return items


def list_acronym(
    grasps: str | os.PathLike | Iterable[str | os.PathLike], mesh_root: str | os.PathLike | None = None
) -> list[SourceItem]:
    """ACRONYM grasp files (a folder of ``.h5`` files, or an iterable of paths).

    Args:
        grasps: the ``grasps/`` folder or a list of ``.h5`` files.
        mesh_root: the folder that ``object/file`` is relative to (default: next to ``grasps/``; see
            :func:`pcfgrasp.data.acronym.read_acronym`).

    Returns:
        Items sorted by file name; the category is the file-name prefix before the first ``_``
        (ACRONYM names files ``<Category>_<id>_<scale>.h5``); the scale is read at load time.
    """
    if isinstance(grasps, (str, os.PathLike)):
        base = Path(grasps)
        if not base.is_dir():
            raise ValueError(f"grasps: not a folder: {base}")
        files = sorted(base.glob("*.h5"))
    else:
        files = sorted(Path(p) for p in grasps)
    root = None if mesh_root is None else str(mesh_root)
    return [
        SourceItem("acronym", f"acronym/{f.stem}", f.stem.split("_")[0], str(f), 1.0, mesh_root=root)
        for f in files
    ]


# ----------------------------------------------------------------------------------------------------------
# Loading
# ----------------------------------------------------------------------------------------------------------


def _rpy_matrix(rpy: list[float]) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx  # URDF: fixed-axis roll, then pitch, then yaw


def _physical(volume: float, mass: float | None, density: float | None) -> dict:
    if density is not None:
        return {"density": float(density)}
    if mass is not None and mass > 0:
        return {"mass": float(mass)}
    return {"density": _DEFAULT_DENSITY}


def load_mesh_file(
    path: str | os.PathLike,
    scale: float = 1.0,
    *,
    name: str | None = None,
    category: str | None = None,
    density: float | None = None,
    mass: float | None = None,
    friction: float | None = None,
    **clean_kw: object,
) -> ObjectSpec:
    """Load one mesh file (OBJ, STL, PLY, GLB, ...) as an :class:`ObjectSpec` (source ``"folder"``).

    Args:
        path: the file.
        scale: factor from file units to metres.
        name, category: default ``"folder/<file name>"`` and the parent folder's name.
        density, mass: physical properties (default density 500 kg/m^3).
        friction: default 0.5.
        **clean_kw: options of :func:`clean_mesh`.

    Raises:
        BadObjectError: unreadable or unusable mesh.
    """
    p = Path(path)
    item = SourceItem(
        "folder", name or f"folder/{p.name}", category or p.parent.name or p.stem, str(p), float(scale)
    )
    return load_object(item, density=density, mass=mass, friction=friction, **clean_kw)


def load_object(
    item: SourceItem,
    *,
    density: float | None = None,
    mass: float | None = None,
    friction: float | None = None,
    **clean_kw: object,
) -> ObjectSpec:
    """Load a :class:`SourceItem` as an :class:`ObjectSpec`.

    Args:
        item: from one of the ``list_*`` functions.
        density, mass, friction: override the source's physical properties. Defaults: procedural objects
            keep theirs; URDFs give mass and lateral friction; ACRONYM files give density and friction;
            otherwise density 500 kg/m^3 and friction 0.5.
        **clean_kw: options of :func:`clean_mesh` (not used for procedural objects, which are clean).

    Returns:
        The object; ``params["repair"]`` lists the cleaning steps taken.

    Raises:
        BadObjectError: the mesh cannot be used (or the file cannot be read).
        ValueError: bad arguments.
    """
    if not isinstance(item, SourceItem):
        raise ValueError(f"item: expected a SourceItem, got {type(item).__name__}")
    if item.source == "procedural":
        obj = make_object(item.category, int(item.seed or 0), scale=item.scale)
        if density is not None or mass is not None or friction is not None:
            obj = ObjectSpec(
                obj.name,
                obj.category,
                obj.source,
                obj.mesh,
                obj.instance_seed,
                obj.scale,
                density=density if mass is None else None,
                mass=mass,
                friction=obj.friction if friction is None else friction,
                params=obj.params,
            )
        return obj
    if item.source == "folder":
        mesh = _read_mesh(Path(item.path))
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * item.scale, mesh.faces, process=False)
        mesh, steps = clean_mesh(mesh, path=item.path, **clean_kw)
        return ObjectSpec(
            item.name,
            item.category,
            "folder",
            mesh,
            scale=item.scale,
            friction=_DEFAULT_FRICTION if friction is None else friction,
            mesh_file=item.path,
            params={"repair": steps},
            **_physical(mesh.volume, mass, density),
        )
    if item.source == "pybullet_data":
        return _load_pybullet(item, density, mass, friction, clean_kw)
    if item.source == "acronym":
        return _load_acronym(item, density, mass, friction, clean_kw)
    raise ValueError(f"item: unknown source {item.source!r}")


def _load_pybullet(
    item: SourceItem, density: float | None, mass: float | None, friction: float | None, clean_kw: dict
) -> ObjectSpec:
    info = item.extra
    if info.get("loose"):
        kinds = [("loose", {"file": item.path, "scale": [1.0] * 3, "xyz": [0.0] * 3, "rpy": [0.0] * 3})]
    else:
        kinds = [(k, info[k]) for k in ("visual", "collision") if k in info]
    errors: list[BadObjectError] = []
    for kind, geo in kinds:
        try:
            raw = _read_mesh(Path(geo["file"]))
            scale = np.asarray(geo["scale"]) * (item.scale if info.get("loose") else 1.0)
            v = np.einsum(
                "ij,nj->ni", _rpy_matrix(geo["rpy"]), np.asarray(raw.vertices) * scale
            ) + np.asarray(geo["xyz"])
            mesh, steps = clean_mesh(
                trimesh.Trimesh(v, raw.faces, process=False), path=geo["file"], **clean_kw
            )
        except BadObjectError as exc:
            errors.append(exc)
            continue
        phys = _physical(mesh.volume, info.get("mass") if mass is None else mass, density)
        return ObjectSpec(
            item.name,
            item.category,
            "pybullet_data",
            mesh,
            scale=item.scale,
            friction=info.get("friction", _DEFAULT_FRICTION) if friction is None else friction,
            mesh_file=geo["file"],
            urdf_file=None if info.get("loose") else item.path,
            params={"repair": steps, "geometry": kind},
            **phys,
        )
    first = errors[0]
    detail = "; ".join(f"{e.reason} ({e.detail})" for e in errors)
    raise BadObjectError(first.reason, detail, item.path)


def _load_acronym(
    item: SourceItem, density: float | None, mass: float | None, friction: float | None, clean_kw: dict
) -> ObjectSpec:
    from pcfgrasp.data.acronym import read_acronym  # written alongside; imported lazily

    try:
        acr = read_acronym(item.path, item.mesh_root)
    except (ValueError, OSError, KeyError) as exc:
        raise BadObjectError("unreadable", str(exc)[:300], item.path) from exc
    if acr.mesh is None:
        raise BadObjectError("empty", "no mesh loaded", item.path)
    mesh, steps = clean_mesh(acr.mesh, path=item.path, **clean_kw)
    dens = density if density is not None else (None if mass is not None else getattr(acr, "density", None))
    phys = _physical(mesh.volume, mass, dens)
    fric = friction if friction is not None else float(getattr(acr, "friction", _DEFAULT_FRICTION))
    return ObjectSpec(
        item.name,
        acr.category or item.category,
        "acronym",
        mesh,
        scale=float(acr.scale),
        friction=fric,
        mesh_file=acr.mesh_file,
        grasp_file=item.path,
        params={
            "repair": steps,
            "n_grasps": len(acr.transforms),
            "n_success": int(np.count_nonzero(acr.success)),
        },
        **phys,
    )


def iter_objects(
    items: Iterable[SourceItem],
    *,
    skip_bad: bool = True,
    counts: dict[str, int] | None = None,
    **load_kw: object,
) -> Iterator[ObjectSpec]:
    """Load items one by one, skipping (and counting) bad meshes.

    Args:
        items: source items.
        skip_bad: skip items that raise :class:`BadObjectError` (otherwise re-raise).
        counts: if given, updated in place: ``counts["ok"]`` and ``counts[reason]`` per skipped reason.
        **load_kw: options of :func:`load_object`.

    Yields:
        :class:`ObjectSpec` per usable item, in order.
    """
    for item in items:
        try:
            obj = load_object(item, **load_kw)
        except BadObjectError as exc:
            if not skip_bad:
                raise
            if counts is not None:
                counts[exc.reason] = counts.get(exc.reason, 0) + 1
            continue
        if counts is not None:
            counts["ok"] = counts.get("ok", 0) + 1
        yield obj
