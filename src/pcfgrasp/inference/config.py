"""Settings of the grasp planner (:class:`PlannerConfig`), validated on construction."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pcfgrasp.inference.filters import HAND_MODELS
from pcfgrasp.inference.preprocess import PreprocessConfig
from pcfgrasp.inference.select import DEFAULT_THRESHOLD
from pcfgrasp.validation import check_bool, check_choice, check_int, check_number

__all__ = ["OPENINGS", "PRECISIONS", "PlannerConfig"]

#: Numeric precisions of the network: fp32, bf16 autocast, or bf16 where the device supports it.
PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "auto")
#: ``PlannerConfig.opening`` choices.
OPENINGS: tuple[str, ...] = ("full", "predicted", "auto")

_DISTANCE = "a non-negative distance in metres"


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`~pcfgrasp.inference.planner.GraspPlanner` (lengths in metres).

    Input and network:
        preprocess: depth back-projection, outlier removal and FPS settings
            (:class:`~pcfgrasp.inference.preprocess.PreprocessConfig`); its ``n_points`` must equal the
            network's ``num_points`` (1024).
        precision: ``"auto"`` (bf16 autocast where the device supports bf16 natively, else fp32),
            ``"fp32"`` or ``"bf16"`` (the device must support it). The point geometry always stays fp32
            (bf16's effect: ``docs/measurements.md``, section "Planner: opening and precision").

    Selection (Contact-GraspNet's spread-out top-k, :func:`~pcfgrasp.inference.select.select_grasps`):
        max_grasps: hard limit on the number of grasps returned (>= 1).
        score_threshold: the spread-out stage takes grasps whose final score is above this
            (Contact-GraspNet: 0.23).
        min_distance: optional minimum spacing of the spread-out contacts.
        max_spread: how many grasps the spread-out stage may take (default ``max_grasps``).
        fill_threshold: grasps that fill up to ``max_grasps`` after the spread-out stage must score above
            this; ``None`` allows any score (Contact-GraspNet fills with the best remaining).

    Score filter (the paper's ScF, METHOD.md section 4):
        score_filter: apply it when a ``T_robot_camera`` is given: final score = ``sigmoid(A . a_hat) *
            score``.
        robot_base_xy: (x, y) of the robot base origin in the robot frame (use it when
            ``T_robot_camera`` is given in a frame whose origin is not the arm's base).
        score_position: which point of a grasp ``A`` starts from: ``"base"`` (the pose translation, the
            paper's grasp origin) or ``"contact"`` (the finger-pad centre).

    Opening (not in the paper; why: ``docs/measurements.md``, section "Planner: opening and precision"):
        opening: the commanded finger opening of every grasp, which a robot opens to before the approach:
            ``"full"`` (0.08 m; the collision filter checks the hand both fully open and at the predicted
            opening), ``"predicted"`` (``min(width + 0.005, 0.08)`` from the width head, as
            Contact-GraspNet and the paper; the collision filter checks that opening) or ``"auto"`` (per
            grasp: fully open where the fully open hand is collision-free, else the predicted opening;
            the predicted opening must be free either way; without the collision filter the same as
            ``"full"``). The predicted width is returned in ``PlanResult.widths`` in every case.
        opening_fit_check: with ``opening="full"``, also require the hand at the *predicted* opening to
            be collision-free (the network's grasp fits the object), as well as the fully open hand
            (default ``True``); ``False`` checks only the fully open hand, the opening the robot uses.
            Only meaningful with ``"full"`` (``"predicted"`` and ``"auto"`` need the predicted opening).

    Collision filter (beyond the paper, :func:`~pcfgrasp.inference.filters.collision_filter`):
        collision: reject grasps whose open hand or straight approach path holds scene points (default
            on, as in ``pcfgrasp predict`` and the demo: without it grasps pass through the table and
            neighbouring objects). The scene is the observation's ``scene_points``, else every valid depth
            pixel (depth input) or every labelled point (scene point clouds), else the object points;
            only its part within the hand's reach of the object is checked.
        collision_approach: approach path length checked, metres (at least ``pregrasp_offset``: the robot's
            straight move from the pre-grasp must lie inside the checked path).
        collision_margin: clearance added around the hand.
        collision_min_points: scene points that make a collision (tolerates isolated depth noise).
        collision_max_points: the scene cloud is reduced to a random subset of this many points first.
        collision_hand: the hand body: ``"box"`` (the bounds of the hand's collision mesh) or ``"hull"``
            (its convex hull; :func:`~pcfgrasp.inference.filters.collision_counts`).
        completion_collision_min_points: with a network that completes the shape (``pcf``,
            ``on_completion``), also reject grasps whose open hand or approach path holds at least this
            many points of the *completed* object (the side the camera does not see; the same openings,
            approach and hand model as the collision filter, no margin); 0 turns the check off. Not in
            the paper; why: ``docs/measurements.md``, section "Completion-aware collision filter".

    Support plane (beyond the paper, :func:`~pcfgrasp.inference.filters.support_plane`):
        support_plane: fit the plane the object stands on to the collision scene (RANSAC) and reject
            grasps whose open hand or approach path goes below it
            (:func:`~pcfgrasp.inference.filters.support_clearance`): the table continues behind the
            object, where the camera sees no table points for the collision filter. No plane found (no
            scene, or no plane under the object): no check. On by default (with the collision filter's
            scene); why: ``docs/measurements.md``, section "The support plane".
        support_margin: the clearance the hand must keep above the plane, metres.

    Closing and reachability filters (beyond the paper):
        closing_min_points: reject grasps with fewer than this many observed object points between the
            open fingers at the commanded opening (:func:`~pcfgrasp.inference.filters.closing_filter`: the
            hand would close on nothing); 0 turns the check off.
        reachability: reject grasps the Panda cannot reach (IK of pre-grasp and grasp, verified by forward
            kinematics; :func:`~pcfgrasp.inference.filters.reachability_filter`). Needs ``T_robot_camera``.
        pregrasp_offset: pre-grasp distance behind the grasp along -approach, metres: where the
            reachability filter solves the pre-grasp and where the results' pre-grasp TCP poses lie.

    Runtime:
        threads: torch's intra-op CPU threads while a call plans (restored afterwards): 0 (default)
            picks them per call from the cores that other processes leave free at that moment
            (:func:`pcfgrasp._runtime.free_cores`, at least 1), so that a busy robot computer does not
            make the threads wait on each other; a positive count fixes them.

    Budget and randomness:
        max_filter_checks: at most this many grasps are checked by the lazy filters per call once one
            has passed (they run on the selected grasps only, see :mod:`pcfgrasp.inference.planner`).
        max_filter_checks_empty: while no grasp has passed, checking goes on up to this many grasps
            (``None``: every network grasp) and stops as soon as one passes. Not in Contact-GraspNet; why:
            with the budget of 256 alone, a demo banana whose 256 best grasps all touched the table got no
            grasp although lower-ranked ones were free (``docs/measurements.md``, section "Planner: grasps
            on every graspable scene").
        seed: seed of the random subsampling of huge clouds (input and collision scene).
    """

    # -- input and network
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    precision: str = "auto"
    # -- selection
    max_grasps: int = 50
    score_threshold: float = DEFAULT_THRESHOLD
    min_distance: float | None = None
    max_spread: int | None = None
    fill_threshold: float | None = None
    # -- score filter
    score_filter: bool = True
    robot_base_xy: tuple[float, float] = (0.0, 0.0)
    score_position: str = "base"
    # -- opening (a departure from the paper: it commands the predicted opening)
    opening: str = "full"
    opening_fit_check: bool = True
    # -- collision filter (beyond the paper)
    collision: bool = True
    collision_approach: float = 0.1
    collision_margin: float = 0.002
    collision_min_points: int = 3
    collision_max_points: int = 20_000
    collision_hand: str = "box"
    completion_collision_min_points: int = 0
    # -- support plane (beyond the paper)
    support_plane: bool = True
    support_margin: float = 0.0
    # -- closing and reachability filters (beyond the paper)
    closing_min_points: int = 0
    reachability: bool = False
    pregrasp_offset: float = 0.1
    # -- runtime (not in the paper: CPU threads chosen per call for a shared machine)
    threads: int = 0
    # -- budget and randomness
    max_filter_checks: int = 256
    max_filter_checks_empty: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        put = object.__setattr__
        if isinstance(self.preprocess, Mapping):
            put(self, "preprocess", PreprocessConfig(**self.preprocess))
        if not isinstance(self.preprocess, PreprocessConfig):
            raise ValueError(f"preprocess: expected a PreprocessConfig, got {type(self.preprocess).__name__}")
        for name, choices in (("precision", PRECISIONS), ("opening", OPENINGS),
                              ("score_position", ("base", "contact")), ("collision_hand", HAND_MODELS)):
            check_choice(getattr(self, name), name, choices)
        for name in ("score_filter", "collision", "reachability", "opening_fit_check", "support_plane"):
            check_bool(getattr(self, name), name)
        if not self.opening_fit_check and self.opening != "full":
            raise ValueError(
                f"opening_fit_check: False is only possible with opening='full' (got opening="
                f"{self.opening!r}, which commands or falls back to the predicted opening)"
            )
        for name, lowest in (("max_grasps", 1), ("collision_min_points", 1), ("collision_max_points", 1),
                             ("completion_collision_min_points", 0), ("closing_min_points", 0),
                             ("max_filter_checks", 1), ("seed", 0), ("threads", 0)):
            check_int(getattr(self, name), name, lowest)
        if self.max_spread is not None:
            check_int(self.max_spread, "max_spread", 0)
        if self.max_filter_checks_empty is not None:
            check_int(self.max_filter_checks_empty, "max_filter_checks_empty", 0)
        for name in ("score_threshold", "fill_threshold"):
            if getattr(self, name) is not None:
                put(self, name, check_number(getattr(self, name), name))
        for name in ("min_distance", "collision_approach", "collision_margin", "pregrasp_offset",
                     "support_margin"):
            if getattr(self, name) is not None:
                put(self, name, check_number(getattr(self, name), name, 0.0, what=_DISTANCE))
        put(self, "robot_base_xy", _xy(self.robot_base_xy))
        if self.collision and self.pregrasp_offset > self.collision_approach + 1e-12:
            raise ValueError(
                f"pregrasp_offset: {self.pregrasp_offset} m exceeds collision_approach "
                f"({self.collision_approach} m): the straight move from the pre-grasp would leave the path "
                "the collision filter checks; raise collision_approach too"
            )

    def replace(self, **changes: Any) -> PlannerConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _xy(value: object) -> tuple[float, float]:
    """``robot_base_xy`` as a finite (x, y) pair of floats."""
    try:
        bx, by = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"robot_base_xy: expected (x, y) in metres, got {value!r}") from exc
    if not (math.isfinite(bx) and math.isfinite(by)):
        raise ValueError(f"robot_base_xy: expected finite (x, y) in metres, got {value!r}")
    return bx, by
