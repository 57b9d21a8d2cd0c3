"""The grasp planner: an observation (object points, or depth + K + mask) in, ranked Panda grasps out.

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
candidates run out, or ``PlannerConfig.max_filter_checks`` grasps have been checked; while none has
passed, the search goes on (``PlannerConfig.max_filter_checks_empty``, by default every candidate) and stops
as soon as one passes.

Frames: ``camera`` is the OpenCV camera frame of the input (x right, y down, z forward); ``robot`` the
robot base frame, reached with ``T_robot_camera`` (the camera pose in the robot frame: ``p_r = R p_c +
t``). Gripper frame: ACRONYM Panda (origin at the hand base, +z approach, +x closing). Units: metres.

Weights (:meth:`GraspPlanner.from_pretrained`): the shipped weights of :mod:`pcfgrasp.models.pretrained`
(package data in ``pcfgrasp/weights/``, or another folder with the same layout). Loaded networks are
cached per (file, modification time, device), so a second ``from_pretrained`` call does not read the
files again; every :meth:`GraspPlanner.plan` call reuses the planner's network.
:meth:`GraspPlanner.from_checkpoint` opens any checkpoint of :func:`pcfgrasp.models.save_model` or a
training run directory; :meth:`GraspPlanner.random_init` builds an
untrained network, for tests and benchmarks only (its grasps are meaningless).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pcfgrasp._runtime import torch_threads
from pcfgrasp.arm import PandaIK
from pcfgrasp.camera import Intrinsics
from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.filters import (
    closing_filter,
    collision_filter,
    hand_reach,
    reachability_filter,
    score_filter,
    support_clearance,
    support_plane,
)
from pcfgrasp.inference.preprocess import prepare_points, uncenter_poses
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.inference.scene import ScenePlan, plan_scene
from pcfgrasp.inference.select import DEFAULT_THRESHOLD, select_grasps
from pcfgrasp.models import (
    GraspNet,
    GraspNetConfig,
    autocast_context,
    bf16_supported,
    build_model,
    load_model,
    prepare_for_inference,
)
from pcfgrasp.models.pretrained import (
    WeightsNotFoundError,
    load_pretrained,
    pretrained_files,
    resolve_model_checkpoint,
)
from pcfgrasp.observation import Observation
from pcfgrasp.validation import check_int, check_rigid

__all__ = [
    "STAGES", "UNTRAINED_NOTE", "FilteredGrasps", "GraspPlanner", "collision_scene", "filter_and_select",
    "lazy_select", "load_planner",
]

#: Stages timed by :meth:`GraspPlanner.plan` (milliseconds in :attr:`PlanResult.timings`).
STAGES: tuple[str, ...] = (
    "input", "fps", "completion", "first_layer", "backbone", "heads", "decode", "filters", "total",
)

#: What every report of a planner with random weights says.
UNTRAINED_NOTE: str = (
    "UNTRAINED: random network weights (--allow-untrained); the pipeline runs but these grasps are "
    "meaningless"
)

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
        grasp, completion = pretrained_files(name, weights_dir)
        dev = _resolve_device(device)
        stamp = grasp.stat().st_mtime_ns + (completion.stat().st_mtime_ns if completion else 0)
        key = (str(grasp.resolve()), stamp, str(completion), str(dev))
        if key not in _NETWORK_CACHE:
            model = load_pretrained(name, weights_dir)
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
        p = resolve_model_checkpoint(p)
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
        check_int(seed, "seed", 0)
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
        """Run the prepared network on centred points (:meth:`GraspNet.forward`), timing its stages.

        Args:
            points: (N, 3) or (1, N, 3) centred object points, metres (``prepare_points``' output).
            timings: if given, receives milliseconds per stage of :data:`pcfgrasp.models.grasp_net.STAGES`
                (``completion``, ``first_layer``, ``backbone``, ``heads``, ``decode``); on CUDA the device
                is synchronised per stage.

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
        sync = torch.cuda.synchronize if self.device.type == "cuda" else (lambda: None)
        marks: list[tuple[str, float]] = []

        def stage_done(name: str) -> None:
            sync()
            marks.append((name, time.perf_counter()))

        with torch.inference_mode(), autocast_context(self.bf16, self.device):
            t0 = time.perf_counter()
            out = self.network(x, stage_hook=stage_done)
        if timings is not None:
            for name, t1 in marks:
                timings[name] = (t1 - t0) * 1e3
                t0 = t1
        return {
            "points": out.points[0],
            "completion": None if out.completion is None else out.completion[0],
            "baseline": out.baseline[0],
            "approach": out.approach[0],
            "score": out.score[0],
            "width": out.width[0],
            "opening": out.opening[0],
            "poses": out.poses[0],
        }

    # -- planning

    def plan(
        self,
        observation: Observation | object = None,
        *,
        depth: np.ndarray | None = None,
        K: np.ndarray | Intrinsics | None = None,
        mask: np.ndarray | None = None,
        segmap: np.ndarray | None = None,
        segment_id: int | None = None,
        T_robot_camera: np.ndarray | None = None,
        scene_points: np.ndarray | None = None,
        max_grasps: int | None = None,
        depth_scale: float | None = None,
    ) -> PlanResult:
        """Plan grasps on one object.

        Give an :class:`~pcfgrasp.observation.Observation`, or (a convenience that builds one) either
        object ``points`` as the first argument or ``depth`` + ``K`` + (``mask`` or ``segmap`` [+
        ``segment_id``]).

        Args:
            observation: an :class:`~pcfgrasp.observation.Observation` (then only ``max_grasps`` may be
                given besides), or (N, 3) object points in metres, camera frame of the view they were
                captured from (N >= 64; any size: huge clouds are randomly subsampled first).
                ``z_range`` applies to depth input only; a given cloud is used as it is (outlier
                removal, FPS, centring).
            depth: (H, W) depth image, metres times ``1 / depth_scale``; 0 / NaN / inf invalid.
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
            depth_scale: metres per depth unit (0.001 for millimetres); default
                ``config.preprocess.depth_scale``, and where that is ``None`` too, float depth is metres and
                integer depth is refused (its unit must be stated).

        Returns:
            A :class:`~pcfgrasp.inference.result.PlanResult`, best grasp first.

        Raises:
            ValueError: bad or unusable input (the message names the argument): wrong shapes, NaN / inf
                points, an empty mask, no valid depth, fewer than 64 valid points, a non-rigid transform.
        """
        k = self.config.max_grasps if max_grasps is None else check_int(max_grasps, "max_grasps")
        keywords = (depth, K, mask, segmap, segment_id, T_robot_camera, scene_points, depth_scale)
        if isinstance(observation, Observation):
            if any(v is not None for v in keywords):
                raise ValueError("observation: give an Observation or the keyword inputs, not both")
            obs = observation
        else:
            if T_robot_camera is not None:
                check_rigid(T_robot_camera, "T_robot_camera")  # named before the input checks
            scale = self.config.preprocess.depth_scale if depth_scale is None else depth_scale
            obs = Observation(points=observation, depth=depth, K=K, mask=mask, segmap=segmap,
                              segment_id=segment_id, depth_scale=scale, T_robot_camera=T_robot_camera,
                              scene_points=scene_points)
        return self._plan(obs, k)

    def plan_scene(
        self, observation: Observation, object_ids: Iterable[int] | None = None, max_grasps: int | None = None
    ) -> ScenePlan:
        """Plan every object of a segmented scene (default all labels > 0), each against the whole scene:
        :func:`pcfgrasp.inference.scene.plan_scene` with this planner."""
        return plan_scene(self, observation, object_ids, max_grasps)

    def _plan(self, obs: Observation, k: int) -> PlanResult:
        cfg = self.config
        T = obs.T_robot_camera
        if cfg.reachability and T is None:
            raise ValueError(
                "T_robot_camera: the reachability filter needs the camera pose in the robot frame"
            )
        timings: dict[str, float] = {}
        t_start = time.perf_counter()
        with torch_threads(cfg.threads) as n_threads:
            result = self._plan_observation(obs, k, timings, t_start)
        result.info["threads"] = n_threads
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return result

    def _plan_observation(self, obs: Observation, k: int, timings: dict[str, float],
                          t_start: float) -> PlanResult:
        cfg = self.config
        T = obs.T_robot_camera
        pre = cfg.preprocess
        obj = obs.object_points(pre.z_range, pre.min_points)
        scene = collision_scene(obs, cfg, obj)
        t_in = time.perf_counter()
        timings["input"] = (t_in - t_start) * 1e3
        result = self._plan_points(obj, T, scene, k, timings, t_in)
        if obs.n_source_points is not None:
            # a reader may have subsampled a huge cloud already: report the file's own count
            result.info["n_loaded_points"] = result.info["n_input_points"]
            result.info["n_input_points"] = int(obs.n_source_points)
        return result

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
        completion = out["completion"]
        completion_cam = None if completion is None else completion.cpu().double().numpy() + mean
        sel = filter_and_select(cfg, poses_all, scores_all, contacts_all, predicted_all, T, scene, obj, k,
                                ik=self._solver, completion=completion_cam)
        idx, joints, stats = sel.indices, sel.joints, sel.stats
        openings_all, final_all, poses_robot_all = sel.openings, sel.final_scores, sel.poses_robot
        result = PlanResult(
            poses=poses_all[idx],
            widths=widths_all[idx],
            openings=openings_all[idx],
            scores=scores_all[idx],
            final_scores=final_all[idx],
            contacts=contacts_all[idx],
            points=sampled.astype(np.float64) + mean,
            completion=completion_cam,
            mean=np.asarray(mean, dtype=np.float64),
            indices=idx,
            poses_robot=None if poses_robot_all is None else poses_robot_all[idx],
            T_robot_camera=T,
            joints=joints,
            pregrasp_offset=cfg.pregrasp_offset,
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
            self._ik = PandaIK()
        return self._ik


# ------------------------------------------------------------------- post-processing shared by planners


def collision_scene(observation: Observation, config: PlannerConfig, obj: np.ndarray) -> np.ndarray | None:
    """The part of the observed scene the collision filter checks for grasps on ``obj`` (camera frame).

    The observation's ``scene_points``, else every valid depth pixel in ``config.preprocess.z_range``
    (every ``s``-th pixel row and column, ``config.collision_max_points``), cropped to what a hand
    grasping ``obj`` can touch (:func:`~pcfgrasp.inference.filters.hand_reach` of its bounding box);
    ``None`` when the collision filter is off and no ``scene_points`` are given, or for point input
    without a scene.

    Args:
        observation: the planner's input.
        config: the collision filter's settings (``collision``, ``collision_approach``,
            ``collision_margin``, ``collision_max_points``) and the depth window.
        obj: (N, 3) the target's points, camera frame, metres.

    Returns:
        (P, 3) camera-frame scene points in metres, or ``None``.
    """
    if not (config.collision or observation.scene_points is not None):
        return None
    # only the scene a hand grasping the object can touch (a big frame is mostly elsewhere)
    finite = obj[np.all(np.isfinite(obj), axis=1)] if obj.dtype.kind == "f" else obj
    reach = hand_reach(config.collision_approach, config.collision_margin)
    return observation.scene_cloud(config.preprocess.z_range, around=finite if len(finite) else None,
                                   radius=reach, max_points=config.collision_max_points)


@dataclass
class FilteredGrasps:
    """What :func:`filter_and_select` chose among ``N`` candidate grasps.

    Attributes:
        indices: (M,) int64 indices of the chosen candidates, best first (``M <= k``).
        final_scores: (N,) final scores of every candidate (the score filter's, or the scores).
        openings: (N,) commanded openings of every candidate, metres (the opening policy's; with
            ``opening="auto"`` the checked candidates that only fit at the predicted opening have it).
        poses_robot: (N, 4, 4) every candidate in the robot base frame, or ``None`` without a transform.
        joints: (M, 7) Panda joint angles of the chosen grasps (radians) when the reachability filter
            ran, else ``None``.
        stats: ``n_checked``, ``n_collisions``, ``n_unreachable``, ``n_empty``; with the completion
            check ``n_completion_collisions``; with ``support_plane`` ``support_plane_found`` and, when a
            plane was found, ``n_below_support``.
    """

    indices: np.ndarray
    final_scores: np.ndarray
    openings: np.ndarray
    poses_robot: np.ndarray | None
    joints: np.ndarray | None
    stats: dict[str, int]


def filter_and_select(
    config: PlannerConfig,
    poses: np.ndarray,
    scores: np.ndarray,
    contacts: np.ndarray,
    predicted: np.ndarray,
    T_robot_camera: np.ndarray | None,
    scene: np.ndarray | None,
    obj: np.ndarray | None,
    k: int,
    ik: Callable[[], PandaIK] | None = None,
    completion: np.ndarray | None = None,
) -> FilteredGrasps:
    """The planner's post-processing of candidate grasps (steps 7 and 8 of ``docs/architecture.md``).

    The opening policy (``config.opening``: which openings are commanded and which the collision filter
    checks), the score filter (with a ``T_robot_camera`` and ``config.score_filter``), then the spread-out
    top-k with the lazy closing, collision and reachability filters (:func:`lazy_select`). Any planner
    with candidate grasps in the camera frame can call it, so that every method passes the same filters.

    Args:
        config: the planner settings (selection, opening, filters, ``seed`` of the scene subsampling).
        poses: (N, 4, 4) candidate gripper poses, camera frame (ACRONYM Panda gripper frame).
        scores: (N,) their grasp scores.
        contacts: (N, 3) their contact points, camera frame (the spread-out selection spaces them).
        predicted: (N,) predicted openings ``min(width + 0.005, 0.08)``, metres.
        T_robot_camera: (4, 4) camera pose in the robot base frame, or ``None``.
        scene: (P, 3) collision scene, camera frame (:func:`collision_scene`); ``None``: the object
            points when the collision filter is on.
        obj: (Q, 3) the target's observed points, camera frame (closing filter, fallback scene).
        k: at most this many grasps.
        ik: returns the Panda IK solver for the reachability filter (called only when it runs).
        completion: (C, 3) the completed object, camera frame, metres, or ``None``; with
            ``config.completion_collision_min_points`` > 0 the lazy filters also reject grasps whose open
            hand or approach path holds that many of its points (the object's unseen side).

    Returns:
        A :class:`FilteredGrasps`.
    """
    cfg = config
    openings_all = predicted
    checked: tuple[np.ndarray, ...] = (predicted,)
    if cfg.opening in ("full", "auto"):
        # the hand opens fully, and the collision filter checks it fully open (what the robot does)
        # and, unless opening_fit_check is off, at the predicted opening (the object fits the network's
        # grasp); "auto" falls back to the predicted opening where only that one is free (the check
        # writes into openings_all)
        openings_all = np.full_like(predicted, MAX_OPENING)
        fit = cfg.opening == "auto" or cfg.opening_fit_check
        checked = (predicted, openings_all) if fit else (openings_all,)
    final_all = scores
    if T_robot_camera is not None and cfg.score_filter:
        final_all = score_filter(poses, scores, T_robot_camera, cfg.robot_base_xy, cfg.score_position)
    poses_robot_all = None if T_robot_camera is None else T_robot_camera @ poses

    if cfg.collision and scene is None:
        scene = obj
    if cfg.collision and scene is not None and len(scene) > cfg.collision_max_points:
        rng = np.random.default_rng([cfg.seed, 0xC011])
        scene = scene[rng.choice(len(scene), size=cfg.collision_max_points, replace=False)]
    plane = None
    if cfg.support_plane and scene is not None and obj is not None and len(scene) >= 3 and len(obj):
        plane = support_plane(scene, obj, seed=cfg.seed)
    if completion is not None:
        completion = np.asarray(completion, dtype=np.float64)
        if completion.ndim != 2 or completion.shape[1] != 3:
            raise ValueError(f"completion: expected shape (C, 3), got {completion.shape}")
    idx, joints, stats = _lazy_filters(
        cfg, final_all, contacts, poses, checked, poses_robot_all, scene, k, obj, openings_all, ik,
        completion, plane,
    )
    if cfg.support_plane:
        stats["support_plane_found"] = plane is not None
    return FilteredGrasps(idx, final_all, openings_all, poses_robot_all, joints, stats)


def _lazy_filters(
    cfg: PlannerConfig,
    final: np.ndarray,
    contacts: np.ndarray,
    poses: np.ndarray,
    openings: tuple[np.ndarray, ...],
    poses_robot: np.ndarray | None,
    scene: np.ndarray | None,
    k: int,
    obj: np.ndarray | None = None,
    commanded: np.ndarray | None = None,
    ik: Callable[[], PandaIK] | None = None,
    completion: np.ndarray | None = None,
    plane: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None, dict[str, int]]:
    """Spread-out top-k with the lazy closing / collision / reachability filters (module docstring).

    ``openings``: the (N,) finger openings the collision filter checks; a grasp must be free at each.
    ``obj`` (P, 3) and ``commanded`` (N,): the object points and the openings the closing filter checks.
    ``ik``: returns the IK solver (a new one per call when ``None``).
    ``completion`` (C, 3): the completed object, checked like the scene when
    ``cfg.completion_collision_min_points`` > 0 (no margin, its own point threshold).
    ``plane`` (4,): the support plane; grasps whose hand or approach goes below it (less than
    ``cfg.support_margin``) are rejected at the commanded opening.
    """
    joints = np.zeros((len(final), 7)) if cfg.reachability else None
    counts = {"n_collisions": 0, "n_unreachable": 0, "n_empty": 0}
    closing = cfg.closing_min_points > 0 and obj is not None and commanded is not None
    auto = cfg.opening == "auto"
    hidden = cfg.completion_collision_min_points > 0 and completion is not None and len(completion) > 0
    if hidden:
        counts["n_completion_collisions"] = 0
    if plane is not None:
        counts["n_below_support"] = 0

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
        # the completion and support-plane checks: at the opening the robot commands (fully open,
        # predicted, or per grasp with "auto", which the scene check above may have set)
        op = commanded if commanded is not None else openings[-1]
        if hidden and ok.any():
            assert completion is not None
            sub = todo[ok]
            free = ok.copy()
            free[ok] = collision_filter(poses[sub], op[sub], completion, cfg.collision_approach, 0.0,
                                        cfg.completion_collision_min_points, hand_model=cfg.collision_hand)
            counts["n_completion_collisions"] += int((ok & ~free).sum())
            ok &= free
        if plane is not None and ok.any():
            sub = todo[ok]
            above = ok.copy()
            clearance = support_clearance(poses[sub], op[sub], plane, cfg.collision_approach)
            above[ok] = clearance >= cfg.support_margin
            counts["n_below_support"] += int((ok & ~above).sum())
            ok &= above
        if cfg.reachability and ok.any():
            assert poses_robot is not None and joints is not None
            sub = todo[ok]
            reach, info = reachability_filter(poses_robot[sub], cfg.pregrasp_offset,
                                              ik=None if ik is None else ik())
            joints[sub] = info["joints_grasp"]
            counts["n_unreachable"] += int((~reach).sum())
            ok[np.flatnonzero(ok)[~reach]] = False
        return ok

    lazy = cfg.collision or cfg.reachability or closing or hidden or plane is not None
    chosen, n_checked = lazy_select(
        final, contacts, k, check if lazy else None, cfg.max_filter_checks, cfg.score_threshold,
        cfg.min_distance, cfg.max_spread, cfg.fill_threshold, cfg.max_filter_checks_empty,
    )
    stats = {"n_checked": n_checked, **counts}
    return chosen, (None if joints is None else joints[chosen]), stats


def load_planner(
    weights: str = "default",
    checkpoint: str | Path | None = None,
    allow_untrained: bool = False,
    config: PlannerConfig | None = None,
    device: str | None = None,
    untrained_size: str = "compact",
) -> GraspPlanner:
    """The planner of the demo and of ``pcfgrasp predict``: a checkpoint, else the shipped weights.

    Falls back to a random ``untrained_size`` network only with ``allow_untrained``.

    Raises:
        WeightsNotFoundError: no weights and not ``allow_untrained``.
    """
    if checkpoint is not None:
        return GraspPlanner.from_checkpoint(checkpoint, device=device, config=config)
    try:
        return GraspPlanner.from_pretrained(weights, device=device, config=config)
    except WeightsNotFoundError as exc:
        if not allow_untrained:
            raise WeightsNotFoundError(
                f"{exc}; or pass --allow-untrained to run the pipeline with random weights (meaningless "
                "grasps, for trying the tool only)"
            ) from None
    return GraspPlanner.random_init(untrained_size, "pcf", seed=0, device=device, config=config)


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
    max_checks_empty: int | None = 0,
) -> tuple[np.ndarray, int]:
    """Spread-out top-k (:func:`~pcfgrasp.inference.select.select_grasps`) with an expensive filter.

    ``check`` is called only on selected grasps it has not seen; the ones it rejects are removed and the
    selection is re-run over the rest, until every selected grasp has passed, no candidate is left, or
    ``max_checks`` grasps have been checked (then the selection is re-run over the grasps that passed).
    While no grasp has passed, checking goes on up to ``max_checks_empty`` grasps in total and stops at
    the first round in which one passes: a scene whose best grasps all collide still gets a grasp when a
    lower-ranked one is free, and the usual budget bounds the time spent filling the list.

    Args:
        scores: (M,) final scores.
        contacts: (M, 3) contact points, metres.
        k: hard limit on the number returned.
        check: ``check(indices (n,) int64) -> (n,) bool`` (True = keep), or ``None`` for no filter.
        max_checks: the most grasps ``check`` sees in total once one has passed (>= 1).
        threshold, min_distance, max_spread, fill_threshold: as :func:`select_grasps`.
        max_checks_empty: the most grasps ``check`` sees in total while none has passed (values below
            ``max_checks`` mean ``max_checks``; ``None``: every candidate).

    Returns:
        ``(indices (<= k,) int64 best first, number of grasps checked)``.
    """
    scores = np.asarray(scores, dtype=np.float64)
    m = len(scores)
    check_int(max_checks, "max_checks")
    if max_checks_empty is not None:
        check_int(max_checks_empty, "max_checks_empty", 0)
    empty_budget = m if max_checks_empty is None else max(max_checks, max_checks_empty)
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
        budget = (max_checks if passed.any() else empty_budget) - n_checked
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
