"""``pcfgrasp data``: generate and inspect training data."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pcfgrasp.data.generate import BACKENDS, LABELLERS, NOISE_MODELS, STAGES, GenerateConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``data generate`` and ``data inspect``."""
    parser = subparsers.add_parser("data", help="generate and inspect training data")
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION")

    g = sub.add_parser(
        "generate",
        help="objects -> grasp labels -> rendered views (resumable)",
        description="Generate a data set. Rerun the same command to resume an interrupted run.",
    )
    g.add_argument("out", metavar="DIR", help="output folder")
    g.add_argument("--stages", default=",".join(STAGES), help=f"comma-separated subset of {','.join(STAGES)}")
    g.add_argument("--workers", type=int, default=2, help="parallel worker processes (default 2)")
    g.add_argument("--backend", choices=BACKENDS, default="process", help="process pool or Ray cluster")
    g.add_argument("--limit", type=int, default=None, help="only the first N objects (quick checks)")
    d = GenerateConfig()
    g.add_argument("--seed", type=int, default=d.seed)
    g.add_argument("--n-train", type=int, default=d.n_train_per_category, help="train instances per category")
    g.add_argument("--n-val", type=int, default=d.n_val_per_category, help="val instances per category")
    g.add_argument("--n-test", type=int, default=d.n_test_per_category, help="test instances per category")
    g.add_argument("--views", type=int, default=d.n_views, help="views per object")
    g.add_argument("--noise", choices=NOISE_MODELS, default=d.noise)
    g.add_argument("--labeller", choices=LABELLERS, default=d.labeller,
                   help="pad_rays (data v2, default: every candidate of every resting pose, pad-ray "
                        "quality) or physics (data v1: shake-tested free-floating candidates)")
    g.add_argument("--candidates", type=int, default=d.n_candidates,
                   help="grasp candidates per resting pose (physics: per object)")
    g.add_argument("--max-poses", type=int, default=d.max_poses, help="pad_rays: resting poses per object")
    g.add_argument("--pose-coverage", type=float, default=d.pose_coverage,
                   help="pad_rays: the poses hold at least this share of the stable-pose probability")
    g.add_argument("--verify", type=int, default=d.n_verify,
                   help="physics: candidates shake-tested per object")
    g.add_argument("--label-density", default=str(d.label_density), metavar="KG_M3",
                   help=f"object density in the physics labeller (default {d.label_density}, ACRONYM's), "
                        "or 'object' for each object's own density")
    g.add_argument(
        "--source",
        action="append",
        default=[],
        metavar="SPEC",
        help="extra objects: folder:PATH[:SCALE], pybullet_data, acronym:GRASP_DIR[:MESH_ROOT] (repeatable)",
    )
    g.add_argument("--max-extra", type=int, default=d.max_extra, help="at most N objects per extra source")
    g.set_defaults(func=_generate)

    i = sub.add_parser("inspect", help="counts, label statistics and a PNG of a few samples")
    i.add_argument("root", metavar="DIR")
    i.add_argument("--png", default=None, help="picture path (default DIR/inspect.png)")
    i.add_argument("--samples", type=int, default=3)
    i.add_argument("--json", action="store_true", help="print the statistics as JSON")
    i.set_defaults(func=_inspect)
    parser.set_defaults(func=lambda args: parser.print_help() or 0)


def _density(text: str) -> float | None:
    if text.strip().lower() == "object":
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--label-density: expected kg/m^3 or 'object', got {text!r}") from None


def _generate(args: argparse.Namespace) -> int:
    from pcfgrasp.data.generate import generate

    config = GenerateConfig(
        seed=args.seed,
        n_train_per_category=args.n_train,
        n_val_per_category=args.n_val,
        n_test_per_category=args.n_test,
        n_views=args.views,
        noise=args.noise,
        n_candidates=args.candidates,
        n_verify=args.verify,
        labeller=args.labeller,
        max_poses=args.max_poses,
        pose_coverage=args.pose_coverage,
        label_density=_density(args.label_density),
        extra_sources=tuple(args.source),
        max_extra=args.max_extra,
    )
    stages = tuple(s.strip() for s in args.stages.split(",") if s.strip())
    m = generate(
        args.out, config, stages=stages, workers=args.workers, backend=args.backend, limit=args.limit
    )
    c, t = m["counts"], m["throughput"]
    print(f"objects: {c['ok']} ok, {c['skipped']} skipped {c['skipped_by_reason'] or ''}")
    print(f"per split: {c['per_split']}; views: {c['views']} {c['views_per_split']}")
    print(f"verified grasps: {c['verified_grasps']}, successful: {c['successful_grasps']}")
    lg, vs = t["labelled_grasps_per_second"], t["views_per_second"]
    print(
        f"throughput (per worker-second): {lg or 0:.1f} labelled grasps/s, {vs or 0:.2f} views/s; "
        f"wall {t['wall_seconds']:.0f} s with {t['workers']} workers"
    )
    print(f"manifest: {Path(args.out) / 'manifest.json'}")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from pcfgrasp.data.inspect import plot_pose_labels, plot_samples, summarize

    stats = summarize(args.root)
    png = plot_samples(args.root, args.png or Path(args.root) / "inspect.png", n=args.samples)
    poses_png = plot_pose_labels(args.root, Path(png).with_name(Path(png).stem + "_poses.png"))
    if args.json:
        print(json.dumps(stats, indent=1))
    else:
        for split, s in stats["splits"].items():
            print(f"{split:5s}: {s['shards']:4d} objects, {s['views']:6d} views")
        print("categories:", ", ".join(f"{k} {v}" for k, v in sorted(stats["categories"].items())))
        print("contacts per object:", stats["contacts_per_object"])
        print(
            "contact widths (m, 5/50/95%):", {k: round(v, 4) for k, v in stats["width_quantiles_m"].items()}
        )
        print("visible object points per view:", stats["visible_points_per_view"])
        print(
            "share of positive partial points (5 mm):", round(stats["positive_share_first_view"]["mean"], 3)
        )
        pv = stats["positive_points_per_view"]
        print(f"positive points per view (5 mm, {pv['views']} views): mean {pv['mean']:.0f}, "
              f"5/50/95% {pv['quantiles']}, share below 50: {pv['share_below_50']:.3f}")
        print("  per category:", ", ".join(f"{k} {v:.0f}" for k, v in pv["per_category"].items()))
        if "positives_per_pose" in stats:
            pp = stats["positives_per_pose"]
            print(f"successful grasps per resting pose ({pp['poses']} poses): mean {pp['mean']:.0f}, "
                  f"min {pp['min']}")
            print("  per category:", ", ".join(f"{k} {v:.0f}" for k, v in pp["per_category"].items()))
        if stats.get("skipped"):
            print(f"skipped objects: {len(stats['skipped'])}")
    # with --json, stdout is the JSON document alone
    print(f"picture: {png}" + (f", labels per resting pose: {poses_png}" if poses_png else ""),
          file=sys.stderr if args.json else sys.stdout)
    return 0
