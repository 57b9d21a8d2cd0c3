"""Request bodies to planner inputs, and the per-request planner options.

Three encodings of the same fields (``docs/service.md``):

- **NPZ** (``Content-Type: application/x-npz`` or ``application/octet-stream``): ``np.savez`` of the
  fields, read with ``allow_pickle=False`` only. Each member's header (shape, dtype) is checked against the
  limits before any data is inflated, so a compressed "zip bomb" is refused from the archive's directory.
- **JSON** (``application/json``): an object of the fields as numbers and nested lists (no NaN / Infinity
  literals: they are not JSON).
- **multipart** (``multipart/form-data``): one part per field; a file part is a PNG image (16-bit depth,
  masks and label images) or a ``.npy`` array, a text part is a JSON value (``K=[[...]]``,
  ``depth_scale=0.001``; a bare word such as ``all`` is taken as text).

Fields of ``POST /v1/plan`` (depth): ``depth`` (H, W), ``K`` (3, 3, or ``{"fx", "fy", "cx", "cy"}``),
``mask`` (H, W) or ``segmap`` (H, W) with ``segment_id``, ``depth_scale`` (metres per unit, required for
integer depth), ``T_robot_camera`` (4, 4), ``object_ids``, ``scene_points`` (P, 3) and ``rgb`` (ignored).
Fields of ``POST /v1/plan/points``: ``points`` (N, 3), ``point_labels`` (N,) with ``segment_id``,
``T_robot_camera``, ``object_ids``, ``scene_points``. A label map (``segmap`` / ``point_labels``) without
``segment_id``, or any ``object_ids`` (``"all"`` or a list of labels > 0), is scene mode: every requested
object planned against the whole scene, grasps grouped by object id.

Frames and units as :class:`~pcfgrasp.observation.Observation`: OpenCV camera frame, metres.
Every problem raises a :class:`~pcfgrasp.service.errors.ServiceError` (400, 413 or 415) naming the field.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcfgrasp.observation import Observation
from pcfgrasp.service.errors import BadInput, ServiceError, TooLarge, UnsupportedMediaType, one_line
from pcfgrasp.service.settings import ServiceSettings

__all__ = [
    "DEPTH_FIELDS",
    "OPTIONS",
    "POINT_FIELDS",
    "PlanRequest",
    "build_request",
    "decode_body",
    "parse_options",
]

#: The fields of a depth request (``POST /v1/plan``).
DEPTH_FIELDS: tuple[str, ...] = (
    "depth", "K", "mask", "segmap", "segment_id", "depth_scale", "T_robot_camera", "object_ids",
    "scene_points", "rgb",
)
#: The fields of a point request (``POST /v1/plan/points``).
POINT_FIELDS: tuple[str, ...] = (
    "points", "point_labels", "segment_id", "T_robot_camera", "object_ids", "scene_points",
)

_NPZ_TYPES = ("application/x-npz", "application/npz", "application/octet-stream", "application/zip")
_NPY_MAGIC = b"\x93NUMPY"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_MAX_MEMBERS = 32


def _boolean(value: str, name: str) -> bool:
    text = value.strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise BadInput(f"{name}: expected true or false, got {value!r}")


def _integer(value: str, name: str) -> int:
    try:
        return int(value.strip())
    except ValueError:
        raise BadInput(f"{name}: expected an integer, got {value!r}") from None


def _real(value: str, name: str) -> float:
    try:
        out = float(value.strip())
    except ValueError:
        raise BadInput(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise BadInput(f"{name}: expected a finite number, got {value!r}")
    return out


def _text(value: str, name: str) -> str:
    return value.strip()


def _xy(value: str, name: str) -> tuple[float, float]:
    parts = value.split(",")
    if len(parts) != 2:
        raise BadInput(f"{name}: expected 'x,y' in metres, got {value!r}")
    return _real(parts[0], name), _real(parts[1], name)


#: The planner options a request may set (query parameters; ``PlannerConfig`` field names) and their
#: parsers. The service's own settings (threads, precision, seed, pre-processing) are not among them.
OPTIONS: dict[str, Any] = {
    "max_grasps": _integer,
    "opening": _text,
    "opening_fit_check": _boolean,
    "collision": _boolean,
    "collision_hand": _text,
    "score_threshold": _real,
    "min_distance": _real,
    "score_filter": _boolean,
    "closing_min_points": _integer,
    "completion_collision_min_points": _integer,
    "support_plane": _boolean,
    "reachability": _boolean,
    "pregrasp_offset": _real,
    "robot_base_xy": _xy,
}


def parse_options(query: Iterable[tuple[str, str]]) -> dict[str, Any]:
    """The planner options of a request's query string (``?max_grasps=5&collision=false``).

    Args:
        query: ``(name, value)`` pairs.

    Returns:
        ``{PlannerConfig field: value}``, typed but not yet range-checked (``PlannerConfig`` checks them).

    Raises:
        BadInput: an unknown or repeated option, or a value of the wrong type.
    """
    out: dict[str, Any] = {}
    for name, value in query:
        if name not in OPTIONS:
            raise BadInput(f"{name}: unknown option (expected one of {', '.join(OPTIONS)})")
        if name in out:
            raise BadInput(f"{name}: given more than once")
        out[name] = OPTIONS[name](value, name)
    return out


# --------------------------------------------------------------------------------------------- bodies


def _media_type(content_type: str | None) -> str:
    return (content_type or "").split(";", 1)[0].strip().lower()


def decode_body(body: bytes, content_type: str | None, settings: ServiceSettings) -> dict[str, Any]:
    """The fields of a request body.

    Args:
        body: the whole body.
        content_type: its ``Content-Type`` header (NPZ, JSON or multipart; module docstring).
        settings: the limits (``max_decoded_bytes``, ``max_pixels``).

    Returns:
        ``{field: value}``: NumPy arrays (NPZ, ``.npy`` and PNG parts) or JSON values.

    Raises:
        UnsupportedMediaType: another content type (415).
        BadInput: an unreadable body or part (400).
        TooLarge: decoded arrays or images over the limits (413).
    """
    media = _media_type(content_type)
    if not body:
        raise BadInput("body: empty; expected the request's fields as NPZ, JSON or multipart")
    if media in _NPZ_TYPES:
        return _read_npz(body, settings.max_decoded_bytes)
    if media == "application/json":
        value = _json(body, "body")
        if not isinstance(value, dict):
            raise BadInput(f"body: expected a JSON object of fields, got a JSON {type(value).__name__}")
        return value
    if media == "multipart/form-data":
        return _read_multipart(body, content_type or "", settings)
    raise UnsupportedMediaType(
        f"Content-Type: {media or 'missing'} is not accepted; expected application/x-npz (np.savez), "
        "application/json or multipart/form-data"
    )


def _reject_constant(text: str) -> Any:
    raise ValueError(f"{text} is not a JSON number")


def _json(data: bytes | str, name: str) -> Any:
    try:
        return json.loads(data, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:
        raise BadInput(f"{name}: not valid JSON ({one_line(exc)})") from None


def _npy_bytes(raw: bytes, name: str, limit: int) -> np.ndarray:
    """One ``.npy`` array from its bytes: the header is checked against the data size before loading."""
    f = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    except ValueError as exc:
        raise BadInput(f"{name}: not a readable .npy array ({one_line(exc)})") from None
    if dtype.hasobject:
        raise BadInput(f"{name}: object arrays are refused (they need pickle); send numbers")
    size = math.prod(shape) * dtype.itemsize
    if size > limit:
        raise TooLarge(f"{name}: {size} bytes of array data exceed the limit of {limit} bytes")
    if size > len(raw) - f.tell():
        raise BadInput(f"{name}: truncated .npy array (header says {shape} {dtype}, data is shorter)")
    try:
        return np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:
        raise BadInput(f"{name}: not a readable .npy array ({one_line(exc)})") from None


def _read_npz(body: bytes, limit: int) -> dict[str, np.ndarray]:
    """The arrays of an NPZ body (``np.savez`` / ``np.savez_compressed``), without pickle."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(body))
        members = archive.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
        raise BadInput(f"body: not a readable NPZ archive (np.savez) ({one_line(exc)})") from None
    if not members:
        raise BadInput("body: the NPZ archive holds no array")
    if len(members) > _MAX_MEMBERS:
        raise BadInput(f"body: the NPZ archive holds {len(members)} members; at most {_MAX_MEMBERS}")
    total = sum(m.file_size for m in members)
    if total > limit:
        raise TooLarge(f"body: the NPZ arrays hold {total} bytes once inflated; the limit is {limit} bytes "
                       "(--max-body-mb x 4)")
    out: dict[str, np.ndarray] = {}
    with archive:
        for m in members:
            if not m.filename.endswith(".npy") or m.is_dir():
                raise BadInput(f"body: NPZ member {m.filename!r} is not a .npy array")
            key = m.filename[: -len(".npy")]
            if key in out:
                raise BadInput(f"{key}: given twice in the NPZ archive")
            try:
                with archive.open(m) as f:
                    raw = f.read(m.file_size + 1)
            except Exception as exc:  # CRC (BadZipFile), zlib.error, encrypted or unknown compression
                raise BadInput(f"{key}: unreadable NPZ member ({type(exc).__name__}: {one_line(exc)})") \
                    from None
            if len(raw) != m.file_size:
                raise BadInput(f"{key}: truncated NPZ member ({len(raw)} of {m.file_size} bytes)")
            out[key] = _npy_bytes(raw, key, limit)
    return out


