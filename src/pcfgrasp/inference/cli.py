"""``pcfgrasp predict`` and ``pcfgrasp demo``.

``pcfgrasp predict INPUT --out DIR`` plans grasps for one object. INPUT is one of

- a Contact-GraspNet style ``.npz`` / ``.npy`` (keys ``depth`` in metres, ``K``, ``segmap``, ``rgb``;
  choose the target with ``--segment-id`` when the segmap has several labels, or pass ``--mask``);
- a 16-bit depth PNG with ``--depth-scale`` (metres per unit: 0.001 for millimetres), ``--intrinsics``
  (JSON/YAML: ``fx fy cx cy``, pyrealsense2's ``ppx ppy``, or ``K``) and
  ``--mask`` (a PNG, non-zero = object, or ``== --segment-id``);
- an object point cloud in the camera frame, metres: ``.ply``, ``.pcd``, ``.xyz`` / ``.txt``, ``.npy``
  (N, 3).

``--camera-to-robot FILE`` gives the camera pose in the robot base frame (``T_robot_camera``: maps
camera to robot coordinates); it enables the paper's score filter and adds robot-frame poses. The file is
a ``.npy`` / ``.txt`` 4x4 matrix, or JSON/YAML with a 4x4 ``matrix`` (also ``T_robot_camera``, ``T``,
``transform``), or ``position`` + ``quaternion_xyzw`` (also ``translation`` / ``quaternion``), or
``rotation`` (3x3) + ``translation``.

Outputs in DIR: ``grasps.json`` (every grasp as a 4x4 matrix and as position + quaternion xyzw, width,
opening, scores, in the camera frame and with ``--camera-to-robot`` the robot frame), ``grasps.npz``,
``grasps_graspnet.npy`` (a GraspNet-API ``GraspGroup`` array, camera frame), ``grasps_cloud.npz`` (the
network points and the completion), and with ``--png`` / ``--html`` pictures.

Bad input ends with one line on stderr and exit status 2 (see :mod:`pcfgrasp.cli`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.errors import InputError

__all__ = ["read_transform", "register"]

_MATRIX_KEYS = ("matrix", "T_robot_camera", "T", "transform", "camera_to_robot")
_POSITION_KEYS = ("position", "translation", "t")
_QUAT_KEYS = ("quaternion_xyzw", "quaternion", "orientation", "q")


#: Library argument names in error messages, as the command line spells them.
_API_TO_FLAG: tuple[tuple[str, str], ...] = (
    ("pass drop_nonfinite=True", "pass --drop-nonfinite"),
    ("pass segment_id", "pass --segment-id"),
    ("pass depth_scale", "pass --depth-scale"),
    ("depth_scale=0.001", "--depth-scale 0.001"),
    ("depth_scale=1", "--depth-scale 1"),
    ("depth_scale:", "--depth-scale:"),
    ("pass the target's mask (or segmap + segment_id)", "pass --mask (or a segmap with --segment-id)"),
)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def read_transform(path: str | Path, name: str = "--camera-to-robot") -> np.ndarray:
    """Read a (4, 4) rigid transform from a file (formats in the module docstring).

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable, not 4x4, NaN / inf, or not a rigid transform.
    """
    from pcfgrasp.validation import check_rigid

    p = Path(path).expanduser()
    if not p.exists():
        raise FileNotFoundError(f"{name}: no such file: {p}")
    if not p.is_file():
        raise InputError(f"{name}: not a regular file: {p}")
    ext = p.suffix.lower()
    try:
        if ext == ".npy":
            raw: Any = np.load(p, allow_pickle=False)
        elif ext in (".json", ".yaml", ".yml"):
            import yaml

            text = p.read_text()
            raw = json.loads(text) if ext == ".json" else yaml.safe_load(text)
        else:
            raw = np.loadtxt(p, delimiter="," if ext == ".csv" else None, comments="#", ndmin=2)
    except Exception as exc:
        raise InputError(f"{name}: cannot read {p} ({type(exc).__name__}: {_one_line(exc)})") from exc
    T = _transform_from(raw, f"{name} ({p})")
    return check_rigid(T, f"{name} ({p})")


def _transform_from(raw: Any, name: str) -> np.ndarray:
    from pcfgrasp.geometry import quaternion_to_matrix

    if isinstance(raw, dict):
        for key in _MATRIX_KEYS:
            if key in raw:
                return _transform_from(raw[key], name)
        pos = next((raw[k] for k in _POSITION_KEYS if k in raw), None)
        if pos is None:
            raise InputError(f"{name}: expected a 4x4 'matrix' or 'position' + 'quaternion_xyzw'")
        T = np.eye(4)
        try:
            T[:3, 3] = np.asarray(pos, dtype=np.float64).reshape(3)
            quat = next((raw[k] for k in _QUAT_KEYS if k in raw), None)
            if quat is not None:
                if isinstance(quat, dict):
                    quat = [quat[c] for c in "xyzw"]
                q = np.asarray(quat, dtype=np.float64).reshape(4)
                if not np.isfinite(q).all():
                    raise InputError(f"{name}: the quaternion contains NaN or inf")
                T[:3, :3] = quaternion_to_matrix(q)
            elif "rotation" in raw:
                T[:3, :3] = np.asarray(raw["rotation"], dtype=np.float64).reshape(3, 3)
            else:
                raise InputError(f"{name}: 'position' needs a 'quaternion_xyzw' or a 3x3 'rotation'")
        except (TypeError, ValueError, KeyError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"{name}: position (3 numbers) / quaternion (4, xyzw) / rotation (3x3) "
                             f"expected ({_one_line(exc)})") from exc
        return T
    try:
        arr = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a 4x4 matrix of numbers") from exc
    if arr.size == 16:
        arr = arr.reshape(4, 4)
    elif arr.size == 12:  # a 3x4 [R | t]
        arr = np.vstack([arr.reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    else:
        raise InputError(f"{name}: expected a 4x4 matrix, got {arr.size} numbers (shape {arr.shape})")
    return arr


# ------------------------------------------------------------------------------------------- arguments


def _add_planner_arguments(p: argparse.ArgumentParser) -> None:
    from pcfgrasp.inference.config import PlannerConfig

    d = PlannerConfig()
    w = p.add_argument_group("network")
    w.add_argument("--weights", default="default", metavar="NAME",
                   help="shipped weights name (pcfgrasp/weights/NAME_grasp.safetensors; default 'default')")
    w.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="a grasp-network checkpoint (.safetensors, checkpoint or run directory) instead")
    w.add_argument("--allow-untrained", action="store_true",
                   help="without weights, use a RANDOM network (meaningless grasps; for trying the tool)")
    w.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    w.add_argument("--precision", choices=("auto", "fp32", "bf16"), default=d.precision,
                   help="network precision: auto (default: bf16 autocast where the CPU/GPU has native bf16, "
                        "else fp32), fp32 or bf16")
    w.add_argument("--bf16", action="store_true", help="same as --precision bf16")
    w.add_argument("--threads", type=int, default=d.threads,
                   help="torch CPU threads while planning (0, the default: chosen per plan from the cores "
                        "other processes leave free; N: exactly N)")
    s = p.add_argument_group("selection and filters")
    s.add_argument("--max-grasps", type=int, default=d.max_grasps,
                   help=f"hard limit on the grasps returned (default {d.max_grasps})")
    s.add_argument("--threshold", type=float, default=d.score_threshold,
                   help=f"score threshold of the spread-out top-k (default {d.score_threshold})")
    s.add_argument("--min-distance", type=float, default=None, metavar="M",
                   help="minimum spacing of the spread-out grasp contacts, metres")
    s.add_argument("--robot-base", type=float, nargs=2, default=d.robot_base_xy, metavar=("X", "Y"),
                   help="robot base origin xy in the robot frame, for the score filter (default 0 0)")
    s.add_argument("--no-score-filter", action="store_true", help="do not apply the score filter")
    s.add_argument("--opening", choices=("full", "predicted", "auto"), default=d.opening,
                   help="commanded finger opening: full (0.08 m, default), predicted by the width head, or "
                        "auto (full where the open hand is collision-free, else predicted)")
    s.add_argument("--no-opening-fit-check", action="store_true",
                   help="with --opening full, check only the fully open hand for collisions, not also the "
                        "hand at the predicted opening")
    s.add_argument("--collision-hand", choices=("box", "hull"), default=d.collision_hand,
                   help=f"collision filter's hand body: box or convex hull (default {d.collision_hand})")
    s.add_argument("--closing-min-points", type=int, default=d.closing_min_points, metavar="N",
                   help="reject grasps with fewer than N observed object points between the open fingers "
                        f"(0: off; default {d.closing_min_points})")
    s.add_argument("--completion-collision-min-points", type=int, default=d.completion_collision_min_points,
                   metavar="N",
                   help="networks that complete the shape (pcf, on_completion): reject grasps whose open "
                        "hand or approach holds N or more points of the completed object, the side the "
                        f"camera does not see (0: off; default {d.completion_collision_min_points})")
    s.add_argument("--no-support-plane", action="store_true",
                   help="do not fit the table plane (by default grasps whose hand or approach goes below the "
                        "plane the object stands on, where the camera does not see the table, are rejected)")
    s.add_argument("--reachability", action="store_true",
                   help="keep only grasps the Panda reaches (IK; needs --camera-to-robot)")
    s.add_argument("--pregrasp-offset", type=float, default=d.pregrasp_offset, metavar="M",
                   help=f"pre-grasp distance for the reachability check (default {d.pregrasp_offset} m)")
    s.add_argument("--max-filter-checks", type=int, default=d.max_filter_checks, metavar="N",
                   help="check at most N network grasps with the collision / closing / reachability filters "
                        f"once one has passed (default {d.max_filter_checks})")
    s.add_argument("--max-filter-checks-empty", type=int, default=d.max_filter_checks_empty, metavar="N",
                   help="while none has passed, go on checking up to N grasps (default: every network "
                        "grasp; 0: stop at --max-filter-checks)")


def _planner_config(args: argparse.Namespace, collision: bool, **pre: Any) -> Any:
    """The PlannerConfig of the common options."""
    from pcfgrasp.inference.config import PlannerConfig
    from pcfgrasp.inference.preprocess import PreprocessConfig

    if args.threads < 0:
        raise ValueError(f"--threads: expected a non-negative number, got {args.threads}")

    return PlannerConfig(
        preprocess=PreprocessConfig(**pre),
        precision="bf16" if args.bf16 else args.precision,
        max_grasps=args.max_grasps,
        score_threshold=args.threshold,
        min_distance=args.min_distance,
        score_filter=not args.no_score_filter,
        robot_base_xy=tuple(args.robot_base),
        opening=args.opening,
        opening_fit_check=not args.no_opening_fit_check,
        collision=collision,
        closing_min_points=args.closing_min_points,
        completion_collision_min_points=args.completion_collision_min_points,
        support_plane=not args.no_support_plane,
        collision_hand=args.collision_hand,
        reachability=args.reachability,
        pregrasp_offset=args.pregrasp_offset,
        threads=args.threads,
        max_filter_checks=args.max_filter_checks,
        max_filter_checks_empty=args.max_filter_checks_empty,
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``predict`` and ``demo`` to the top-level CLI."""
    p = subparsers.add_parser(
        "predict",
        help="plan grasps for one object (depth + K + mask, a .npz/.npy, or a point cloud)",
        description="Plan grasps for one object. INPUT: a Contact-GraspNet style .npz/.npy (depth, K, "
                    "segmap, rgb), a 16-bit depth PNG with --depth-scale (0.001 for mm), --intrinsics and "
                    "--mask, or an object point cloud (.ply, .pcd, .xyz, .txt, .npy; camera frame, metres). "
                    "Writes NAME.json, NAME.npz, NAME_graspnet.npy and NAME_cloud.npz to --out.",
    )
    p.add_argument("input", metavar="INPUT",
                   help=".npz/.npy (Contact-GraspNet keys), a 16-bit depth PNG or a .ply/.pcd/.xyz/.npy "
                        "cloud")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--mask", default=None, metavar="PATH",
                   help="object mask (PNG or .npy, non-zero = object)")
    p.add_argument("--segment-id", type=int, default=None, metavar="ID",
                   help="the target's label in the segmap / label mask")
    p.add_argument("--segmap", default=None, metavar="PATH",
                   help="scene mode: an integer label image (PNG / .npy; 0 background, > 0 objects) on the "
                        "depth grid; every object is planned against the whole scene")
    p.add_argument("--object-ids", default=None, metavar="IDS",
                   help="scene mode: 'all' or comma-separated labels to plan (with --segmap, or the input "
                        "file's own segmap); results grouped by object id")
    p.add_argument("--intrinsics", default=None, metavar="PATH",
                   help="camera intrinsics JSON/YAML (fx fy cx cy, or K); required for a depth PNG")
    p.add_argument("--depth-scale", type=float, default=None, metavar="S",
                   help="metres per depth unit, required for integer depth (a PNG, uint16 arrays): 0.001 "
                        "for millimetres; float depth defaults to metres")
    p.add_argument("--camera-to-robot", default=None, metavar="PATH",
                   help="camera pose in the robot base frame (4x4 .npy/.txt, or JSON/YAML)")
    p.add_argument("--z-range", type=float, nargs=2, default=(0.2, 1.8), metavar=("MIN", "MAX"),
                   help="depth window in metres (default 0.2 1.8)")
    p.add_argument("--drop-nonfinite", action="store_true",
                   help="drop NaN/inf points of a point cloud instead of failing")
    p.add_argument("--collision", dest="collision", action="store_true", default=True,
                   help="reject grasps that collide with the scene: every valid depth pixel (the object "
                        "points for point-cloud input); the default")
    p.add_argument("--no-collision", dest="collision", action="store_false",
                   help="skip the collision filter (grasps may then pass through the table or the object)")
    p.add_argument("--name", default="grasps", help="output file stem (default 'grasps')")
    p.add_argument("--png", action="store_true", help="also write NAME.png")
    p.add_argument("--html", action="store_true", help="also write NAME.html (interactive 3-D view)")
    p.add_argument("--top", type=int, default=10, help="grasps printed and drawn (default 10)")
    p.add_argument("--quiet", action="store_true", help="print only the output paths")
    _add_planner_arguments(p)
    p.set_defaults(func=_predict)

    d = subparsers.add_parser(
        "demo",
        help="the whole pipeline on an embedded scene (nothing to download): table, PNG and HTML view",
        description="Render a packaged object scene, plan grasps with the shipped weights, print the top "
                    "grasps and write a PNG and a self-contained interactive HTML view. Without installed "
                    "weights it refuses to run unless --allow-untrained is given.",
    )
    d.add_argument("--out", default="pcfgrasp_demo", metavar="DIR", help="output folder (pcfgrasp_demo)")
    d.add_argument("--object", default="mug", help="object category (default mug)")
    d.add_argument("--seed", type=int, default=0, help="object and scene seed (default 0)")
    d.add_argument("--view", type=int, default=0, help="camera view index 0-7 (default 0)")
    d.add_argument("--top", type=int, default=10, help="grasps printed and drawn (default 10)")
    d.add_argument("--collision", dest="collision", action="store_true", default=None,
                   help="collision filter against the whole depth image (default: on with trained weights, "
                        "off with --allow-untrained random weights, whose grasps all collide)")
    d.add_argument("--no-collision", dest="collision", action="store_false", help="skip the collision filter")
    d.add_argument("--no-png", action="store_true", help="do not write demo.png")
    d.add_argument("--no-html", action="store_true", help="do not write demo.html")
    d.add_argument("--survey", type=int, default=None, metavar="N",
                   help="instead of one scene: plan on seeds 0..N-1 of each object of --objects and compare "
                        "with the data-v2 labeller's verdict of whether a grasp from the table exists "
                        "(writes survey.md and survey.json to --out)")
    d.add_argument("--objects", default=None, metavar="A,B,...",
                   help="object categories of --survey (default: the ten of Table I)")
    _add_planner_arguments(d)
    d.set_defaults(func=_demo)


