"""Grasp labels in context: every candidate of every resting pose, free of the object and of the table.

:func:`label_in_context` labels one object the way data v2 does (v1 labelled the free-floating object and
filtered its grasps per view, :mod:`pcfgrasp.data.table`):

1. the object's resting poses on a table (:func:`pcfgrasp.data.scenes.resting_poses`: those that together
   hold ``coverage`` of trimesh's stable-pose probability);
2. per pose, ``n_candidates`` antipodal candidates (:func:`pcfgrasp.data.antipodal.sample_antipodal_grasps`)
   on the posed mesh whose open hand and its straight ``approach_distance`` approach stay above the table
   (:func:`pcfgrasp.data.table.hand_above_table`, exact) and are free of the object (the swept hand of
   :class:`pcfgrasp.data.collision.GripperCollisionChecker`, exact FCL);
3. every candidate scored by :func:`pcfgrasp.data.quality.pad_ray_quality`; candidates whose closing
   fingers would dip into the table (checked at the closing width) are dropped, so every kept grasp is
   possible on the table as it is.

Frames: the grasps are stored in the mesh frame M (as ACRONYM's); pose ``p`` maps M into the table frame
(z up, table top z = 0, centre of mass above the origin). Units: metres.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from pcfgrasp.data.antipodal import AntipodalConfig, sample_antipodal_grasps
from pcfgrasp.data.collision import GripperCollisionChecker
from pcfgrasp.data.contacts import finger_contacts
from pcfgrasp.data.quality import PadRayConfig, pad_ray_quality
from pcfgrasp.data.scenes import resting_poses
from pcfgrasp.data.table import hand_above_table
from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.gripper import PANDA, PandaGripper
from pcfgrasp.validation import check_int, check_number

__all__ = ["ContextLabelConfig", "ContextLabels", "label_in_context", "label_pose"]


@dataclass(frozen=True)
class ContextLabelConfig:
    """Settings of :func:`label_in_context` (lengths in metres).

    Attributes:
        coverage: the resting poses kept hold at least this much of the stable-pose probability ...
        max_poses: ... with at most this many poses.
        n_candidates: candidates drawn per pose (the issue's floor: 2000).
        approach_distance: the straight approach checked against the object and the table.
        table_clearance: the hand must stay this high above the table top (negative tolerates grazing).
        antipodal: the candidate sampler's settings (its ``max_rounds`` bounds the effort per pose).
        quality: the labeller's settings (:class:`~pcfgrasp.data.quality.PadRayConfig`).
    """

    # -- resting poses
    coverage: float = 0.95
    max_poses: int = 16
    # -- candidates
    n_candidates: int = 2000
    approach_distance: float = 0.1
    table_clearance: float = 0.0
    antipodal: AntipodalConfig = field(default_factory=lambda: AntipodalConfig(max_rounds=80))
    # -- labeller
    quality: PadRayConfig = field(default_factory=PadRayConfig)

    def __post_init__(self) -> None:
        check_number(self.coverage, "coverage", 0.0, 1.0, "a fraction in (0, 1]", open_lo=True)
        check_int(self.max_poses, "max_poses")
        check_int(self.n_candidates, "n_candidates")
        check_number(self.approach_distance, "approach_distance", 0.0, what="a non-negative distance")
        check_number(self.table_clearance, "table_clearance")
        if not isinstance(self.antipodal, AntipodalConfig):
            raise ValueError(f"antipodal: expected an AntipodalConfig, got {type(self.antipodal).__name__}")
        if not isinstance(self.quality, PadRayConfig):
            raise ValueError(f"quality: expected a PadRayConfig, got {type(self.quality).__name__}")


@dataclass
class ContextLabels:
    """Labelled grasps of one object in all its resting poses (N grasps over P poses).

    Attributes:
        poses: (P, 4, 4) resting poses, mesh frame -> table frame.
        pose_probabilities: (P,) their stable-pose probabilities.
        transforms: (N, 4, 4) gripper poses in the mesh frame.
        pose_index: (N,) int64, the resting pose each grasp belongs to.
        quality: (N,) pad-ray quality (higher is better).
        success: (N,) bool, ``quality >= threshold``.
        width: (N,) closing width at first contact, metres.
        friction: (N,) friction coefficient the contacts need.
        contacts: (N, 2, 3) the training contacts: the hits of the rays from the -x and +x pad centres
            toward each other (:func:`pcfgrasp.data.contacts.finger_contacts`), mesh frame; NaN where
            ``contact_valid`` is False.
        contact_valid: (N,) bool, both pad-centre rays hit within the opening.
        n_drawn: (P,) candidates the sampler returned per pose (before the closing-table check).
        seconds: wall time per step (``poses``, ``sample``, ``quality``), s.
    """

    poses: np.ndarray
    pose_probabilities: np.ndarray
    transforms: np.ndarray
    pose_index: np.ndarray
    quality: np.ndarray
    success: np.ndarray
    width: np.ndarray
    friction: np.ndarray
    contacts: np.ndarray
    contact_valid: np.ndarray
    n_drawn: np.ndarray
    seconds: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.transforms)

    def for_pose(self, p: int) -> np.ndarray:
        """(n,) indices of the grasps of resting pose ``p``."""
        return np.flatnonzero(self.pose_index == p)


def label_pose(
    posed: trimesh.Trimesh,
    config: ContextLabelConfig | None = None,
    rng: np.random.Generator | int | None = 0,
    gripper: PandaGripper = PANDA,
) -> ContextLabels:
    """Label the grasps of an object already resting on the table (steps 2-3 of the module docstring).

    Args:
        posed: the object in the table frame (z up, table top z = 0), metres: e.g. where a simulation
            left it.
        config: settings (its ``coverage`` and ``max_poses`` are not used).
        rng: a NumPy Generator or seed.
        gripper: the hand model.

    Returns:
        :class:`ContextLabels` with one pose (the identity): grasps in the table frame, best quality first.
    """
    if not isinstance(posed, trimesh.Trimesh) or len(posed.faces) == 0:
        raise ValueError("posed: expected a non-empty trimesh.Trimesh")
    cfg = ContextLabelConfig() if config is None else config
    if not isinstance(cfg, ContextLabelConfig):
        raise ValueError(f"config: expected a ContextLabelConfig, got {type(cfg).__name__}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    seconds = {"poses": 0.0, "sample": 0.0, "quality": 0.0}
    opening = float(cfg.antipodal.opening)

    def above(world: np.ndarray) -> np.ndarray:
        return hand_above_table(world, cfg.approach_distance, cfg.table_clearance, (opening,), gripper)

    t = time.perf_counter()
    checker = GripperCollisionChecker(posed, opening, gripper, approach_distance=cfg.approach_distance)
    cands = sample_antipodal_grasps(posed, cfg.n_candidates, cfg.antipodal, gen, checker, gripper,
                                    accept=above)
    seconds["sample"] = time.perf_counter() - t
    t = time.perf_counter()
    world = cands.transforms
    q = pad_ray_quality(posed, world, cfg.quality, gripper)
    # the closing fingers stop at the closing width: that sweep must stay above the table too
    closed = np.round(np.clip(np.nan_to_num(q.width, nan=MAX_OPENING), 0.0, opening), 3)
    keep = np.ones(len(world), dtype=bool)
    for w in np.unique(closed):
        sel = closed == w
        keep[sel] = hand_above_table(world[sel], 0.0, cfg.table_clearance, (float(w),), gripper)
    order = np.flatnonzero(keep)[np.argsort(-q.quality[keep], kind="stable")]
    fc = finger_contacts(posed, world[order], float(gripper.max_opening), gripper)
    seconds["quality"] = time.perf_counter() - t
    return ContextLabels(
        poses=np.eye(4)[None],
        pose_probabilities=np.ones(1),
        transforms=world[order],
        pose_index=np.zeros(len(order), dtype=np.int64),
        quality=q.quality[order],
        success=q.success[order],
        width=q.width[order],
        friction=q.friction[order],
        contacts=fc.points,
        contact_valid=fc.valid,
        n_drawn=np.array([len(cands)], dtype=np.int64),
        seconds=seconds,
    )


def label_in_context(
    mesh: trimesh.Trimesh,
    config: ContextLabelConfig | None = None,
    rng: np.random.Generator | int | None = 0,
    gripper: PandaGripper = PANDA,
) -> ContextLabels:
    """Label an object's grasps in each of its resting poses on a table (see the module docstring).

    Args:
        mesh: the object, metres, mesh frame M (watertight for meaningful resting poses).
        config: settings (default :class:`ContextLabelConfig`).
        rng: a NumPy Generator or seed (the same seed gives the same labels).
        gripper: the hand model.

    Returns:
        :class:`ContextLabels` (grasps in M, best quality first within each pose).
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
    cfg = ContextLabelConfig() if config is None else config
    if not isinstance(cfg, ContextLabelConfig):
        raise ValueError(f"config: expected a ContextLabelConfig, got {type(cfg).__name__}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    t0 = time.perf_counter()
    poses, probs = resting_poses(mesh, cfg.coverage, cfg.max_poses)
    seconds = {"poses": time.perf_counter() - t0, "sample": 0.0, "quality": 0.0}
    parts = []
    for T_pose in poses:
        posed = mesh.copy()
        posed.apply_transform(T_pose)
        lab = label_pose(posed, cfg, gen, gripper)
        for k in ("sample", "quality"):
            seconds[k] += lab.seconds[k]
        T_inv = np.linalg.inv(T_pose)  # back into the mesh frame
        lab.transforms = T_inv[None] @ lab.transforms
        lab.contacts = np.einsum("ij,nkj->nki", T_inv[:3, :3], lab.contacts) + T_inv[:3, 3]
        parts.append(lab)
    cat = {k: np.concatenate([getattr(lab, k) for lab in parts])
           for k in ("transforms", "quality", "success", "width", "friction", "contacts", "contact_valid")}
    return ContextLabels(
        poses=poses,
        pose_probabilities=probs,
        pose_index=np.concatenate([np.full(len(lab), p, dtype=np.int64) for p, lab in enumerate(parts)]),
        n_drawn=np.concatenate([lab.n_drawn for lab in parts]),
        seconds=seconds,
        **cat,
    )