def _read_png(data: bytes, name: str, max_pixels: int) -> np.ndarray:
    """A PNG image as an array (16-bit kept); the size is checked from the header before decoding."""
    from PIL import Image

    try:
        img = Image.open(io.BytesIO(data))
    except Exception as exc:
        raise BadInput(f"{name}: not a readable PNG image ({type(exc).__name__}: {one_line(exc)})") from None
    with img:
        if img.format != "PNG":
            raise BadInput(f"{name}: expected a PNG image, got {img.format}")
        w, h = img.size
        if w * h > max_pixels:
            raise TooLarge(f"{name}: {w}x{h} pixels exceed the limit of {max_pixels} pixels (--max-pixels)")
        try:
            img.load()
            arr = np.array(img)
        except Exception as exc:
            raise BadInput(f"{name}: not a readable PNG image ({type(exc).__name__}: {one_line(exc)})") \
                from None
    return arr


def _multipart_parts(body: bytes, content_type: str) -> list[tuple[dict[bytes, bytes], bytes]]:
    """``[(headers, data)]`` of a ``multipart/form-data`` body (python-multipart's parser)."""
    try:
        from python_multipart.multipart import MultipartParser, parse_options_header
    except ImportError:  # python-multipart < 0.0.13
        from multipart.multipart import MultipartParser, parse_options_header  # type: ignore[no-redef]

    _, params = parse_options_header(content_type)
    boundary = params.get(b"boundary")
    if not boundary:
        raise BadInput("Content-Type: multipart/form-data without a boundary")
    parts: list[tuple[dict[bytes, bytes], bytearray]] = []
    field, value = bytearray(), bytearray()
    ended = []

    def begin() -> None:
        parts.append(({}, bytearray()))

    def header_field(data: bytes, start: int, end: int) -> None:
        field.extend(data[start:end])

    def header_value(data: bytes, start: int, end: int) -> None:
        value.extend(data[start:end])

    def header_end() -> None:
        parts[-1][0][bytes(field).lower()] = bytes(value)
        field.clear()
        value.clear()

    def part_data(data: bytes, start: int, end: int) -> None:
        parts[-1][1].extend(data[start:end])

    callbacks = {"on_part_begin": begin, "on_header_field": header_field, "on_header_value": header_value,
                 "on_header_end": header_end, "on_part_data": part_data, "on_end": lambda: ended.append(1)}
    try:
        parser = MultipartParser(boundary, callbacks)  # type: ignore[arg-type]
        parser.write(body)
        parser.finalize()
    except Exception as exc:  # python-multipart's MultipartParseError and friends
        raise BadInput(f"body: malformed multipart/form-data ({one_line(exc)})") from None
    if not ended:
        raise BadInput("body: truncated multipart/form-data (no closing boundary)")
    return [(h, bytes(d)) for h, d in parts]


