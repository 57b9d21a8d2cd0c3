"""Pinhole depth cameras: intrinsics presets, depth back-projection and projection.

Camera frame: OpenCV convention, x right, y down, z forward (optical axis), metres. A pixel (u, v) is
column u, row v; pixel centres are at integer coordinates (the convention of OpenCV, Contact-GraspNet and
the RealSense SDK intrinsics).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth camera.

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels.
        width, height: image size in pixels.
        name: a label for logs and files.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    name: str = "custom"

    def __post_init__(self) -> None:
        for key in ("fx", "fy"):
            v = getattr(self, key)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{key}: expected a positive focal length in pixels, got {v}")
        for key in ("cx", "cy"):
            if not np.isfinite(getattr(self, key)):
                raise ValueError(f"{key}: expected a finite principal point, got {getattr(self, key)}")
        for key in ("width", "height"):
            v = getattr(self, key)
            if int(v) != v or v <= 0:
                raise ValueError(f"{key}: expected a positive integer image size, got {v}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as (height, width)."""
        return (int(self.height), int(self.width))

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int, name: str = "custom") -> Intrinsics:
        """Build from a (3, 3) camera matrix and the image size in pixels."""
        K = check_K(K)
        return cls(
            float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height), name
        )

    def to_dict(self) -> dict:
        """A JSON-serialisable dictionary (round-trips through ``Intrinsics(**d)``)."""
        return asdict(self)


#: Intel RealSense D435 depth at 640x480: the intrinsics used by Contact-GraspNet's renderer and PCF-Grasp.
REALSENSE_D435 = Intrinsics(
    fx=616.36529541,
    fy=616.20294189,
    cx=310.25881958,
    cy=236.59980774,
    width=640,
    height=480,
    name="realsense_d435",
)
#: Azure Kinect colour camera at 1280x720. These are the nominal values implied by the published
#: 90 x 59 degree field of view (fx = 640 / tan 45 deg, fy = 360 / tan 29.5 deg) with the principal point at
#: the image centre; real devices differ by a few pixels, so pass your device's factory calibration for
#: real data.
AZURE_KINECT = Intrinsics(
    fx=640.0,
    fy=float(360.0 / np.tan(np.radians(29.5))),
    cx=639.5,
    cy=359.5,
    width=1280,
    height=720,
    name="azure_kinect_720p",
)

PRESETS: dict[str, Intrinsics] = {i.name: i for i in (REALSENSE_D435, AZURE_KINECT)}


def check_K(K: object, name: str = "K") -> np.ndarray:
    """Return ``K`` as a (3, 3) float64 camera matrix, or raise ValueError naming ``name``."""
    try:
        arr = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a 3x3 camera matrix of numbers") from exc
    if arr.shape != (3, 3):
        raise ValueError(f"{name}: expected a 3x3 camera matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: camera matrix contains NaN or inf")
    if arr[0, 0] <= 0 or arr[1, 1] <= 0:
        raise ValueError(
            f"{name}: focal lengths K[0,0] and K[1,1] must be positive, got {arr[0, 0]}, {arr[1, 1]}"
        )
    if not np.allclose(arr[2], (0.0, 0.0, 1.0), atol=1e-9):
        hint = " (a transposed K? cx, cy belong in the last column)" if np.any(arr[2, :2] != 0) else ""
        raise ValueError(f"{name}: the last row of a camera matrix is (0, 0, 1), got {arr[2].tolist()}{hint}")
    return arr


