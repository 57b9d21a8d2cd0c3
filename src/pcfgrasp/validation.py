"""Argument checks shared by the whole package: numbers, choices, point clouds, poses and transforms.

Each check returns the value converted to the type the caller works with (``int``, ``float``, a float64
NumPy array) or raises :class:`ValueError` whose message starts with the argument's name and says what
was expected, e.g. ``"max_grasps: expected a positive integer, got 0"``. Tensors are accepted wherever
arrays are (moved to the CPU first). The tensor checks of the point-cloud operators are in
:mod:`pcfgrasp.ops._validate`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "as_array",
    "check_bool",
    "check_choice",
    "check_cloud",
    "check_direction",
    "check_int",
    "check_number",
    "check_numbers",
    "check_pair",
    "check_points",
    "check_poses",
    "check_rigid",
    "check_vector",
]

# ------------------------------------------------------------------------------------------------ scalars


def check_bool(value: object, name: str) -> bool:
    """``value`` if it is ``True`` or ``False`` (not merely truthy)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return value


def check_int(value: object, name: str, minimum: int = 1, *, allow_none: bool = False) -> int | None:
    """``value`` as an ``int`` >= ``minimum`` (booleans are rejected).

    The message says "a positive integer" for ``minimum`` 1, "a non-negative integer" for 0 and "an
    integer >= minimum" otherwise (", or None" appended with ``allow_none``).
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {1: "a positive integer", 0: "a non-negative integer"}.get(minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name}: expected {what}{' or None' if allow_none else ''}, got {value!r}")
    return int(value)


def check_number(
    value: object,
    name: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    what: str = "a number",
    *,
    open_lo: bool = False,
) -> float:
    """``value`` as a finite ``float`` in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``); booleans rejected.

    ``what`` is the expectation the message states (e.g. ``"a non-negative distance in metres"``).
    """
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {what}, got {value!r}") from exc
    if not (math.isfinite(v) and lo <= v <= hi) or (open_lo and v <= lo):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


def check_numbers(
    value: object,
    name: str,
    lo: float,
    hi: float,
    what: str,
    *,
    open_lo: bool = False,
    open_hi: bool = False,
) -> tuple[float, ...]:
    """A non-empty sequence of distinct finite numbers in ``[lo, hi]`` (ends excluded as asked), as floats."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list, np.ndarray)):
        raise ValueError(f"{name}: expected a non-empty sequence of {what}, got {value!r}")
    out = tuple(check_number(v, name, lo, hi, f"a sequence of {what}") for v in value)
    if not out:
        raise ValueError(f"{name}: expected a non-empty sequence of {what}, got {value!r}")
    if (open_lo and min(out) <= lo) or (open_hi and max(out) >= hi):
        raise ValueError(f"{name}: expected a sequence of {what}, got {value!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: expected distinct values, got {value!r}")
    return out


def check_pair(value: object, name: str) -> tuple[float, float]:
    """``value`` as a finite ``(min, max)`` pair of floats with ``min <= max``."""
    try:
        a, b = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected (min, max), got {value!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b)) or a > b:
        raise ValueError(f"{name}: expected finite (min, max) with min <= max, got {value!r}")
    return a, b


def check_choice(value: Any, name: str, choices: Sequence[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(map(str, choices))}, got {value!r}")
    return value


# ------------------------------------------------------------------------------------------------- arrays


def as_array(x: object, name: str, kinds: str = "fiub") -> np.ndarray:
    """``x`` (array-like or tensor) as a float64 NumPy array; its dtype kind must be one of ``kinds``."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch tensor (torch is not imported here)
        x = x.detach().cpu().numpy()  # type: ignore[union-attr]
    try:
        arr = np.asarray(x)
    except Exception as exc:
        raise ValueError(f"{name}: expected an array of numbers") from exc
    if arr.dtype.kind not in kinds:
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def check_vector(x: object, name: str, m: int) -> np.ndarray:
    """``x`` as a finite (m,) float64 vector."""
    arr = as_array(x, name)
    if arr.shape != (m,):
        raise ValueError(f"{name}: expected shape ({m},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def check_direction(x: object, name: str) -> np.ndarray:
    """``x`` as a finite, non-zero (3,) vector, normalised to unit length."""
    v = as_array(x, name, "fiu")
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name}: expected a finite (3,) direction, got shape {v.shape}")
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ValueError(f"{name}: expected a non-zero direction")
    return v / norm


def check_cloud(x: object, name: str, allow_empty: bool = True) -> np.ndarray:
    """``x`` as a finite (P, 3) float64 point cloud (P = 0 allowed unless ``allow_empty`` is False)."""
    arr = as_array(x, name, "fiu")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (P, 3), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    if not allow_empty and len(arr) == 0:
        raise ValueError(f"{name}: expected at least one point")
    return arr


def check_points(points: object, name: str = "points", min_points: int = 1) -> np.ndarray:
    """``points`` as an (N, 3) float64 array of at least ``min_points`` finite points.

    Unlike :func:`check_cloud` the messages count the non-finite points and say to drop them, as befits
    a user's object cloud.
    """
    if hasattr(points, "detach") and hasattr(points, "cpu"):
        points = points.detach().cpu().numpy()  # type: ignore[union-attr]
    try:
        arr = np.asarray(points)
    except Exception as exc:
        raise ValueError(f"{name}: expected an (N, 3) array of numbers") from exc
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected a numeric (N, 3) array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        raise ValueError(
            f"{name}: {int((~finite).sum())} of {len(arr)} points contain NaN or inf; drop them first"
        )
    if len(arr) < min_points:
        raise ValueError(f"{name}: expected at least {min_points} valid points, got {len(arr)}")
    return arr


def check_poses(poses: object, name: str = "poses") -> np.ndarray:
    """``poses`` as an (M, 4, 4) float64 array of finite transforms."""
    arr = as_array(poses, name)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected shape (M, 4, 4), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def check_rigid(T: object, name: str, tol: float = 1e-4) -> np.ndarray:
    """``T`` as a (4, 4) float64 rigid transform: orthonormal rotation with det +1, last row [0, 0, 0, 1]."""
    arr = as_array(T, name)
    if arr.shape != (4, 4):
        raise ValueError(f"{name}: expected a (4, 4) transform, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    R = arr[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > tol or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: the rotation part is not a rotation matrix (R^T R != I or det < 0)")
    if np.abs(arr[3] - [0, 0, 0, 1]).max() > tol:
        raise ValueError(f"{name}: the last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    return arr