def _read_multipart(body: bytes, content_type: str, settings: ServiceSettings) -> dict[str, Any]:
    try:
        from python_multipart.multipart import parse_options_header
    except ImportError:  # python-multipart < 0.0.13
        from multipart.multipart import parse_options_header  # type: ignore[no-redef]

    out: dict[str, Any] = {}
    budget = settings.max_decoded_bytes
    for headers, data in _multipart_parts(body, content_type):
        _, disposition = parse_options_header(headers.get(b"content-disposition", b""))
        raw_name = disposition.get(b"name")
        if not raw_name:
            raise BadInput("body: a multipart part has no field name (Content-Disposition: form-data; "
                           "name=...)")
        name = raw_name.decode("utf-8", "replace")
        if name in out:
            raise BadInput(f"{name}: given twice in the multipart body")
        if data.startswith(_PNG_MAGIC):
            arr = _read_png(data, name, settings.max_pixels)
            if name == "mask":  # a mask image: non-zero is the object (any colour channel)
                arr = (arr[..., :3].max(axis=-1) if arr.ndim == 3 else arr) != 0
            out[name] = arr
        elif data.startswith(_NPY_MAGIC):
            out[name] = _npy_bytes(data, name, budget)
        elif b"filename" in disposition and _media_type(headers.get(b"content-type", b"").decode("latin-1")) \
                not in ("application/json", "text/plain", ""):
            raise BadInput(f"{name}: expected a PNG image, a .npy array or a JSON value")
        else:
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError:
                raise BadInput(f"{name}: expected a PNG image, a .npy array or a JSON value") from None
            try:
                out[name] = json.loads(text, parse_constant=_reject_constant)
            except (ValueError, RecursionError):
                stripped = text.strip()
                if not stripped or not stripped.replace("_", "").replace(",", "").isalnum():
                    raise BadInput(f"{name}: not valid JSON ({stripped[:40]!r})") from None
                out[name] = stripped  # a bare word, e.g. object_ids=all
    return out


