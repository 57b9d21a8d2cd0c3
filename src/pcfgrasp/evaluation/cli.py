"""``pcfgrasp sim``: the paper's robot experiments in PyBullet (:mod:`pcfgrasp.evaluation.experiments`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``sim table1|table3|cameras|clutter|methods|compare``.

    Nothing heavy is imported here (PyBullet only when a simulation runs), so that every other command
    works on machines without it (e.g. a GPU training machine).
    """
    parser = subparsers.add_parser("sim", help="simulated robot grasp experiments (Panda arm, PyBullet)")
    sub = parser.add_subparsers(dest="sim_command", metavar="EXPERIMENT")
    helps = {
        "table1": "ten categories x N trials, camera opposite the robot (Table I analog)",
        "table3": "ablation: score filter on/off, PCF vs PointNet, grasping on the completion (Table III)",
        "cameras": "three camera placements; out-of-workspace failures with and without the filters",
        "clutter": "shelter / close clutter removal (Table II analog); --trials = rounds per scenario",
    }
    for name in helps:  # the keys of experiments.EXPERIMENTS (tests/test_evaluation_experiments.py)
        p = sub.add_parser(name, help=helps[name], description=helps[name])
        p.add_argument(
            "--out",
            default=None,
            help="output folder (default runs/sim/single, clutter: runs/sim/clutter); reruns resume, "
            "single-object experiments share trials there",
        )
        p.add_argument(
            "--trials",
            type=int,
            default=10 if name == "clutter" else 50,
            help="trials per category (clutter: rounds per scenario)",
        )
        p.add_argument("--methods", default=None, help="comma-separated methods (see `pcfgrasp sim methods`)")
        p.add_argument("--categories", default=None, help="comma-separated categories (default: the ten)")
        p.add_argument("--cameras", default=None, help="comma-separated placements: opposite,right,robot")
        p.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--noise", choices=("sensor", "gaussian", "none"), default="sensor")
        p.add_argument(
            "--no-collision-filter",
            action="store_true",
            help="do not reject grasps that collide with the observed scene",
        )
        p.add_argument(
            "--opening",
            choices=("full", "predicted", "auto"),
            default="full",
            help="approach with the hand fully open (default), at each method's planned opening, or "
            "auto (network planners: fully open where that is collision-free, else predicted)",
        )
        p.add_argument(
            "--no-opening-fit-check",
            action="store_true",
            help="with --opening full, the network and cgn planners check only the fully open hand for "
            "collisions, not also the hand at the predicted opening",
        )
        p.add_argument(
            "--closing-min-points",
            type=int,
            default=0,
            metavar="N",
            help="network planners reject grasps with fewer than N observed object points between the "
            "open fingers (0: off, default)",
        )
        p.add_argument(
            "--completion-collision-min-points",
            type=int,
            default=0,
            metavar="N",
            help="network planners that complete the shape (pcf, on_completion) reject grasps whose open "
            "hand holds N or more points of the completed object (0: off, default)",
        )
        p.add_argument(
            "--no-support-plane",
            action="store_true",
            help="network planners do not fit the table plane (by default they reject grasps whose hand or "
            "approach goes below the table plane fitted to the observed scene)",
        )
        p.add_argument(
            "--collision-hand",
            choices=("box", "hull"),
            default="box",
            help="the network planners' collision filter hand body: box or convex hull",
        )
        p.add_argument("--weights-dir", default=None, help="folder with <name>_grasp.safetensors weights")
        p.set_defaults(func=_run, experiment=name)
    m = sub.add_parser("methods", help="list the methods and whether they can run here (weights, peers)")
    m.set_defaults(func=_methods)
    c = sub.add_parser(
        "compare",
        help="paired comparison of two methods or settings on the same trials (exact sign test)",
        description="Compare two sides trial by trial: each side is DIR or DIR:METHOD (an experiment folder "
        "or its trials.jsonl; METHOD may be left out when the folder holds one method). Both must come "
        "from runs with the same --seed (the same scenes). B is the candidate, A the reference.",
    )
    c.add_argument("a", metavar="A", help="reference side, DIR[:METHOD]")
    c.add_argument("b", metavar="B", help="candidate side, DIR[:METHOD]")
    c.add_argument("--json", default=None, metavar="FILE", help="also write the comparison as JSON")
    c.add_argument("--markdown", default=None, metavar="FILE", help="also write the table as Markdown")
    c.set_defaults(func=_compare)
    parser.set_defaults(func=lambda args: parser.print_help() or 0)


def _split(s: str | None) -> tuple[str, ...]:
    return tuple(x.strip() for x in s.split(",") if x.strip()) if s else ()


def _run(args: argparse.Namespace) -> int:
    from pcfgrasp.data.objects import TEST_CATEGORIES
    from pcfgrasp.evaluation.cell import CellConfig
    from pcfgrasp.evaluation.experiments import ExperimentConfig, output_files, run_experiment

    config = ExperimentConfig(
        experiment=args.experiment,
        methods=_split(args.methods),
        categories=_split(args.categories) or TEST_CATEGORIES,
        trials=args.trials,
        cameras=_split(args.cameras),
        seed=args.seed,
        workers=args.workers,
        collision_filter=not args.no_collision_filter,
        opening=args.opening,
        opening_fit_check=not args.no_opening_fit_check,
        closing_min_points=args.closing_min_points,
        completion_collision_min_points=args.completion_collision_min_points,
        support_plane=not args.no_support_plane,
        collision_hand=args.collision_hand,
        cell=CellConfig(noise=args.noise),
        weights_dir=args.weights_dir,
    )
    out = Path(args.out or ("runs/sim/clutter" if args.experiment == "clutter" else "runs/sim/single"))
    summary = run_experiment(config, out)
    files = output_files(out, args.experiment)
    print(files["table"].read_text())
    print("wrote " + ", ".join(str(p) for p in files.values()))
    return 0 if summary["methods"] else 2


def _methods(args: argparse.Namespace) -> int:
    from pcfgrasp.evaluation.experiments import METHODS, method_available

    for name, spec in METHODS.items():
        ok, why = method_available(name)
        print(f"{name:18s} {spec.description}{'' if ok else '  [unavailable: ' + why + ']'}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    import json

    from pcfgrasp.evaluation.compare import compare_records, comparison_markdown, load_side

    result = compare_records(load_side(args.a), load_side(args.b))
    table = comparison_markdown(result)
    print(table, end="")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.markdown:
        Path(args.markdown).write_text(table)
    return 0