# -------------------------------------------------------------------------------------------- commands


def _predict(args: argparse.Namespace) -> int:
    from pcfgrasp.inference.planner import UNTRAINED_NOTE, load_planner
    from pcfgrasp.inference.readers import load_input

    try:
        config = _planner_config(args, args.collision, z_range=tuple(args.z_range))
        T = None if args.camera_to_robot is None else read_transform(args.camera_to_robot)
        if args.reachability and T is None:
            raise ValueError("--reachability: needs --camera-to-robot")
        if args.top < 0:
            raise ValueError(f"--top: expected a non-negative number, got {args.top}")
        scene_ids = _object_ids(args.object_ids)
        scene = args.segmap is not None or args.object_ids is not None
        if scene and (args.mask is not None or args.segment_id is not None):
            raise ValueError(
                "--segmap / --object-ids: scene mode plans every object; drop --mask / --segment-id"
            )
        data = load_input(args.input, mask=args.mask, segment_id=args.segment_id, intrinsics=args.intrinsics,
                          depth_scale=args.depth_scale, drop_nonfinite=args.drop_nonfinite,
                          segmap=args.segmap, scene=scene)
        if T is not None:
            data = data.replace(T_robot_camera=T)
        # Reject unusable input before any weights are loaded (the back-projection is kept for planning).
        pre = config.preprocess
        if data.kind == "points":
            n = len(data.points)  # type: ignore[arg-type]
            if n < pre.min_points:
                raise InputError(f"{data.source}: expected at least {pre.min_points} valid points, got {n}")
        if scene:
            present = data.object_ids()
            wanted = present if scene_ids is None else scene_ids
            missing = sorted(set(wanted) - set(present))
            if missing or not wanted:
                raise ValueError(f"--object-ids: {missing or 'no object'} not among the segmap's objects "
                                 f"{present} (labels > 0)")
        else:
            data.object_points(pre.z_range, pre.min_points)  # + the unit and whole-scene checks
        planner = load_planner(args.weights, args.checkpoint, args.allow_untrained, config, args.device)
        if scene:
            return _save_scene(args, planner, planner.plan_scene(data, wanted), data, T)
        result = planner.plan(data)
    except (ValueError, OSError) as exc:
        message = _one_line(exc)
        for api, flag in _API_TO_FLAG:
            message = message.replace(api, flag)
        if message == str(exc):
            raise
        raise (FileNotFoundError if isinstance(exc, FileNotFoundError) else InputError)(message) from None
    import dataclasses

    meta = {"input": str(data.source), "kind": data.kind, "untrained": not planner.trained,
            "config": dataclasses.asdict(planner.config)}  # the planner settings behind these grasps
    files = result.save(args.out, name=args.name, metadata=meta)
    if args.png or args.html:
        from pcfgrasp.visualization import display_transform, save_html, save_png

        T_disp = display_transform(T)
        title = f"pcfgrasp: {Path(args.input).name}" + ("" if planner.trained else " - UNTRAINED")
        if args.png:
            files["png"] = save_png(Path(args.out) / f"{args.name}.png", result.points, result.poses,
                                    result.openings, result.final_scores, result.completion, T_disp,
                                    top=args.top, title=title)
        if args.html:
            files["html"] = save_html(Path(args.out) / f"{args.name}.html", result.points, result.poses,
                                      result.openings, result.scores, result.completion, T_disp,
                                      top=max(args.top, 1), title=title,
                                      notes=[] if planner.trained else [UNTRAINED_NOTE],
                                      final_scores=result.final_scores)
    if not planner.trained:
        print(f"WARNING: {UNTRAINED_NOTE}.", file=sys.stderr)
    if args.quiet:
        for path in files.values():
            print(path)
        return 0
    print(f"{data.source}: {data.kind} input, {result.info['n_input_points']} object points; "
          f"{len(result)} grasps of {result.info['n_candidates']} ({planner.source}, "
          f"{result.info['precision']}); plan {result.timings['total']:.0f} ms")
    print(result.table(args.top))
    print("wrote " + ", ".join(str(p) for p in files.values()))
    return 0