# --------------------------------------------------------------------------------------------- fields


@dataclass
class PlanRequest:
    """A decoded plan request.

    Attributes:
        observation: the planner input (source ``"POST /v1/plan"`` or ``"POST /v1/plan/points"``).
        scene: scene mode (several objects, results grouped by object id).
        object_ids: the objects of a scene request, ascending (every label > 0 unless given).
    """

    observation: Observation
    scene: bool = False
    object_ids: list[int] | None = None


def _array(value: Any, name: str, kinds: str = "biuf") -> np.ndarray:
    if isinstance(value, np.ndarray):
        arr = value
    elif isinstance(value, (list, int, float)) and not isinstance(value, bool):
        try:
            arr = np.asarray(value)
        except ValueError:
            raise BadInput(f"{name}: expected a numeric array (nested lists of numbers of equal length)") \
                from None
    else:
        raise BadInput(f"{name}: expected a numeric array, got a JSON {type(value).__name__}")
    if arr.dtype.kind not in kinds:
        raise BadInput(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    return arr


def _scalar(value: Any, name: str) -> Any:
    if isinstance(value, np.ndarray):
        if value.shape != ():
            raise BadInput(f"{name}: expected a single value, got an array of shape {value.shape}")
        return value.item()
    return value


def _label(value: Any, name: str) -> int:
    v = _scalar(value, name)
    if isinstance(v, bool) or not isinstance(v, int):
        raise BadInput(f"{name}: expected an integer label, got {v!r}")
    return v


def _object_ids(value: Any) -> list[int] | None:
    """``object_ids``: ``"all"`` -> None (every object), else a sorted list of labels > 0."""
    v = _scalar(value, "object_ids") if isinstance(value, np.ndarray) and value.shape == () else value
    if isinstance(v, str):
        if v.strip().lower() == "all":
            return None
        try:
            ids = [int(t) for t in v.split(",") if t.strip()]
        except ValueError:
            raise BadInput(f"object_ids: expected 'all' or labels > 0, got {v!r}") from None
    else:
        arr = _array(v, "object_ids", "iu")
        if arr.ndim > 1:
            raise BadInput(f"object_ids: expected a list of labels, got shape {arr.shape}")
        ids = arr.reshape(-1).tolist()
    if not ids or min(ids) <= 0:
        raise BadInput(f"object_ids: expected 'all' or labels > 0, got {v!r}")
    return sorted(set(ids))


def _limit_points(arr: np.ndarray, name: str, settings: ServiceSettings) -> np.ndarray:
    n = arr.shape[0] if arr.ndim else 1
    if n > settings.max_points:
        raise TooLarge(f"{name}: {n} points exceed the limit of {settings.max_points} (--max-points)")
    return arr


def _limit_pixels(arr: np.ndarray, name: str, settings: ServiceSettings) -> np.ndarray:
    if arr.size > settings.max_pixels:
        raise TooLarge(f"{name}: {arr.size} values exceed the limit of {settings.max_pixels} pixels "
                       "(--max-pixels)")
    return arr


def build_request(
    fields: Mapping[str, Any],
    kind: str,
    settings: ServiceSettings,
    z_range: tuple[float, float] | None,
    min_points: int,
) -> PlanRequest:
    """The planner input of a request's fields, checked as far as possible before it is queued.

    Args:
        fields: :func:`decode_body`'s output.
        kind: ``"depth"`` (``POST /v1/plan``) or ``"points"`` (``POST /v1/plan/points``).
        settings: the point and pixel limits.
        z_range: the planner's depth window (metres), for the early back-projection check.
        min_points: the planner's minimum number of object points.

    Returns:
        A :class:`PlanRequest`; the single-object observation has its object points back-projected and
        checked already (cached for the planner).

    Raises:
        BadInput: unknown or missing fields, wrong types or shapes, NaN / inf where they are not allowed,
            an empty mask, too few points, ids that are not in the label map (the planner's own messages).
        TooLarge: more points or pixels than the limits.
    """
    allowed = DEPTH_FIELDS if kind == "depth" else POINT_FIELDS
    unknown = sorted(set(fields) - set(allowed))
    if unknown:
        endpoint = "POST /v1/plan" if kind == "depth" else "POST /v1/plan/points"
        raise BadInput(f"{unknown[0]}: unknown field of {endpoint} (expected: {', '.join(allowed)})")
    main, what = ("depth", "the depth image") if kind == "depth" else ("points", "the object points")
    if main not in fields:
        raise BadInput(f"{main}: missing ({what})")
    try:
        return _build(fields, kind, settings, z_range, min_points)
    except ServiceError:
        raise
    except ValueError as exc:  # the package's own input checks (InputError included) name the argument
        raise BadInput(str(exc)) from None


def _build(fields: Mapping[str, Any], kind: str, settings: ServiceSettings,
           z_range: tuple[float, float] | None, min_points: int) -> PlanRequest:
    from pcfgrasp.inference.readers import read_intrinsics

    get = fields.get
    common: dict[str, Any] = {}
    if get("T_robot_camera") is not None:
        common["T_robot_camera"] = _array(get("T_robot_camera"), "T_robot_camera", "iuf").astype(np.float64)
    if get("scene_points") is not None:
        common["scene_points"] = _limit_points(_array(get("scene_points"), "scene_points", "iuf"),
                                               "scene_points", settings)
    segment_id = None if get("segment_id") is None else _label(get("segment_id"), "segment_id")
    ids_given = "object_ids" in fields
    object_ids = _object_ids(get("object_ids")) if ids_given else None

    if kind == "depth":
        depth = _limit_pixels(_array(get("depth"), "depth"), "depth", settings)
        if "K" not in fields:
            raise BadInput("K: missing (the (3, 3) camera matrix, or fx fy cx cy)")
        K_value = get("K")
        if isinstance(K_value, Mapping):
            K, size = read_intrinsics(K_value, "K")
        else:
            K_arr = _array(K_value, "K", "iuf").astype(np.float64)
            K, size = read_intrinsics(K_arr.reshape(3, 3) if K_arr.size == 9 else K_arr, "K")
        if size is not None and depth.ndim == 2 and size != depth.shape:
            raise BadInput(f"K: image size (height, width) {size} does not match the depth image "
                           f"{depth.shape}")
        mask = None if get("mask") is None else _limit_pixels(_array(get("mask"), "mask"), "mask", settings)
        segmap = None if get("segmap") is None else _limit_pixels(_array(get("segmap"), "segmap", "iu"),
                                                                   "segmap", settings)
        scale = get("depth_scale")
        if scale is not None:
            scale = _scalar(scale, "depth_scale")
            if isinstance(scale, bool) or not isinstance(scale, (int, float)):
                raise BadInput(f"depth_scale: expected metres per depth unit (a number), got {scale!r}")
        labels, labels_name = segmap, "segmap"
        scene = ids_given or (segmap is not None and segment_id is None)
        if scene and mask is not None:
            raise BadInput("mask: scene mode (object_ids, or a segmap without segment_id) takes a segmap, "
                           "not a mask")
        obs = Observation(depth=depth, K=K, mask=mask, segmap=segmap,
                          segment_id=None if scene else segment_id, depth_scale=scale,
                          source="POST /v1/plan", **common)
    else:
        points = _limit_points(_array(get("points"), "points", "iuf"), "points", settings)
        labels = None if get("point_labels") is None else _array(get("point_labels"), "point_labels", "iu")
        labels_name = "point_labels"
        scene = ids_given or (labels is not None and segment_id is None)
        obs = Observation(points=points, point_labels=labels, segment_id=None if scene else segment_id,
                          source="POST /v1/plan/points", **common)
    if not scene:
        obs.object_points(z_range, min_points)  # unit, whole-scene and size checks; cached for the planner
        return PlanRequest(obs)
    if segment_id is not None:
        raise BadInput("segment_id: scene mode (object_ids) plans every object; drop segment_id")
    if labels is None:
        raise BadInput(f"object_ids: scene mode needs a label map ({labels_name})")
    present = obs.object_ids()
    wanted = present if object_ids is None else object_ids
    missing = sorted(set(wanted) - set(present))
    if missing or not wanted:
        raise BadInput(f"object_ids: {missing or 'no object'} not among the {labels_name}'s objects "
                       f"{present} (labels > 0)")
    return PlanRequest(obs, scene=True, object_ids=wanted)