def depth_to_points(
    depth: np.ndarray,
    K: np.ndarray | Intrinsics,
    mask: np.ndarray | None = None,
    z_range: tuple[float, float] | None = None,
    depth_scale: float = 1.0,
    return_pixels: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Back-project a depth image to 3-D points in the camera frame (OpenCV pinhole model).

    ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy`` for every pixel with a valid depth inside the mask.

    Args:
        depth: (H, W) depth image; ``z = depth * depth_scale`` metres (use ``depth_scale=0.001`` for a
            uint16 image in millimetres). 0, NaN and inf are invalid and dropped.
        K: (3, 3) camera matrix or :class:`Intrinsics`.
        mask: optional (H, W) boolean (or 0/1) mask of the pixels to keep.
        z_range: optional (z_min, z_max) in metres; points outside are dropped.
        depth_scale: positive factor from depth units to metres.
        return_pixels: also return the (N, 2) integer (u, v) pixel of every point.

    Returns:
        (N, 3) float32 points in metres, camera frame, in row-major pixel order; with ``return_pixels``
        also (N, 2) int64 (u, v).

    Raises:
        ValueError: depth not 2-D, K not 3x3, mask shape different from depth's, a non-positive depth
            scale, a bad z range, or no valid point left (the message names the argument).
    """
    Km = K.K if isinstance(K, Intrinsics) else check_K(K)
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {depth.shape}")
    if depth.dtype.kind not in "fiub":
        raise ValueError(f"depth: expected a numeric image, got dtype {depth.dtype}")
    if not np.isfinite(depth_scale) or depth_scale <= 0:
        raise ValueError(f"depth_scale: expected a positive number, got {depth_scale}")
    u0 = v0 = 0
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != depth.shape:
            raise ValueError(f"mask: expected the depth image's shape {depth.shape}, got {mask.shape}")
        mask = mask.astype(bool, copy=False)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if rows.size == 0:
            raise ValueError("mask: the mask is empty (no pixel selected)")
        # only the mask's bounding box is back-projected (a small object in a 1280 x 720 frame: ~1 %)
        v0, u0 = int(rows[0]), int(cols[0])
        depth = depth[v0 : rows[-1] + 1, u0 : cols[-1] + 1]
        mask = mask[v0 : rows[-1] + 1, u0 : cols[-1] + 1]
    z = depth.astype(np.float64) * float(depth_scale)
    valid = np.isfinite(z) & (z > 0)
    if mask is not None:
        valid &= mask
    if z_range is not None:
        lo, hi = (float(v) for v in z_range)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo >= hi or hi <= 0:
            raise ValueError(f"z_range: expected (z_min, z_max) with 0 <= z_min < z_max, got {z_range}")
        valid &= (z >= lo) & (z <= hi)
    v, u = np.nonzero(valid)
    if u.size == 0:
        raise ValueError("depth: no valid depth value left (all 0, NaN, inf, masked out or outside z_range)")
    zz = z[v, u]
    u, v = u + u0, v + v0
    pts = np.stack([(u - Km[0, 2]) * zz / Km[0, 0], (v - Km[1, 2]) * zz / Km[1, 1], zz], axis=1)
    pts = pts.astype(np.float32)
    if return_pixels:
        return pts, np.stack([u, v], axis=1).astype(np.int64)
    return pts


def points_to_pixels(points: np.ndarray, K: np.ndarray | Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixel coordinates.

    Args:
        points: (N, 3) points in metres, camera frame; z must be positive for a meaningful pixel.
        K: (3, 3) camera matrix or :class:`Intrinsics`.

    Returns:
        ``(uv, z)``: (N, 2) float64 sub-pixel coordinates (u column, v row) and (N,) depths in metres.
        Points with z <= 0 get NaN pixels.
    """
    Km = K.K if isinstance(K, Intrinsics) else check_K(K)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {p.shape}")
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > 0, Km[0, 0] * p[:, 0] / z + Km[0, 2], np.nan)
        v = np.where(z > 0, Km[1, 1] * p[:, 1] / z + Km[1, 2], np.nan)
    return np.stack([u, v], axis=1), z


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose of an OpenCV camera at ``eye`` looking at ``target``.

    Args:
        eye: (3,) camera position in the world frame, metres.
        target: (3,) point the optical axis (+z) passes through.
        up: (3,) world direction that should appear up in the image (image -y); must not be parallel to
            the viewing direction.

    Returns:
        (4, 4) ``T_world_camera``.
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    z = target - eye
    n = np.linalg.norm(z)
    if n < 1e-12:
        raise ValueError("target: must differ from eye")
    z /= n
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up: must not be parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T
