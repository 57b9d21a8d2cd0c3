"""Scene mode: grasps for several objects of one observation, grouped by object id.

A scene is an :class:`~pcfgrasp.observation.Observation` with a segmentation map (depth input) or
per-point labels (point input) whose labels ``> 0`` are objects (0 the background, negative nothing).
:func:`plan_scene` plans every requested object with any :class:`~pcfgrasp.inference.result.Planner`,
each time against the whole observed scene (every valid depth pixel, or every point): the other objects
and the table are obstacles for each object's grasps. :class:`ScenePlan` holds the results by object id and
writes them, grouped by object, in every output format of :func:`pcfgrasp.inference.writers.write_results`.

Frames and units as :mod:`pcfgrasp.inference.result`: camera frame of the observation, metres.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.inference.result import Planner, PlanResult, _jsonable
from pcfgrasp.observation import Observation

__all__ = ["ScenePlan", "plan_scene"]


@dataclass
class ScenePlan:
    """The grasps of several objects of one scene.

    Attributes:
        results: ``{object id: PlanResult}`` for every object planned (a result may hold no grasp),
            ascending ids.
        skipped: ``{object id: reason}`` for requested objects that could not be planned (too few valid
            points, ...): one line each, as the single-object planner would raise it.
        T_robot_camera: (4, 4) camera pose in the robot base frame, or ``None``.
        timings: ``{"total": ms}`` for the whole scene.
    """

    results: dict[int, PlanResult]
    skipped: dict[int, str] = field(default_factory=dict)
    T_robot_camera: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return sum(len(r) for r in self.results.values())

    def __getitem__(self, object_id: int) -> PlanResult:
        return self.results[int(object_id)]

    @property
    def pregrasp_offset(self) -> float:
        """The planner's pre-grasp distance, metres, as its results carry it (where :meth:`save` puts the
        pre-grasp TCP poses; 0.1 for a scene without results)."""
        return next((r.pregrasp_offset for r in self.results.values()), 0.1)

    @property
    def object_ids(self) -> list[int]:
        """The planned object ids, ascending."""
        return sorted(self.results)

    def best(self) -> tuple[int, int] | None:
        """``(object id, grasp index)`` of the grasp with the highest final score in the scene, or
        ``None`` when no object got a grasp."""
        best = None
        for oid in self.object_ids:
            r = self.results[oid]
            if len(r) and (best is None or r.final_scores[0] > self.results[best[0]].final_scores[0]):
                best = (oid, 0)
        return best

    def arrays(self) -> dict[str, np.ndarray]:
        """Every grasp of the scene, grouped by object id (ascending) and best first within an object:
        ``object_ids`` (M,) int64, ``poses`` (M, 4, 4), ``widths``, ``openings``, ``scores``,
        ``final_scores`` (M,), ``contacts`` (M, 3), and ``poses_robot`` (M, 4, 4) with
        ``T_robot_camera``."""
        ids = self.object_ids
        parts = [self.results[o] for o in ids]
        out: dict[str, np.ndarray] = {
            "object_ids": np.concatenate([np.full(len(r), o, dtype=np.int64)
                                          for o, r in zip(ids, parts, strict=True)])
            if parts else np.zeros(0, dtype=np.int64),
        }
        for key in ("poses", "widths", "openings", "scores", "final_scores", "contacts"):
            shape = {"poses": (0, 4, 4), "contacts": (0, 3)}.get(key, (0,))
            out[key] = np.concatenate([getattr(r, key) for r in parts]) if parts else np.zeros(shape)
        if self.T_robot_camera is not None:
            out["poses_robot"] = self.T_robot_camera @ out["poses"]
        return out

    def save(
        self,
        out_dir: str | Path,
        name: str = "grasps",
        formats: Sequence[str] = ("json", "npz", "graspnet"),
        metadata: Mapping[str, Any] | None = None,
    ) -> dict[str, Path]:
        """Write the scene's grasps as one file per format, grouped by object id
        (:func:`pcfgrasp.inference.writers.write_results` with per-grasp ``object_id``: the JSON's
        ``objects`` index and per-grasp ``object_id``, the NPZ's ``object_ids``, the GraspNet array's
        object-id column), and ``<name>_cloud.npz`` with each object's network points
        (``points_<id>``, ``completion_<id>``).

        Returns:
            ``{"json" | "npz" | "graspnet" | "cloud": path}``.
        """
        from pcfgrasp.inference.writers import write_results

        a = self.arrays()
        written = write_results(
            out_dir, a["poses"], a["scores"], a["widths"], final_scores=a["final_scores"],
            contacts=a["contacts"], T_robot_camera=self.T_robot_camera, object_id=a["object_ids"], name=name,
            formats=formats, metadata=self._metadata(metadata), openings=a["openings"],
            pregrasp_offset=self.pregrasp_offset,
        )
        cloud = Path(out_dir) / f"{name}_cloud.npz"
        arrays: dict[str, np.ndarray] = {}
        for o, r in self.results.items():
            arrays[f"points_{o}"] = r.points
            if r.completion is not None:
                arrays[f"completion_{o}"] = r.completion
        np.savez(cloud, **arrays)
        written["cloud"] = cloud
        return written

    def document(self, metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The scene's grasps as the JSON document :meth:`save` writes to ``<name>.json``, grouped by object
        id (:func:`pcfgrasp.inference.writers.grasps_document`), without writing anything.

        Args:
            metadata: extra JSON-serialisable entries of the document's ``metadata``.
        """
        from pcfgrasp.inference.writers import grasps_document

        a = self.arrays()
        return grasps_document(
            a["poses"], a["scores"], a["widths"], final_scores=a["final_scores"], contacts=a["contacts"],
            T_robot_camera=self.T_robot_camera, object_id=a["object_ids"], metadata=self._metadata(metadata),
            openings=a["openings"], pregrasp_offset=self.pregrasp_offset,
        )

    def _metadata(self, metadata: Mapping[str, Any] | None) -> dict[str, Any]:
        """The files' ``metadata``: the scene's timings, each object's timings and info, the skipped objects,
        then ``metadata``."""
        return {
            "timings_ms": self.timings,
            "objects": {str(o): {"timings_ms": r.timings, **_jsonable(r.info)}
                        for o, r in self.results.items()},
            "skipped": {str(o): why for o, why in self.skipped.items()},
            **dict(metadata or {}),
        }


