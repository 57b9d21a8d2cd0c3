"""The geometric baseline planner: antipodal and closing-region grasps on the observed cloud, no learning.

:class:`AntipodalPlanner` is the geometric baseline of the simulation experiments, the floor that learned
planners must beat (in the spirit of the antipodal / GPD baselines of the VGN and GIGA papers). It takes
the same :class:`~pcfgrasp.observation.Observation` as :class:`pcfgrasp.inference.planner.GraspPlanner`,
cleans the object cloud the same way and returns the same :class:`~pcfgrasp.inference.result.PlanResult`;
the candidates come from :func:`pcfgrasp.inference.geometric.antipodal_cloud_grasps` (the method is
described there).

Frames: ``camera`` is the OpenCV camera frame (x right, y down, z forward; camera at the origin); gripper
frame as everywhere in pcfgrasp (ACRONYM Panda: origin at the hand base, +z approach, +x closing).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from pcfgrasp.geometry.grasp import opening_from_width
from pcfgrasp.inference.filters import score_filter
from pcfgrasp.inference.geometric import KIND_NAMES, AntipodalBaselineConfig, search_grasps
from pcfgrasp.inference.preprocess import PreprocessConfig, adaptive_outlier_mask
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.observation import Observation
from pcfgrasp.validation import as_array, check_int, check_points

__all__ = ["AntipodalPlanner"]


# ------------------------------------------------------------------------------------------------ planner


class AntipodalPlanner:
    """Drop-in stand-in for :class:`pcfgrasp.inference.planner.GraspPlanner` that plans geometric grasps.

    Antipodal pairs and GPD closing regions by default (``config.mode``; the module docstring).

    The input handling mirrors :meth:`GraspPlanner.plan`: a given object cloud, or depth + K + mask /
    segmap back-projected with the same :class:`~pcfgrasp.inference.preprocess.PreprocessConfig`
    (``z_range``, ``depth_scale``, ``min_points``), then the same random subsampling of huge clouds and
    adaptive radius-outlier removal. The preprocessing's ``n_points`` is not used: the baseline's own
    ``config.n_points`` sets the farthest-point samples. The collision check uses ``scene_points`` if
    given, else every valid depth pixel (depth input), else the object points.

    Args:
        config: the baseline's settings (defaults if ``None``).
        score_filter: apply PCF-Grasp's score filter (:func:`pcfgrasp.inference.filters.score_filter`,
            robot base at the robot frame's origin) when a ``T_robot_camera`` is given; it re-ranks the
            ``max_grasps`` grasps found. Off by default: the baseline's final scores are its scores.
        preprocess: depth back-projection and cleaning settings (the planner's defaults if ``None``).
    """

    def __init__(
        self,
        config: AntipodalBaselineConfig | None = None,
        score_filter: bool = False,
        preprocess: PreprocessConfig | None = None,
    ) -> None:
        config = AntipodalBaselineConfig() if config is None else config
        if not isinstance(config, AntipodalBaselineConfig):
            raise ValueError(f"config: expected an AntipodalBaselineConfig, got {type(config).__name__}")
        if not isinstance(score_filter, bool):
            raise ValueError(f"score_filter: expected True or False, got {score_filter!r}")
        preprocess = PreprocessConfig() if preprocess is None else preprocess
        if not isinstance(preprocess, PreprocessConfig):
            raise ValueError(f"preprocess: expected a PreprocessConfig, got {type(preprocess).__name__}")
        self.config = config
        self.score_filter = score_filter
        self.preprocess = preprocess

    def __repr__(self) -> str:
        return f"AntipodalPlanner(config={self.config!r}, score_filter={self.score_filter})"

    def _clean(self, obj: np.ndarray) -> np.ndarray:
        """Validate, subsample huge clouds and remove sparse outliers, as :func:`prepare_points` does."""
        pre = self.preprocess
        pts = check_points(obj, "points", min_points=max(pre.min_points, self.config.normal_k))
        keep_ratio = 1.0
        if len(pts) > pre.max_points:
            rng = np.random.default_rng(self.config.seed)
            pts = pts[np.sort(rng.choice(len(pts), size=pre.max_points, replace=False))]
            keep_ratio = pre.max_points / len(obj)
        return pts[adaptive_outlier_mask(pts, pre, keep_ratio)]

    # -- planning

    def plan(self, observation: Observation | object, *, max_grasps: int | None = None) -> PlanResult:
        """Plan geometric grasps on one object (the :class:`~pcfgrasp.inference.result.Planner` protocol).

        Args:
            observation: an :class:`~pcfgrasp.observation.Observation` (object points, or depth + K +
                mask / segmap, with an optional ``T_robot_camera`` that adds the robot-frame poses and,
                with ``score_filter=True``, the score filter, and optional ``scene_points`` for the
                collision check: default every valid depth pixel for depth input, the object points for
                point input), or (N, 3) object points in metres, camera frame (N >= 64). Depth is scaled
                by the observation's ``depth_scale``; ``z_range`` and ``min_points`` are
                ``preprocess``'s.
            max_grasps: overrides ``config.max_grasps`` for this call.

        Returns:
            A :class:`~pcfgrasp.inference.result.PlanResult`, best first: camera-frame poses, contact
            widths, openings ``min(width + 0.005, 0.08)``, scores, final scores (the scores, or the score
            filter's), contacts (the -x finger's, see
            :func:`~pcfgrasp.inference.geometric.antipodal_cloud_grasps`), ``points`` (the farthest-point
            samples the pairs were searched among), ``completion=None``, ``mean`` (of ``points``),
            ``indices`` (into ``points``: an antipodal grasp's first contact, a region grasp's sample
            nearest to its anchor), ``poses_robot`` with ``T_robot_camera``, timings (ms: ``input``,
            ``fps``, ``normals``, ``pairs``, ``region``, ``collision``, ``filters``, ``total``) and
            ``info`` (``method="antipodal_baseline"``, ``trained=False``, ``mode``, ``grasp_kinds``:
            ``"antipodal"`` or ``"region"`` per grasp, counts).

        Raises:
            ValueError: bad or unusable input (the message names the argument).
        """
        cfg = self.config
        k = cfg.max_grasps if max_grasps is None else check_int(max_grasps, "max_grasps", 1)
        if not isinstance(observation, Observation):
            if observation is not None:
                as_array(observation, "points", "fiu")  # the baseline's own dtype check comes first
            observation = Observation(points=observation)
        T = observation.T_robot_camera
        timings: dict[str, float] = {}
        t_start = time.perf_counter()
        pre = self.preprocess
        if observation.kind == "points":
            obj = as_array(observation.points, "points", "fiu")
        else:
            obj = observation.object_points(pre.z_range, pre.min_points)
        scene = observation.scene_cloud(pre.z_range)
        clean = self._clean(obj)
        t_in = time.perf_counter()
        timings["input"] = (t_in - t_start) * 1e3
        out = search_grasps(clean, cfg, clean if scene is None else scene, None, None, max_grasps=k)
        timings.update(out["timings"])
        t_f = time.perf_counter()
        poses, scores = out["poses"], out["scores"]
        final = scores.copy()
        order = np.arange(len(scores))
        if self.score_filter and T is not None and len(poses):
            final = score_filter(poses, scores, T)
            order = np.argsort(-final, kind="stable")
        poses, final = poses[order], final[order]
        widths = out["widths"][order]
        kinds = tuple(KIND_NAMES[k] for k in out["kinds"][order])
        samples = out["samples"]
        timings["filters"] = (time.perf_counter() - t_f) * 1e3
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return PlanResult(
            poses=poses,
            widths=widths,
            openings=np.asarray(opening_from_width(widths), dtype=np.float64),
            scores=scores[order],
            final_scores=final,
            contacts=out["contacts"][order],
            points=samples,
            completion=None,
            mean=samples.mean(axis=0),
            indices=out["contact_indices"][order],
            poses_robot=None if T is None else T @ poses,
            T_robot_camera=T,
            joints=None,
            timings=timings,
            info={
                "method": "antipodal_baseline",
                "trained": False,
                "weights": None,
                "network": "antipodal_baseline",
                "n_input_points": len(obj),
                "n_clean_points": len(clean),
                **out["stats"],
                "grasp_kinds": kinds,
                "n_unreachable": 0,
                "score_filter": bool(self.score_filter and T is not None),
                "config": dataclasses.asdict(cfg),
            },
        )
