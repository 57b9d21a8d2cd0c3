"""Replay simulated single-object trials and measure each executed grasp against the object's true mesh.

For every chosen trial of a records file (``pcfgrasp sim table1`` writes them), the trial's scene is rebuilt
(same seed, same cell), the method plans again and executes its best grasp, and the grasp is compared with
what no planner sees: the object's mesh where the cell left it (20,000 surface samples, robot frame). Per
trial it writes the outcome, the predicted width and how many mesh samples lie inside the open hand or its
10 cm approach path (``collision_counts`` with no margin: a finger planned into the unseen side of the
object), the lowest point of the hand at the grasp above the table top and the approach direction's
height component (-1: straight down), then prints the share of such grasps per outcome group.

    python scripts/sim_failure_geometry.py RECORDS.jsonl.gz --method pcf --weights-dir DIR \\
        --outcomes collision,empty --out runs/diag/pcf.jsonl [--completion-collision-min-points 3]

``--against OTHER.jsonl.gz --against-outcomes success`` keeps only the trials where the other records'
method got that outcome (the scenes one method fails and the other does not).
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
from pathlib import Path

import numpy as np


def _records(path: str) -> dict[tuple[str, str, int], dict]:
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rt") as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return {(r["camera"], r["category"], int(r["trial"])): r for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", help="trial records (jsonl or jsonl.gz) of one method")
    ap.add_argument("--method", required=True, help="the method to replay (a pcfgrasp sim method name)")
    ap.add_argument("--weights-dir", default=None, help="weights folder the records were made with")
    ap.add_argument("--outcomes", default="", help="comma-separated outcomes to replay (default: all)")
    ap.add_argument("--against", default=None, help="records of another method on the same scenes")
    ap.add_argument("--against-outcomes", default="", help="keep trials where --against had these outcomes")
    ap.add_argument("--every", type=int, default=1, help="replay every N-th chosen trial (default 1)")
    ap.add_argument("--completion-collision-min-points", type=int, default=0, metavar="N",
                    help="replay with PlannerConfig.completion_collision_min_points = N (default 0: off)")
    ap.add_argument("--no-support-plane", action="store_true",
                    help="replay with PlannerConfig.support_plane off (records made before 2026-12-25 10:00)")
    ap.add_argument("--out", required=True, help="output jsonl, one line per replayed trial")
    args = ap.parse_args()

    from pcfgrasp.evaluation import experiments as ex
    from pcfgrasp.evaluation.cell import RobotCell
    from pcfgrasp.inference.filters import collision_counts, gripper_boxes

    mine = _records(args.records)
    keys = sorted(mine)
    if args.outcomes:
        keep = set(args.outcomes.split(","))
        keys = [k for k in keys if mine[k]["outcome"] in keep]
    if args.against:
        other = _records(args.against)
        keep = set(args.against_outcomes.split(",")) if args.against_outcomes else None
        keys = [k for k in keys if k in other and (keep is None or other[k]["outcome"] in keep)]
    keys = keys[:: max(1, args.every)]
    cfg = ex.ExperimentConfig(experiment="table1", methods=(args.method,), weights_dir=args.weights_dir,
                              completion_collision_min_points=args.completion_collision_min_points,
                              support_plane=not args.no_support_plane)
    planner = ex.config_planner(ex.METHODS[args.method], cfg)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with open(args.out, "w") as out:
        for camera, category, trial in keys:
            seed = ex.trial_seed(cfg.seed, camera, category, trial)
            obj = ex.trial_object(category, seed)
            rec = dict(camera=camera, category=category, trial=trial, method=args.method,
                       recorded=mine[(camera, category, trial)]["outcome"])
            with RobotCell(cfg.trial_cell(camera), seed=seed) as cell:
                oid = cell.add_object(obj)
                cell.settle()
                obs = cell.observe(seed=seed)
                try:
                    res = planner.plan(obs.replace(segment_id=oid), max_grasps=cfg.max_grasps)
                except ValueError:  # too few points, empty mask: the trial's no_grasp
                    res = None
                if res is None or len(res) == 0:
                    rec.update(outcome="no_grasp")
                else:
                    mesh = cell.objects[oid].world_mesh(cell.client)
                    surface = np.asarray(mesh.sample(20_000, seed=0), dtype=np.float64)
                    hits = collision_counts(res.poses_robot[:1], res.openings[:1], surface, 0.1, 0.0)
                    T = res.poses_robot[0]
                    boxes = gripper_boxes(float(res.openings[0]), 0.0, 0.0)
                    corners = np.array([[b[i, 0], b[j, 1], b[k, 2]] for b in boxes
                                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])
                    lowest = float((corners @ T[:3, :3].T + T[:3, 3])[:, 2].min())
                    done = cell.execute(T, float(res.openings[0]), oid)
                    rec.update(outcome=done.outcome, detail=done.detail, width_m=float(res.widths[0]),
                               opening_m=float(res.openings[0]), mesh_points_in_hand=int(hits[0]),
                               hand_lowest_z_m=lowest, approach_z=float(T[2, 2]),
                               mesh_extents_m=[float(e) for e in mesh.extents])
            rows.append(rec)
            print(json.dumps(rec), file=out, flush=True)
            print(f"{category:10s} {trial:3d} {rec['recorded']:>12s} -> {rec['outcome']:12s} "
                  f"hand holds {rec.get('mesh_points_in_hand', '-')} mesh samples  {rec.get('detail', '')}",
                  flush=True)
    groups: dict[str, list[dict]] = collections.defaultdict(list)
    for r in rows:
        groups[r["outcome"]].append(r)
    print("\noutcome       trials  hand in the mesh (> 50 of 20,000 samples)  median width  "
          "median approach z")
    for outcome, rs in sorted(groups.items()):
        executed = [r for r in rs if "mesh_points_in_hand" in r]
        inside = sum(r["mesh_points_in_hand"] > 50 for r in executed)
        width = np.median([r["width_m"] for r in executed]) * 100 if executed else float("nan")
        az = np.median([r["approach_z"] for r in executed]) if executed else float("nan")
        print(f"{outcome:12s} {len(rs):7d}  {inside:4d} of {len(executed):4d}{'':26s}{width:.1f} cm"
              f"  {az:+.2f}")


if __name__ == "__main__":
    main()
