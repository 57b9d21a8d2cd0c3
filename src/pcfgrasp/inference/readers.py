"""Readers of planner inputs (depth + intrinsics + mask, or a point cloud) and of result files.

Inputs (:func:`load_input`, returning an :class:`~pcfgrasp.observation.Observation`):

- ``.npz`` (preferred) or ``.npy`` holding a dict in the Contact-GraspNet layout: ``depth`` (H, W) in
  metres, ``K`` (3, 3) (or ``cam_K``), ``segmap`` (or ``seg``) (H, W) integer labels, optional ``rgb``;
  or a point cloud under ``xyz`` / ``points`` / ``pc``. A ``.npy`` may also be a plain (N, 3) cloud or an
  (H, W) depth image.

  Security: a ``.npy`` dict is a pickled Python object, and unpickling a file can run arbitrary code.
  :func:`load_input` first tries ``np.load(allow_pickle=False)`` and falls back to pickle only for a
  ``.npy`` that holds an object array, and only when ``allow_pickle=True`` (the default, for
  Contact-GraspNet's example files). Load pickled files only from sources you trust; ``.npz`` files are
  always read without pickle. An empty, truncated or corrupt ``.npz`` / ``.npy`` (or one that is not
  NumPy data at all) raises :class:`~pcfgrasp.errors.InputError` "<file>: unreadable file: not a
  readable NumPy .npz archive (reason)" / "... .npy file (reason)".
- a depth PNG (single channel, 16-bit; its unit must be given: ``depth_scale=0.001`` for millimetres) with
  ``intrinsics`` (a JSON/YAML file, dict, (3, 3) matrix or :class:`~pcfgrasp.camera.Intrinsics`) and a
  mask (PNG or array: non-zero = object, or ``== segment_id``).
- a point cloud: ``.ply`` (read with trimesh), ``.pcd`` (own reader: ASCII and binary, fields x y z),
  ``.xyz`` / ``.txt`` (whitespace or comma separated, the first three columns), ``.npy`` (N, 3). Point
  clouds must be in the camera frame of their view, metres. :func:`load_input` keeps at most
  ``max_points`` of them (default the planner's own input cap, ``PreprocessConfig.max_points`` = 50 000):
  a bigger cloud is checked for NaN/inf block-wise in its file dtype and reduced to a seeded random subset
  before the float64 conversion (a huge ``.npy`` is memory-mapped), so a 10-million-point file is cheap.

Results: :func:`read_results` reads back every file of :func:`pcfgrasp.inference.writers.write_results`.
Frames: ``camera`` is the OpenCV camera frame of the input (x right, y down, z forward), ``robot`` the
robot base frame; gripper frame ACRONYM (origin at the hand base, +z approach, +x closing). Units: metres.
"""

from __future__ import annotations

import io as _io
import json
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pcfgrasp.camera import Intrinsics, check_K
from pcfgrasp.errors import InputError
from pcfgrasp.inference.graspnet import graspnet_to_poses
from pcfgrasp.inference.preprocess import PreprocessConfig
from pcfgrasp.observation import Observation

__all__ = [
    "ARRAY_SUFFIXES",
    "IMAGE_SUFFIXES",
    "POINT_CLOUD_SUFFIXES",
    "load_input",
    "read_image",
    "read_intrinsics",
    "read_pcd",
    "read_point_cloud",
    "read_results",
]

PathLike = str | Path

POINT_CLOUD_SUFFIXES: tuple[str, ...] = (".ply", ".pcd", ".xyz", ".txt")
IMAGE_SUFFIXES: tuple[str, ...] = (".png",)
ARRAY_SUFFIXES: tuple[str, ...] = (".npy", ".npz")

def _check_file(path: PathLike, name: str = "path") -> Path:
    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"{name}: no such file: {p}")
    if not p.is_file():
        raise InputError(f"{name}: not a regular file: {p}")
    return p


#: First bytes of a ``.npy`` file.
_NPY_MAGIC = b"\x93NUMPY"
#: First bytes of a zip archive (an ``.npz``): with entries, or empty (``np.savez`` of nothing).
_ZIP_MAGICS: tuple[bytes, ...] = (b"PK\x03\x04", b"PK\x05\x06")


