"""The grasp planner: object points (or depth + K + mask) in, ranked Panda grasps out.

:class:`GraspPlanner` wires the pieces of :mod:`pcfgrasp.inference` around one loaded network
(METHOD.md sections 1 and 4):

1. **Pre-processing** (:mod:`~pcfgrasp.inference.preprocess`): back-project the masked depth pixels
   (OpenCV pinhole, ``z_range``), subsample huge clouds, remove sparse outliers, farthest point sampling
   of 1024 points, centre them on their mean.
2. **Network** (:class:`~pcfgrasp.models.GraspNet`, prepared once with
   :func:`~pcfgrasp.models.prepare_for_inference`): frozen PCN completion, PCF-Layer, PointNet++
   backbone, four heads, decoding into one gripper pose per input point, all in the centred frame.
3. **Post-processing**: poses back to the camera frame; the paper's score filter (ScF, with a
   camera-to-robot transform); Contact-GraspNet's spread-out top-k (farthest point sampling over grasps
   above a score threshold, then the best remaining) with a hard limit; optional closing (observed object
   points between the open fingers), collision (scene points in the open hand or its approach path) and
   reachability (Panda IK of pre-grasp and grasp) filters.

The expensive filters (closing, collision, IK) run lazily: only the grasps the selection picks are checked; a
rejected grasp is removed and the selection re-run over the rest, until the selected set passes, the
candidates run out, or ``PlannerConfig.max_filter_checks`` grasps have been checked.

Frames: ``camera`` is the OpenCV camera frame of the input (x right, y down, z forward); ``robot`` the
robot base frame, reached with ``T_robot_camera`` (the camera pose in the robot frame: ``p_r = R p_c +
t``). Gripper frame: ACRONYM Panda (origin at the hand base, +z approach, +x closing). Units: metres.

Weights (:meth:`GraspPlanner.from_pretrained`): package data, flat files in ``pcfgrasp/weights/``
(the package-data globs ``weights/*.safetensors`` and ``weights/*.json``)::

    weights/<name>_grasp.safetensors        the grasp network (pcfgrasp.models.save_model; it contains
    weights/<name>_grasp.json               its frozen completion network) and its config (for people)
    weights/<name>_completion.safetensors   optional: a completion network (PCN) whose weights replace
    weights/<name>_completion.json          the ones stored in the grasp network

``weights_dir`` (or the environment variable ``PCFGRASP_WEIGHTS_DIR``) points at another folder with the
same layout. Loaded networks are cached per (file, modification time, device), so a second
``from_pretrained`` call does not read the files again; every :meth:`GraspPlanner.plan` call reuses the
planner's network. :meth:`GraspPlanner.from_checkpoint` opens any checkpoint of
:func:`pcfgrasp.models.save_model` or a training run directory; :meth:`GraspPlanner.random_init` builds an
untrained network, for tests and benchmarks only (its grasps are meaningless).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pcfgrasp.camera import Intrinsics
from pcfgrasp.errors import PcfgraspError
from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.inference.filters import (
    HAND_MODELS,
    check_rigid,
    closing_filter,
    collision_filter,
    reachability_filter,
    score_filter,
)
from pcfgrasp.inference.preprocess import (
    PreprocessConfig,
    prepare_points,
    uncenter_poses,
    view_points,
)
from pcfgrasp.inference.select import DEFAULT_THRESHOLD, select_grasps
from pcfgrasp.models import (
    GraspNet,
    GraspNetConfig,
    autocast_context,
    bf16_supported,
    build_model,
    load_model,
    prepare_for_inference,
    read_config,
)
from pcfgrasp.models.grasp_net import decode_grasps

__all__ = [
    "PRECISIONS",
    "STAGES",
    "GraspPlanner",
    "PlanResult",
    "PlannerConfig",
    "WeightsNotFoundError",
    "lazy_select",
    "pretrained_paths",
    "weights_dir",
]

#: Numeric precisions of the network: fp32, bf16 autocast, or bf16 where the device supports it.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "auto")
#: Stages timed by :meth:`GraspPlanner.plan` (milliseconds in :attr:`PlanResult.timings`).
STAGES: tuple[str, ...] = (
    "input", "fps", "completion", "first_layer", "backbone", "heads", "decode", "filters", "total",
)

_TRAIN_HINT = (
    "train them with `pcfgrasp data generate DATA` and `pcfgrasp train` (the completion network first, "
    "then the grasp network), then save the grasp network with pcfgrasp.models.save_model as "
    "{path}; or pass a checkpoint explicitly (GraspPlanner.from_checkpoint / --checkpoint)"
)


class WeightsNotFoundError(PcfgraspError, FileNotFoundError):
    """The named pretrained weights are not installed; the message says where they were expected."""


# ------------------------------------------------------------------------------------------------ config


def _check_pos_int(value: object, name: str, allow_zero: bool = False) -> int:
    lowest = 0 if allow_zero else 1
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name}: expected a {kind} integer, got {value!r}")
    return int(value)


def _check_float(value: object, name: str, lo: float | None = None, what: str = "a number") -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {what}, got {value!r}") from exc
    if not math.isfinite(v) or (lo is not None and v < lo):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return v


#: ``PlannerConfig.opening`` choices.
OPENINGS = ("full", "predicted", "auto")


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`GraspPlanner` (validated; lengths in metres).

    Attributes:
        preprocess: depth back-projection, outlier removal and FPS settings
            (:class:`~pcfgrasp.inference.preprocess.PreprocessConfig`); its ``n_points`` must equal the
            network's ``num_points`` (1024).
        precision: ``"auto"`` (default: bf16 autocast where the device supports bf16 natively, else
            fp32), ``"fp32"`` or ``"bf16"`` (the device must support it). bf16 moved scores by at most 2e-4
            and kept every width bin (``pcfgrasp bench models``); the simulated experiments run it. The point
            geometry always stays fp32.
        max_grasps: hard limit on the number of grasps returned (>= 1).
        score_threshold: the spread-out stage takes grasps whose final score is above this
            (Contact-GraspNet: 0.23).
        min_distance: optional minimum spacing of the spread-out contacts, metres.
        max_spread: how many grasps the spread-out stage may take (default ``max_grasps``).
        fill_threshold: grasps that fill up to ``max_grasps`` after the spread-out stage must score above
            this; ``None`` allows any score (Contact-GraspNet fills with the best remaining).
        score_filter: apply the paper's score filter (METHOD.md section 4) when a ``T_robot_camera`` is
            given: final score = ``sigmoid(A . a_hat) * score``.
        robot_base_xy: (x, y) of the robot base origin in the robot frame, for the score filter (use it
            when ``T_robot_camera`` is given in a frame whose origin is not the arm's base).
        score_position: which point of a grasp the score filter's ``A`` starts from: ``"base"`` (the pose
            translation, the paper's grasp origin) or ``"contact"`` (the finger-pad centre).
        opening: the commanded finger opening of every grasp, which a robot should open to before the
            approach: ``"full"`` (0.08 m, default; the collision filter checks the hand both fully open
            and at the predicted opening), ``"predicted"`` (``min(width + 0.005, 0.08)`` from the width
            head, as Contact-GraspNet and the paper; the collision filter checks that opening) or
            ``"auto"`` (per grasp: fully open where the fully open hand is collision-free, else the
            predicted opening; the predicted opening must be free either way; without the collision
            filter the same as ``"full"``). Not in
            the paper: in the simulated Table I, opening fully raised success from 24 to 37 % (pcf) and
            25 to 42 % (pointnet) on the same 100 scenes, because the width head often predicts too narrow
            a width (41 % of positive points get their label's width bin on validation views); the
            predicted width is still returned in ``widths``.
        collision: reject grasps whose open hand or straight approach path holds scene points
            (:func:`~pcfgrasp.inference.filters.collision_filter`). The scene is the ``scene_points`` given
            to :meth:`GraspPlanner.plan`, else every valid depth pixel (depth input), else the object points.
        collision_approach: approach path length checked by the collision filter, metres.
        collision_margin: clearance added around the hand boxes, metres.
        collision_min_points: scene points that make a collision (tolerates isolated depth noise).
        collision_max_points: the scene cloud is reduced to a random subset of this many points first.
        collision_hand: the collision filter's hand body: ``"box"`` (the bounds of the hand's collision
            mesh) or ``"hull"`` (its convex hull, about 60 % of the box's volume;
            :func:`~pcfgrasp.inference.filters.collision_counts`).
        closing_min_points: reject grasps with fewer than this many observed object points between the
            open fingers at the commanded opening (:func:`~pcfgrasp.inference.filters.closing_filter`: the
            hand would close on nothing); 0 turns the check off. Not in the paper.
        reachability: reject grasps the Panda cannot reach (IK of pre-grasp and grasp, verified by forward
            kinematics; :func:`~pcfgrasp.inference.filters.reachability_filter`). Needs ``T_robot_camera``.
        pregrasp_offset: pre-grasp distance behind the grasp along -approach, metres.
        max_filter_checks: at most this many grasps are checked by the collision and reachability filters
            per call (they run lazily on the selected grasps, see the module docstring).
        seed: seed of the random subsampling of huge clouds (input and collision scene).
    """

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    precision: str = "auto"
    max_grasps: int = 50
    score_threshold: float = DEFAULT_THRESHOLD
    min_distance: float | None = None
    max_spread: int | None = None
    fill_threshold: float | None = None
    score_filter: bool = True
    robot_base_xy: tuple[float, float] = (0.0, 0.0)
    score_position: str = "base"
    opening: str = "full"
    collision: bool = False
    collision_approach: float = 0.1
    collision_margin: float = 0.002
    collision_min_points: int = 3
    collision_max_points: int = 20_000
    collision_hand: str = "box"
    closing_min_points: int = 0
    reachability: bool = False
    pregrasp_offset: float = 0.1
    max_filter_checks: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.preprocess, Mapping):
            object.__setattr__(self, "preprocess", PreprocessConfig(**self.preprocess))
        if not isinstance(self.preprocess, PreprocessConfig):
            raise ValueError(
                f"preprocess: expected a PreprocessConfig, got {type(self.preprocess).__name__}"
            )
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        _check_pos_int(self.max_grasps, "max_grasps")
        object.__setattr__(self, "score_threshold", _check_float(self.score_threshold, "score_threshold"))
        if self.min_distance is not None:
            object.__setattr__(
                self, "min_distance",
                _check_float(self.min_distance, "min_distance", 0.0, "a non-negative distance in metres"),
            )
        if self.max_spread is not None:
            _check_pos_int(self.max_spread, "max_spread", allow_zero=True)
        if self.fill_threshold is not None:
            object.__setattr__(self, "fill_threshold", _check_float(self.fill_threshold, "fill_threshold"))
        for name in ("score_filter", "collision", "reachability"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        try:
            bx, by = (float(v) for v in self.robot_base_xy)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"robot_base_xy: expected (x, y) in metres, got {self.robot_base_xy!r}") from exc
        if not (math.isfinite(bx) and math.isfinite(by)):
            raise ValueError(f"robot_base_xy: expected finite (x, y) in metres, got {self.robot_base_xy!r}")
        object.__setattr__(self, "robot_base_xy", (bx, by))
        if self.opening not in OPENINGS:
            raise ValueError(f"opening: expected one of {', '.join(OPENINGS)}, got {self.opening!r}")
        if self.score_position not in ("base", "contact"):
            raise ValueError(f"score_position: expected 'base' or 'contact', got {self.score_position!r}")
        for name in ("collision_approach", "collision_margin", "pregrasp_offset"):
            object.__setattr__(
                self, name, _check_float(getattr(self, name), name, 0.0, "a non-negative distance in metres")
            )
        _check_pos_int(self.collision_min_points, "collision_min_points")
        _check_pos_int(self.collision_max_points, "collision_max_points")
        if self.collision_hand not in HAND_MODELS:
            raise ValueError(
                f"collision_hand: expected one of {', '.join(HAND_MODELS)}, got {self.collision_hand!r}"
            )
        _check_pos_int(self.closing_min_points, "closing_min_points", allow_zero=True)
        _check_pos_int(self.max_filter_checks, "max_filter_checks")
        _check_pos_int(self.seed, "seed", allow_zero=True)

    def replace(self, **changes: Any) -> PlannerConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------------------------ result


