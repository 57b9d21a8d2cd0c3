"""The oracle method of the simulated experiments: the object's own label grasps where it came to rest.

:class:`OraclePlanner` knows what no real planner knows: the object's true mesh, as the robot cell left it on
the table. It labels that resting pose exactly as data v2 does (:func:`pcfgrasp.data.context.label_pose`:
candidates free of the object and the table, scored by the pad-ray quality), takes the label successes
best quality first, then, where too few pass, the best remaining candidates (both pads touch, with
feasible friction and room for the approach), and passes them through the same collision filter against
the observed scene as the network planners (:func:`pcfgrasp.inference.filters.collision_filter`), with
the same opening policy, and through the Panda's IK. Its success rate is the ceiling of the cell and of
the labels: a grasp the labels call good that the cell fails is a fault of the labeller, the execution or
the cell, not of a network.

Frames: the cell's robot base frame has the table top at z = 0 (:mod:`pcfgrasp.evaluation.cell`); results
are in the observation's camera frame like every planner's, with ``poses_robot``.
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from pcfgrasp.arm import PandaIK
from pcfgrasp.data.context import ContextLabelConfig, label_pose
from pcfgrasp.geometry import MAX_OPENING, opening_from_width
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH
from pcfgrasp.geometry.transforms import invert
from pcfgrasp.inference.config import OPENINGS, PlannerConfig
from pcfgrasp.inference.filters import collision_filter, reachability_filter
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.observation import Observation
from pcfgrasp.validation import check_choice, check_int

__all__ = ["ORACLE_VERSION", "OraclePlanner"]

#: Bumped when the oracle's choice of grasps changes (part of its fingerprint in the trial records).
ORACLE_VERSION: int = 2

#: Grasps checked by the collision filter per batch.
_BATCH = 64


class OraclePlanner:
    """Plans the label grasps of a known object in its known resting pose (the module docstring).

    Args:
        mesh_robot: the target object's mesh in the robot base frame (table top z = 0), metres, as the
            cell left it (``RobotCell.objects[id].world_mesh(client)``).
        labels: the labeller's settings (default :class:`~pcfgrasp.data.context.ContextLabelConfig`).
        collision: apply the collision filter against the observed scene (as the network planners do).
        opening: ``"full"``, ``"predicted"`` or ``"auto"``
            (:class:`~pcfgrasp.inference.config.PlannerConfig`); the predicted opening is the label's
            closing width + 5 mm.
        planner: the collision filter's settings are taken from this config (approach, margin, minimum
            points, hand model, preprocessing z-range of the scene cloud).
        reachability: keep only grasps the Panda reaches (pre-grasp and grasp IK, as the cell executes
            them: :func:`pcfgrasp.inference.filters.reachability_filter`); the oracle knows the robot.
        max_checks: at most this many grasps go through the collision filter.
        seed: seed of the candidate sampling.
    """

    def __init__(
        self,
        mesh_robot: trimesh.Trimesh,
        labels: ContextLabelConfig | None = None,
        collision: bool = True,
        opening: str = "full",
        planner: PlannerConfig | None = None,
        reachability: bool = True,
        max_checks: int = 1024,
        seed: int = 0,
    ) -> None:
        if not isinstance(mesh_robot, trimesh.Trimesh) or len(mesh_robot.faces) == 0:
            raise ValueError("mesh_robot: expected a non-empty trimesh.Trimesh")
        self.mesh = mesh_robot
        self.labels = ContextLabelConfig() if labels is None else labels
        self.collision = bool(collision)
        self.opening = check_choice(opening, "opening", OPENINGS)
        self.planner = PlannerConfig() if planner is None else planner
        self.reachability = bool(reachability)
        self.max_checks = int(check_int(max_checks, "max_checks"))
        self.seed = int(check_int(seed, "seed", 0))
        self._ik: PandaIK | None = None

    def close(self) -> None:
        """Free the IK solver's PyBullet client (if one was created)."""
        if self._ik is not None:
            self._ik.close()
            self._ik = None

    def plan(self, observation: Observation, /, *, max_grasps: int | None = None) -> PlanResult:
        """The best label grasps that pass the collision filter (the Planner protocol).

        Args:
            observation: the cell's observation (its ``T_robot_camera`` is required; the scene cloud for
                the collision filter is every valid depth pixel).
            max_grasps: at most this many grasps (default ``PlannerConfig.max_grasps``).
        """
        if not isinstance(observation, Observation):
            raise ValueError(f"observation: expected an Observation, got {type(observation).__name__}")
        T_rc = observation.T_robot_camera
        if T_rc is None:
            raise ValueError("T_robot_camera: the oracle needs the camera pose in the robot frame")
        k = self.planner.max_grasps if max_grasps is None else int(check_int(max_grasps, "max_grasps"))
        t0 = time.perf_counter()
        lab = label_pose(self.mesh, self.labels, self.seed)
        t1 = time.perf_counter()
        # the label successes first, then the best of the rest (both pads touch, feasible friction and
        # room for the approach): the best grasps available for this pose (already best quality first)
        good = np.flatnonzero(lab.quality > 0)
        T_cr = invert(T_rc)
        poses = T_cr[None] @ lab.transforms[good]
        widths = np.nan_to_num(lab.width[good], nan=MAX_OPENING)
        predicted = np.asarray(opening_from_width(widths), dtype=np.float64)
        full = np.full(len(good), MAX_OPENING)
        openings = predicted.copy() if self.opening == "predicted" else full
        scene = observation.scene_cloud(self.planner.preprocess.z_range) if self.collision else None
        chosen: list[int] = []
        n_checked = n_coll = n_unreach = 0
        cfg = self.planner
        for start in range(0, min(len(good), self.max_checks), _BATCH):
            if len(chosen) >= k:
                break
            idx = np.arange(start, min(start + _BATCH, len(good), self.max_checks))
            ok = np.ones(len(idx), dtype=bool)
            if scene is not None and len(scene):
                checks = [predicted] if self.opening == "predicted" else [predicted, full]
                free = [collision_filter(poses[idx], o[idx], scene, cfg.collision_approach,
                                         cfg.collision_margin, cfg.collision_min_points,
                                         hand_model=cfg.collision_hand)
                        for o in checks]
                if self.opening == "auto":
                    # fully open where that is free, else the predicted opening (which must be free)
                    openings[idx] = np.where(free[1], full[idx], predicted[idx])
                    ok = free[0]
                else:
                    ok = np.logical_and.reduce(free)
            n_checked += len(idx)
            n_coll += int((~ok).sum())
            if self.reachability and ok.any():
                if self._ik is None:
                    self._ik = PandaIK()
                robot = lab.transforms[good][idx[ok]]
                reach, _ = reachability_filter(robot, cfg.pregrasp_offset, ik=self._ik)
                n_unreach += int((~reach).sum())
                ok[np.flatnonzero(ok)[~reach]] = False
            chosen.extend(idx[ok].tolist())
        sel = np.asarray(chosen[:k], dtype=np.int64)
        # the -x pad's contact (camera frame); where its centre ray misses, the pad centre itself
        pose = poses[sel]
        pad = pose[:, :3, 3] + GRIPPER_DEPTH * pose[:, :3, 2] - widths[sel, None] / 2 * pose[:, :3, 0]
        c = lab.contacts[good][sel, 0] @ T_cr[:3, :3].T + T_cr[:3, 3] if len(sel) else np.zeros((0, 3))
        contacts = np.where(np.isfinite(c), c, pad)
        obj = observation.object_points(self.planner.preprocess.z_range, 1)
        mean = np.asarray(obj, dtype=np.float64).mean(axis=0)
        quality = lab.quality[good][sel]
        t2 = time.perf_counter()
        return PlanResult(
            poses=poses[sel],
            widths=widths[sel],
            openings=openings[sel],
            scores=quality,
            final_scores=quality,
            contacts=contacts,
            points=np.asarray(obj, dtype=np.float64),
            completion=None,
            mean=mean,
            indices=sel,
            poses_robot=lab.transforms[good][sel],
            T_robot_camera=T_rc,
            pregrasp_offset=cfg.pregrasp_offset,
            timings={"labels": (t1 - t0) * 1e3, "filters": (t2 - t1) * 1e3, "total": (t2 - t0) * 1e3},
            info={"method": "oracle", "trained": False, "weights": None, "network": "oracle",
                  "n_candidates": len(lab), "n_label_successes": int(lab.success.sum()),
                  "n_below_threshold": int((~lab.success[good][sel]).sum()), "n_checked": n_checked,
                  "n_collisions": n_coll, "n_unreachable": n_unreach, "n_input_points": len(obj)},
        )