def _reason(exc: BaseException) -> str:
    """``"Type: message"`` of an exception, first line only and at most 200 characters."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _unreadable(path: Path, reason: str) -> InputError:
    """The error for a file that is not valid NumPy data: names the file and says why."""
    what = "NumPy .npz archive" if path.suffix.lower() == ".npz" else "NumPy .npy file"
    return InputError(f"{path}: unreadable file: not a readable {what} ({reason})")


def _npy_header(path: Path, size: int) -> tuple[tuple[int, ...], np.dtype] | None:
    """``(shape, dtype)`` from the header of a ``.npy`` file of ``size`` bytes.

    Returns ``None`` for a header version this check does not parse (3.0: left to ``np.load``).

    Raises:
        InputError: a malformed header, or less data than the header announces (a truncated file).
    """
    fmt = np.lib.format
    try:
        with open(path, "rb") as f:
            version = fmt.read_magic(f)
            if version == (1, 0):
                shape, _, dtype = fmt.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, _, dtype = fmt.read_array_header_2_0(f)
            else:
                return None
            offset = f.tell()
    except Exception as exc:
        raise _unreadable(path, f"malformed .npy header: {_reason(exc)}") from exc
    if not dtype.hasobject:
        need = math.prod(shape) * dtype.itemsize
        if size - offset < need:
            raise _unreadable(
                path,
                f"truncated: its header announces a {shape} {dtype} array, {need} bytes of data, but the "
                f"file holds {size - offset}",
            )
    return tuple(shape), dtype


def _np_load(path: Path, allow_pickle: bool, mmap_rows: int | None = None) -> Any:
    """``np.load`` a ``.npy`` / ``.npz`` file without pickle where possible (see the module docstring).

    The file type is told by its first bytes, not its name: a zip archive is opened as an ``NpzFile``
    (never with pickle; its entries are read by :func:`_npz_arrays`), a ``.npy`` header is checked
    against the file size first, and only an object array (or a raw pickle, ``ndarray.dump``) in a
    ``.npy`` file is unpickled, and only with ``allow_pickle``.

    Args:
        path: the file.
        allow_pickle: allow unpickling a ``.npy`` object array (a Contact-GraspNet style dict).
        mmap_rows: memory-map (read-only) a plain ``.npy`` array with more than this many rows instead
            of reading it, for huge point clouds that are subsampled next; ``None``: never.

    Raises:
        InputError: an empty, truncated or corrupt file, one that is not NumPy data, or a pickled one
            without ``allow_pickle``; the message names the file and says why.
    """
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(_NPY_MAGIC))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file ({_reason(exc)})") from exc
    if size == 0:
        raise _unreadable(path, "the file is empty")
    if head.startswith(_ZIP_MAGICS):
        try:
            return np.load(path, allow_pickle=False)
        except Exception as exc:
            reason = f"truncated or corrupt: starts like a zip archive but cannot be opened; {_reason(exc)}"
            raise _unreadable(path, reason) from exc
    if head == _NPY_MAGIC:
        header = _npy_header(path, size)
        if header is not None and header[1].hasobject:
            return _unpickle(path, allow_pickle)
        mmap = (
            header is not None and mmap_rows is not None and len(header[0]) == 2 and header[0][0] > mmap_rows
        )
        try:
            try:
                return np.load(path, allow_pickle=False, mmap_mode="r" if mmap else None)
            except OSError:
                if not mmap:
                    raise
                return np.load(path, allow_pickle=False)  # a file system without mmap support
        except ValueError as exc:
            if header is None and "allow_pickle" in str(exc):  # an object array under a 3.0 header
                return _unpickle(path, allow_pickle)
            raise _unreadable(path, _reason(exc)) from exc
        except Exception as exc:
            raise _unreadable(path, _reason(exc)) from exc
    if path.suffix.lower() == ".npy":  # no NumPy header: maybe a raw pickle (ndarray.dump, pickle.dump)
        if allow_pickle:
            return _unpickle(path, True, "no .npy header or zip archive at its start, not a pickle either")
        if head.startswith(b"\x80"):  # the PROTO opcode of pickle protocol 2 and later
            return _unpickle(path, False)
    raise _unreadable(path, "it starts with neither a .npy header nor a zip archive: not NumPy data")


def _unpickle(path: Path, allow_pickle: bool, what: str = "pickled data that cannot be unpickled") -> Any:
    """``np.load(path, allow_pickle=True)`` of a pickled ``.npy`` file, refused without ``allow_pickle``."""
    if not allow_pickle:
        raise InputError(
            f"{path}: holds a pickled object (a Contact-GraspNet style dict); unpickling can run "
            "arbitrary code, so it is refused with allow_pickle=False. Re-save it as .npz, or pass "
            "allow_pickle=True for a file you trust"
        )
    try:
        return np.load(path, allow_pickle=True)
    except Exception as exc:
        cause = exc.__cause__ or exc  # np.load wraps the UnpicklingError in one naming the file
        raise _unreadable(path, f"{what}: {_reason(cause)}") from exc


def _npz_arrays(path: Path, npz: Any) -> dict[str, np.ndarray]:
    """Every entry of an open ``NpzFile`` (closed afterwards), or an InputError naming the bad entry."""
    out: dict[str, np.ndarray] = {}
    name = "?"
    with npz:
        try:
            for name in npz.files:
                out[name] = npz[name]
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise InputError(
                    f"{path}: entry {name!r} holds pickled Python objects; .npz files are read without "
                    "pickle (unpickling can run arbitrary code)"
                ) from exc
            raise _unreadable(path, f"entry {name!r}: {_reason(exc)}") from exc
        except Exception as exc:
            raise _unreadable(path, f"entry {name!r}: {_reason(exc)}") from exc
    return out


def _first_key(data: Mapping[str, Any], keys: Sequence[str]) -> Any:
    for k in keys:
        if k in data and data[k] is not None:
            return data[k]
    return None


def read_image(path: PathLike, name: str = "path") -> np.ndarray:
    """Read a PNG (or any Pillow-readable image) into an array, keeping 16-bit values.

    Returns:
        (H, W) or (H, W, C) array (uint8, uint16 or int32).
    """
    p = _check_file(path, name)
    try:
        from PIL import Image
    except ImportError as exc:  # pragma: no cover - Pillow is a dependency of matplotlib
        raise ImportError("reading PNG files needs Pillow (pip install pillow)") from exc
    try:
        with Image.open(p) as img:
            img.load()
            arr = np.array(img)
    except Exception as exc:
        raise InputError(f"{name}: unreadable image {p} ({type(exc).__name__}: {exc})") from exc
    return arr


def read_intrinsics(
    intrinsics: PathLike | Mapping[str, Any] | Intrinsics | np.ndarray | Sequence[Sequence[float]],
    name: str = "intrinsics",
) -> tuple[np.ndarray, tuple[int, int] | None]:
    """Camera matrix (and image size, if known) from a file, dict, matrix or :class:`Intrinsics`.

    Accepted: a JSON/YAML file or dict with ``fx fy cx cy`` (or pyrealsense2's ``fx fy ppx ppy``;
    optional ``width height``), or a ``K`` /
    ``camera_matrix`` entry (a 3x3 nested list, 9 numbers, or a ROS-style ``{"data": [...]}``), or a
    (3, 3) array.

    Returns:
        ``(K, size)``: (3, 3) float64 and ``(height, width)`` or ``None``.
    """
    if isinstance(intrinsics, Intrinsics):
        return intrinsics.K, intrinsics.shape
    if isinstance(intrinsics, (str, Path)):
        p = _check_file(intrinsics, name)
        try:
            text = p.read_text()
            data = json.loads(text) if p.suffix.lower() == ".json" else yaml.safe_load(text)
        except Exception as exc:
            raise InputError(f"{name}: cannot parse {p} as JSON/YAML ({type(exc).__name__}: {exc})") from exc
        if not isinstance(data, Mapping):
            raise InputError(f"{name}: {p} must hold a mapping with fx fy cx cy or K")
        return _intrinsics_from_mapping(data, f"{name} ({p})")
    if isinstance(intrinsics, Mapping):
        return _intrinsics_from_mapping(intrinsics, name)
    return check_K(intrinsics, name), None


def _intrinsics_from_mapping(data: Mapping[str, Any], name: str) -> tuple[np.ndarray, tuple[int, int] | None]:
    size = None
    w = _first_key(data, ("width", "image_width", "w"))
    h = _first_key(data, ("height", "image_height", "h"))
    if w is not None and h is not None:
        try:
            size = (int(h), int(w))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: width/height must be integers, got {w!r}, {h!r}") from exc
    K = _first_key(data, ("K", "k", "camera_matrix", "intrinsic_matrix", "cam_K"))
    if K is not None:
        if isinstance(K, Mapping):
            K = K.get("data")
        try:
            arr = np.asarray(K, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: K must be a 3x3 matrix of numbers") from exc
        if arr.size == 9:
            arr = arr.reshape(3, 3)
        return check_K(arr, f"{name}: K"), size
    if "ppx" in data and "ppy" in data and "cx" not in data:  # pyrealsense2's rs.intrinsics names
        data = {**data, "cx": data["ppx"], "cy": data["ppy"]}
    if all(k in data for k in ("fx", "fy", "cx", "cy")):
        try:
            fx, fy, cx, cy = (float(data[k]) for k in ("fx", "fy", "cx", "cy"))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: fx fy cx cy must be numbers") from exc
        return check_K(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), name), size
    raise InputError(f"{name}: expected fx, fy, cx, cy (and optionally width, height) or a 3x3 K")


# ----------------------------------------------------------------------------------------- point clouds


_PCD_TYPES = {"F": "f", "I": "i", "U": "u"}


def read_pcd(path: PathLike) -> np.ndarray:
    """Read the x, y, z fields of a PCD file (``DATA ascii`` or ``DATA binary``).

    ``binary_compressed`` (LZF) is not supported: convert it with ``pcl_convert_pcd_ascii_binary``.

    Returns:
        (N, 3) float64 points (NaN rows of organised clouds are kept; see :func:`read_point_cloud`).
    """
    p = _check_file(path)
    raw = p.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{p}: PCD header without a DATA line")
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError as exc:
            raise InputError(f"{p}: not a PCD file (binary data in the header)") from exc
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header.get("FIELDS") or header["FIELD"]
        sizes = [int(v) for v in header["SIZE"]]
        types = [v.upper() for v in header["TYPE"]]
        counts = [int(v) for v in header.get("COUNT", ["1"] * len(fields))]
        if "POINTS" in header:
            n = int(header["POINTS"][0])
        else:
            n = int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        fmt = header["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as exc:
        raise InputError(f"{p}: malformed PCD header ({type(exc).__name__}: {exc})") from exc
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise InputError(f"{p}: PCD header FIELDS, SIZE, TYPE and COUNT have different lengths")
    if any(t not in _PCD_TYPES for t in types) or any(s not in (1, 2, 4, 8) for s in sizes):
        raise InputError(f"{p}: unsupported PCD TYPE/SIZE {types}/{sizes}")
    for axis in ("x", "y", "z"):
        if axis not in fields:
            raise InputError(f"{p}: PCD file has no '{axis}' field (fields: {fields})")
    cols = {}
    offset = 0
    for f, c in zip(fields, counts, strict=True):
        cols.setdefault(f, offset)
        offset += c
    if fmt == "ascii":
        body = raw[pos:].decode("ascii", errors="replace")
        try:
            table = np.loadtxt(_io.StringIO(body), ndmin=2, dtype=np.float64) if body.strip() else None
        except ValueError as exc:
            raise InputError(f"{p}: malformed PCD ascii data ({exc})") from exc
        if table is None:
            table = np.zeros((0, offset))
        if table.shape[0] < n or (n and table.shape[1] != offset):
            raise InputError(f"{p}: PCD ascii data has {table.shape} values, the header says {n} x {offset}")
        table = table[:n]
        return np.stack([table[:, cols[a]] for a in ("x", "y", "z")], axis=1)
    if fmt == "binary":
        names = []
        for i, f in enumerate(fields):
            names.append(f if f not in names else f"_dup{i}")
        dtype = np.dtype(
            [
                (nm, f"<{_PCD_TYPES[t]}{s}", (c,)) if c > 1 else (nm, f"<{_PCD_TYPES[t]}{s}")
                for nm, t, s, c in zip(names, types, sizes, counts, strict=True)
            ]
        )
        if len(raw) - pos < n * dtype.itemsize:
            raise InputError(f"{p}: PCD binary data is truncated ({len(raw) - pos} bytes for {n} points)")
        rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
        return np.stack([rec[a].astype(np.float64) for a in ("x", "y", "z")], axis=1)
    if fmt == "binary_compressed":
        raise InputError(
            f"{p}: PCD 'binary_compressed' (LZF) is not supported; convert it to binary or ascii first"
        )
    raise InputError(f"{p}: unknown PCD DATA format {fmt!r}")


#: Rows per block of the block-wise finiteness check of :func:`_cloud_points` (12 MiB of float32 x y z).
_CHUNK_ROWS: int = 1 << 20


def _check_max_points(max_points: object) -> int | None:
    if max_points is None:
        return None
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 1:
        raise ValueError(f"max_points: expected a positive integer or None, got {max_points!r}")
    return int(max_points)


def _cloud_points(
    arr: np.ndarray,
    where: str,
    drop_nonfinite: bool,
    max_points: int | None = None,
    seed: int | np.random.Generator = 0,
) -> tuple[np.ndarray, int]:
    """The finite x y z rows of a numeric (N, C >= 3) array as float64, at most ``max_points`` of them.

    Cheap for huge clouds: the finiteness check runs block-wise in the array's own dtype, and the
    random subset (when more than ``max_points`` finite rows remain) is taken before the float64
    conversion, so only the kept rows are converted. ``arr`` may be a read-only memory map.

    Args:
        arr: (N, C) numeric array, C >= 3 (the first three columns are x y z, metres).
        where: the input's name for error messages.
        drop_nonfinite: drop rows with NaN/inf coordinates instead of raising.
        max_points: keep a uniformly random subset of this many finite rows (sorted, in file order)
            when there are more; ``None`` keeps every row.
        seed: seed (or Generator) of the subset: ``np.random.default_rng(seed).choice(n, max_points,
            replace=False)``, the same draw as :func:`~pcfgrasp.inference.preprocess.prepare_points`.

    Returns:
        ``(points, n_finite)``: (M, 3) float64 points, ``M = min(n_finite, max_points)``, and the
        number of finite rows before the subsampling.

    Raises:
        InputError: NaN/inf rows without ``drop_nonfinite``, or no (finite) row at all.
    """
    n = len(arr)
    rows: np.ndarray | None = None  # None: every row, in order
    n_finite = n
    if arr.dtype.kind == "f":  # integers are always finite
        finite: np.ndarray | None = None  # (N,) row mask, made at the first block with NaN/inf
        for start in range(0, n, _CHUNK_ROWS):
            ok = np.isfinite(arr[start : start + _CHUNK_ROWS, :3])
            if ok.all():  # a flat reduction (``docs/measurements.md``, section "Reading point clouds")
                continue
            if finite is None:
                finite = np.ones(n, dtype=bool)
            finite[start : start + len(ok)] = ok[:, 0] & ok[:, 1] & ok[:, 2]
        if finite is not None:
            n_finite = int(np.count_nonzero(finite))
            if not drop_nonfinite:
                raise InputError(
                    f"{where}: {n - n_finite} of {n} points contain NaN or inf; pass "
                    "drop_nonfinite=True to drop them (organised PCD clouds mark invalid points with NaN)"
                )
            rows = np.flatnonzero(finite)
            del finite
    if n_finite == 0:
        raise InputError(f"{where}: the point cloud has no (finite) points")
    if max_points is not None and n_finite > max_points:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        sel = np.sort(rng.choice(n_finite, size=max_points, replace=False))
        rows = sel if rows is None else rows[sel]
    xyz = arr[:, :3] if rows is None else arr[rows, :3]
    if isinstance(arr, np.memmap) and rows is None:
        return np.array(xyz, dtype=np.float64), n_finite  # never return a view of the mapped file
    return np.ascontiguousarray(xyz, dtype=np.float64), n_finite


def read_point_cloud(
    path: PathLike,
    drop_nonfinite: bool = False,
    max_points: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Read a point cloud file: ``.ply``, ``.pcd``, ``.xyz`` / ``.txt`` or ``.npy`` (N, C >= 3).

    Args:
        path: the file.
        drop_nonfinite: drop points with NaN/inf coordinates instead of raising.
        max_points: return a seeded, uniformly random subset of this many points (in file order) when
            the file has more finite points; ``None`` (the default) returns every point.
            :func:`load_input` passes the planner's input cap, ``PreprocessConfig.max_points``. With a
            cap, a huge ``.npy`` cloud is memory-mapped, checked block-wise in its own dtype and only the
            kept points are converted to float64 (why: ``docs/measurements.md``, section "Reading point
            clouds").
        seed: seed of that subset.

    Returns:
        (N, 3) float64 points, 1 <= N (<= ``max_points``).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError (:class:`~pcfgrasp.errors.InputError`): unknown format, unreadable content (an empty,
            truncated or corrupt ``.npy``: "unreadable file: not a readable NumPy .npy file"), no points,
            or NaN/inf points without ``drop_nonfinite``.
    """
    return _read_point_cloud(path, drop_nonfinite, max_points, seed)[0]