@dataclass
class PlanResult:
    """Planned grasps, best first (index 0 has the highest final score).

    All arrays are float64 NumPy arrays in the camera frame of the input unless stated; ``M`` is the number
    of grasps returned (``M <= PlannerConfig.max_grasps``; 0 when nothing passed the filters).

    Attributes:
        poses: (M, 4, 4) gripper poses ``T_camera_gripper`` (ACRONYM Panda gripper frame).
        widths: (M,) predicted contact widths (distance between the two contacts), metres.
        openings: (M,) commanded finger openings, metres: 0.08 (``PlannerConfig.opening='full'``),
            ``min(width + 0.005, 0.08)`` (``'predicted'``) or either, per grasp (``'auto'``).
        scores: (M,) network grasp scores (probabilities).
        final_scores: (M,) scores after the score filter (equal to ``scores`` without one).
        contacts: (M, 3) the grasp contact points (the network points the grasps were predicted at).
        points: (N, 3) the network's input points (1024 FPS samples of the object), camera frame.
        completion: (C, 3) the completed object points, camera frame (``None`` for the ``pointnet``
            variant, which has no completion network).
        mean: (3,) the centre of ``points`` (the network works in the frame ``camera - mean``).
        indices: (M,) int64 indices of the grasps into the network's per-point arrays (``points``).
        poses_robot: (M, 4, 4) the same poses in the robot base frame, or ``None`` without
            ``T_robot_camera``.
        T_robot_camera: (4, 4) camera pose in the robot base frame, or ``None``.
        joints: (M, 7) Panda joint angles (radians) of the grasp poses when the reachability filter ran,
            else ``None``.
        timings: milliseconds per stage (see :data:`STAGES`).
        info: counts and settings: ``n_input_points``, ``n_candidates`` (network grasps), ``n_checked``
            (grasps the lazy filters checked), ``n_collisions``, ``n_unreachable``, ``precision``,
            ``trained`` (False for random weights), ``weights`` (where they came from).
    """

    poses: np.ndarray
    widths: np.ndarray
    openings: np.ndarray
    scores: np.ndarray
    final_scores: np.ndarray
    contacts: np.ndarray
    points: np.ndarray
    completion: np.ndarray | None
    mean: np.ndarray
    indices: np.ndarray
    poses_robot: np.ndarray | None = None
    T_robot_camera: np.ndarray | None = None
    joints: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def best(self) -> np.ndarray | None:
        """(4, 4) the best grasp's camera-frame pose, or ``None`` when there is none."""
        return self.poses[0] if len(self.poses) else None

    @property
    def approaches(self) -> np.ndarray:
        """(M, 3) unit approach directions (the poses' z columns), camera frame."""
        return self.poses[:, :3, 2]

    def save(
        self,
        out_dir: str | Path,
        name: str = "grasps",
        formats: Sequence[str] = ("json", "npz", "graspnet"),
        metadata: Mapping[str, Any] | None = None,
    ) -> dict[str, Path]:
        """Write the grasps (:func:`pcfgrasp.inference.io.write_results`) and ``<name>_cloud.npz``.

        The JSON file has every grasp as a 4x4 matrix and as position + quaternion (xyzw), with width,
        opening, score and final score, in the camera frame and (with ``T_robot_camera``) the robot frame;
        the NPZ file has the same arrays; ``<name>_graspnet.npy`` is a GraspNet-API ``GraspGroup`` array
        (camera frame, final scores). ``<name>_cloud.npz`` holds ``points``, ``completion`` and ``mean``.

        Returns:
            ``{"json" | "npz" | "graspnet" | "cloud": path}``.
        """
        from pcfgrasp.inference.io import write_results

        meta = {"timings_ms": self.timings, **_jsonable(self.info), **dict(metadata or {})}
        written = write_results(
            out_dir, self.poses, self.scores, self.widths, final_scores=self.final_scores,
            contacts=self.contacts, T_robot_camera=self.T_robot_camera, name=name, formats=formats,
            metadata=meta,
        )
        cloud = Path(out_dir) / f"{name}_cloud.npz"
        arrays = {"points": self.points, "mean": self.mean}
        if self.completion is not None:
            arrays["completion"] = self.completion
        np.savez(cloud, **arrays)
        written["cloud"] = cloud
        return written

    def table(self, k: int = 10) -> str:
        """A text table of the ``k`` best grasps (camera-frame positions in metres, approach direction)."""
        robot = self.poses_robot is not None
        head = f"{'rank':>4} {'final':>6} {'score':>6} {'width':>6}  {'position (camera) m':>24}  " \
               f"{'approach (camera)':>21}"
        if robot:
            head += f"  {'position (robot) m':>24}"
        lines = [head, "-" * len(head)]
        for i in range(min(int(k), len(self))):
            p, a = self.poses[i, :3, 3], self.poses[i, :3, 2]
            row = (f"{i:>4} {self.final_scores[i]:6.3f} {self.scores[i]:6.3f} {self.widths[i]:6.3f}  "
                   f"{p[0]:+7.3f} {p[1]:+7.3f} {p[2]:+7.3f}  {a[0]:+6.2f} {a[1]:+6.2f} {a[2]:+6.2f}")
            if robot:
                q = self.poses_robot[i, :3, 3]  # type: ignore[index]
                row += f"  {q[0]:+7.3f} {q[1]:+7.3f} {q[2]:+7.3f}"
            lines.append(row)
        if not len(self):
            lines.append("(no grasp passed the filters)")
        return "\n".join(lines)