def _object_ids(text: str | None) -> list[int] | None:
    """``--object-ids``: ``None`` / ``"all"`` -> None (every object), else the listed positive labels."""
    if text is None or text.strip().lower() == "all":
        return None
    try:
        ids = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise ValueError(f"--object-ids: expected 'all' or comma-separated integers, got {text!r}") from None
    if not ids or min(ids) <= 0:
        raise ValueError(f"--object-ids: expected labels > 0, got {text!r}")
    return ids


def _save_scene(args: argparse.Namespace, planner: Any, plan: Any, data: Any, T: np.ndarray | None) -> int:
    """Write and report a scene plan (``predict`` in scene mode)."""
    import dataclasses

    from pcfgrasp.inference.planner import UNTRAINED_NOTE

    meta = {"input": str(data.source), "kind": "scene", "untrained": not planner.trained,
            "config": dataclasses.asdict(planner.config)}
    files = plan.save(args.out, name=args.name, metadata=meta)
    if not planner.trained:
        print(f"WARNING: {UNTRAINED_NOTE}.", file=sys.stderr)
    if args.quiet:
        for path in files.values():
            print(path)
        return 0
    print(f"{data.source}: scene of {len(plan.results) + len(plan.skipped)} objects; {len(plan)} grasps "
          f"({planner.source}); plan {plan.timings['total']:.0f} ms")
    for oid in plan.object_ids:
        r = plan.results[oid]
        best = f", best final score {r.final_scores[0]:.3f}" if len(r) else ""
        print(f"  object {oid}: {len(r)} grasps of {r.info['n_candidates']}{best}")
    for oid, why in plan.skipped.items():
        print(f"  object {oid}: skipped ({why})")
    print("wrote " + ", ".join(str(p) for p in files.values()))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from pcfgrasp.inference.demo import run_demo

    if args.survey is not None or args.objects is not None:
        return _demo_survey(args)
    config = _planner_config(args, bool(args.collision))
    run_demo(out_dir=args.out, category=args.object, seed=args.seed, view=args.view, weights=args.weights,
             checkpoint=args.checkpoint, allow_untrained=args.allow_untrained, top=args.top, config=config,
             collision=args.collision, device=args.device, png=not args.no_png, html=not args.no_html)
    return 0


def _demo_survey(args: argparse.Namespace) -> int:
    import dataclasses

    from pcfgrasp.inference.demo import survey_demo, survey_table

    if args.survey is None:
        raise ValueError("--objects: only used with --survey N")
    if args.survey < 1:
        raise ValueError(f"--survey: expected a positive number of seeds, got {args.survey}")
    if args.collision is False:
        raise ValueError("--survey: counts collision-free grasps; drop --no-collision")
    cats = None if args.objects is None else [c.strip() for c in args.objects.split(",") if c.strip()]
    config = _planner_config(args, True)
    rows = survey_demo(cats, args.survey, args.view, args.weights, args.checkpoint, config, args.device)
    table = survey_table(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "survey.md").write_text(table + "\n")
    doc = {"weights": args.weights if args.checkpoint is None else str(args.checkpoint),
           "planner": dataclasses.asdict(config), "rows": [dataclasses.asdict(r) for r in rows]}
    (out / "survey.json").write_text(json.dumps(doc, indent=1, default=str) + "\n")
    print(table)
    print(f"wrote {out / 'survey.md'}, {out / 'survey.json'}")
    return 0