def _read_point_cloud(
    path: PathLike, drop_nonfinite: bool, max_points: int | None, seed: int
) -> tuple[np.ndarray, int]:
    """:func:`read_point_cloud`, plus the number of finite points before the subsampling."""
    max_points = _check_max_points(max_points)
    p = _check_file(path)
    ext = p.suffix.lower()
    if ext == ".pcd":
        pts = read_pcd(p)
    elif ext == ".ply":
        import trimesh

        try:
            geom = trimesh.load(p, process=False)
        except Exception as exc:
            raise InputError(f"{p}: unreadable PLY file ({type(exc).__name__}: {exc})") from exc
        if not hasattr(geom, "vertices"):
            raise InputError(f"{p}: PLY file holds no single point cloud or mesh")
        pts = np.asarray(geom.vertices, dtype=np.float64).reshape(-1, 3)
    elif ext in (".xyz", ".txt"):
        try:
            text = p.read_text().replace(",", " ")
            with warnings.catch_warnings():  # an empty file: reported below, not as a warning
                warnings.simplefilter("ignore", UserWarning)
                table = np.loadtxt(_io.StringIO(text), ndmin=2, dtype=np.float64, comments="#")
        except Exception as exc:
            raise InputError(f"{p}: unreadable text point cloud ({type(exc).__name__}: {exc})") from exc
        if table.size == 0:
            raise InputError(f"{p}: the point cloud has no points")
        if table.shape[1] < 3:
            raise InputError(f"{p}: expected at least 3 columns (x y z), got {table.shape[1]}")
        pts = table[:, :3]
    elif ext == ".npy":
        arr = _np_load(p, allow_pickle=False, mmap_rows=max_points)
        if isinstance(arr, np.lib.npyio.NpzFile):
            arr.close()
            raise InputError(f"{p}: expected an (N, 3) numeric array, got an .npz archive")
        if (
            not isinstance(arr, np.ndarray)
            or arr.ndim != 2
            or arr.shape[1] < 3
            or arr.dtype.kind not in "fiu"
        ):
            raise InputError(f"{p}: expected an (N, 3) numeric array, got {getattr(arr, 'shape', None)}")
        pts = arr
    else:
        raise InputError(f"{p}: unknown point cloud format {ext!r} (expected .ply, .pcd, .xyz, .txt, .npy)")
    return _cloud_points(pts, str(p), drop_nonfinite, max_points, seed)


