"""``pcfgrasp bench pipeline``: end-to-end planner latency per stage, against a Contact-GraspNet-style run.

The input is the demo scene (:func:`pcfgrasp.inference.demo.demo_scene`: a packaged mug on a table, one
RealSense D435 view with depth noise), already back-projected to the object's camera-frame points, with
the camera pose in the robot frame for the score filter. Timed from those object points to the final
filtered, selected grasps (camera and robot frame), per stage:

- ``prep+fps``: outlier removal and farthest point sampling of 1024 points, centring
  (:func:`pcfgrasp.inference.preprocess.prepare_points`);
- ``completion`` (PCN), ``first_layer`` (PCF-Layer), ``backbone`` (SA2-SA4, FP3-FP1), ``heads``,
  ``decode`` (poses, widths): :meth:`GraspPlanner.run_network`;
- ``filters``: poses back to the camera frame, score filter, spread-out top-k with the hard limit, and the
  collision / reachability filters when switched on (``--collision``, ``--reachability``);
- ``total``: the whole :meth:`GraspPlanner.plan` call.

for the ``compact`` and ``paper`` sizes, in fp32 and bf16 autocast (where the CPU supports it), with
randomly initialised weights (the work done does not depend on the weights, except for the lazy
collision / IK filters, which are therefore off by default).

In the same run, the same network sizes run **as Contact-GraspNet runs them**: the object cloud is
resampled to 20 000 points (random subset, or random repeats when it has fewer, as Contact-GraspNet's
``regularize_pc_point_count``), and the first layer is a PointNet++ MSG set abstraction with FPS of 2048
centres over all 20 000 points (the ``pointnet`` variant's radii, neighbour counts and widths), followed by
the same backbone, heads and decoding on the 2048 centres (2048 grasps), and the same filters. Its
``prep+fps`` column is the resampling plus the in-network FPS of 2048 of 20 000 points (``fast`` FPS, as the
planner's). The ``ratio`` column is its median total over the PCF-Grasp pipeline's of the same size and
precision; ``paired`` the median of the run-by-run ratios (the two pipelines alternate run by run, so both
see the same load on a shared machine).

Two more modes, each with its own table:

- ``--busy``: latency under CPU contention. For each thread policy of ``--thread-policies`` (``auto``:
  the planner's default ``PlannerConfig.threads = 0``, threads chosen per plan from the free cores;
  ``all``: every usable core, torch's default; or a fixed count) the PCF-Grasp pipeline is timed on a
  quiet machine and then with a competing busy process (a Python spin loop pinned to the last usable
  core, which stops by itself after ``--busy-seconds``), in the same run. ``ratio`` = busy / quiet median
  of that policy; ``vs quiet default`` = busy median / the quiet median of the first policy.
- ``--frame``: the whole plan from a rendered 1280x720 depth frame (the demo object seen by
  :data:`pcfgrasp.camera.AZURE_KINECT`), mask, intrinsics and camera pose, collision filter on: the
  ``input`` stage is the pre-processing of the frame (mask crop, back-projection, the collision scene
  cropped to the hand's reach).

Numbers are medians over ``--repeats`` runs after ``--warmup`` runs (and the fastest run's total);
nothing is asserted. The CLI's allocator tuning (:func:`pcfgrasp._runtime.tune_allocator`) is applied
first.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from pcfgrasp._runtime import torch_threads, tune_allocator, usable_cores
from pcfgrasp.bench import Column, format_table, format_values
from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.filters import score_filter
from pcfgrasp.inference.planner import GraspPlanner, _randomise_batchnorm
from pcfgrasp.inference.preprocess import PreprocessConfig, object_points_from_depth, uncenter_poses
from pcfgrasp.inference.select import select_grasps
from pcfgrasp.models import (
    GraspNetConfig,
    autocast_context,
    bf16_supported,
    build_model,
    prepare_for_inference,
)
from pcfgrasp.models.grasp_net import decode_grasps

__all__ = ["COLUMNS", "CgnStyleRunner", "add_arguments", "busy_process", "run", "time_pipeline"]

#: Stage columns of the table, in order.
COLUMNS: tuple[str, ...] = (
    "prep+fps", "completion", "first_layer", "backbone", "heads", "decode", "filters", "total",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pcfgrasp bench pipeline``."""
    parser.add_argument("--sizes", default="compact,paper", help="comma-separated sizes (compact,paper)")
    parser.add_argument("--dtypes", default="fp32,bf16", help="comma-separated: fp32, bf16")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per measurement (10)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first (2)")
    parser.add_argument("--threads", type=int, default=0,
                        help="torch threads of both pipelines (0: the planner's automatic choice per run)")
    parser.add_argument("--object", default="mug", help="demo object category (mug)")
    parser.add_argument("--seed", type=int, default=0, help="scene and weights seed (0)")
    parser.add_argument("--cgn-points", type=int, default=20000,
                        help="input points of the Contact-GraspNet-style run (20000)")
    parser.add_argument("--cgn-npoint", type=int, default=2048,
                        help="first-layer FPS centres of the Contact-GraspNet-style run (2048)")
    parser.add_argument("--no-cgn", action="store_true", help="skip the Contact-GraspNet-style run")
    parser.add_argument("--max-grasps", type=int, default=PlannerConfig().max_grasps,
                        help="hard limit on the grasps returned")
    parser.add_argument("--collision", action="store_true", help="include the collision filter")
    parser.add_argument("--reachability", action="store_true", help="include the reachability (IK) filter")
    parser.add_argument("--busy", action="store_true",
                        help="contention mode: each thread policy quiet, then against a busy process")
    parser.add_argument("--thread-policies", default="auto,all,1",
                        help="--busy: comma-separated policies: auto (the planner default), all (every "
                             "usable core) or a thread count (auto,all,1)")
    parser.add_argument("--busy-seconds", type=float, default=600.0,
                        help="--busy: the busy process stops by itself after this long (600)")
    parser.add_argument("--frame", action="store_true",
                        help="also time the whole plan from a rendered 1280x720 depth frame")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")


