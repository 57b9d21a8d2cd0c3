"""Read and write grasp files in the ACRONYM HDF5 layout.

An ACRONYM grasp file (Eppner et al., ICRA 2021) holds, for one object:

- ``grasps/transforms``: float64 (N, 4, 4) Panda gripper poses ``T_mesh_gripper`` in the frame of the
  *scaled* mesh (gripper frame: origin at the hand base, +z approach, +x closing; metres);
- ``grasps/qualities/flex/object_in_gripper``: int (N,) 1 = the shake test kept the object in the hand;
- ``object/file``: the mesh path, relative to a dataset root (e.g. ``meshes/Mug/<id>.obj``);
- ``object/scale``: float, multiply the raw mesh vertices by it to get metres;
- ``object/density`` (kg/m^3), ``object/friction``, and ``gripper/type`` = ``'panda'``.

The real files also carry ``object/mass``, ``object/com``, ``object/volume``, ``object/inertia``,
``gripper/configuration`` and further ``grasps/qualities/flex/*`` measures; they are read when present and
written by :func:`write_acronym` so that its files drop into ACRONYM readers unchanged. pcfgrasp adds two
datasets that ACRONYM readers ignore:

- ``grasps/contact_points``: float64 (N, 2, 3) finger-pad ray contacts in the scaled mesh frame (row 0:
  the contact of the finger at gripper -x, row 1: of the finger at +x; NaN where invalid);
- ``grasps/contact_valid``: bool (N,) the grasp succeeded and both pad rays hit within 0.08 m.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import trimesh

__all__ = ["AcronymObject", "read_acronym", "write_acronym"]


@dataclass
class AcronymObject:
    """One object with its labelled grasps, everything in the scaled mesh frame (metres).

    Attributes:
        mesh: the object mesh, already multiplied by ``scale`` (``None`` when the mesh file was not
            loaded, see :func:`read_acronym`).
        transforms: (N, 4, 4) float64 gripper poses ``T_mesh_gripper``.
        success: (N,) bool shake-test outcome (``object_in_gripper``).
        scale: factor from raw mesh units to metres.
        mesh_file: ``object/file`` as stored (relative to the dataset root).
        category: the object category (the first folder under ``meshes/``, or ``""``).
        density: kg/m^3.
        friction: Coulomb friction coefficient used by the labeller.
        contacts: optional (N, 2, 3) finger-pad contacts (NaN where invalid).
        contact_valid: optional (N,) bool.
        qualities: extra per-grasp arrays (N,) from ``grasps/qualities/flex``, keyed by name
            (``object_in_gripper`` itself is in ``success``), and pcfgrasp's own labels from
            ``grasps/qualities/pcfgrasp`` keyed ``"pcfgrasp/<name>"``.
        extra: other scalars or small arrays from ``object/`` and ``gripper/`` (``mass``, ``com``, ...).
    """

    mesh: trimesh.Trimesh | None
    transforms: np.ndarray
    success: np.ndarray
    scale: float = 1.0
    mesh_file: str = ""
    category: str = ""
    density: float = 150.0
    friction: float = 1.0
    contacts: np.ndarray | None = None
    contact_valid: np.ndarray | None = None
    qualities: dict[str, np.ndarray] = field(default_factory=dict)
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.transforms)


def _category_of(mesh_file: str) -> str:
    """Category = the folder below ``meshes/`` (ACRONYM: ``meshes/<Category>/<id>.obj``), else the parent."""
    parts = Path(mesh_file).parts
    if "meshes" in parts[:-1]:
        i = parts.index("meshes")
        if i + 1 < len(parts) - 1:
            return parts[i + 1]
    return parts[-2] if len(parts) >= 2 else ""


def _as_str(value: object) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _as_str(value[()])
    return str(value)


def load_scaled_mesh(path: str | os.PathLike, scale: float) -> trimesh.Trimesh:
    """Load a mesh file as one :class:`trimesh.Trimesh` and multiply its vertices by ``scale``.

    Args:
        path: mesh file (OBJ, STL, PLY, ...).
        scale: raw units to metres.

    Returns:
        The scaled mesh (vertices in metres, no re-centring).
    """
    loaded = trimesh.load(str(path), force="mesh", process=False)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"path: {path} holds no triangle mesh")
    mesh = trimesh.Trimesh(
        vertices=np.asarray(loaded.vertices, dtype=np.float64) * float(scale),
        faces=np.asarray(loaded.faces),
        process=True,
    )
    return mesh


def read_acronym(
    h5_path: str | os.PathLike, mesh_root: str | os.PathLike | None = None, load_mesh: bool = True
) -> AcronymObject:
    """Read an ACRONYM grasp file (and its mesh).

    Args:
        h5_path: the ``.h5`` grasp file.
        mesh_root: directory that ``object/file`` is relative to (the folder holding ``meshes/``);
            ``None`` tries the grasp file's parent's parent (ACRONYM's ``grasps/`` next to ``meshes/``)
            and then the grasp file's folder. An absolute ``object/file`` is used as is.
        load_mesh: load and scale the mesh; with ``False`` ``mesh`` is ``None`` and the mesh need not exist.

    Returns:
        An :class:`AcronymObject`.

    Raises:
        ValueError: the file lacks a required dataset, or the mesh is not found.
    """
    h5_path = Path(h5_path)
    if not h5_path.is_file():
        raise ValueError(f"h5_path: no such file {h5_path}")
    with h5py.File(h5_path, "r") as f:
        for key in ("grasps/transforms", "grasps/qualities/flex/object_in_gripper", "object/file"):
            if key not in f:
                raise ValueError(f"h5_path: {h5_path} has no dataset {key!r}; not an ACRONYM grasp file")
        transforms = np.asarray(f["grasps/transforms"][()], dtype=np.float64)
        if transforms.ndim != 3 or transforms.shape[1:] != (4, 4):
            raise ValueError(f"h5_path: grasps/transforms has shape {transforms.shape}, expected (N, 4, 4)")
        success = np.asarray(f["grasps/qualities/flex/object_in_gripper"][()]).astype(bool).reshape(-1)
        if len(success) != len(transforms):
            raise ValueError(
                f"h5_path: {len(success)} object_in_gripper labels for {len(transforms)} transforms"
            )
        mesh_file = _as_str(f["object/file"][()])
        scale = float(f["object/scale"][()]) if "object/scale" in f else 1.0
        density = float(f["object/density"][()]) if "object/density" in f else 150.0
        friction = float(f["object/friction"][()]) if "object/friction" in f else 1.0
        qualities = {
            k: np.asarray(v[()])
            for k, v in f["grasps/qualities/flex"].items()
            if k != "object_in_gripper" and isinstance(v, h5py.Dataset)
        }
        if "grasps/qualities/pcfgrasp" in f:
            qualities.update({
                f"pcfgrasp/{k}": np.asarray(v[()])
                for k, v in f["grasps/qualities/pcfgrasp"].items()
                if isinstance(v, h5py.Dataset)
            })
        contacts = (
            np.asarray(f["grasps/contact_points"][()], dtype=np.float64)
            if ("grasps/contact_points" in f)
            else None
        )
        contact_valid = (
            np.asarray(f["grasps/contact_valid"][()]).astype(bool) if ("grasps/contact_valid" in f) else None
        )
        extra: dict[str, np.ndarray] = {}
        for group in ("object", "gripper"):
            if group not in f:
                continue
            for k, v in f[group].items():
                if isinstance(v, h5py.Dataset) and k not in ("file", "scale", "density", "friction"):
                    val = v[()]
                    extra[f"{group}/{k}"] = np.asarray(_as_str(val) if isinstance(val, bytes) else val)
    category = _category_of(mesh_file)
    mesh = None
    if load_mesh:
        mesh_path = _resolve_mesh(mesh_file, h5_path, mesh_root)
        mesh = load_scaled_mesh(mesh_path, scale)
    return AcronymObject(
        mesh=mesh,
        transforms=transforms,
        success=success,
        scale=scale,
        mesh_file=mesh_file,
        category=category,
        density=density,
        friction=friction,
        contacts=contacts,
        contact_valid=contact_valid,
        qualities=qualities,
        extra=extra,
    )


def _resolve_mesh(mesh_file: str, h5_path: Path, mesh_root: str | os.PathLike | None) -> Path:
    p = Path(mesh_file)
    if p.is_absolute():
        if p.is_file():
            return p
        raise ValueError(f"mesh_root: the mesh {p} named by {h5_path} does not exist")
    roots = [Path(mesh_root)] if mesh_root is not None else [h5_path.parent.parent, h5_path.parent]
    for root in roots:
        if (root / p).is_file():
            return root / p
    raise ValueError(
        f"mesh_root: mesh {mesh_file!r} of {h5_path.name} not found under {', '.join(map(str, roots))}"
    )


def write_acronym(
    path: str | os.PathLike,
    transforms: np.ndarray,
    success: np.ndarray,
    mesh_file: str,
    scale: float = 1.0,
    density: float = 150.0,
    friction: float = 1.0,
    mesh: trimesh.Trimesh | None = None,
    contacts: np.ndarray | None = None,
    contact_valid: np.ndarray | None = None,
    qualities: dict[str, np.ndarray] | None = None,
    labels: dict[str, np.ndarray] | None = None,
    object_extra: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write grasps in the ACRONYM layout, atomically (a temp file in the same folder, then ``os.replace``).

    Args:
        path: output ``.h5`` path.
        transforms: (N, 4, 4) gripper poses in the scaled mesh frame, metres.
        success: (N,) bool or int shake-test outcome, written as int64 ``object_in_gripper``.
        mesh_file: value of ``object/file`` (relative to the dataset root, e.g. ``meshes/Mug/x.obj``).
        scale: ``object/scale``.
        density: ``object/density``, kg/m^3.
        friction: ``object/friction``.
        mesh: the *scaled* mesh; when given, ``object/mass``, ``object/volume``, ``object/com`` and
            ``object/inertia`` are written as ACRONYM does (from ``density``).
        contacts: optional (N, 2, 3) finger-pad contacts -> ``grasps/contact_points``.
        contact_valid: optional (N,) bool -> ``grasps/contact_valid``.
        qualities: optional extra (N,) arrays written under ``grasps/qualities/flex/<name>``.
        labels: optional (N,) arrays of pcfgrasp's own labeller written under
            ``grasps/qualities/pcfgrasp/<name>`` (read back as ``qualities["pcfgrasp/<name>"]``), e.g.
            ``quality`` and ``pose_index`` of data v2 (:mod:`pcfgrasp.data.context`).
        object_extra: optional arrays written under ``object/<name>`` (read back in ``extra``), e.g. the
            ``resting_poses`` (P, 4, 4) and ``resting_probabilities`` (P,) of data v2.

    Returns:
        The written path.
    """
    path = Path(path)
    transforms = np.asarray(transforms, dtype=np.float64)
    if transforms.ndim != 3 or transforms.shape[1:] != (4, 4):
        raise ValueError(f"transforms: expected shape (N, 4, 4), got {transforms.shape}")
    n = len(transforms)
    success = np.asarray(success).reshape(-1)
    if len(success) != n:
        raise ValueError(f"success: expected {n} values, got {len(success)}")
    if contacts is not None:
        contacts = np.asarray(contacts, dtype=np.float64)
        if contacts.shape != (n, 2, 3):
            raise ValueError(f"contacts: expected shape ({n}, 2, 3), got {contacts.shape}")
    if contact_valid is not None:
        contact_valid = np.asarray(contact_valid).astype(bool).reshape(-1)
        if len(contact_valid) != n:
            raise ValueError(f"contact_valid: expected {n} values, got {len(contact_valid)}")
    for group, arrays in (("qualities", qualities), ("labels", labels)):
        for k, v in (arrays or {}).items():
            if len(np.asarray(v).reshape(-1)) != n:
                raise ValueError(f"{group}: {k!r} has {len(np.asarray(v).reshape(-1))} values, expected {n}")
    reserved = {"file", "scale", "density", "friction", "mass", "volume", "com", "inertia"}
    if set(object_extra or {}) & reserved:
        raise ValueError(f"object_extra: names {sorted(set(object_extra or {}) & reserved)} are reserved")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale: expected a positive number, got {scale}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("grasps/transforms", data=transforms)
            f.create_dataset("grasps/qualities/flex/object_in_gripper", data=success.astype(np.int64))
            for k, v in (qualities or {}).items():
                f.create_dataset(f"grasps/qualities/flex/{k}", data=np.asarray(v).reshape(-1))
            for k, v in (labels or {}).items():
                f.create_dataset(f"grasps/qualities/pcfgrasp/{k}", data=np.asarray(v).reshape(-1))
            for k, v in (object_extra or {}).items():
                f.create_dataset(f"object/{k}", data=np.asarray(v))
            if contacts is not None:
                f.create_dataset("grasps/contact_points", data=contacts)
            if contact_valid is not None:
                f.create_dataset("grasps/contact_valid", data=contact_valid)
            str_dt = h5py.string_dtype()
            f.create_dataset("object/file", data=str(mesh_file), dtype=str_dt)
            f.create_dataset("object/scale", data=float(scale))
            f.create_dataset("object/density", data=float(density))
            f.create_dataset("object/friction", data=float(friction))
            if mesh is not None:
                m = mesh.copy()
                m.density = float(density)
                f.create_dataset("object/mass", data=float(m.mass))
                f.create_dataset("object/volume", data=float(m.volume))
                f.create_dataset("object/com", data=np.asarray(m.center_mass, dtype=np.float64))
                f.create_dataset("object/inertia", data=np.asarray(m.moment_inertia, dtype=np.float64))
            f.create_dataset("gripper/type", data="panda", dtype=str_dt)
            f.create_dataset("gripper/configuration", data=np.array([0.04]))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