# ------------------------------------------------------------------------------------------ load_input


def _points_not_scene(scene: bool, p: Path) -> None:
    if scene:
        raise ValueError(
            f"segmap: {p} is a point cloud; scene mode reads depth + a label image (for labelled points use "
            "Observation(points=..., point_labels=...) in Python)"
        )


def _label_image(labels: object, name: str = "segmap") -> np.ndarray:
    """(H, W) integer labels from an array, a ``.npy`` file or a single-channel image."""
    if isinstance(labels, (str, Path)):
        p = Path(labels)
        arr = np.asarray(_np_load(_check_file(p, name), False)) if p.suffix.lower() == ".npy" else None
        if arr is None:
            arr = read_image(p, name)
        name = f"{name} ({p})"
    else:
        arr = np.asarray(labels)
    if arr.ndim != 2 or arr.dtype.kind not in "iu":
        raise ValueError(f"{name}: expected an (H, W) integer label image, got shape {arr.shape} dtype "
                         f"{arr.dtype}")
    return arr.astype(np.int64)


def _as_mask(mask: object, segment_id: int | None, name: str = "mask") -> np.ndarray:
    if isinstance(mask, (str, Path)):
        p = Path(mask)
        arr = np.asarray(_np_load(_check_file(p, name), False)) if p.suffix.lower() == ".npy" else None
        if arr is None:
            arr = read_image(p, name)
        if arr.ndim == 3:  # an RGB(A) mask image: any non-zero channel
            arr = arr[..., :3].max(axis=-1) if segment_id is None else arr[..., 0]
        name = f"{name} ({p})"
    else:
        arr = np.asarray(mask)
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) mask, got shape {arr.shape}")
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected a boolean or integer mask, got dtype {arr.dtype}")
    return arr == segment_id if segment_id is not None else arr != 0