def _medians(runs: list[dict[str, float]]) -> dict[str, float]:
    """Per-stage medians, plus ``min_total`` (the fastest run: a floor on a shared, noisy machine)."""
    keys = [k for k in COLUMNS if all(k in r for r in runs)]
    out = {k: statistics.median(r[k] for r in runs) for k in keys}
    out["min_total"] = min(r["total"] for r in runs)
    return out


def time_pipeline(
    planner: GraspPlanner,
    points: np.ndarray,
    T_robot_camera: np.ndarray | None,
    repeats: int,
    warmup: int,
    raw: bool = False,
) -> dict[str, float]:
    """Median milliseconds per stage (:data:`COLUMNS`, and ``min_total``) of ``planner.plan(points)``.

    With ``raw`` (and ``repeats == 1``) the stage times of the single timed run, without ``min_total``.
    """
    runs = []
    for i in range(warmup + repeats):
        r = planner.plan(points, T_robot_camera=T_robot_camera)
        t = dict(r.timings)
        t["prep+fps"] = t.pop("fps") + t.pop("input", 0.0)
        if i >= warmup:
            runs.append(t)
    if raw and len(runs) == 1:
        return runs[0]
    return _medians(runs)


class CgnStyleRunner:
    """The planner's network sizes, run as Contact-GraspNet runs its network (see the module docstring).

    Args:
        size: ``"compact"`` or ``"paper"``.
        n_input: input points (20 000).
        npoint: FPS centres of the first layer (2048), which are also the grasp points.
        config: planner settings (precision, selection, score filter; its preprocessing FPS mode is used
            for the first layer's FPS).
        seed: weights and resampling seed.
    """

    def __init__(self, size: str, n_input: int = 20000, npoint: int = 2048,
                 config: PlannerConfig | None = None, seed: int = 0) -> None:
        if npoint > n_input:
            raise ValueError(f"npoint: {npoint} exceeds n_input {n_input}")
        self.config = config or PlannerConfig()
        self.n_input, self.npoint = int(n_input), int(npoint)
        net_config = GraspNetConfig.preset(size, "pointnet", num_points=self.n_input)
        state = torch.random.get_rng_state()
        try:
            torch.manual_seed(seed)
            model = build_model(net_config)
        finally:
            torch.random.set_rng_state(state)
        _randomise_batchnorm(model, torch.Generator().manual_seed(seed + 1))
        self.network = prepare_for_inference(model.eval())
        self.network.first_layer.npoint = self.npoint
        self.network.first_layer.fps_mode = self.config.preprocess.fps_mode
        self.bf16 = self.config.precision == "bf16"
        self._rng = np.random.default_rng(seed)

    def plan(self, points: np.ndarray, T_robot_camera: np.ndarray | None) -> dict[str, float]:
        """One run from object points to selected grasps; returns milliseconds per stage."""
        t: dict[str, float] = {}
        t0 = time.perf_counter()
        pts = np.asarray(points, dtype=np.float32)
        n = len(pts)
        idx = self._rng.choice(n, size=self.n_input, replace=n < self.n_input)
        pts = pts[idx]
        mean = pts.mean(axis=0)
        x = torch.from_numpy(pts - mean)[None]
        net = self.network
        sa1 = net.first_layer
        with torch.inference_mode(), autocast_context(self.bf16, "cpu"):
            t1 = time.perf_counter()
            centres = sa1.sample_centers(x)
            t2 = time.perf_counter()
            xyz0, feats0 = sa1(x, None, centers=centres)
            t3 = time.perf_counter()
            feats = net.backbone(xyz0, feats0)
            t4 = time.perf_counter()
            b, a, s, w = net.heads(feats)
            t5 = time.perf_counter()
            poses, _, _, _ = decode_grasps(xyz0.float(), b, a, w)
            score = torch.sigmoid(s)
            t6 = time.perf_counter()
        cfg = self.config
        poses_c = uncenter_poses(poses[0].double().numpy(), mean)
        scores = score[0].double().numpy()
        contacts = xyz0[0].double().numpy() + mean
        final = scores
        if T_robot_camera is not None and cfg.score_filter:
            final = score_filter(poses_c, scores, T_robot_camera, cfg.robot_base_xy, cfg.score_position)
        sel = select_grasps(final, contacts, cfg.max_grasps, cfg.score_threshold, cfg.min_distance,
                            cfg.max_spread, cfg.fill_threshold)
        if T_robot_camera is not None:
            _ = T_robot_camera @ poses_c[sel]
        t7 = time.perf_counter()
        t.update({"prep+fps": ((t1 - t0) + (t2 - t1)) * 1e3, "first_layer": (t3 - t2) * 1e3,
                  "backbone": (t4 - t3) * 1e3, "heads": (t5 - t4) * 1e3, "decode": (t6 - t5) * 1e3,
                  "filters": (t7 - t6) * 1e3, "total": (t7 - t0) * 1e3})
        return t


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print its table; returns 0."""
    from pcfgrasp.inference.demo import demo_scene

    allocator = tune_allocator()
    if args.threads < 0:
        raise ValueError("--threads: expected 0 (automatic) or a positive count")
    sizes = [s for s in args.sizes.split(",") if s]
    dtypes = [d for d in args.dtypes.split(",") if d]
    for s in sizes:
        if s not in ("compact", "paper"):
            raise ValueError(f"--sizes: unknown size {s!r} (expected compact, paper)")
    for d in dtypes:
        if d not in ("fp32", "bf16"):
            raise ValueError(f"--dtypes: unknown dtype {d!r} (expected fp32, bf16)")
    for name in ("repeats", "cgn_points", "cgn_npoint", "max_grasps"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive integer")
    if args.warmup < 0:
        raise ValueError("--warmup: expected a non-negative integer")
    policies = _thread_policies(args.thread_policies) if args.busy else []
    if args.busy and args.busy_seconds <= 0:
        raise ValueError("--busy-seconds: expected a positive number of seconds")
    if "bf16" in dtypes and not bf16_supported("cpu"):
        print("bf16: not supported natively on this CPU; skipped")
        dtypes = [d for d in dtypes if d != "bf16"]
    scene = demo_scene(args.object, args.seed)
    pre = PreprocessConfig()
    obs = scene.observation
    points = object_points_from_depth(obs.depth, obs.K, obs.mask, pre)
    T = obs.T_robot_camera
    print(f"pcfgrasp bench pipeline: {scene.object_name}, {len(points)} object points -> 1024; torch "
          f"{torch.__version__}, threads {args.threads or 'auto'} of {usable_cores()} cores, allocator: "
          f"{allocator}; median of "
          f"{args.repeats} runs after {args.warmup}; filters: score filter + spread-out top-{args.max_grasps}"
          + (" + collision" if args.collision else "") + (" + reachability" if args.reachability else ""))
    rows: list[dict[str, Any]] = []
    for size in sizes:
        for dtype in dtypes:
            config = PlannerConfig(precision=dtype, max_grasps=args.max_grasps, collision=args.collision,
                                   reachability=args.reachability, seed=args.seed, threads=args.threads)
            planner = GraspPlanner.random_init(size, "pcf", seed=args.seed, device="cpu", config=config)
            cgn = None if args.no_cgn else CgnStyleRunner(size, args.cgn_points, args.cgn_npoint, config,
                                                          args.seed)
            # The two pipelines alternate run by run, so that both see the same load on a shared machine.
            pcf_runs, cgn_runs = [], []
            for i in range(args.warmup + args.repeats):
                t = time_pipeline(planner, points, T, 1, 0, raw=True)
                with torch_threads(args.threads):
                    c = None if cgn is None else cgn.plan(points, T)
                if i >= args.warmup:
                    pcf_runs.append(t)
                    if c is not None:
                        cgn_runs.append(c)
            planner.close()
            ms = _medians(pcf_runs)
            row: dict[str, Any] = {"pipeline": "pcf-grasp", "size": size, "dtype": dtype, "ms": ms}
            rows.append(row)
            _print_row(row)
            if cgn_runs:
                cms = _medians(cgn_runs)
                ratios = [c["total"] / t["total"] for c, t in zip(cgn_runs, pcf_runs, strict=True)]
                crow: dict[str, Any] = {"pipeline": f"cgn-style {args.cgn_points}/{args.cgn_npoint}",
                                        "size": size, "dtype": dtype, "ms": cms,
                                        "ratio": cms["total"] / ms["total"],
                                        "ratio_paired_median": statistics.median(ratios)}
                row["ratio"] = 1.0
                rows.append(crow)
                _print_row(crow)
    _print_table(rows)
    results: dict[str, Any] = {"pipeline": rows}
    if args.busy:
        results["contention"] = run_contention(sizes, dtypes, policies, points, T, args)
    if args.frame:
        results["frame"] = run_frame(sizes, dtypes, args)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


# ------------------------------------------------------------------------------------ contention mode


def _thread_policies(text: str) -> list[str]:
    """``--thread-policies`` as a list of ``"auto"``, ``"all"`` and positive counts (as strings)."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        if item not in ("auto", "all") and not (item.isdigit() and int(item) > 0):
            raise ValueError(f"--thread-policies: unknown policy {item!r} (expected auto, all or a count)")
        out.append(item)
    if not out:
        raise ValueError("--thread-policies: expected at least one policy")
    return out