def _jsonable(info: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, (np.integer, np.floating)):
            v = v.item()
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
    return out


# ----------------------------------------------------------------------------------------------- weights


def weights_dir(path: str | Path | None = None) -> Path:
    """The pretrained-weights folder: ``path``, else ``$PCFGRASP_WEIGHTS_DIR``, else ``pcfgrasp/weights``."""
    if path is not None:
        return Path(path).expanduser()
    env = os.environ.get("PCFGRASP_WEIGHTS_DIR")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parent.parent / "weights"


def pretrained_paths(name: str = "default", directory: str | Path | None = None) -> dict[str, Path]:
    """``{"grasp": <dir>/<name>_grasp.safetensors, "completion": <dir>/<name>_completion.safetensors}``.

    The files need not exist (see :meth:`GraspPlanner.from_pretrained`).
    """
    if not isinstance(name, str) or not name or any(c in name for c in "/\\") or name.startswith("."):
        raise ValueError(f"name: expected a plain weights name such as 'default', got {name!r}")
    root = weights_dir(directory)
    return {part: root / f"{name}_{part}.safetensors" for part in ("grasp", "completion")}


_NETWORK_CACHE: dict[tuple[str, int, str, str], nn.Module] = {}


def _resolve_device(device: str | torch.device | None) -> torch.device:
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device: not a torch device: {device!r}") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} requested but CUDA is not available")
    return dev


