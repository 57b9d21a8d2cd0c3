"""The planners' one input record: what a camera saw of the target object, and where the camera was.

An :class:`Observation` is either the target object's points or a depth image with its camera matrix and
the target's pixels (a boolean mask, or a segmentation map and the target's label), with the optional
camera pose in the robot base frame and an optional collision scene. The planners
(:class:`pcfgrasp.inference.planner.GraspPlanner`, :class:`pcfgrasp.inference.baseline.AntipodalPlanner`),
the file reader :func:`pcfgrasp.inference.readers.load_input`, the demo and the simulated robot cell all
produce or consume it.

Frames and units: points and depth are in the OpenCV camera frame of the view (x right, y down, z
forward), metres (depth values are metres times ``1 / depth_scale``); ``T_robot_camera`` maps camera to
robot base coordinates, ``p_r = R p_c + t``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.camera import Intrinsics, check_K, depth_to_points
from pcfgrasp.validation import check_cloud, check_number, check_rigid

__all__ = ["DEPTH_RANGE", "MAX_OBJECT_SIZE", "Observation"]

#: A target's median distance from the camera must lie in this range (metres): outside it, the units are
#: almost surely wrong (millimetres read as metres puts a tabletop object 500-1000 m away).
DEPTH_RANGE: tuple[float, float] = (0.1, 5.0)
#: An "object" larger than this (metres) along all three axes is a whole scene (robust 2-98 % extents).
MAX_OBJECT_SIZE: float = 0.5


def _robust_extent(points: np.ndarray) -> np.ndarray:
    """(3,) 2nd-98th percentile extents of an (N, 3) cloud (a few stray points do not count)."""
    lo, hi = np.percentile(np.asarray(points, dtype=np.float64), [2.0, 98.0], axis=0)
    return hi - lo


@dataclass(frozen=True, eq=False)
class Observation:
    """One view of a target object (validated on construction; see the module docstring).

    Give either ``points`` (+ ``point_labels`` [+ ``segment_id``]) or ``depth`` + ``K`` (+ ``mask``, or
    ``segmap`` [+ ``segment_id``]). A whole scene with several objects is a ``segmap`` (or ``point_labels``)
    with labels ``> 0`` for the objects (0 the background, negative nothing): :meth:`object_ids` lists them,
    ``obs.replace(segment_id=k)`` picks one, and ``GraspPlanner.plan_scene`` plans them all.

    Attributes:
        points: (N, 3) numeric object points in metres, camera frame, or ``None`` for depth input; with
            ``point_labels`` the points of a whole scene.
        point_labels: (N,) integer label per point (scene point clouds): the target is ``segment_id``
            (optional when a single label is > 0); every point is part of the collision scene.
        depth: (H, W) numeric depth image, metres times ``1 / depth_scale``; 0 / NaN / inf are invalid.
        K: (3, 3) camera matrix (an :class:`~pcfgrasp.camera.Intrinsics` is converted), with ``depth``.
        mask: (H, W) boolean (or 0/1) mask of the target's pixels; ``None`` with no ``segmap``: every
            valid pixel is the object.
        segmap: (H, W) integer segmentation labels (instead of ``mask``); the target is ``segment_id``,
            which may be left out when the map has a single non-zero label.
        segment_id: the target's label in ``segmap``.
        depth_scale: factor from depth units to metres (0.001 for millimetres). ``None`` (the default)
            takes float depth as metres and refuses integer depth: a uint16 image has no unit of its own
            (millimetres for most RGB-D cameras, 0.1 mm or 0.25 mm on some), so it must be stated; the
            file readers apply the same rule.
        T_robot_camera: (4, 4) camera pose in the robot base frame (float64), or ``None``.
        scene_points: (P, 3) float64 camera-frame scene cloud for collision checks, or ``None`` (the
            planners then use every valid depth pixel, or the object points for point input).
        rgb: (H, W, 3) uint8 colour image, carried along, not used by the planners.
        source: where it came from (a file path, ``"cell"``, ``"demo"``), for reports.
        n_source_points: for point input read from a file, the number of finite points the file held
            before a reader subsampled it (``None`` otherwise).
        meta: free-form facts of the producer (e.g. visible pixels per object in the robot cell).
    """

    points: np.ndarray | None = None
    point_labels: np.ndarray | None = None
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    mask: np.ndarray | None = None
    segmap: np.ndarray | None = None
    segment_id: int | None = None
    depth_scale: float | None = None
    T_robot_camera: np.ndarray | None = None
    scene_points: np.ndarray | None = None
    rgb: np.ndarray | None = None
    source: str | Path | None = None
    n_source_points: int | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    _cache: dict[Any, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        if self.points is not None:
            if any(v is not None for v in (self.depth, self.K, self.mask, self.segmap)):
                raise ValueError("points: give either points or depth + K + mask/segmap, not both")
            if self.segment_id is not None and self.point_labels is None:
                raise ValueError("segment_id: needs a segmap (or point_labels with points)")
            pts = self.points
            if hasattr(pts, "detach") and hasattr(pts, "cpu"):
                pts = pts.detach().cpu().numpy()
            arr = np.asarray(pts)
            if arr.dtype.kind not in "fiu":
                raise ValueError(f"points: expected a numeric (N, 3) array, got dtype {arr.dtype}")
            if arr.ndim != 2 or arr.shape[1] != 3:
                raise ValueError(f"points: expected shape (N, 3), got {arr.shape}")
            put(self, "points", arr)
            if self.point_labels is not None:
                lab = np.asarray(self.point_labels)
                if lab.shape != (len(arr),) or lab.dtype.kind not in "iu":
                    raise ValueError(
                        f"point_labels: expected ({len(arr)},) integer labels, got shape {lab.shape} "
                        f"dtype {lab.dtype}"
                    )
                put(self, "point_labels", lab)
            self._check_segment_id()
        else:
            if self.point_labels is not None:
                raise ValueError("point_labels: only with points (depth input takes a segmap)")
            self._check_image()
        if self.depth_scale is None:
            if self.depth is not None and np.asarray(self.depth).dtype.kind in "iub":
                raise ValueError(
                    f"depth_scale: integer depth ({np.asarray(self.depth).dtype}) needs its unit: pass "
                    "depth_scale in metres per unit (0.001 for millimetres, the exact value is the camera's "
                    "depth scale); float depth is taken as metres"
                )
            put(self, "depth_scale", 1.0)
        put(self, "depth_scale", check_number(self.depth_scale, "depth_scale", 0.0, what="a positive number",
                                              open_lo=True))
        if self.T_robot_camera is not None:
            put(self, "T_robot_camera", check_rigid(self.T_robot_camera, "T_robot_camera"))
        if self.scene_points is not None:
            scene = np.asarray(self.scene_points)
            if scene.dtype.kind not in "fiu" or scene.ndim != 2 or scene.shape[1] != 3:
                raise ValueError(f"scene_points: expected a numeric (P, 3) array, got shape {scene.shape}")
            put(self, "scene_points", check_cloud(scene, "scene_points"))

    def _check_image(self) -> None:
        put = object.__setattr__
        if self.depth is None:
            raise ValueError("points: give an object point cloud (N, 3) or depth (H, W) with K and a mask")
        if self.K is None:
            raise ValueError("K: the camera matrix (3, 3) is required with depth")
        put(self, "K", self.K.K if isinstance(self.K, Intrinsics) else check_K(self.K, "K"))
        d = np.asarray(self.depth)
        if d.ndim != 2 or d.dtype.kind not in "fiub":
            raise ValueError(f"depth: expected an (H, W) numeric image, got shape {d.shape} dtype {d.dtype}")
        cx, cy = float(self.K[0, 2]), float(self.K[1, 2])
        if not (0 <= cx <= d.shape[1] and 0 <= cy <= d.shape[0]):
            raise ValueError(
                f"K: the principal point ({cx:g}, {cy:g}) lies outside the {d.shape[1]} x {d.shape[0]} depth "
                "image; is K for this image size (and not transposed)?"
            )
        put(self, "depth", d)
        if self.mask is not None and self.segmap is not None:
            raise ValueError("mask: give either mask or segmap + segment_id, not both")
        if self.segmap is not None:
            seg = np.asarray(self.segmap)
            if seg.shape != d.shape:
                raise ValueError(f"segmap: shape {seg.shape} differs from the depth image shape {d.shape}")
            put(self, "segmap", seg)
            self._check_segment_id()
        elif self.segment_id is not None:
            raise ValueError("segment_id: needs a segmap")
        elif self.mask is not None:
            m = np.asarray(self.mask)
            if m.shape != d.shape:
                raise ValueError(f"mask: shape {m.shape} differs from the depth image shape {d.shape}")
            if m.dtype.kind not in "biu":
                raise ValueError(f"mask: expected a boolean or 0/1 mask, got dtype {m.dtype}")
            put(self, "mask", m.astype(bool))

    # -- views of the record

    def _check_segment_id(self) -> None:
        sid = self.segment_id
        if sid is not None and (isinstance(sid, bool) or not isinstance(sid, (int, np.integer))):
            raise ValueError(f"segment_id: expected an integer label, got {sid!r}")

    def object_ids(self) -> list[int]:
        """The object labels (> 0) of the ``segmap`` or ``point_labels``, ascending; ``[]`` without."""
        labels = self.segmap if self.segmap is not None else self.point_labels
        if labels is None:
            return []
        return [int(v) for v in np.unique(labels[labels > 0])]

    @property
    def kind(self) -> str:
        """``"points"`` or ``"depth"``."""
        return "points" if self.points is not None else "depth"

    def replace(self, **changes: Any) -> Observation:
        """A copy with some fields changed (validated again), e.g. ``obs.replace(segment_id=3)``."""
        return dataclasses.replace(self, _cache={}, **changes)

    def target_mask(self) -> np.ndarray | None:
        """(H, W) bool mask of the target's pixels (``None``: every valid pixel; ``None`` for points).

        Raises:
            ValueError: a segmap with several labels and no ``segment_id``, or a label not in the map.
        """
        if self.points is not None:
            return None
        if self.segmap is None:
            return self.mask
        return self._select(self.segmap, "segmap")

    def _select(self, seg: np.ndarray, what: str) -> np.ndarray:
        sid = self.segment_id
        if sid is None:
            labels = np.unique(seg[seg != 0])
            if len(labels) != 1:
                raise ValueError(f"segment_id: the {what} has labels {labels.tolist()}; pass the target's id")
            sid = int(labels[0])
        m = seg == sid
        if not m.any():
            raise ValueError(f"segment_id: label {sid} does not occur in the {what}")
        return m

    def object_points(self, z_range: tuple[float, float] | None = None, min_points: int = 1) -> np.ndarray:
        """(N, 3) object points in the camera frame, metres.

        Point input comes back as it is (numeric, not yet checked for NaN); depth input is the
        back-projection of the target's valid pixels (float32, :func:`pcfgrasp.camera.depth_to_points`)
        with depths in ``z_range`` metres. Computed once per ``(z_range, min_points)``.

        Raises:
            ValueError: fewer than ``min_points`` valid object pixels (depth input), an empty mask, ...
        """
        if self.points is not None:
            if "plausible" not in self._cache:
                pts = self.points
                if self.point_labels is not None:
                    pts = pts[self._select(self.point_labels, "point_labels")]
                self._check_points(pts)
                self._cache["plausible"] = pts
            return self._cache["plausible"]
        key = ("object", None if z_range is None else tuple(z_range), int(min_points))
        if key not in self._cache:
            assert self.depth is not None and self.K is not None
            target = self.target_mask()
            self._check_depth_scale(target)
            pts = depth_to_points(self.depth, self.K, mask=target, z_range=z_range,
                                  depth_scale=self.depth_scale)
            if len(pts) < min_points:
                raise ValueError(
                    f"depth: only {len(pts)} valid object points (need {min_points}); check the mask, the "
                    f"depth units (depth_scale={self.depth_scale}) and z_range={z_range}"
                )
            if target is None:
                span = _robust_extent(pts)
                if np.all(span > MAX_OBJECT_SIZE):
                    raise ValueError(
                        "mask: without a mask every valid depth pixel is the object, and these span "
                        f"{span[0]:.2f} x {span[1]:.2f} x {span[2]:.2f} m (more than {MAX_OBJECT_SIZE} m "
                        "every way: a whole scene); pass the target's mask (or segmap + segment_id)"
                    )
            self._cache[key] = pts
        return self._cache[key]

    # -- plausibility: the checks that catch wrong units and whole scenes passed as one object

    def _check_depth_scale(self, target: np.ndarray | None) -> None:
        assert self.depth is not None
        d = self.depth if target is None else self.depth[target]
        z = d[np.isfinite(d) & (d > 0)] if d.dtype.kind == "f" else d[d > 0]
        if len(z) == 0:
            return  # "no valid points" is reported by the caller, with its counts
        med = float(np.median(z)) * float(self.depth_scale)
        if not DEPTH_RANGE[0] <= med <= DEPTH_RANGE[1]:
            raise ValueError(
                f"depth_scale: the object's median depth is {med:.4g} m with "
                f"depth_scale={self.depth_scale:g} (expected {DEPTH_RANGE[0]:g}-{DEPTH_RANGE[1]:g} m from "
                "the camera); depth in millimetres needs depth_scale=0.001, depth in metres depth_scale=1"
            )

    @staticmethod
    def _check_points(points: np.ndarray) -> None:
        pts = points[np.all(np.isfinite(points), axis=1)] if points.dtype.kind == "f" else points
        if len(pts) == 0:
            return  # reported by the planners' own checks (NaN / inf, too few points)
        med = float(np.median(pts[:, 2]))
        if not DEPTH_RANGE[0] <= med <= DEPTH_RANGE[1]:
            hint = " (in millimetres? divide by 1000)" if med > DEPTH_RANGE[1] else ""
            raise ValueError(
                f"points: the object's median depth (z, camera frame) is {med:.4g} m, expected "
                f"{DEPTH_RANGE[0]:g}-{DEPTH_RANGE[1]:g} m in front of the camera{hint}; points must be "
                "metres in the camera frame (x right, y down, z forward)"
            )
        span = _robust_extent(pts)
        if np.all(span > MAX_OBJECT_SIZE):
            raise ValueError(
                f"points: the cloud spans {span[0]:.2f} x {span[1]:.2f} x {span[2]:.2f} m (more than "
                f"{MAX_OBJECT_SIZE} m every way: a whole scene?); pass one object's points, or depth + K "
                "with the target's mask"
            )

    def scene_cloud(
        self,
        z_range: tuple[float, float] | None = None,
        around: np.ndarray | None = None,
        radius: float | None = None,
        max_points: int | None = None,
    ) -> np.ndarray | None:
        """(P, 3) camera-frame collision scene: ``scene_points`` if given, else every valid depth pixel in
        ``z_range`` (float32), else ``None`` (point input without a scene).

        Args:
            z_range: depth window in metres (depth input).
            around: (N, 3) points (e.g. the object's) ...
            radius: ... with only the scene within ``radius`` metres of their axis-aligned bounding box
                kept (what a hand grasping them can touch). For depth input only the image window that box
                can project into is back-projected: on a 1280 x 720 frame a tabletop object's window is a
                small part of the image.
            max_points: for depth input, back-project only every ``s``-th pixel row and column, with ``s``
                the largest stride that leaves at least twice this many pixels in the window (a regular
                grid: the planners' collision filter reduces the scene to a random subset of
                ``collision_max_points`` anyway, and a grid is the cheaper and more even way there).
        """
        box = None
        if around is not None:
            if radius is None:
                raise ValueError("radius: needed with around")
            pts = np.asarray(around, dtype=np.float64)
            box = (pts.min(axis=0) - float(radius), pts.max(axis=0) + float(radius))
        if self.scene_points is not None or self.point_labels is not None:
            scene = self.scene_points if self.scene_points is not None else self.points
            if box is None:
                return scene
            return scene[np.all((scene >= box[0]) & (scene <= box[1]), axis=1)]
        if self.points is not None:
            return None
        key = ("scene", None if z_range is None else tuple(z_range),
               None if box is None else tuple(np.round(np.concatenate(box), 9)), max_points)
        if key not in self._cache:
            self._cache[key] = self._backproject_scene(z_range, box, max_points)
        return self._cache[key]

    def _backproject_scene(
        self, z_range: tuple[float, float] | None, box: tuple | None, max_points: int | None
    ) -> np.ndarray:
        assert self.depth is not None and self.K is not None
        if box is None:
            return _grid_points(self.depth, self.K, z_range, self.depth_scale, max_points)
        lo, hi = box
        z_lo = max(float(lo[2]), 1e-3 if z_range is None else max(float(z_range[0]), 1e-3))
        z_hi = float(hi[2]) if z_range is None else min(float(hi[2]), float(z_range[1]))
        empty = np.zeros((0, 3), dtype=np.float32)
        if z_hi <= z_lo:
            return empty
        K = self.K
        # x / z and y / z over the box are extreme at its corners: the pixel window it can project into
        xs = np.array([lo[0], hi[0]])[:, None] / np.array([z_lo, z_hi])[None]
        ys = np.array([lo[1], hi[1]])[:, None] / np.array([z_lo, z_hi])[None]
        H, W = self.depth.shape
        u0 = int(np.clip(np.floor(K[0, 0] * xs.min() + K[0, 2]), 0, W))
        u1 = int(np.clip(np.ceil(K[0, 0] * xs.max() + K[0, 2]) + 1, 0, W))
        v0 = int(np.clip(np.floor(K[1, 1] * ys.min() + K[1, 2]), 0, H))
        v1 = int(np.clip(np.ceil(K[1, 1] * ys.max() + K[1, 2]) + 1, 0, H))
        window = self.depth[v0:v1, u0:u1]
        if window.size == 0:
            return empty
        Kw = K.copy()
        Kw[0, 2] -= u0
        Kw[1, 2] -= v0
        # a hair wider in depth: the exact (float32) box test below decides, as on the whole frame
        pts = _grid_points(window, Kw, (z_lo - 1e-4, z_hi + 1e-4), self.depth_scale, max_points)
        if z_range is not None:
            pts = pts[(pts[:, 2] >= z_range[0]) & (pts[:, 2] <= z_range[1])]
        return pts[np.all((pts >= lo) & (pts <= hi), axis=1)]


def _grid_points(
    depth: np.ndarray,
    K: np.ndarray,
    z_range: tuple[float, float] | None,
    scale: float,
    max_points: int | None,
) -> np.ndarray:
    """Back-projection of every ``s``-th pixel (see :meth:`Observation.scene_cloud`); (0, 3) when none."""
    s = 1 if max_points is None else max(1, int(np.sqrt(depth.size / (2.0 * max_points))))
    if s > 1:
        depth = depth[::s, ::s]
        K = K.copy()
        K[:2] /= s  # pixel (i, j) of the grid is pixel (s i, s j) of the image
        K[2] = (0.0, 0.0, 1.0)
    try:
        return depth_to_points(depth, K, None, z_range=z_range, depth_scale=scale)
    except ValueError:  # nothing valid
        return np.zeros((0, 3), dtype=np.float32)
