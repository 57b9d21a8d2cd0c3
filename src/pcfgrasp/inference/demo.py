"""``pcfgrasp demo``: the whole pipeline on an embedded scene, with nothing to download.

:func:`demo_scene` builds a packaged procedural object (a mug by default,
:func:`pcfgrasp.data.objects.make_object`), rests it on a table (:func:`pcfgrasp.data.scenes.make_scene`)
and renders one RealSense D435 view with depth noise (:func:`pcfgrasp.data.scenes.render_view`). A
Franka Panda base is placed on the table opposite the camera (as in the paper's real-robot experiments),
0.55 m from the object, facing it; that gives the camera pose in the robot frame for the score filter.

:func:`run_demo` plans grasps on that view with the shipped weights (:meth:`GraspPlanner.from_pretrained`),
prints a table of the top grasps and writes ``demo.png``, ``demo.html`` (a self-contained interactive view:
object points, completion, the top grasps as gripper shapes, the best in red) and the result files
(``grasps.json``, ``grasps.npz``, ``grasps_graspnet.npy``, ``grasps_cloud.npz``).

Without installed weights it refuses to run unless ``allow_untrained`` (``--allow-untrained``) is given;
it then uses a randomly initialised compact network and says so in every output: the pipeline runs, but
the grasps are meaningless.

The planner picks its CPU threads per plan from the cores that other processes leave free
(``PlannerConfig.threads = 0``; ``--threads N`` fixes them): on a machine whose cores are shared with other
work, OpenMP threads that cannot all run wait on each other (``docs/measurements.md``, section
"Planner threads under load").

Frames: world (table top z = 0, z up), camera (OpenCV), robot (Panda base, z up, x towards the object).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pcfgrasp.camera import Intrinsics
from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.planner import UNTRAINED_NOTE, load_planner
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.observation import Observation

if TYPE_CHECKING:
    import trimesh

__all__ = [
    "DemoReport", "DemoScene", "SurveyRow", "demo_scene", "robot_pose_opposite_camera", "run_demo",
    "survey_demo", "survey_table",
]

#: Distance of the robot base from the object in the demo (metres, in the table plane).
ROBOT_DISTANCE: float = 0.55


@dataclass
class DemoScene:
    """One rendered demo view.

    Attributes:
        observation: what the planner gets: (H, W) float32 noisy depth in metres (0 = no return), the
            (H, W) bool object mask, the (3, 3) camera matrix and the camera pose in the robot base frame.
        T_world_camera: (4, 4) camera pose in the world (table) frame.
        T_world_robot: (4, 4) robot base pose in the world frame.
        object_name: the object's name.
        view_index: the rendered view.
        n_visible: object pixels with valid depth.
        object_mesh: the object where it rests, world frame (table top z = 0).
    """

    observation: Observation
    T_world_camera: np.ndarray
    T_world_robot: np.ndarray
    object_name: str
    view_index: int
    n_visible: int
    object_mesh: trimesh.Trimesh | None = None


@dataclass
class DemoReport:
    """What :func:`run_demo` did: the scene, the result, the files written and the wall times (seconds)."""

    scene: DemoScene
    result: PlanResult
    files: dict[str, Path]
    trained: bool
    seconds: dict[str, float] = field(default_factory=dict)


def robot_pose_opposite_camera(
    target: np.ndarray, T_world_camera: np.ndarray, distance: float = ROBOT_DISTANCE
) -> np.ndarray:
    """(4, 4) robot base pose on the table plane (z = 0), on the far side of ``target`` from the camera.

    The base sits ``distance`` metres from the target's xy, on the line from the camera through the target,
    with its x axis pointing at the target and z up.
    """
    target = np.asarray(target, dtype=np.float64)
    cam = np.asarray(T_world_camera, dtype=np.float64)[:3, 3]
    u = cam[:2] - target[:2]
    n = float(np.linalg.norm(u))
    u = np.array([1.0, 0.0]) if n < 1e-9 else u / n
    base = target[:2] - distance * u
    x = np.array([u[0], u[1], 0.0])
    z = np.array([0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = [base[0], base[1], 0.0]
    return T


def demo_scene(category: str = "mug", seed: int = 0, view: int = 0,
               intrinsics: Intrinsics | None = None) -> DemoScene:
    """Render the demo view of a packaged procedural object (deterministic for a (category, seed, view)).

    Views with too few object points are skipped (the next index is tried).

    Args:
        category: an object category of :data:`pcfgrasp.data.objects.CATEGORIES`.
        seed: object and scene seed (non-negative).
        view: first view index to try (0-7).
        intrinsics: the depth camera (default: RealSense D435 at 640x480; for example
            :data:`pcfgrasp.camera.AZURE_KINECT` renders a 1280x720 frame).
    """
    from pcfgrasp.data.objects import CATEGORIES, make_object
    from pcfgrasp.data.scenes import ViewConfig, make_scene, render_view
    from pcfgrasp.geometry import invert

    if category not in CATEGORIES:
        raise ValueError(f"category: unknown object {category!r} (one of {', '.join(CATEGORIES)})")
    n_views = 8
    if isinstance(view, bool) or not isinstance(view, int) or not 0 <= view < n_views:
        raise ValueError(f"view: expected an index 0-{n_views - 1}, got {view!r}")
    obj = make_object(category, int(seed))
    views = ViewConfig(n_views=n_views, keep_images=True)
    if intrinsics is not None:
        if not isinstance(intrinsics, Intrinsics):
            kind = type(intrinsics).__name__
            raise ValueError(f"intrinsics: expected a pcfgrasp.camera.Intrinsics, got {kind}")
        views = dataclasses.replace(views, intrinsics=intrinsics)
    scene = make_scene(obj, views, seed=int(seed))
    for i in [*range(view, n_views), *range(view)]:
        v = render_view(scene, i)
        if v is not None and v.depth is not None and v.mask is not None:
            break
    else:  # pragma: no cover - every packaged object is visible from some view
        raise ValueError(f"category: no view of {category!r} (seed {seed}) shows enough of the object")
    target = scene.object_mesh.bounds.mean(axis=0)
    T_wr = robot_pose_opposite_camera(target, v.T_world_camera)
    obs = Observation(depth=v.depth, K=scene.intrinsics.K, mask=v.mask,
                      T_robot_camera=invert(T_wr) @ v.T_world_camera, source="demo")
    return DemoScene(
        observation=obs,
        T_world_camera=v.T_world_camera,
        T_world_robot=T_wr,
        object_name=v.object_name,
        view_index=v.view_index,
        n_visible=v.n_visible,
        object_mesh=scene.object_mesh,
    )


def run_demo(
    out_dir: str | Path = "pcfgrasp_demo",
    category: str = "mug",
    seed: int = 0,
    view: int = 0,
    weights: str = "default",
    checkpoint: str | Path | None = None,
    allow_untrained: bool = False,
    top: int = 10,
    config: PlannerConfig | None = None,
    collision: bool | None = None,
    device: str | None = None,
    png: bool = True,
    html: bool = True,
    echo: Callable[[str], object] | None = print,
) -> DemoReport:
    """Render the demo scene, plan grasps, print the top ones and write the pictures and result files.

    Args:
        out_dir: output folder (created).
        category, seed, view: the scene (:func:`demo_scene`).
        weights: shipped weights name; ``checkpoint`` (a path) wins over it.
        allow_untrained: without weights, use a random compact network (the output says so).
        top: grasps printed and drawn.
        config: planner settings (default :class:`PlannerConfig`).
        collision: the collision filter against the whole depth image (table and object); ``None``: on
            with trained weights, off with random ones (their near-constant approach directions make
            every grasp collide). Overrides ``config.collision`` unless ``None``.
        device: torch device.
        png, html: write ``demo.png`` / ``demo.html``.
        echo: where the report lines go (``None``: silent).

    Returns:
        A :class:`DemoReport`.
    """
    say = echo or (lambda s: None)
    t0 = time.perf_counter()
    config = PlannerConfig() if config is None else config
    planner = load_planner(weights, checkpoint, allow_untrained, config, device)
    use_collision = planner.trained if collision is None else bool(collision)
    if use_collision != planner.config.collision:
        planner = planner.with_config(collision=use_collision)
    t1 = time.perf_counter()
    scene = demo_scene(category, seed, view)
    t2 = time.perf_counter()
    result = planner.plan(scene.observation)
    t3 = time.perf_counter()
    if not planner.trained:
        say(f"WARNING: {UNTRAINED_NOTE}.")
    say(f"pcfgrasp demo: {scene.object_name}, view {scene.view_index}: {scene.n_visible} object pixels "
        f"-> {result.info['n_input_points']} points; network {result.info['network']} "
        f"({planner.source}, {result.info['precision']}, {planner.device})")
    say(f"robot base {ROBOT_DISTANCE:.2f} m from the object, opposite the camera; score filter on; "
        f"collision filter {'on' if planner.config.collision else 'off'}, reachability "
        f"{'on' if planner.config.reachability else 'off'}")
    say(f"{len(result)} grasps (of {result.info['n_candidates']}); top {min(top, len(result))}:")
    say(result.table(top))
    out = Path(out_dir)
    meta = {"demo": {"object": scene.object_name, "seed": int(seed), "view": scene.view_index},
            "untrained": not planner.trained}
    files = result.save(out, metadata=meta)
    from pcfgrasp.visualization import display_transform, save_html, save_png

    T_disp = display_transform(scene.observation.T_robot_camera)
    title = f"pcfgrasp demo: {scene.object_name} (robot frame)" + ("" if planner.trained else " - UNTRAINED")
    notes = [] if planner.trained else [UNTRAINED_NOTE]
    if png:
        files["png"] = save_png(out / "demo.png", result.points, result.poses, result.openings,
                                result.final_scores, result.completion, T_disp, top=top, title=title)
    if html:
        files["html"] = save_html(out / "demo.html", result.points, result.poses, result.openings,
                                  result.scores, result.completion, T_disp, top=max(top, 20), title=title,
                                  notes=notes, final_scores=result.final_scores)
    t4 = time.perf_counter()
    seconds = {"load": t1 - t0, "scene": t2 - t1, "plan": t3 - t2, "write": t4 - t3, "total": t4 - t0}
    stages = ", ".join(f"{k} {v:.0f}" for k, v in result.timings.items() if k != "total")
    say(f"plan {result.timings['total']:.0f} ms ({stages} ms)")
    say("wrote " + ", ".join(str(p) for p in files.values()))
    say(f"demo time: {seconds['total']:.2f} s (weights {seconds['load']:.2f}, scene {seconds['scene']:.2f}, "
        f"plan {seconds['plan']:.2f}, files {seconds['write']:.2f})")
    if not planner.trained:
        say(f"WARNING: {UNTRAINED_NOTE}.")
    return DemoReport(scene=scene, result=result, files=files, trained=planner.trained, seconds=seconds)


# ------------------------------------------------------------------------------------------- survey


@dataclass(frozen=True)
class SurveyRow:
    """One demo scene of :func:`survey_demo`.

    Attributes:
        category, seed, view: the scene (:func:`demo_scene`); ``view`` is the view actually rendered.
        object_name: the object's name.
        label_candidates: antipodal candidates free of the object and the table in the pose the object
            rests in (:func:`pcfgrasp.data.context.label_pose`, the data-v2 labeller).
        label_successes: how many of them the pad-ray labeller calls a success; 0 means that the
            labeller finds no grasp a parallel gripper can take from the table in this pose.
        grasps: grasps the planner returned after its filters.
        checked, collisions: network grasps the lazy filters checked, and how many of them collided.
        plan_ms: the planner's wall time.
    """

    category: str
    seed: int
    view: int
    object_name: str
    label_candidates: int
    label_successes: int
    grasps: int
    checked: int
    collisions: int
    plan_ms: float

    @property
    def graspable(self) -> bool:
        """Whether the labeller finds a successful grasp in this resting pose."""
        return self.label_successes > 0


def survey_demo(
    categories: tuple[str, ...] | list[str] | None = None,
    seeds: int = 10,
    view: int = 0,
    weights: str = "default",
    checkpoint: str | Path | None = None,
    config: PlannerConfig | None = None,
    device: str | None = None,
    label_candidates: int = 500,
    progress: bool = True,
) -> list[SurveyRow]:
    """Plan on many demo scenes and say, per scene, whether a grasp from the table exists at all.

    For every category and seed ``0 .. seeds - 1`` it renders :func:`demo_scene` (view ``view``), plans
    with the shipped weights (collision filter on) and labels the object where it rests with the data-v2
    labeller (:func:`pcfgrasp.data.context.label_pose`, ``label_candidates`` candidates). A scene whose
    resting pose has no candidate free of the object and the table (a book or a closed laptop lying flat,
    a bowl upside down) cannot be taken from the table by a parallel gripper: a planner that returns
    nothing there is right.

    Args:
        categories: object categories (default: the ten of Table I,
            :data:`pcfgrasp.data.objects.TEST_CATEGORIES`).
        seeds: scenes per category (>= 1).
        view: first view index to try (0-7).
        weights, checkpoint, device: the network (as :func:`run_demo`).
        config: planner settings (default :class:`PlannerConfig`; its collision filter is used as given).
        label_candidates: candidates the labeller draws per scene (>= 1).
        progress: show a progress bar.

    Returns:
        One :class:`SurveyRow` per scene, in category then seed order.
    """
    from tqdm import tqdm

    from pcfgrasp.data.context import ContextLabelConfig, label_pose
    from pcfgrasp.data.objects import CATEGORIES, TEST_CATEGORIES
    from pcfgrasp.validation import check_int

    cats = tuple(TEST_CATEGORIES if categories is None else categories)
    if not cats:
        raise ValueError("categories: expected at least one object category")
    unknown = [c for c in cats if c not in CATEGORIES]
    if unknown:
        raise ValueError(f"categories: unknown {unknown} (known: {', '.join(CATEGORIES)})")
    check_int(seeds, "seeds", 1)
    check_int(label_candidates, "label_candidates", 1)
    planner = load_planner(weights, checkpoint, False, config, device)
    label_cfg = ContextLabelConfig(n_candidates=int(label_candidates))
    rows: list[SurveyRow] = []
    jobs = [(c, s) for c in cats for s in range(int(seeds))]
    for cat, seed in tqdm(jobs, desc="demo survey", unit="scene", disable=not progress):
        scene = demo_scene(cat, seed, view)
        result = planner.plan(scene.observation)
        labels = label_pose(scene.object_mesh, label_cfg, rng=seed)
        rows.append(SurveyRow(
            category=cat, seed=seed, view=scene.view_index, object_name=scene.object_name,
            label_candidates=len(labels.transforms), label_successes=int(labels.success.sum()),
            grasps=len(result), checked=int(result.info.get("n_checked", 0)),
            collisions=int(result.info.get("n_collisions", 0)), plan_ms=float(result.timings["total"]),
        ))
    return rows


def survey_table(rows: list[SurveyRow]) -> str:
    """A Markdown table of :func:`survey_demo` rows per category, with a total row.

    Columns: scenes; scenes whose resting pose has free candidates (free of the object and the table) and
    label successes; on how many of the scenes with label successes the planner returned grasps; on how
    many of those without it still did (the labeller's pad rules are stricter than the cell's physics:
    for example an apple that fills the open hand fails the 5 mm clearance beside each finger); and the
    median plan time.
    """
    cats = list(dict.fromkeys(r.category for r in rows))
    head = ("| category | scenes | with free candidates | with label successes | planner grasps where "
            "labels succeed | planner grasps where none succeed | plan ms (median) |\n"
            "|---|---|---|---|---|---|---|")
    lines = [head]

    def line(name: str, rs: list[SurveyRow]) -> str:
        g = [r for r in rs if r.graspable]
        u = [r for r in rs if not r.graspable]
        free = sum(r.label_candidates > 0 for r in rs)
        ok = sum(r.grasps > 0 for r in g)
        still = sum(r.grasps > 0 for r in u)
        ms = float(np.median([r.plan_ms for r in rs])) if rs else float("nan")
        return f"| {name} | {len(rs)} | {free} | {len(g)} | {ok} / {len(g)} | {still} / {len(u)} | {ms:.0f} |"

    for c in cats:
        lines.append(line(c, [r for r in rows if r.category == c]))
    lines.append(line("**all**", rows))
    return "\n".join(lines)