def _randomise_batchnorm(model: nn.Module, generator: torch.Generator) -> None:
    """Non-trivial BatchNorm statistics and affine parameters, as a trained network has."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm1d):
            n = m.num_features
            with torch.no_grad():
                m.running_mean.copy_(torch.randn(n, generator=generator) * 0.1)
                m.running_var.copy_(torch.rand(n, generator=generator) + 0.5)
                if m.affine:
                    m.weight.copy_(torch.rand(n, generator=generator) + 0.5)
                    m.bias.copy_(torch.randn(n, generator=generator) * 0.1)


# ----------------------------------------------------------------------------------------------- planner


class GraspPlanner:
    """Plans Panda grasps on one object with a loaded PCF-Grasp network (see the module docstring).

    Args:
        model: a :class:`~pcfgrasp.models.GraspNet` (trained; use :meth:`from_pretrained`,
            :meth:`from_checkpoint` or :meth:`random_init` to get one). The planner keeps an
            inference-prepared copy (BatchNorm folded, eval mode, no gradients) on ``device``.
        config: planner settings (defaults if ``None``).
        device: ``"cpu"``, ``"cuda"``, ... (default: CUDA if available, else CPU).
        trained: False marks random weights (reported in every result's ``info``).
        source: where the weights came from (for reports).

    Attributes:
        network: the prepared network.
        network_config: its :class:`~pcfgrasp.models.GraspNetConfig`.
        config: the :class:`PlannerConfig`.
        device: the torch device.
        trained: whether the weights are trained.
    """

    def __init__(
        self,
        model: nn.Module,
        config: PlannerConfig | None = None,
        device: str | torch.device | None = None,
        *,
        trained: bool = True,
        source: str = "model",
    ) -> None:
        net_config = getattr(model, "config", None)
        if not isinstance(model, nn.Module) or not isinstance(net_config, GraspNetConfig):
            raise ValueError(f"model: expected a pcfgrasp GraspNet, got {type(model).__name__}")
        self.network_config = net_config
        self.device = _resolve_device(device)
        self._ik: Any = None
        self._set_config(PlannerConfig() if config is None else config)
        self.trained = bool(trained)
        self.source = str(source)
        self.network = prepare_for_inference(model).to(self.device)

    def _set_config(self, config: PlannerConfig) -> None:
        if not isinstance(config, PlannerConfig):
            raise ValueError(f"config: expected a PlannerConfig, got {type(config).__name__}")
        if config.preprocess.n_points != self.network_config.num_points:
            raise ValueError(
                f"config: preprocess.n_points ({config.preprocess.n_points}) must equal the network's "
                f"num_points ({self.network_config.num_points})"
            )
        if config.precision == "bf16" and not bf16_supported(self.device):
            raise ValueError(f"config: precision 'bf16' is not supported natively on device {self.device}")
        self.bf16 = config.precision == "bf16" or (config.precision == "auto" and bf16_supported(self.device))
        self.config = config

    # -- constructors

    @classmethod
    def from_pretrained(
        cls,
        name: str = "default",
        device: str | torch.device | None = None,
        config: PlannerConfig | None = None,
        weights_dir: str | Path | None = None,
    ) -> GraspPlanner:
        """The planner with the shipped weights ``name`` (loaded once per process and device, then cached).

        Args:
            name: weights name: files ``<name>_grasp.safetensors`` (+ optional
                ``<name>_completion.safetensors``) in the weights folder (module docstring).
            device: torch device (default: CUDA if available, else CPU).
            config: planner settings.
            weights_dir: another folder with the same layout (default ``$PCFGRASP_WEIGHTS_DIR`` or the
                package's ``weights/``).

        Raises:
            WeightsNotFoundError: the weights are not installed (the message says how to get them).
        """
        paths = pretrained_paths(name, weights_dir)
        grasp = paths["grasp"]
        if not grasp.is_file():
            raise WeightsNotFoundError(
                f"name: pretrained weights {name!r} are not installed (no {grasp}); "
                + _TRAIN_HINT.format(path=grasp)
            )
        completion = paths["completion"] if paths["completion"].is_file() else None
        if completion is None and getattr(read_config(grasp), "variant", "pointnet") != "pointnet":
            # shipped grasp weights share the default completion network (saved without their own copy)
            shared = pretrained_paths("default", weights_dir)["completion"]
            completion = shared if shared.is_file() else None
        dev = _resolve_device(device)
        stamp = grasp.stat().st_mtime_ns + (completion.stat().st_mtime_ns if completion else 0)
        key = (str(grasp.resolve()), stamp, str(completion), str(dev))
        if key not in _NETWORK_CACHE:
            model = load_model(grasp, completion_checkpoint=completion)
            if not isinstance(model, GraspNet):
                raise ValueError(f"name: {grasp} is a completion network, not a grasp network")
            _NETWORK_CACHE[key] = prepare_for_inference(model, inplace=True).to(dev)
        return cls(_NETWORK_CACHE[key], config, dev, trained=True, source=f"pretrained:{name}")

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str | torch.device | None = None,
        config: PlannerConfig | None = None,
        completion_checkpoint: str | Path | None = None,
    ) -> GraspPlanner:
        """The planner with a grasp-network checkpoint.

        Args:
            path: a ``.safetensors`` file or checkpoint directory of :func:`pcfgrasp.models.save_model`,
                or a training run directory (its ``best/``, else ``last/``).
            device: torch device.
            config: planner settings.
            completion_checkpoint: a completion checkpoint replacing the stored completion weights.
        """
        p = Path(path).expanduser()
        if not p.exists():
            raise FileNotFoundError(f"path: no such checkpoint: {p}")
        try:
            from pcfgrasp.training.checkpoint import resolve_model_checkpoint

            p = resolve_model_checkpoint(p)
        except ImportError:  # training extras absent: take the path as it is
            pass
        model = load_model(p, completion_checkpoint=completion_checkpoint)
        if not isinstance(model, GraspNet):
            raise ValueError(f"path: {p} holds a completion network, not a grasp network")
        return cls(model, config, device, trained=True, source=f"checkpoint:{p}")

    @classmethod
    def random_init(
        cls,
        size: str = "compact",
        variant: str = "pcf",
        seed: int = 0,
        device: str | torch.device | None = None,
        config: PlannerConfig | None = None,
        **overrides: Any,
    ) -> GraspPlanner:
        """A planner with a randomly initialised network: FOR TESTS AND BENCHMARKS ONLY.

        The grasps of random weights are meaningless; results say so (``info["trained"] = False``).

        Args:
            size: ``"compact"`` or ``"paper"`` (:meth:`GraspNetConfig.preset`).
            variant: ``"pcf"``, ``"pointnet"`` or ``"on_completion"``.
            seed: torch seed of the initialisation (the same seed gives the same network).
            device: torch device.
            config: planner settings.
            **overrides: further :class:`GraspNetConfig` fields.
        """
        net_config = GraspNetConfig.preset(size, variant, **overrides)
        _check_pos_int(seed, "seed", allow_zero=True)
        state = torch.random.get_rng_state()
        try:
            torch.manual_seed(int(seed))
            model = build_model(net_config)
        finally:
            torch.random.set_rng_state(state)
        _randomise_batchnorm(model, torch.Generator().manual_seed(int(seed) + 1))
        model.eval()
        return cls(model, config, device, trained=False, source=f"random:{size}/{variant}/seed{seed}")

    # -- lifecycle

    def close(self) -> None:
        """Free the IK solver's PyBullet client (if one was created); the planner stays usable."""
        if self._ik is not None:
            self._ik.close()
            self._ik = None

    def __enter__(self) -> GraspPlanner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    def __repr__(self) -> str:
        nc = self.network_config
        return (f"GraspPlanner({nc.size}/{nc.variant}, {self.source}, device={self.device}, "
                f"{'bf16' if self.bf16 else 'fp32'}{'' if self.trained else ', UNTRAINED'})")

    # -- the network

    def run_network(
        self, points: np.ndarray | torch.Tensor, timings: dict[str, float] | None = None
    ) -> dict[str, torch.Tensor | None]:
        """Run the prepared network on centred points, stage by stage.

        The stages are those of :meth:`GraspNet.forward` (completion, first layer, backbone, heads,
        decoding), called one by one so that each can be timed.

        Args:
            points: (N, 3) or (1, N, 3) centred object points, metres (``prepare_points``' output).
            timings: if given, receives milliseconds per stage (``completion``, ``first_layer``,
                ``backbone``, ``heads``, ``decode``); on CUDA the device is synchronised per stage.

        Returns:
            Float32 tensors on the planner's device, batch dimension dropped: ``points`` (N, 3) grasp
            points, ``completion`` (C, 3) or None, ``baseline`` / ``approach`` (N, 3), ``score`` (N,),
            ``width`` (N,) m, ``opening`` (N,) m, ``poses`` (N, 4, 4), all in the centred frame.
        """
        x = torch.as_tensor(points, dtype=torch.float32)
        if x.dim() == 2:
            x = x[None]
        if x.dim() != 3 or x.shape[0] != 1 or x.shape[-1] != 3:
            raise ValueError(f"points: expected shape (N, 3), got {tuple(x.shape)}")
        x = x.to(self.device)
        net = self.network
        sync = torch.cuda.synchronize if self.device.type == "cuda" else (lambda: None)
        t: dict[str, float] = {}
        with torch.inference_mode(), autocast_context(self.bf16, self.device):
            t0 = time.perf_counter()
            completion = net.complete(x)
            sync()
            t1 = time.perf_counter()
            xyz0, feats0 = net.point_features(x, completion)
            sync()
            t2 = time.perf_counter()
            feats = net.backbone(xyz0, feats0)
            sync()
            t3 = time.perf_counter()
            baseline, approach, score_logits, width_logits = net.heads(feats)
            sync()
            t4 = time.perf_counter()
            xyz0 = xyz0.float()
            poses, _, width, opening = decode_grasps(xyz0, baseline, approach, width_logits)
            score = torch.sigmoid(score_logits)
            sync()
            t5 = time.perf_counter()
        t.update(completion=(t1 - t0) * 1e3, first_layer=(t2 - t1) * 1e3, backbone=(t3 - t2) * 1e3,
                 heads=(t4 - t3) * 1e3, decode=(t5 - t4) * 1e3)
        if timings is not None:
            timings.update(t)
        return {
            "points": xyz0[0],
            "completion": None if completion is None else completion[0].float(),
            "baseline": baseline[0],
            "approach": approach[0],
            "score": score[0],
            "width": width[0],
            "opening": opening[0],
            "poses": poses[0],
        }

    # -- inputs

    def object_points(
        self,
        points: object = None,
        *,
        depth: np.ndarray | None = None,
        K: np.ndarray | Intrinsics | None = None,
        mask: np.ndarray | None = None,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The object's camera-frame points from either input form (see :meth:`plan`).

        Returns:
            ``(object_points (N, 3), scene_points (P, 3) or None)`` in the camera frame, metres: the given
            cloud as it is (validated by :func:`prepare_points` later), or the back-projected masked pixels
            (float32); the scene points (every valid depth pixel in ``z_range``) only for depth input with
            the collision filter on.
        """
        return view_points(points, depth=depth, K=K, mask=mask, segmap=segmap, segment_id=segment_id,
                           config=self.config.preprocess, scene=self.config.collision)

    # -- planning

    def plan(
        self,
        points: object = None,
        *,
        depth: np.ndarray | None = None,
        K: np.ndarray | Intrinsics | None = None,
        mask: np.ndarray | None = None,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
        T_robot_camera: np.ndarray | None = None,
        scene_points: np.ndarray | None = None,
        max_grasps: int | None = None,
    ) -> PlanResult:
        """Plan grasps on one object.

        Give either ``points`` or ``depth`` + ``K`` + (``mask`` or ``segmap`` [+ ``segment_id``]).

        Args:
            points: (N, 3) object points in metres, camera frame of the view they were captured from
                (N >= 64; any size: huge clouds are randomly subsampled first). ``z_range`` applies to
                depth input only; a given cloud is used as it is (outlier removal, FPS, centring).
            depth: (H, W) depth image, metres times ``1 / config.preprocess.depth_scale``; 0 / NaN / inf
                invalid.
            K: (3, 3) camera matrix (or :class:`~pcfgrasp.camera.Intrinsics`).
            mask: (H, W) boolean mask of the target object (``None``: every valid pixel).
            segmap: (H, W) integer segmentation labels, with ``segment_id`` the target's label (optional
                when the segmap has a single non-zero label).
            segment_id: the target's label in ``segmap``.
            T_robot_camera: (4, 4) camera pose in the robot base frame: enables the score filter and the
                robot-frame poses (and is required by the reachability filter).
            scene_points: (P, 3) camera-frame scene cloud for the collision filter (default: every valid
                depth pixel for depth input, the object points for point-cloud input).
            max_grasps: overrides ``config.max_grasps`` for this call.

        Returns:
            A :class:`PlanResult`, best grasp first.

        Raises:
            ValueError: bad or unusable input (the message names the argument): wrong shapes, NaN / inf
                points, an empty mask, no valid depth, fewer than 64 valid points, a non-rigid transform.
        """
        cfg = self.config
        k = cfg.max_grasps if max_grasps is None else _check_pos_int(max_grasps, "max_grasps")
        T = None if T_robot_camera is None else check_rigid(T_robot_camera, "T_robot_camera")
        if cfg.reachability and T is None:
            raise ValueError(
                "T_robot_camera: the reachability filter needs the camera pose in the robot frame"
            )
        timings: dict[str, float] = {}
        t_start = time.perf_counter()
        obj, scene = self.object_points(
            points, depth=depth, K=K, mask=mask, segmap=segmap, segment_id=segment_id
        )
        if scene_points is not None:
            scene = np.asarray(scene_points)
            if scene.dtype.kind not in "fiu" or scene.ndim != 2 or scene.shape[1] != 3:
                raise ValueError(f"scene_points: expected a numeric (P, 3) array, got shape {scene.shape}")
            if not np.isfinite(scene).all():
                raise ValueError("scene_points: contains NaN or inf")
        t_in = time.perf_counter()
        timings["input"] = (t_in - t_start) * 1e3
        result = self._plan_points(obj, T, scene, k, timings, t_in)
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return result

    def plan_input(self, data: Any, T_robot_camera: np.ndarray | None = None, **kwargs: Any) -> PlanResult:
        """Plan on an :class:`~pcfgrasp.inference.io.InputData` (see :func:`pcfgrasp.inference.load_input`).

        Its depth is in metres already (``depth_scale`` 1 is used); ``kwargs`` go to :meth:`plan`.
        """
        if data.kind == "points":
            result = self.plan(data.points, T_robot_camera=T_robot_camera, **kwargs)
            if getattr(data, "n_source_points", None) is not None:
                # load_input may have subsampled a huge cloud already: report the file's own count
                result.info["n_loaded_points"] = result.info["n_input_points"]
                result.info["n_input_points"] = int(data.n_source_points)
            return result
        pre = dataclasses.replace(self.config.preprocess, depth_scale=1.0)  # InputData depth is in metres
        planner = self if pre == self.config.preprocess else self.with_config(preprocess=pre)
        return planner.plan(depth=data.depth, K=data.K, mask=data.mask, T_robot_camera=T_robot_camera,
                            **kwargs)

    def with_config(self, **changes: Any) -> GraspPlanner:
        """A planner sharing this one's network with some config fields changed."""
        other = object.__new__(GraspPlanner)
        other.__dict__.update(self.__dict__)
        other._ik = None
        other._set_config(self.config.replace(**changes))
        return other

    def _plan_points(
        self,
        obj: np.ndarray,
        T: np.ndarray | None,
        scene: np.ndarray | None,
        k: int,
        timings: dict[str, float],
        t0: float,
    ) -> PlanResult:
        cfg = self.config
        sampled, mean = prepare_points(obj, cfg.preprocess, seed=cfg.seed)
        t1 = time.perf_counter()
        timings["fps"] = (t1 - t0) * 1e3
        out = self.run_network(sampled, timings)
        t2 = time.perf_counter()

        # -- post-processing: camera frame, score filter, selection, lazy filters
        poses_all = uncenter_poses(out["poses"].cpu().double().numpy(), mean)
        scores_all = out["score"].cpu().double().numpy()
        contacts_all = out["points"].cpu().double().numpy() + mean
        widths_all = out["width"].cpu().double().numpy()
        predicted_all = out["opening"].cpu().double().numpy()
        openings_all = predicted_all
        checked: tuple[np.ndarray, ...] = (predicted_all,)
        if cfg.opening in ("full", "auto"):
            # the hand opens fully, and the collision filter checks it both fully open (what the robot
            # does) and at the predicted opening (the object fits the network's grasp); "auto" falls back
            # to the predicted opening where only that one is free (the check writes into openings_all)
            openings_all = np.full_like(predicted_all, MAX_OPENING)
            checked = (predicted_all, openings_all)
        final_all = scores_all
        if T is not None and cfg.score_filter:
            final_all = score_filter(poses_all, scores_all, T, cfg.robot_base_xy, cfg.score_position)
        poses_robot_all = None if T is None else T @ poses_all

        if cfg.collision and scene is None:
            scene = obj
        if cfg.collision and scene is not None and len(scene) > cfg.collision_max_points:
            rng = np.random.default_rng([cfg.seed, 0xC011])
            scene = scene[rng.choice(len(scene), size=cfg.collision_max_points, replace=False)]
        idx, joints, stats = self._select_and_filter(
            final_all, contacts_all, poses_all, checked, poses_robot_all, scene, k, obj, openings_all
        )
        completion = out["completion"]
        result = PlanResult(
            poses=poses_all[idx],
            widths=widths_all[idx],
            openings=openings_all[idx],
            scores=scores_all[idx],
            final_scores=final_all[idx],
            contacts=contacts_all[idx],
            points=sampled.astype(np.float64) + mean,
            completion=None if completion is None else completion.cpu().double().numpy() + mean,
            mean=np.asarray(mean, dtype=np.float64),
            indices=idx,
            poses_robot=None if poses_robot_all is None else poses_robot_all[idx],
            T_robot_camera=T,
            joints=joints,
            timings=timings,
            info={
                "n_input_points": len(obj),
                "n_candidates": len(scores_all),
                **stats,
                "precision": "bf16" if self.bf16 else "fp32",
                "trained": self.trained,
                "weights": self.source,
                "network": f"{self.network_config.size}/{self.network_config.variant}",
            },
        )
        timings["filters"] = (time.perf_counter() - t2) * 1e3
        return result

    def _solver(self) -> Any:
        if self._ik is None:
            from pcfgrasp.inference.filters import PandaIK

            self._ik = PandaIK()
        return self._ik

    def _select_and_filter(
        self,
        final: np.ndarray,
        contacts: np.ndarray,
        poses: np.ndarray,
        openings: tuple[np.ndarray, ...],
        poses_robot: np.ndarray | None,
        scene: np.ndarray | None,
        k: int,
        obj: np.ndarray | None = None,
        commanded: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, int]]:
        """Spread-out top-k with the lazy closing / collision / reachability filters (module docstring).

        ``openings``: the (N,) finger openings the collision filter checks; a grasp must be free at each.
        ``obj`` (P, 3) and ``commanded`` (N,): the object points and the openings the closing filter checks.
        """
        cfg = self.config
        joints = np.zeros((len(final), 7)) if cfg.reachability else None
        counts = {"n_collisions": 0, "n_unreachable": 0, "n_empty": 0}
        closing = cfg.closing_min_points > 0 and obj is not None and commanded is not None
        auto = cfg.opening == "auto"

        def check(todo: np.ndarray) -> np.ndarray:
            ok = np.ones(len(todo), dtype=bool)
            if closing:
                assert obj is not None and commanded is not None
                ok = closing_filter(poses[todo], commanded[todo], obj, cfg.closing_min_points)
                counts["n_empty"] += int((~ok).sum())
            if cfg.collision and scene is not None and len(scene) and ok.any():
                free = ok.copy()
                for j, op in enumerate(openings):
                    if free.any():
                        sub = todo[free]
                        passed = collision_filter(poses[sub], op[sub], scene, cfg.collision_approach,
                                                  cfg.collision_margin, cfg.collision_min_points,
                                                  hand_model=cfg.collision_hand)
                        if auto and j == len(openings) - 1 and commanded is not None:
                            # "auto": where the fully open hand collides, open to the predicted opening
                            commanded[sub[~passed]] = openings[0][sub[~passed]]
                            passed[:] = True
                        free[free] = passed
                counts["n_collisions"] += int((ok & ~free).sum())
                ok &= free
            if cfg.reachability and ok.any():
                assert poses_robot is not None and joints is not None
                sub = todo[ok]
                reach, info = reachability_filter(poses_robot[sub], cfg.pregrasp_offset, ik=self._solver())
                joints[sub] = info["joints_grasp"]
                counts["n_unreachable"] += int((~reach).sum())
                ok[np.flatnonzero(ok)[~reach]] = False
            return ok

        lazy = cfg.collision or cfg.reachability or closing
        chosen, n_checked = lazy_select(
            final, contacts, k, check if lazy else None, cfg.max_filter_checks, cfg.score_threshold,
            cfg.min_distance, cfg.max_spread, cfg.fill_threshold,
        )
        stats = {"n_checked": n_checked, **counts}
        return chosen, (None if joints is None else joints[chosen]), stats


def lazy_select(
    scores: np.ndarray,
    contacts: np.ndarray,
    k: int,
    check: Callable[[np.ndarray], np.ndarray] | None = None,
    max_checks: int = 256,
    threshold: float = DEFAULT_THRESHOLD,
    min_distance: float | None = None,
    max_spread: int | None = None,
    fill_threshold: float | None = None,
) -> tuple[np.ndarray, int]:
    """Spread-out top-k (:func:`~pcfgrasp.inference.select.select_grasps`) with an expensive filter.

    ``check`` is called only on selected grasps it has not seen; the ones it rejects are removed and the
    selection is re-run over the rest, until every selected grasp has passed, no candidate is left, or
    ``max_checks`` grasps have been checked (then the selection is re-run over the grasps that passed).

    Args:
        scores: (M,) final scores.
        contacts: (M, 3) contact points, metres.
        k: hard limit on the number returned.
        check: ``check(indices (n,) int64) -> (n,) bool`` (True = keep), or ``None`` for no filter.
        max_checks: the most grasps ``check`` sees in total (>= 1).
        threshold, min_distance, max_spread, fill_threshold: as :func:`select_grasps`.

    Returns:
        ``(indices (<= k,) int64 best first, number of grasps checked)``.
    """
    scores = np.asarray(scores, dtype=np.float64)
    m = len(scores)
    _check_pos_int(max_checks, "max_checks")
    rejected = np.zeros(m, dtype=bool)
    passed = np.zeros(m, dtype=bool)

    def select() -> np.ndarray:
        cand = np.flatnonzero(~rejected)
        if not len(cand):
            return np.zeros(0, dtype=np.int64)
        sel = select_grasps(scores[cand], np.asarray(contacts)[cand], k, threshold, min_distance,
                            max_spread, fill_threshold)
        return cand[sel]

    chosen = select()
    n_checked = 0
    if check is None:
        return chosen, 0
    while True:
        todo = chosen[~passed[chosen]]
        if not len(todo):
            break
        budget = max_checks - n_checked
        if budget <= 0:
            # out of checks: the spread-out top-k over the verified grasps (those that passed in earlier
            # rounds may have dropped out of the last selection)
            verified = np.flatnonzero(passed)
            chosen = verified[
                select_grasps(scores[verified], np.asarray(contacts)[verified], k, threshold, min_distance,
                              max_spread, fill_threshold)
            ] if len(verified) else verified.astype(np.int64)
            break
        todo = todo[:budget]
        n_checked += len(todo)
        ok = np.asarray(check(todo), dtype=bool).reshape(-1)
        if ok.shape != todo.shape:
            raise ValueError(f"check: returned shape {ok.shape} for {len(todo)} grasps")
        passed[todo[ok]] = True
        rejected[todo[~ok]] = True
        chosen = select()
    return chosen, n_checked