def plan_scene(
    planner: Planner,
    observation: Observation,
    object_ids: Iterable[int] | None = None,
    max_grasps: int | None = None,
) -> ScenePlan:
    """Plan grasps for several objects of one observation (see the module docstring).

    Args:
        planner: any planner (:class:`~pcfgrasp.inference.planner.GraspPlanner`, the baseline, ...).
        observation: depth + K + ``segmap``, or points + ``point_labels``; ``segment_id`` is ignored.
        object_ids: the objects to plan (labels > 0); default every object of the map.
        max_grasps: at most this many grasps per object (default the planner's).

    Returns:
        A :class:`ScenePlan`.

    Raises:
        ValueError: no segmentation (``segmap`` / ``point_labels``), an id that is not in it, or no object
            at all.
    """
    if not isinstance(observation, Observation):
        raise ValueError(f"observation: expected an Observation, got {type(observation).__name__}")
    if observation.segmap is None and observation.point_labels is None:
        raise ValueError("observation: scene mode needs a segmap (depth input) or point_labels (points)")
    present = observation.object_ids()
    if object_ids is None:
        wanted = present
    else:
        wanted = sorted({int(o) for o in object_ids})
        missing = [o for o in wanted if o not in present]
        if missing or any(o <= 0 for o in wanted):
            raise ValueError(
                f"object_ids: {missing or wanted} not among the scene's objects {present} (ids > 0)"
            )
    if not wanted:
        raise ValueError("observation: the segmentation has no object (no label > 0)")
    t0 = time.perf_counter()
    results: dict[int, PlanResult] = {}
    skipped: dict[int, str] = {}
    for oid in wanted:
        try:
            results[oid] = planner.plan(observation.replace(segment_id=oid), max_grasps=max_grasps)
        except ValueError as exc:  # this object is unusable (too few points, ...): the others still plan
            skipped[oid] = " ".join(str(exc).split())
    return ScenePlan(results, skipped, observation.T_robot_camera,
                     {"total": (time.perf_counter() - t0) * 1e3})
