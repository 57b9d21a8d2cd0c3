"""What a planner returns (:class:`PlanResult`) and what every planner offers (:class:`Planner`).

Frames: ``camera`` is the OpenCV camera frame of the observation; ``robot`` the robot base frame, reached
with ``T_robot_camera`` (``p_r = R p_c + t``). Gripper frame: ACRONYM Panda (origin at the hand base, +z
approach, +x closing). Units: metres.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pcfgrasp.observation import Observation

__all__ = ["PlanResult", "Planner"]


@runtime_checkable
class Planner(Protocol):
    """A grasp planner: an :class:`~pcfgrasp.observation.Observation` in, ranked grasps out.

    :class:`~pcfgrasp.inference.planner.GraspPlanner` (the PCF-Grasp network) and
    :class:`~pcfgrasp.inference.baseline.AntipodalPlanner` (the geometric baseline) implement it.
    """

    def plan(self, observation: Observation, /, *, max_grasps: int | None = None) -> PlanResult:
        """Plan grasps on the observation's target, best first (at most ``max_grasps``)."""
        ...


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
        pregrasp_offset: the planner's pre-grasp distance, metres (``PlannerConfig.pregrasp_offset``):
            where :meth:`save` puts the pre-grasp TCP poses.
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
    pregrasp_offset: float = 0.1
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
        """Write the grasps (:func:`pcfgrasp.inference.writers.write_results`) and ``<name>_cloud.npz``.

        The JSON file has every grasp as a 4x4 matrix and as position + quaternion (xyzw), with width,
        the commanded opening (``openings``), score and final score, in the camera frame and (with
        ``T_robot_camera``) the robot frame; the NPZ file has the same arrays; ``<name>_graspnet.npy`` is
        a GraspNet-API ``GraspGroup`` array (camera frame, final scores, the openings as its widths).
        ``<name>_cloud.npz`` holds ``points``, ``completion`` and ``mean``.

        Returns:
            ``{"json" | "npz" | "graspnet" | "cloud": path}``.
        """
        from pcfgrasp.inference.writers import write_results

        written = write_results(
            out_dir, self.poses, self.scores, self.widths, final_scores=self.final_scores,
            contacts=self.contacts, T_robot_camera=self.T_robot_camera, name=name, formats=formats,
            metadata=self._metadata(metadata), openings=self.openings, pregrasp_offset=self.pregrasp_offset,
        )
        cloud = Path(out_dir) / f"{name}_cloud.npz"
        arrays = {"points": self.points, "mean": self.mean}
        if self.completion is not None:
            arrays["completion"] = self.completion
        np.savez(cloud, **arrays)
        written["cloud"] = cloud
        return written

    def document(self, metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The grasps as the JSON document :meth:`save` writes to ``<name>.json``
        (:func:`pcfgrasp.inference.writers.grasps_document`), without writing anything.

        Args:
            metadata: extra JSON-serialisable entries of the document's ``metadata`` (after ``timings_ms``
                and the scalar ``info`` entries, as :meth:`save` stores them).
        """
        from pcfgrasp.inference.writers import grasps_document

        return grasps_document(
            self.poses, self.scores, self.widths, final_scores=self.final_scores, contacts=self.contacts,
            T_robot_camera=self.T_robot_camera, metadata=self._metadata(metadata), openings=self.openings,
            pregrasp_offset=self.pregrasp_offset,
        )

    def _metadata(self, metadata: Mapping[str, Any] | None) -> dict[str, Any]:
        """The files' ``metadata``: the timings, the scalar ``info`` entries, then ``metadata``."""
        return {"timings_ms": self.timings, **_jsonable(self.info), **dict(metadata or {})}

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
            lines.append(f"({self.why_empty()})")
        return "\n".join(lines)

    def why_empty(self) -> str | None:
        """Why no grasp was returned, from the counts in ``info``; ``None`` when there are grasps.

        Names what rejected the checked grasps (collision with the observed scene or the completed
        object, reach, an empty closing region) and how many network grasps were never checked because
        the lazy filters' budget (``PlannerConfig.max_filter_checks_empty``) ran out.
        """
        if len(self):
            return None
        info = self.info
        n = int(info.get("n_candidates", 0))
        if n == 0:
            return "the network proposed no grasp"
        checked = int(info.get("n_checked", 0))
        if checked == 0:
            return f"no grasp passed the filters: none of the {n} network grasps passed the score thresholds"
        causes = [f"{int(info[key])} {what}" for key, what in (
            ("n_collisions", "collide with the observed scene"),
            ("n_completion_collisions", "collide with the completed object's unseen side"),
            ("n_below_support", "go below the table plane"),
            ("n_unreachable", "are out of the arm's reach"),
            ("n_empty", "would close on nothing"),
        ) if int(info.get(key, 0))]
        text = f"no grasp passed the filters: of the {checked} best of {n} network grasps, " + (
            ", ".join(causes) or "none passed")
        if checked < n:
            text += f"; {n - checked} were not checked (PlannerConfig.max_filter_checks_empty)"
        if int(info.get("n_collisions", 0)) == checked:
            text += ("; when every grasp collides, the object may lie where a parallel gripper cannot take "
                     "it from the table (flat on a large face, upside down)")
        return text


def _jsonable(info: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, (np.integer, np.floating)):
            v = v.item()
        if isinstance(v, (str, int, float, bool)) or v is None:
            out[k] = v
    return out