def _depth_metres(depth: np.ndarray, depth_scale: float | None, where: str) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.dtype.kind not in "fiu":
        raise InputError(
            f"{where}: expected an (H, W) numeric depth image, got shape {d.shape} dtype {d.dtype}"
        )
    if depth_scale is None:
        if d.dtype.kind != "f":
            raise ValueError(
                f"depth_scale: {where} is integer ({d.dtype}) and has no unit of its own: pass "
                "depth_scale in metres per unit (0.001 for millimetres; a RealSense reports its own depth "
                "scale); float depth is taken as metres"
            )
        depth_scale = 1.0
    if not math.isfinite(depth_scale) or depth_scale <= 0:
        raise ValueError(f"depth_scale: expected a positive number, got {depth_scale}")
    z = d.astype(np.float32) * np.float32(depth_scale)
    if not (np.isfinite(z) & (z > 0)).any():
        raise InputError(f"{where}: all depth values are invalid (0, NaN or inf)")
    return z


def load_input(
    path: PathLike,
    mask: PathLike | np.ndarray | None = None,
    segment_id: int | None = None,
    intrinsics: PathLike | Mapping[str, Any] | Intrinsics | np.ndarray | None = None,
    depth_scale: float | None = None,
    allow_pickle: bool = True,
    drop_nonfinite: bool = False,
    max_points: int | None = PreprocessConfig.max_points,
    seed: int = 0,
    segmap: PathLike | np.ndarray | None = None,
    scene: bool = False,
) -> Observation:
    """Read one planning input (see the module docstring for the formats).

    Mask resolution for depth inputs: an explicit ``mask`` (bool, or labels compared with ``segment_id``,
    else non-zero) wins; else the file's ``segmap == segment_id``; else a segmap with a single non-zero
    label is used as the mask; else (no segmap) every valid pixel is used.

    Args:
        path: the input file.
        mask: (H, W) mask array or mask image/``.npy`` file, for depth inputs.
        segment_id: the target's label in the segmap / label mask.
        intrinsics: camera intrinsics; required for a depth PNG or a depth ``.npy`` array, and overrides
            the file's ``K`` otherwise.
        depth_scale: metres per depth unit (0.001 for millimetres); ``None``: float depth is metres,
            integer depth (a PNG, a uint16 array) is refused, as :class:`~pcfgrasp.observation.Observation`
            refuses it: an integer image has no unit of its own.
        allow_pickle: allow unpickling a ``.npy`` dict (see the module docstring's security note).
        drop_nonfinite: drop NaN/inf points of point clouds instead of raising.
        max_points: point-cloud inputs with more finite points are reduced to a seeded, uniformly random
            subset of this many (in file order) while reading, before the float64 conversion; default
            the planner's own input cap ``PreprocessConfig.max_points`` (50 000), which it would apply
            anyway; ``None`` keeps every point. Pass ``config.preprocess.max_points`` when planning with
            another cap. The random draw is the planner's (same seed, same subset), but the planner then
            sees a cloud of ``max_points`` points, so its outlier rule is not scaled by the subsampling
            ratio (``keep_ratio``, see :class:`~pcfgrasp.inference.preprocess.PreprocessConfig`); pass
            ``None`` to reproduce the planner's result on the full cloud exactly.
            The observation's ``n_source_points`` keeps the original count. Depth inputs are not
            affected.
        seed: seed of that subset (``PlannerConfig.seed`` has the same default, 0).
        segmap: (H, W) integer label image (PNG, ``.npy`` or array; 0 background, > 0 objects) for a
            depth input; implies ``scene``.
        scene: return the whole segmented scene (``segmap`` set, no ``mask``) for
            :meth:`~pcfgrasp.inference.planner.GraspPlanner.plan_scene`: the labels are ``segmap``, else
            the file's own segmap.

    Returns:
        An :class:`~pcfgrasp.observation.Observation`: object ``points`` (float64, camera frame, metres;
        ``n_source_points`` set), or ``depth`` in metres (float32, ``depth_scale`` 1) with ``K``, the
        target ``mask`` (``None``: every valid pixel), ``rgb`` if the file had one and the file's segmap
        in ``meta["segmap"]``; ``source`` is the file.

    Raises:
        FileNotFoundError: a missing input, mask or intrinsics file (the message names it).
        ValueError: unknown format, unreadable file (an empty, truncated or corrupt ``.npz`` / ``.npy``
            raises :class:`~pcfgrasp.errors.InputError` "<file>: unreadable file: not a readable NumPy
            .npz archive / .npy file (reason)"), K not 3x3, mask and depth shapes differ, an empty
            mask, no valid depth (in the mask), NaN/inf points, missing intrinsics or segment id.
    """
    p = _check_file(path)
    ext = p.suffix.lower()
    max_points = _check_max_points(max_points)
    if segment_id is not None and (isinstance(segment_id, bool) or int(segment_id) != segment_id):
        raise ValueError(f"segment_id: expected an integer label, got {segment_id!r}")
    K_override, size = (None, None) if intrinsics is None else read_intrinsics(intrinsics)

    if ext in POINT_CLOUD_SUFFIXES:
        if mask is not None:
            raise ValueError(
                "mask: only depth inputs take a mask (a point cloud should hold the object only)"
            )
        pts, n_source = _read_point_cloud(p, drop_nonfinite, max_points, seed)
        _points_not_scene(scene or segmap is not None, p)
        return Observation(points=pts, source=p, n_source_points=n_source)

    data: dict[str, Any]
    if ext in ARRAY_SUFFIXES:
        loaded = _np_load(p, allow_pickle, mmap_rows=max_points)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            data = _npz_arrays(p, loaded)
        elif isinstance(loaded, np.ndarray) and loaded.dtype == object:
            item = loaded.item() if loaded.shape == () else None
            if not isinstance(item, Mapping):
                raise InputError(f"{p}: expected a pickled dict (Contact-GraspNet layout), got {type(item)}")
            data = dict(item)
        elif isinstance(loaded, np.ndarray) and loaded.ndim == 2 and loaded.shape[1] == 3:
            if mask is not None:
                raise ValueError("mask: only depth inputs take a mask")
            if loaded.dtype.kind not in "fiu":
                raise ValueError(
                    f"{p}: expected a numeric (N, 3) array, got shape {loaded.shape} dtype {loaded.dtype}"
                )
            pts, n_source = _cloud_points(loaded, str(p), drop_nonfinite, max_points, seed)
            _points_not_scene(scene or segmap is not None, p)
            return Observation(points=pts, source=p, n_source_points=n_source)
        elif isinstance(loaded, np.ndarray) and loaded.ndim == 2:
            data = {"depth": np.array(loaded) if isinstance(loaded, np.memmap) else loaded}
        else:
            raise InputError(f"{p}: expected a dict, an (N, 3) cloud or an (H, W) depth image")
    elif ext in IMAGE_SUFFIXES:
        img = read_image(p)
        if img.ndim != 2 or img.dtype not in (np.uint16, np.int32, np.uint32):
            raise InputError(
                f"{p}: expected a single-channel 16-bit depth PNG, got shape {img.shape} "
                f"dtype {img.dtype}"
            )
        data = {"depth": img}
    else:
        raise InputError(
            f"{p}: unknown input format {ext!r} (expected .npz, .npy, a depth .png, .ply, .pcd, .xyz, .txt)"
        )

    depth_raw = data.get("depth")
    if depth_raw is None:
        cloud = _first_key(data, ("xyz", "points", "pc", "pc_full"))
        if cloud is None:
            raise InputError(f"{p}: no 'depth' or 'xyz' entry (keys: {sorted(data)})")
        if mask is not None:
            raise ValueError("mask: only depth inputs take a mask")
        pts = np.asarray(cloud)
        if pts.dtype.kind not in "fiu" or pts.ndim == 0 or pts.shape[-1] != 3:
            raise InputError(f"{p}: 'xyz' must be an (N, 3) numeric array, got shape {pts.shape}")
        pts, n_source = _cloud_points(pts.reshape(-1, 3), str(p), drop_nonfinite, max_points, seed)
        _points_not_scene(scene or segmap is not None, p)
        return Observation(points=pts, source=p, n_source_points=n_source)

    depth = _depth_metres(depth_raw, depth_scale, f"{p}: depth")
    K = K_override
    if K is None:
        K_file = _first_key(data, ("K", "cam_K", "intrinsics"))
        if K_file is None:
            raise ValueError(f"intrinsics: required for {p} (the file has no 'K')")
        arr = np.asarray(K_file, dtype=np.float64)
        K = check_K(arr.reshape(3, 3) if arr.size == 9 else arr, f"{p}: K")
    if size is not None and size != depth.shape:
        raise ValueError(
            f"intrinsics: image size (height, width) {size} does not match the depth image {depth.shape}"
        )

    given = segmap
    segmap = _first_key(data, ("segmap", "seg"))
    if given is not None:
        segmap, scene = _label_image(given), True
    if segmap is not None:
        segmap = np.asarray(segmap)
        if segmap.shape != depth.shape:
            raise InputError(f"{p}: segmap shape {segmap.shape} differs from the depth shape {depth.shape}")
    if scene:
        if mask is not None:
            raise ValueError("mask: scene mode takes a segmap (labels), not a mask")
        if segmap is None:
            raise ValueError(f"segmap: scene mode needs a label image; {p} has no segmap (pass segmap)")
        if segmap.dtype.kind not in "iu":
            raise ValueError(f"segmap: expected integer labels, got dtype {segmap.dtype}")
        rgb = data.get("rgb")
        return Observation(depth=depth, K=K, segmap=segmap, rgb=None if rgb is None else np.asarray(rgb),
                           source=p)
    if mask is not None:
        m = _as_mask(mask, segment_id)
    elif segmap is not None:
        labels = np.unique(segmap[segmap != 0])
        if segment_id is not None:
            if segment_id not in labels:
                raise ValueError(
                    f"segment_id: label {segment_id} is not in the segmap of {p} (labels: {labels.tolist()})"
                )
            m = segmap == segment_id
        elif len(labels) == 1:
            m = segmap == labels[0]
        else:
            raise ValueError(
                f"segment_id: the segmap of {p} has labels {labels.tolist()}; "
                "pass segment_id to choose the target"
            )
    else:
        m = None
    if m is not None:
        if m.shape != depth.shape:
            raise ValueError(f"mask: shape {m.shape} differs from the depth image shape {depth.shape}")
        if not m.any():
            raise ValueError("mask: the mask is empty (no pixel selected)")
        if not (m & np.isfinite(depth) & (depth > 0)).any():
            raise ValueError("mask: no valid depth value inside the mask")
    rgb = data.get("rgb")
    return Observation(
        depth=depth,
        K=K,
        mask=m,
        rgb=None if rgb is None else np.asarray(rgb),
        source=p,
        meta={} if segmap is None else {"segmap": segmap},
    )