def _policy_threads(policy: str) -> int:
    """``PlannerConfig.threads`` of a policy: 0 (auto), every usable core (all) or the count."""
    return 0 if policy == "auto" else usable_cores() if policy == "all" else int(policy)


@contextlib.contextmanager
def busy_process(seconds: float = 600.0, core: int | None = None) -> Iterator[subprocess.Popen]:
    """Run a competing CPU-bound process (a Python spin loop) for the duration of a block.

    It is pinned to ``core`` (default: the last core this process may use) where the platform allows,
    stops by itself after ``seconds`` even if the block never ends (a killed benchmark leaves nothing
    spinning), and is killed when the block exits. The block starts once the loop runs.

    Args:
        seconds: the loop's own time limit.
        core: the CPU index to pin it to.
    """
    if core is None:
        try:
            import os

            core = max(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            core = None
    code = (
        "import os, sys, time\n"
        f"core = {core!r}\n"
        "if core is not None and hasattr(os, 'sched_setaffinity'):\n"
        "    os.sched_setaffinity(0, {core})\n"
        "print('ready', flush=True)\n"
        f"end = time.monotonic() + {float(seconds)!r}\n"
        "while time.monotonic() < end:\n"
        "    pass\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        proc.stdout.readline()  # "ready": the spin loop starts right after
        time.sleep(0.2)
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _time_totals(planner: GraspPlanner, points: np.ndarray, T: np.ndarray | None, repeats: int,
                 warmup: int) -> tuple[list[float], list[int]]:
    """Total milliseconds and the thread counts used, per timed run."""
    totals, threads = [], []
    for i in range(warmup + repeats):
        r = planner.plan(points, T_robot_camera=T)
        if i >= warmup:
            totals.append(r.timings["total"])
            threads.append(int(r.info.get("threads", 0)))
    return totals, threads


def run_contention(sizes: list[str], dtypes: list[str], policies: list[str], points: np.ndarray,
                   T: np.ndarray | None, args: argparse.Namespace) -> list[dict[str, Any]]:
    """The ``--busy`` table: each thread policy quiet, then against a busy process on one core."""
    print(f"\ncontention: a busy process pinned to one of {usable_cores()} usable cores; policies "
          f"{', '.join(policies)}", flush=True)
    rows: list[dict[str, Any]] = []
    for size in sizes:
        for dtype in dtypes:
            base_quiet = None
            for policy in policies:
                config = PlannerConfig(precision=dtype, max_grasps=args.max_grasps, collision=args.collision,
                                       reachability=args.reachability, seed=args.seed,
                                       threads=_policy_threads(policy))
                planner = GraspPlanner.random_init(size, "pcf", seed=args.seed, device="cpu", config=config)
                quiet, tq = _time_totals(planner, points, T, args.repeats, args.warmup)
                with busy_process(args.busy_seconds):
                    busy, tb = _time_totals(planner, points, T, args.repeats, args.warmup)
                planner.close()
                q, b = statistics.median(quiet), statistics.median(busy)
                base_quiet = q if base_quiet is None else base_quiet
                row = {"policy": policy, "size": size, "dtype": dtype, "quiet": q, "busy": b,
                       "ratio": b / q, "vs_default": b / base_quiet, "busy_max": max(busy),
                       "threads_quiet": _spread(tq), "threads_busy": _spread(tb)}
                rows.append(row)
                print(f"  [{policy} / {size} / {dtype}] quiet {q:.1f} ms ({row['threads_quiet']} threads), "
                      f"busy {b:.1f} ms ({row['threads_busy']} threads), ratio {b / q:.2f}", flush=True)
    columns = (
        Column("policy", 7), Column("size", 8), Column("dtype", 5),
        Column("threads_quiet", 8, ">", title="thr q"), Column("quiet", 9, ">", ".1f"),
        Column("threads_busy", 8, ">", title="thr b"), Column("busy", 9, ">", ".1f"),
        Column("busy_max", 9, ">", ".1f", title="busy max"), Column("ratio", 6, ">", ".2f"),
        Column("vs_default", 10, ">", ".2f", title="vs q dflt"),
    )
    print("\nmedian total ms, quiet and with a busy process on one core (thr = threads the planner used; "
          "ratio = busy / quiet of the policy; vs q dflt = busy / quiet median of the first policy)")
    print(format_table(columns, rows))
    return rows


def _spread(values: list[int]) -> str:
    """``"2"`` or ``"1-2"``: the range of thread counts used."""
    lo, hi = min(values), max(values)
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


# ----------------------------------------------------------------------------------------- frame mode


def run_frame(sizes: list[str], dtypes: list[str], args: argparse.Namespace) -> list[dict[str, Any]]:
    """The ``--frame`` table: the whole plan from a 1280x720 depth frame, pre-processing included."""
    from pcfgrasp.camera import AZURE_KINECT
    from pcfgrasp.inference.demo import demo_scene

    scene = demo_scene(args.object, args.seed, intrinsics=AZURE_KINECT)
    obs = scene.observation
    h, w = obs.depth.shape
    print(f"\nframe: {w}x{h} depth, {int(obs.mask.sum())} mask pixels ({scene.object_name}), collision "
          "filter on", flush=True)
    rows: list[dict[str, Any]] = []
    for size in sizes:
        for dtype in dtypes:
            config = PlannerConfig(precision=dtype, max_grasps=args.max_grasps, collision=True,
                                   reachability=args.reachability, seed=args.seed)
            planner = GraspPlanner.random_init(size, "pcf", seed=args.seed, device="cpu", config=config)
            runs = []
            for i in range(args.warmup + args.repeats):
                r = planner.plan(obs)
                if i >= args.warmup:
                    runs.append(dict(r.timings))
            planner.close()
            ms = {k: statistics.median(r[k] for r in runs) for k in ("input", "fps", "completion",
                                                                       "first_layer", "backbone", "heads",
                                                                       "decode", "filters", "total")
                  if all(k in r for r in runs)}
            row = {"frame": f"{w}x{h}", "size": size, "dtype": dtype, **ms}
            rows.append(row)
    columns = (Column("frame", 9), Column("size", 8), Column("dtype", 5),
               *(Column(k, 11, ">", ".1f") for k in ("input", "fps", "completion", "first_layer",
                                                      "backbone", "heads", "decode", "filters", "total")))
    print("\nmedian ms per stage from the depth frame (input = pre-processing of the frame: mask crop, "
          "back-projection, collision scene)")
    print(format_table(columns, rows))
    return rows


def _print_row(row: dict[str, Any]) -> None:
    print(f"  [{row['pipeline']} / {row['size']} / {row['dtype']}] {format_values(row['ms'], '.1f')} ms",
          flush=True)


#: Columns of the summary table (``ratio`` and ``paired`` blank where a row has none).
_TABLE_COLUMNS: tuple[Column, ...] = (
    Column("pipeline", 22),
    Column("size", 8),
    Column("dtype", 5),
    *(Column(c, 11, ">", ".1f") for c in COLUMNS),
    Column("ratio", 6, ">", ".2f", missing=""),
    Column("ratio_paired_median", 6, ">", ".2f", missing="", title="paired"),
    Column("min_total", 9, ">", ".1f", title="min total"),
)


def _print_table(rows: list[dict[str, Any]]) -> None:
    print("\nmedian ms per stage, object points -> final grasps ('-' = stage absent; ratio = total / "
          "PCF-Grasp total of the same size and dtype; paired = median of the run-by-run ratios; "
          "min total = the fastest run)")
    print(format_table(_TABLE_COLUMNS, ({**r, **r["ms"]} for r in rows)))
