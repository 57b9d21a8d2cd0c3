"""The paper's robot experiments (METHOD.md section 6) in simulation: trials, tables, charts.

Experiments (each one command of ``pcfgrasp sim``, appending to ``trials.jsonl`` and writing
``<experiment>_summary.json``, ``<experiment>_table.md`` and ``<experiment>_chart.png`` in its output
folder):

- ``table1``: the ten test categories x N trials, camera opposite the robot; methods ``pcf`` (the full
  method: PCF network + score filter), ``pointnet`` (the Contact-GraspNet-like baseline), ``on_completion``
  and ``antipodal`` (non-learned floor), and ``cgn`` (Contact-GraspNet trained on ACRONYM, the peer package
  cgn-pytorch: :mod:`pcfgrasp.peers.cgn`) where it is installed.
- ``table3``: the ablation: ``pcf`` with and without the score filter, ``pointnet`` with and without it,
  ``on_completion``.
- ``cameras``: the three camera placements (Fig. 10/12): success and out-of-workspace (unreachable)
  failures per method, with and without the score filter and with the reachability filter.
- ``clutter``: "shelter" and "close" scenes of 6-8 objects, removed one at a time (Table II): grasp
  success rate and share of objects cleared (a round ends after two consecutive failures).

A single-object trial is identified by ``(camera, category, trial)``; its seed (object instance, stable
pose, position, camera jitter, depth noise) derives from the experiment seed and that key only, so every
method sees the same scene and an interrupted run resumes by skipping the trials already in
``trials.jsonl``. Each trial's record is appended as soon as it ends. Because a trial's scene depends only
on its key, single-object experiments may share one output folder: ``table3`` then reuses the ``pcf`` and
``pointnet`` trials that ``table1`` already ran (same seed), and each summary counts only the records of
its own cameras, categories, trial range and methods.

Every method uses the planner's collision filter against the observed scene (the table included): the
training labels know nothing of the table, and a grasp through the table is not a fair test of any
method. Disable with ``collision_filter=False``.

Peer methods (``cgn``, ``cgn_local``) need packages that pcfgrasp does not install
(``scripts/install_peers.sh``): :data:`PEER_DEFAULTS` joins the default lists only where they are
available, and asking for one explicitly where it is not is an error (:func:`run_experiment`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import zlib
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.data.noise import SensorNoise
from pcfgrasp.data.objects import CATEGORIES, TEST_CATEGORIES, UNSEEN_CATEGORIES, make_object
from pcfgrasp.data.quality import PadRayConfig
from pcfgrasp.evaluation.cell import CAMERA_PLACEMENTS, CellConfig, RobotCell
from pcfgrasp.inference.scene import plan_scene

__all__ = [
    "EXPERIMENTS",
    "METHODS",
    "PEER_DEFAULTS",
    "ExperimentConfig",
    "MethodSpec",
    "default_methods",
    "read_records",
    "run_clutter_round",
    "run_experiment",
    "run_trial",
    "summarise",
]


@dataclass(frozen=True)
class MethodSpec:
    """A grasp method under test.

    Attributes:
        name: its name in tables.
        kind: ``"network"`` (a :class:`~pcfgrasp.inference.planner.GraspPlanner` with shipped weights),
            ``"antipodal"`` (the geometric baseline), ``"oracle"``
            (:class:`~pcfgrasp.evaluation.oracle.OraclePlanner`: the object's own labels in its true pose),
            ``"cgn"`` (:class:`~pcfgrasp.peers.cgn.CGNPlanner`: Contact-GraspNet from the peer package
            cgn-pytorch, where installed) or ``"random"`` (untrained random network: harness tests only).
        weights: shipped weights name (``pcfgrasp/weights/<weights>_grasp.safetensors``) or, for
            ``"random"``, the variant, or, for ``"cgn"``, what the network sees (``CGNPlanner``'s
            ``region``: ``"scene"`` or ``"local"``).
        score_filter: apply the paper's score filter (METHOD.md section 4).
        reachability: apply the planner's IK reachability filter (beyond the paper).
        description: one line for the tables.
    """

    name: str
    kind: str
    weights: str = ""
    score_filter: bool = True
    reachability: bool = False
    description: str = ""


METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec("pcf", "network", "default", True, False, "PCF-Grasp: PCF network + score filter"),
        MethodSpec("pcf_noscf", "network", "default", False, False, "PCF network, no score filter"),
        MethodSpec("pcf_reach", "network", "default", True, True, "PCF + score filter + IK reachability"),
        MethodSpec("pcf_noscf_reach", "network", "default", False, True, "PCF + IK reachability only"),
        MethodSpec(
            "pointnet",
            "network",
            "compact_pointnet",
            False,
            False,
            "Contact-GraspNet-like (no PCF), no score filter",
        ),
        MethodSpec(
            "pointnet_scf", "network", "compact_pointnet", True, False, "Contact-GraspNet-like + score filter"
        ),
        MethodSpec(
            "on_completion",
            "network",
            "compact_on_completion",
            True,
            False,
            "grasps predicted on the completion points + score filter",
        ),
        MethodSpec(
            "antipodal", "antipodal", "", False, False, "antipodal + closing-region grasps, observed cloud"
        ),
        MethodSpec("antipodal_scf", "antipodal", "", True, False, "geometric baseline + score filter"),
        MethodSpec("oracle", "oracle", "", False, False, "label grasps of the true resting pose (ceiling)"),
        MethodSpec(
            "cgn", "cgn", "scene", False, False,
            "Contact-GraspNet (cgn-pytorch, trained on ACRONYM), whole scene, no score filter",
        ),
        MethodSpec(
            "cgn_local", "cgn", "local", False, False,
            "Contact-GraspNet on the target's local region (its --local_regions), no score filter",
        ),
        MethodSpec("random_pcf", "random", "pcf", True, False, "UNTRAINED random PCF network (tests)"),
    )
}

#: Default methods of each experiment.
EXPERIMENTS: dict[str, tuple[str, ...]] = {
    "table1": ("pcf", "pointnet", "on_completion", "antipodal"),
    "table3": ("pcf", "pcf_noscf", "pointnet_scf", "pointnet", "on_completion"),
    "cameras": ("pcf", "pcf_noscf", "pointnet_scf", "pointnet", "pcf_reach", "pcf_noscf_reach"),
    "clutter": ("pcf", "pointnet", "antipodal"),
}
#: Peer methods added to an experiment's default methods where they are available (``method_available``).
PEER_DEFAULTS: dict[str, tuple[str, ...]] = {"table1": ("cgn",), "cameras": ("cgn",), "clutter": ("cgn",)}
CLUTTER_SCENARIOS: tuple[str, ...] = ("shelter", "close")


def default_methods(experiment: str, weights_dir: str | None = None) -> tuple[str, ...]:
    """An experiment's default methods: :data:`EXPERIMENTS`, plus its :data:`PEER_DEFAULTS` that can run
    here."""
    peers = tuple(m for m in PEER_DEFAULTS.get(experiment, ()) if method_available(m, weights_dir)[0])
    return EXPERIMENTS[experiment] + peers


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment run (saved in its ``summary.json``).

    Attributes:
        experiment: one of :data:`EXPERIMENTS`.
        methods: method names (:data:`METHODS`); default the experiment's (:func:`default_methods`).
        categories: object categories (default the paper's ten test categories).
        trials: trials per category (paper: 50) or, for ``clutter``, rounds per scenario.
        cameras: camera placements (``cameras`` experiment: all three; else ``("opposite",)``).
        scenarios: clutter scenarios.
        seed: master seed.
        workers: parallel worker processes (1 = in this process).
        collision_filter: use the planner's collision filter (see the module docstring).
        max_grasps: grasps each method returns (the best is executed).
        opening: how far the hand opens for the approach: ``"full"`` (0.08 m, default; every method's
            grasp is executed fully open, and the network planners check collisions for the fully open
            hand, ``PlannerConfig.opening``) or ``"predicted"`` (each method's planned opening; the
            network's width head, the antipodal baseline's measured width, + 5 mm) or ``"auto"`` (the
            network planners open fully where the fully open hand is collision-free, else to the
            predicted opening, ``PlannerConfig.opening="auto"``; the antipodal baseline as
            ``"predicted"``). The antipodal baseline checks its collisions at its measured opening either
            way.
        opening_fit_check: the network and cgn planners' ``PlannerConfig.opening_fit_check`` (with
            ``opening="full"``, also check the hand at the predicted opening; default ``True``).
        closing_min_points: the network planners' ``PlannerConfig.closing_min_points`` (reject grasps with
            fewer observed object points between the open fingers; 0: off).
        collision_hand: the network planners' ``PlannerConfig.collision_hand`` (``"box"`` or ``"hull"``).
        completion_collision_min_points: the network planners'
            ``PlannerConfig.completion_collision_min_points`` (methods whose network completes the shape
            also reject grasps whose open hand holds that many completion points; 0: off).
        support_plane: the network planners' ``PlannerConfig.support_plane`` (reject grasps whose hand or
            approach goes below the table plane fitted to the observed scene; default on, as in the
            planner since 2026-12-25; every earlier record was made without it).
        cell: simulated cell settings (its ``camera`` is overridden per trial; ``open_fully`` is set by
            ``opening="full"``).
        weights_dir: folder of the weights (default: the package's).
    """

    experiment: str = "table1"
    methods: tuple[str, ...] = ()
    categories: tuple[str, ...] = TEST_CATEGORIES
    trials: int = 50
    cameras: tuple[str, ...] = ()
    scenarios: tuple[str, ...] = CLUTTER_SCENARIOS
    seed: int = 0
    workers: int = 2
    collision_filter: bool = True
    max_grasps: int = 20
    opening: str = "full"
    opening_fit_check: bool = True
    closing_min_points: int = 0
    collision_hand: str = "box"
    completion_collision_min_points: int = 0
    support_plane: bool = True
    cell: CellConfig = field(default_factory=CellConfig)
    weights_dir: str | None = None

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"experiment: expected one of {tuple(EXPERIMENTS)}, got {self.experiment!r}")
        defaults = {
            "methods": () if self.methods else default_methods(self.experiment, self.weights_dir),
            "cameras": CAMERA_PLACEMENTS if self.experiment == "cameras" else ("opposite",),
        }
        for name, allowed in (
            ("methods", tuple(METHODS)),
            ("categories", CATEGORIES),
            ("cameras", CAMERA_PLACEMENTS),
            ("scenarios", CLUTTER_SCENARIOS),
        ):
            values = tuple(getattr(self, name)) or defaults.get(name, ())
            bad = [v for v in values if v not in allowed]
            if bad or not values:
                raise ValueError(f"{name}: unknown {bad}; expected some of {allowed}")
            object.__setattr__(self, name, values)
        for name in ("trials", "workers", "max_grasps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if self.collision_hand not in ("box", "hull"):
            raise ValueError(f"collision_hand: expected 'box' or 'hull', got {self.collision_hand!r}")
        for name in ("closing_min_points", "completion_collision_min_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name}: expected a non-negative integer, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed!r}")
        if self.opening not in ("full", "predicted", "auto"):
            raise ValueError(f"opening: expected 'full', 'predicted' or 'auto', got {self.opening!r}")
        for name in ("opening_fit_check", "support_plane"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")
        if not self.opening_fit_check and self.opening != "full":
            raise ValueError(
                f"opening_fit_check: False is only possible with opening='full', got {self.opening!r}"
            )
        if not isinstance(self.cell, CellConfig):
            raise ValueError(f"cell: expected a CellConfig, got {type(self.cell).__name__}")

    def trial_cell(self, camera: str) -> CellConfig:
        """The cell of a trial: ``cell`` with its camera placement, fully open when ``opening == "full"``."""
        return replace(self.cell, camera=camera, open_fully=self.cell.open_fully or self.opening == "full")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings."""
        d = asdict(self)
        d["cell"] = self.cell.to_dict()
        return d


def trial_seed(master: int, *key: object) -> int:
    """Deterministic 31-bit seed of a trial key (independent of worker count and order)."""
    parts = [int(master)] + [zlib.crc32(str(k).encode()) for k in key]
    return int(np.random.default_rng(parts).integers(0, 2**31 - 1))


# ------------------------------------------------------------------------------------------ the methods

_PLANNERS: dict[tuple[str, str | None, bool], Any] = {}


def make_planner(
    spec: MethodSpec,
    weights_dir: str | None = None,
    collision: bool = True,
    opening: str = "full",
    closing_min_points: int = 0,
    collision_hand: str = "box",
    opening_fit_check: bool = True,
    completion_collision_min_points: int = 0,
    support_plane: bool = True,
) -> Any:
    """The planner of a method (cached per process): an object with ``plan(depth=, K=, segmap=, ...)``.

    ``opening``, ``closing_min_points``, ``collision_hand``, ``opening_fit_check``,
    ``completion_collision_min_points`` and ``support_plane`` are the network planners' ``PlannerConfig``
    fields (the antipodal baseline ignores them); the ``cgn`` planners take the same ``PlannerConfig``.

    Raises:
        pcfgrasp.models.pretrained.WeightsNotFoundError: a network method whose weights are not installed.
        pcfgrasp.peers.cgn.PeerUnavailableError: a ``cgn`` method whose package is not installed.
    """
    key = (spec.name, weights_dir, collision, opening, closing_min_points, collision_hand, opening_fit_check,
           completion_collision_min_points, support_plane)
    if key in _PLANNERS:
        return _PLANNERS[key]
    if spec.kind == "antipodal":
        from pcfgrasp.inference.baseline import AntipodalPlanner

        planner = AntipodalPlanner(score_filter=spec.score_filter)
    else:
        from pcfgrasp.inference.config import PlannerConfig

        cfg = PlannerConfig(
            precision="auto",
            score_filter=spec.score_filter,
            reachability=spec.reachability,
            collision=collision,
            opening=opening,
            opening_fit_check=opening_fit_check,
            closing_min_points=closing_min_points,
            collision_hand=collision_hand,
            completion_collision_min_points=completion_collision_min_points,
            support_plane=support_plane,
        )
        if spec.kind == "cgn":
            from pcfgrasp.peers.cgn import CGNPlanner

            planner = CGNPlanner(cfg, region=spec.weights)
        else:
            from pcfgrasp.inference.planner import GraspPlanner

            if spec.kind == "random":
                planner = GraspPlanner.random_init("compact", spec.weights, seed=0, config=cfg)
            else:
                planner = GraspPlanner.from_pretrained(spec.weights, config=cfg, weights_dir=weights_dir)
    _PLANNERS[key] = planner
    return planner


def config_planner(spec: MethodSpec, config: ExperimentConfig) -> Any:
    """:func:`make_planner` with an experiment's planner settings."""
    return make_planner(
        spec, config.weights_dir, config.collision_filter, config.opening, config.closing_min_points,
        config.collision_hand, config.opening_fit_check, config.completion_collision_min_points,
        config.support_plane,
    )


def method_available(name: str, weights_dir: str | None = None) -> tuple[bool, str]:
    """Whether a method can run here, and why not (one line: what is missing and what to run)."""
    spec = METHODS[name]
    if spec.kind == "cgn":
        from pcfgrasp.peers.cgn import cgn_available

        return cgn_available()
    if spec.kind != "network":
        return True, ""
    from pcfgrasp.models.pretrained import pretrained_paths

    path = pretrained_paths(spec.weights, weights_dir)["grasp"]
    return (True, "") if path.is_file() else (False, f"weights {spec.weights!r} not installed ({path.name})")


def method_fingerprint(name: str, weights_dir: str | None = None) -> str:
    """A short id of what a method runs: for a network method, the SHA-256 (12 hex digits) of its grasp
    weights file and of the completion weights it shares; for a ``cgn`` method, of its checkpoint, the
    cgn-pytorch and wrapper versions and its region; ``"<kind>"`` otherwise.

    Every trial record carries it, and a resumed run only reuses the records whose id matches, so trials
    of earlier weights are rerun rather than mixed into the new results.
    """
    spec = METHODS[name]
    if spec.kind == "oracle":  # the labeller's settings decide its grasps
        from pcfgrasp.data.context import ContextLabelConfig
        from pcfgrasp.evaluation.oracle import ORACLE_VERSION

        key = repr((ORACLE_VERSION, ContextLabelConfig()))
        return "oracle:" + hashlib.sha256(key.encode()).hexdigest()[:12]
    if spec.kind == "cgn":  # the checkpoint, the package and the wrapper decide its grasps
        from pcfgrasp.peers.cgn import CGN_VERSION, WRAPPER_VERSION, cgn_checkpoint

        ckpt = cgn_checkpoint()
        h = hashlib.sha256(repr((CGN_VERSION, WRAPPER_VERSION, spec.weights)).encode())
        if ckpt is not None and ckpt.is_file():
            h.update(ckpt.read_bytes())
        return h.hexdigest()[:12]
    if spec.kind != "network":
        return f"{spec.kind}:{spec.weights}" if spec.weights else spec.kind
    from pcfgrasp.models.pretrained import pretrained_files, pretrained_paths

    grasp = pretrained_paths(spec.weights, weights_dir)["grasp"]
    # the files the planner loads (before 2026-12-25 the default completion was hashed for every variant,
    # pointnet too)
    files = pretrained_files(spec.weights, weights_dir) if grasp.is_file() else ()
    h = hashlib.sha256()
    for path in files:
        if path is not None:
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def setup_id(config: ExperimentConfig) -> str:
    """A short id (12 hex digits) of the settings that change a trial's outcome besides its key and the
    method's weights: the seed, the collision filter, ``max_grasps``, the opening, the closing filter, the
    collision filter's hand model and the opening fit check (these three only when not the original, so that
    the ids of earlier runs stay valid), the cell (except the camera placement, which is part of the key)
    and, with the sensor noise model, its parameters. Experiments that differ only in their lists
    (methods, categories, trials, cameras, scenarios) or worker count share it, and so share trials."""
    d = config.to_dict()
    cell = dict(d["cell"])
    cell.pop("camera", None)
    keep = {"seed": d["seed"], "collision_filter": d["collision_filter"], "max_grasps": d["max_grasps"],
            "opening": d["opening"], "cell": cell}
    if d.get("closing_min_points"):
        keep["closing_min_points"] = d["closing_min_points"]
    if d.get("collision_hand", "box") != "box":
        keep["collision_hand"] = d["collision_hand"]
    if not d.get("opening_fit_check", True):
        keep["opening_fit_check"] = False
    if d.get("completion_collision_min_points"):
        keep["completion_collision_min_points"] = d["completion_collision_min_points"]
    if d.get("support_plane"):
        keep["support_plane"] = True
    if cell.get("noise") == "sensor":
        # the sensor model's parameters (its depth-scale error was 10x too large before 2026-12-16):
        # trials with another model are not reused
        keep["sensor_noise"] = asdict(SensorNoise())
    return hashlib.sha256(json.dumps(_jsonable(keep), sort_keys=True).encode()).hexdigest()[:12]


def _plan(planner: Any, obs: Any, object_id: int, max_grasps: int) -> tuple[Any, str]:
    try:
        res = planner.plan(obs.replace(segment_id=object_id), max_grasps=max_grasps)
    except ValueError as exc:  # too few points, empty mask, ...
        return None, str(exc)
    return res, ""


# ------------------------------------------------------------------------------------ single-object trial


def trial_object(category: str, seed: int):
    """The procedural object instance of a trial."""
    return make_object(category, int(np.random.default_rng([seed, 1]).integers(0, 2**31 - 1)))


def run_trial(
    config: ExperimentConfig, camera: str, category: str, trial: int, methods: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Run one single-object trial for each method (same scene for all) and return their records.

    Returns:
        One dict per method: ``method, camera, category, trial, seed, object, outcome`` (``"success"``
        or a cause of :data:`~pcfgrasp.evaluation.cell.FAILURE_CAUSES`), ``detail``, ``lift`` (m),
        ``score`` (final score of the executed grasp), ``n_grasps``, ``plan_ms``, ``sim_s``.
    """
    seed = trial_seed(config.seed, camera, category, trial)
    obj = trial_object(category, seed)
    cell_cfg = config.trial_cell(camera)
    out = []
    for name in methods or config.methods:
        spec = METHODS[name]
        rec: dict[str, Any] = dict(
            method=name, camera=camera, category=category, trial=trial, seed=seed, object=obj.name
        )
        t0 = time.perf_counter()
        with RobotCell(cell_cfg, seed=seed) as cell:
            oid = cell.add_object(obj)
            cell.settle()
            obs = cell.observe(seed=seed)
            if spec.kind == "oracle":  # built per trial: it knows the object where the cell left it
                from pcfgrasp.evaluation.oracle import OraclePlanner
                from pcfgrasp.inference.config import PlannerConfig

                planner = OraclePlanner(
                    cell.objects[oid].world_mesh(cell.client), collision=config.collision_filter,
                    opening=config.opening, planner=PlannerConfig(collision_hand=config.collision_hand),
                    seed=seed,
                )
            else:
                planner = config_planner(spec, config)
            t1 = time.perf_counter()
            res, err = _plan(planner, obs, oid, config.max_grasps)
            rec["plan_ms"] = (time.perf_counter() - t1) * 1e3
            if spec.kind == "oracle":
                planner.close()
            if res is None or len(res) == 0:
                rec.update(outcome="no_grasp", detail=err or "no grasp passed the filters", n_grasps=0)
            else:
                ex = cell.execute(res.poses_robot[0], float(res.openings[0]), oid)
                rec.update(
                    outcome=ex.outcome,
                    detail=ex.detail,
                    lift=ex.lift,
                    n_grasps=len(res),
                    score=float(res.final_scores[0]),
                )
                if "n_below_threshold" in res.info:  # the oracle: was its executed grasp a label success?
                    rec["label_success"] = bool(res.final_scores[0] >= PadRayConfig().threshold)
        rec["sim_s"] = time.perf_counter() - t0 - rec["plan_ms"] / 1e3
        out.append(rec)
    return out


# ----------------------------------------------------------------------------------------------- clutter

#: Categories used to fill clutter scenes (the test categories) and the "shelter" objects put in front.
SHELTER_CATEGORIES: tuple[str, ...] = ("box", "book")


def _clutter_scene(
    cell: RobotCell, scenario: str, rng: np.random.Generator, categories: Sequence[str]
) -> None:
    """Add 6-8 objects: ``close`` packs them in a 0.2 m square; ``shelter`` puts 2 tall objects between
    the camera and the others so that the targets are partly covered."""
    n = int(rng.integers(6, 9))
    cx, cy = cell.config.workspace_centre[:2]
    cam = cell.T_robot_camera[:3, 3]
    towards = np.array([cam[0] - cx, cam[1] - cy])
    towards /= max(np.linalg.norm(towards), 1e-9)
    side = np.array([-towards[1], towards[0]])
    placed: list[np.ndarray] = []

    def spot(spread: float, centre: np.ndarray) -> tuple[float, float]:
        for _ in range(50):
            p = centre + rng.uniform(-spread, spread, 2)
            if all(np.linalg.norm(p - q) > 0.07 for q in placed):
                break
        placed.append(p)
        return float(p[0]), float(p[1])

    centre = np.array([cx, cy])
    k = 0
    if scenario == "shelter":
        for j in range(2):
            obj = make_object(SHELTER_CATEGORIES[j % 2], int(rng.integers(0, 2**31 - 1)))
            p = centre + 0.12 * towards + (j - 0.5) * 0.1 * side
            placed.append(p)
            cell.add_object(obj, xy=(float(p[0]), float(p[1])))
            k += 1
    while k < n:
        obj = make_object(str(rng.choice(list(categories))), int(rng.integers(0, 2**31 - 1)))
        cell.add_object(obj, xy=spot(0.1 if scenario == "close" else 0.09, centre - 0.02 * towards))
        k += 1
    cell.settle(1.0)
    for oid in list(cell.objects):  # anything that fell off the table is out of the game
        if not cell.on_table(oid):
            cell.remove_object(oid)


def run_clutter_round(
    config: ExperimentConfig, scenario: str, round_index: int, method: str, min_pixels: int = 150
) -> dict[str, Any]:
    """One clutter-removal round (VGN/GIGA protocol): plan every visible object in one scene-mode call
    (:func:`pcfgrasp.inference.scene.plan_scene`: each object against the whole observed scene), execute
    the best-scored grasp of the scene, remove the object on success; stop after two consecutive failures
    or when the table is clear.

    Returns:
        ``method, scenario, round, seed, n_objects, attempts, successes, cleared, outcomes`` (list),
        ``plan_ms`` (planning time of the round), ``sim_s``.
    """
    seed = trial_seed(config.seed, "clutter", scenario, round_index)
    spec = METHODS[method]
    planner = config_planner(spec, config)
    t0 = time.perf_counter()
    with RobotCell(config.trial_cell("opposite"), seed=seed) as cell:
        _clutter_scene(cell, scenario, np.random.default_rng([seed, 7]), config.categories)
        n_objects = len(cell.objects)
        outcomes: list[str] = []
        fails = 0
        successes = 0
        plan_ms = 0.0
        while cell.objects and fails < 2 and len(outcomes) < 2 * n_objects:
            obs = cell.observe(seed=seed + len(outcomes))
            # scene mode: every visible object planned once against the whole observed scene
            targets = [oid for oid, px in obs.meta["visible"].items() if px >= min_pixels]
            best = None
            if targets:
                scene = plan_scene(planner, obs, targets, config.max_grasps)
                plan_ms += scene.timings["total"]
                best = scene.best()
            if best is None:
                outcomes.append("no_grasp")
                fails += 1
                continue
            oid, g = best
            res = scene[oid]
            ex = cell.execute(res.poses_robot[g], float(res.openings[g]), oid)
            outcomes.append(ex.outcome)
            if ex.success:
                successes += 1
                fails = 0
                cell.remove_object(oid)
            else:
                fails += 1
            cell.home()
            cell.settle(0.5)
            for o in list(cell.objects):
                if not cell.on_table(o):
                    cell.remove_object(o)
    return dict(
        method=method,
        scenario=scenario,
        round=round_index,
        seed=seed,
        n_objects=n_objects,
        attempts=len(outcomes),
        successes=successes,
        cleared=successes / max(n_objects, 1),
        outcomes=outcomes,
        plan_ms=plan_ms,
        sim_s=time.perf_counter() - t0,
    )


# ----------------------------------------------------------------------------------------------- runner


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _task_key(rec: dict[str, Any]) -> tuple:
    if "scenario" in rec:
        return ("clutter", rec["scenario"], rec["round"], rec["method"])
    return (rec["camera"], rec["category"], rec["trial"], rec["method"])


def _run_task(config: ExperimentConfig, task: tuple) -> list[dict[str, Any]]:
    if task[0] == "clutter":
        _, scenario, r, method = task
        return [run_clutter_round(config, scenario, r, method)]
    camera, category, trial, methods = task
    return run_trial(config, camera, category, trial, methods)


def run_experiment(
    config: ExperimentConfig, out_dir: str | Path, progress: bool = True, log: Callable[[str], None] = print
) -> dict[str, Any]:
    """Run (or resume) an experiment, appending per-trial records to ``out_dir/trials.jsonl``; then write
    ``summary.json``, ``table.md`` and ``chart.png``. Methods whose weights are missing are skipped and
    listed in the summary.

    Returns:
        The summary dict (see :func:`summarise`).

    Raises:
        ValueError: a peer method (``cgn``, ``cgn_local``) that cannot run here (its package is missing);
            the message says what to install.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unavailable = {}
    methods = []
    for m in config.methods:
        ok, why = method_available(m, config.weights_dir)
        if ok:
            methods.append(m)
        elif METHODS[m].kind == "cgn":  # a peer is only in a run that asked for it: say so, do not skip
            raise ValueError(f"methods: {m} is unavailable here: {why}")
        else:
            unavailable[m] = why
            log(f"skipping method {m}: {why}")
    path = out / "trials.jsonl"
    done: set[tuple] = set()
    ids = {m: method_fingerprint(m, config.weights_dir) for m in methods}
    sid = setup_id(config)
    records = [
        r for r in read_records(path)
        if r.get("method") in ids and r.get("weights_id") == ids[r["method"]] and r.get("setup_id") == sid
    ]
    for r in records:
        done.add(_task_key(r))
    tasks: list[tuple] = []
    n_units = 0
    if config.experiment == "clutter":
        for s in config.scenarios:
            for r in range(config.trials):
                for m in methods:
                    if ("clutter", s, r, m) not in done:
                        tasks.append(("clutter", s, r, m))
                        n_units += 1
    else:
        for cam in config.cameras:
            for cat in config.categories:
                for t in range(config.trials):
                    todo = tuple(m for m in methods if (cam, cat, t, m) not in done)
                    if todo:
                        tasks.append((cam, cat, t, todo))
                        n_units += len(todo)
    t0 = time.perf_counter()
    from tqdm import tqdm

    bar = tqdm(total=n_units, desc=config.experiment, unit="trial", disable=not progress)
    wins: Counter = Counter()
    runs: Counter = Counter()

    def record(recs: list[dict[str, Any]]) -> None:
        with open(path, "a") as f:
            for r in recs:
                r["weights_id"] = ids[r["method"]]
                r["setup_id"] = sid
                f.write(json.dumps(_jsonable(r)) + "\n")
                runs[r["method"]] += 1
                if config.experiment == "clutter":
                    wins[r["method"]] += r["cleared"]
                else:
                    wins[r["method"]] += r["outcome"] == "success"
        records.extend(recs)
        bar.update(len(recs))
        bar.set_postfix({m: f"{100 * wins[m] / runs[m]:.0f}%" for m in runs})

    if config.workers == 1 or len(tasks) <= 1:
        for task in tasks:
            record(_run_task(config, task))
    else:
        with ProcessPoolExecutor(config.workers, initializer=_worker_init) as pool:
            futs = [pool.submit(_run_task, config, t) for t in tasks]
            for f in as_completed(futs):
                record(f.result())
    bar.close()
    wall = time.perf_counter() - t0
    summary = summarise(config, records, wall, unavailable)
    summary["weights_ids"] = ids
    summary["setup_id"] = sid
    files = output_files(out, config.experiment)
    prev = _read_json(files["summary"])
    same = prev and prev.get("setup_id") == sid and all(
        prev.get("weights_ids", {}).get(m) == i for m, i in ids.items()
    )
    summary["wall_s_total"] = wall + float(prev.get("wall_s_total", 0.0)) if same else wall
    summary["n_new_trials"] = n_units
    files["summary"].write_text(json.dumps(_jsonable(summary), indent=1))
    files["table"].write_text(markdown_tables(summary))
    plot_summary(summary, files["chart"])
    return summary


def output_files(out_dir: str | Path, experiment: str) -> dict[str, Path]:
    """``{"trials", "summary", "table", "chart"}`` paths of an experiment in ``out_dir``."""
    out = Path(out_dir)
    return {
        "trials": out / "trials.jsonl",
        "summary": out / f"{experiment}_summary.json",
        "table": out / f"{experiment}_table.md",
        "chart": out / f"{experiment}_chart.png",
    }


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """The trial records of a ``trials.jsonl`` file, or of a gzip-compressed copy (``*.jsonl.gz``, as
    ``docs/sim/records/`` keeps them); ``[]`` when it does not exist. A line cut by an interrupted run is
    skipped."""
    path = Path(path)
    if not path.is_file():
        return []
    if path.suffix == ".gz":
        import gzip

        with gzip.open(path, "rt", encoding="utf-8") as f:
            text = f.read()
    else:
        text = path.read_text()
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by an interruption: that trial is rerun
                continue
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# --------------------------------------------------------------------------------------------- summaries


def _rate(records: Iterable[dict[str, Any]]) -> tuple[float, int]:
    rs = list(records)
    return (sum(r["outcome"] == "success" for r in rs) / len(rs) if rs else float("nan")), len(rs)


def summarise(
    config: ExperimentConfig,
    records: list[dict[str, Any]],
    wall_s: float,
    unavailable: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Success rates per method (and category / camera), failure causes, timing; plus the config."""
    if config.experiment == "clutter":
        records = [
            r
            for r in records
            if "scenario" in r
            and r["scenario"] in config.scenarios
            and r["round"] < config.trials
            and r["method"] in config.methods
        ]
    else:
        records = [
            r
            for r in records
            if "camera" in r
            and r["camera"] in config.cameras
            and r["category"] in config.categories
            and r["trial"] < config.trials
            and r["method"] in config.methods
        ]
    s: dict[str, Any] = dict(
        experiment=config.experiment,
        config=config.to_dict(),
        wall_s=wall_s,
        unavailable=unavailable or {},
        n_records=len(records),
    )
    methods = [m for m in config.methods if any(r["method"] == m for r in records)]
    s["methods"] = methods
    if config.experiment == "clutter":
        per: dict[str, Any] = {}
        for m in methods:
            per[m] = {}
            for sc in config.scenarios:
                rs = [r for r in records if r["method"] == m and r["scenario"] == sc]
                att = sum(r["attempts"] for r in rs)
                per[m][sc] = dict(
                    rounds=len(rs),
                    success_rate=sum(r["successes"] for r in rs) / att if att else float("nan"),
                    cleared=float(np.mean([r["cleared"] for r in rs])) if rs else float("nan"),
                    causes=dict(Counter(o for r in rs for o in r["outcomes"])),
                )
        s["clutter"] = per
        return s
    by: dict[str, Any] = {}
    for m in methods:
        rs = [r for r in records if r["method"] == m]
        entry: dict[str, Any] = {}
        entry["overall"], entry["n"] = _rate(rs)
        entry["unseen"], _ = _rate(r for r in rs if r["category"] in UNSEEN_CATEGORIES)
        entry["seen"], _ = _rate(r for r in rs if r["category"] not in UNSEEN_CATEGORIES)
        entry["per_category"] = {c: _rate(r for r in rs if r["category"] == c)[0] for c in config.categories}
        entry["per_camera"] = {}
        for cam in config.cameras:
            rc = [r for r in rs if r["camera"] == cam]
            rate, n = _rate(rc)
            entry["per_camera"][cam] = dict(
                success=rate,
                n=n,
                unreachable=sum(r["outcome"] == "unreachable" for r in rc),
                causes=dict(Counter(r["outcome"] for r in rc)),
            )
        entry["causes"] = dict(Counter(r["outcome"] for r in rs))
        entry["plan_ms_median"] = float(np.median([r["plan_ms"] for r in rs])) if rs else float("nan")
        by[m] = entry
    s["results"] = by
    return s


def _pct(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def markdown_tables(summary: dict[str, Any]) -> str:
    """The summary as markdown tables (success rates in percent)."""
    cfg = summary["config"]
    lines = [f"# Simulation experiment `{summary['experiment']}`", ""]
    lines.append(
        f"Seed {cfg['seed']}, {cfg['trials']} {'rounds' if summary['experiment'] == 'clutter' else 'trials'}"
        f" per {'scenario' if summary['experiment'] == 'clutter' else 'category'}, "
        f"wall time {summary.get('wall_s_total', summary['wall_s']):.0f} s "
        f"with {cfg['workers']} worker(s)."
    )
    if summary.get("unavailable"):
        lines.append("")
        lines.append("Not run: " + "; ".join(f"`{m}` ({why})" for m, why in summary["unavailable"].items()))
    lines.append("")
    methods = summary["methods"]
    if summary["experiment"] == "clutter":
        lines.append("| method | scenario | rounds | grasp success % | cleared % | outcomes |")
        lines.append("|---|---|---|---|---|---|")
        for m in methods:
            for sc, e in summary["clutter"][m].items():
                causes = ", ".join(f"{k} {v}" for k, v in sorted(e["causes"].items()))
                lines.append(
                    f"| {m} | {sc} | {e['rounds']} | {_pct(e['success_rate'])} | "
                    f"{_pct(e['cleared'])} | {causes} |"
                )
        return "\n".join(lines) + "\n"
    res = summary["results"]
    if summary["experiment"] == "cameras":
        lines.append("Success % (unreachable / out-of-workspace failures) per camera placement:")
        lines.append("")
        lines.append("| camera | " + " | ".join(methods) + " |")
        lines.append("|---" * (len(methods) + 1) + "|")
        for cam in cfg["cameras"]:
            cells = [
                f"{_pct(res[m]['per_camera'][cam]['success'])} ({res[m]['per_camera'][cam]['unreachable']})"
                for m in methods
            ]
            lines.append(f"| {cam} | " + " | ".join(cells) + " |")
    else:
        lines.append("Success % per category (unseen categories marked *):")
        lines.append("")
        lines.append("| category | " + " | ".join(methods) + " |")
        lines.append("|---" * (len(methods) + 1) + "|")
        for c in cfg["categories"]:
            mark = "*" if c in UNSEEN_CATEGORIES else ""
            lines.append(
                f"| {c}{mark} | " + " | ".join(_pct(res[m]["per_category"][c]) for m in methods) + " |"
            )
        lines.append("| **mean unseen** | " + " | ".join(_pct(res[m]["unseen"]) for m in methods) + " |")
        lines.append("| **mean seen** | " + " | ".join(_pct(res[m]["seen"]) for m in methods) + " |")
        lines.append("| **mean** | " + " | ".join(_pct(res[m]["overall"]) for m in methods) + " |")
    lines.append("")
    lines.append("Outcomes per method (trials):")
    lines.append("")
    lines.append(
        "| method | n | "
        + " | ".join(("success", "unreachable", "collision", "empty", "slipped", "no_grasp"))
        + " | plan ms (median) |"
    )
    lines.append("|---" * 9 + "|")
    for m in methods:
        c = res[m]["causes"]
        lines.append(
            f"| {m} | {res[m]['n']} | "
            + " | ".join(
                str(c.get(k, 0))
                for k in ("success", "unreachable", "collision", "empty", "slipped", "no_grasp")
            )
            + f" | {res[m]['plan_ms_median']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def plot_summary(summary: dict[str, Any], path: str | Path) -> Path:
    """A grouped bar chart of the summary (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = summary["methods"]
    fig, ax = plt.subplots(figsize=(10, 4.5), dpi=110)
    if summary["experiment"] == "clutter":
        groups = list(summary["config"]["scenarios"])
        vals = {m: [summary["clutter"][m][g]["success_rate"] for g in groups] for m in methods}
        title = "clutter removal: grasp success rate"
    elif summary["experiment"] == "cameras":
        groups = list(summary["config"]["cameras"])
        vals = {m: [summary["results"][m]["per_camera"][g]["success"] for g in groups] for m in methods}
        title = "success rate per camera placement"
    else:
        groups = [*summary["config"]["categories"], "mean"]
        vals = {
            m: [
                *(summary["results"][m]["per_category"][c] for c in groups[:-1]),
                summary["results"][m]["overall"],
            ]
            for m in methods
        }
        title = f"{summary['experiment']}: success rate per category"
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(groups))
    for i, m in enumerate(methods):
        v = np.array([np.nan if a is None else 100 * a for a in vals[m]], dtype=float)
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, np.nan_to_num(v), width, label=m)
    ax.set_xticks(x)
    ax.set_xticklabels(groups, rotation=30, ha="right")
    ax.set_ylabel("success %")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=min(len(methods), 4))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out


def regroup(records: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Records grouped by method (for notebooks)."""
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        out[r["method"]].append(r)
    return dict(out)