def read_results(path: PathLike) -> dict[str, Any]:
    """Read back a file of :func:`write_results` (``.json``, ``.npz`` or ``_graspnet.npy``).

    Returns:
        A dict with ``poses_camera`` (M, 4, 4), ``scores``, ``final_scores``, ``widths`` (not in the
        GraspNet file), ``openings`` (M,), and where stored ``contacts`` (M, 3), ``poses_robot``,
        ``tcp_robot``, ``pregrasp_tcp_robot`` (M, 4, 4), ``pregrasp_offset`` (metres),
        ``T_robot_camera``, ``metadata``, ``object_ids`` (M,) int64 (scene results; the GraspNet file
        always has its object-id column); for a GraspNet file also ``graspnet`` (M, 17).
    """
    p = _check_file(path)
    ext = p.suffix.lower()
    if ext == ".json":
        try:
            doc = json.loads(p.read_text())
            grasps = doc["grasps"]
        except Exception as exc:
            raise InputError(f"{p}: not a pcfgrasp grasp JSON file ({type(exc).__name__}: {exc})") from exc
        res: dict[str, Any] = {
            "poses_camera": np.array([g["camera"]["pose"] for g in grasps], dtype=np.float64).reshape(
                -1, 4, 4
            ),
            "scores": np.array([g["score"] for g in grasps], dtype=np.float64),
            "final_scores": np.array([g["final_score"] for g in grasps], dtype=np.float64),
            "widths": np.array([g["width"] for g in grasps], dtype=np.float64),
            "openings": np.array([g["opening"] for g in grasps], dtype=np.float64),
            "quaternions_camera": np.array(
                [g["camera"]["quaternion_xyzw"] for g in grasps], dtype=np.float64
            ).reshape(-1, 4),
            "metadata": doc.get("metadata", {}),
        }
        if grasps and "object_id" in grasps[0]:
            res["object_ids"] = np.array([g["object_id"] for g in grasps], dtype=np.int64)
        if grasps and "contact" in grasps[0]:
            res["contacts"] = np.array([g["contact"] for g in grasps], dtype=np.float64)
        if doc.get("T_robot_camera") is not None:
            res["T_robot_camera"] = np.array(doc["T_robot_camera"], dtype=np.float64)
            for key, entry in (("poses_robot", "robot"), ("tcp_robot", "robot_tcp"),
                               ("pregrasp_tcp_robot", "robot_pregrasp_tcp")):
                if not grasps or entry in grasps[0]:  # files written before 2026-12-25 lack the TCP entries
                    res[key] = np.array([g[entry]["pose"] for g in grasps], dtype=np.float64).reshape(
                        -1, 4, 4
                    )
        if "pregrasp_offset" in doc:
            res["pregrasp_offset"] = float(doc["pregrasp_offset"])
        return res
    if ext == ".npz":
        loaded = _np_load(p, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise _unreadable(p, "it holds a single .npy array")
        res = _npz_arrays(p, loaded)
        if "metadata_json" in res:
            res["metadata"] = json.loads(str(res.pop("metadata_json")))
        return res
    if ext == ".npy":
        arr = _np_load(p, allow_pickle=False)
        poses, openings, scores = graspnet_to_poses(arr)
        return {"poses_camera": poses, "openings": openings, "scores": scores, "graspnet": arr,
                "object_ids": arr[:, 16].astype(np.int64)}
    raise InputError(f"{p}: unknown result format {ext!r} (expected .json, .npz, .npy)")
