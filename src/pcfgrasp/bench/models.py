"""``pcfgrasp bench models``: parameters, MACs and per-stage forward time of the networks.

For every size (``compact``, ``paper``) and variant (``pcf``, ``pointnet``, ``on_completion``) the
benchmark builds a randomly initialised grasp network, prepares it for inference
(:func:`pcfgrasp.models.prepare_for_inference`: BatchNorm folded, first layers before grouping) and, on a
synthetic partial view of a box (1024 points, mean-centred, a realistic neighbourhood density), reports

- parameters (all, and trainable = without the frozen completion network),
- MACs per stage, counted analytically from every matrix product (``in * out * rows`` per linear
  layer), with the first layers before grouping (as run) and, for comparison, after grouping,
- the median forward milliseconds per stage (completion, first layer, backbone, heads + decoding) and
  in total, in fp32 and in bf16 autocast (where the CPU supports it), batch 1 by default,
- the bf16 accuracy against fp32 (max / mean absolute differences of the outputs).

The numbers are printed; nothing is asserted. The allocator tuning of the CLI
(:func:`pcfgrasp._runtime.tune_allocator`) is applied first; preload tcmalloc for slightly better
numbers. Timings depend on ``torch.get_num_threads()`` (``--threads``).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode, register_flop_formula

from pcfgrasp._runtime import tune_allocator
from pcfgrasp.bench import Column, format_count, format_table, format_values, median_ms
from pcfgrasp.models import (
    VARIANTS,
    GraspNet,
    GraspNetConfig,
    autocast_context,
    bf16_supported,
    build_model,
    prepare_for_inference,
)
from pcfgrasp.models.pointnet2 import fused_linear_available, set_pregroup

if fused_linear_available():

    @register_flop_formula(torch.ops.mkldnn._linear_pointwise)
    def _fused_linear_flop(
        x_shape: tuple[int, ...], w_shape: tuple[int, ...], *args: object, **kwargs: object
    ) -> int:
        """FLOPs of the fused inference layer (``PointConv.enable_fused``): ``2 * rows * in * out``."""
        return 2 * math.prod(x_shape[:-1]) * x_shape[-1] * w_shape[0]


STAGES: tuple[str, ...] = ("completion", "first_layer", "backbone", "heads")
_STAGE_OF_MODULE: dict[str, str] = {
    "completion": "completion",
    "first_layer": "first_layer",
    "sa2": "backbone",
    "sa3": "backbone",
    "sa4": "backbone",
    "fp3": "backbone",
    "fp2": "backbone",
    "fp1": "backbone",
    "heads": "heads",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pcfgrasp bench models``."""
    parser.add_argument("--sizes", default="compact,paper", help="comma-separated sizes (compact,paper)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variants")
    parser.add_argument("--dtypes", default="fp32,bf16", help="comma-separated: fp32, bf16")
    parser.add_argument("--completion", default="pcn", choices=("pcn", "foldingnet"),
                        help="completion backend")
    parser.add_argument("--batch", type=int, default=1, help="batch size (1)")
    parser.add_argument("--points", type=int, default=1024, help="points per cloud (1024)")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per measurement (10)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first (2)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    parser.add_argument("--clock", default="wall", choices=("wall", "cpu"),
                        help="wall: median wall-clock ms (pcfgrasp.bench.median_ms); cpu: median process CPU "
                             "ms, robust on a shared machine (with --threads 1 it equals the latency of an "
                             "idle machine)")
    parser.add_argument("--plain", action="store_true",
                        help="also time the unprepared network (BatchNorm kept, first layers after grouping)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")


def synthetic_view(batch: int = 1, n: int = 1024, seed: int = 0) -> torch.Tensor:
    """A partial view of a 0.16 x 0.10 x 0.08 m box: the three faces seen from one side, mean-centred.

    Returns ``(batch, n, 3)`` float32 points (metres), a stand-in for the FPS-sampled object points.
    """
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([0.16, 0.10, 0.08])
    out = []
    for _ in range(batch):
        face = torch.randint(0, 3, (n,), generator=g)
        p = torch.rand(n, 3, generator=g) * size - size / 2
        p[torch.arange(n), face] = -size[face] / 2  # on the faces x = -sx/2, y = -sy/2, z = -sz/2
        rot, _ = torch.linalg.qr(torch.randn(3, 3, generator=g))
        p = p @ rot.T
        out.append(p - p.mean(dim=0))
    return torch.stack(out).float()


def count_macs(model: GraspNet, points: torch.Tensor) -> dict[str, int]:
    """MACs of one forward pass per stage, counted analytically from every matrix product.

    Uses :class:`torch.utils.flop_counter.FlopCounterMode` (``in * out * rows`` multiply-adds for each
    linear layer, i.e. FLOPs / 2), attributed to the top-level submodule that ran it.
    """
    counter = FlopCounterMode(display=False, depth=2)
    with torch.inference_mode(), counter:
        model(points)
    counts: dict[str, int] = dict.fromkeys(STAGES, 0)
    for name, ops in counter.get_flop_counts().items():
        parts = name.split(".")
        if len(parts) != 2:
            continue
        stage = _STAGE_OF_MODULE.get(parts[1], "other")
        counts[stage] = counts.get(stage, 0) + sum(int(v) for v in ops.values()) // 2
    return counts


def stage_functions(model: GraspNet, points: torch.Tensor) -> dict[str, Callable[[], object]]:
    """Closures running each stage on precomputed inputs (plus ``total``, the whole forward)."""
    with torch.inference_mode():
        completion = model.complete(points)
        xyz0, feats0 = model.point_features(points, completion)
        feats = model.backbone(xyz0, feats0)
    fns: dict[str, Callable[[], object]] = {}
    if completion is not None:
        fns["completion"] = lambda: model.complete(points)
    fns["first_layer"] = lambda: model.point_features(points, completion)
    fns["backbone"] = lambda: model.backbone(xyz0, feats0)

    def heads() -> object:
        from pcfgrasp.models.grasp_net import decode_grasps

        b, a, _s, w = model.heads(feats)
        return decode_grasps(xyz0, b, a, w)

    fns["heads"] = heads
    fns["total"] = lambda: model(points)
    return fns


def median_cpu_ms(fn: Callable[[], object], repeats: int = 20, warmup: int = 3) -> float:
    """Median process CPU time of ``fn()`` in milliseconds (all threads of this process)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append((time.process_time() - t0) * 1e3)
    return statistics.median(times)


def time_model(
    model: GraspNet, points: torch.Tensor, bf16: bool, repeats: int, warmup: int, clock: str = "wall"
) -> dict[str, float]:
    """Median milliseconds per stage (and ``total``) under inference mode, optionally bf16 autocast."""
    timer = median_ms if clock == "wall" else median_cpu_ms
    out: dict[str, float] = {}
    with torch.inference_mode(), autocast_context(bf16, points.device):
        for name, fn in stage_functions(model, points).items():
            out[name] = timer(fn, repeats=repeats, warmup=warmup)
    return out


def bf16_accuracy(model: GraspNet, points: torch.Tensor) -> dict[str, float]:
    """Max / mean absolute differences of bf16-autocast outputs against fp32 (same prepared model)."""
    with torch.inference_mode():
        ref = model(points)
        with autocast_context(True, points.device):
            low = model(points)
    out: dict[str, float] = {}
    pairs = {"score": (ref.score, low.score), "baseline": (ref.baseline, low.baseline),
             "approach": (ref.approach, low.approach), "width_logits": (ref.width_logits, low.width_logits)}
    if ref.completion is not None and low.completion is not None:
        pairs["completion_m"] = (ref.completion, low.completion)
    for key, (a, b) in pairs.items():
        d = (a.float() - b.float()).abs()
        out[f"{key}_max"] = float(d.max())
        out[f"{key}_mean"] = float(d.mean())
    out["width_bin_agree"] = float((ref.width_bin == low.width_bin).float().mean())
    return out


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print its tables; returns 0."""
    allocator = tune_allocator()
    if args.threads:
        torch.set_num_threads(args.threads)
    sizes = [s for s in args.sizes.split(",") if s]
    variants = [v for v in args.variants.split(",") if v]
    dtypes = [d for d in args.dtypes.split(",") if d]
    for d in dtypes:
        if d not in ("fp32", "bf16"):
            raise ValueError(f"--dtypes: unknown dtype {d!r} (expected fp32, bf16)")
    if "bf16" in dtypes and not bf16_supported("cpu"):
        print("bf16: not supported natively on this CPU; skipped")
        dtypes = [d for d in dtypes if d != "bf16"]
    torch.manual_seed(args.seed)
    points = synthetic_view(args.batch, args.points, args.seed)
    print(f"pcfgrasp bench models: batch {args.batch}, {args.points} points, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, allocator: {allocator}, completion: {args.completion}, "
          f"clock: {args.clock}")
    results = []
    for size in sizes:
        for variant in variants:
            cfg = GraspNetConfig.preset(size, variant, num_points=args.points)
            if args.completion != "pcn":
                from dataclasses import replace

                cfg = replace(cfg, completion=replace(cfg.completion, backend=args.completion))
            model = build_model(cfg).eval()
            _randomise_bn(model, args.seed)
            fast = prepare_for_inference(model)
            n_params = sum(p.numel() for p in model.parameters())
            n_train = sum(p.numel() for p in model.trainable_parameters())
            macs = count_macs(fast, points)
            plain = set_pregroup(copy.deepcopy(fast), False)
            macs_plain = sum(count_macs(plain, points).values())
            row = {"size": size, "variant": variant, "params": n_params, "trainable": n_train,
                   "macs": macs, "macs_grouping_first": macs_plain, "ms": {}}
            for d in dtypes:
                row["ms"][d] = time_model(fast, points, d == "bf16", args.repeats, args.warmup, args.clock)
            if args.plain:
                plain_model = set_pregroup(copy.deepcopy(model), False)
                row["ms"]["fp32_plain"] = time_model(plain_model, points, False, args.repeats, args.warmup,
                                                     args.clock)
            if "bf16" in dtypes:
                row["bf16_accuracy"] = bf16_accuracy(fast, points)
            results.append(row)
            _print_row(row)
    _print_table(results)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


def _randomise_bn(model: nn.Module, seed: int) -> None:
    """Give the BatchNorms non-trivial running statistics, as a trained network has."""
    g = torch.Generator().manual_seed(seed + 1)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm1d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(n, generator=g) * 0.1)


def _print_row(row: dict) -> None:
    macs = row["macs"]
    total = sum(macs.values())
    print(f"\n[{row['size']} / {row['variant']}] params {format_count(row['params'])} "
          f"(trainable {format_count(row['trainable'])}), MACs {format_count(total)} "
          f"({format_count(row['macs_grouping_first'])} with the first layers after grouping): "
          + format_values({k: v for k, v in macs.items() if v}, format_count))
    for d, ms in row["ms"].items():
        print(f"  {d:>10}: " + format_values(ms, ".1f", " ms"))
    if "bf16_accuracy" in row:
        print("  bf16 vs fp32: " + format_values(row["bf16_accuracy"], ".3g"))


#: Columns of the summary table: one line per network and dtype, median ms per stage.
_TABLE_COLUMNS: tuple[Column, ...] = (
    Column("size", 8),
    Column("variant", 14),
    Column("dtype", 10),
    Column("params", 9, ">"),
    Column("GMAC", 6, ">", ".2f"),
    *(Column(s, 11, ">", ".1f") for s in (*STAGES, "total")),
)


def _print_table(results: list[dict]) -> None:
    print("\nmedian forward ms per stage (batch, threads and clock as above; '-' = stage absent; "
          "fp32_plain = BatchNorm kept, first layers after grouping)")
    lines = [
        {"size": row["size"], "variant": row["variant"], "dtype": d, "params": format_count(row["params"]),
         "GMAC": sum(row["macs"].values()) / 1e9, **ms}
        for row in results
        for d, ms in row["ms"].items()
    ]
    print(format_table(_TABLE_COLUMNS, lines))
    if any("bf16_accuracy" in r for r in results):
        print("\nbf16 autocast vs fp32 (same weights): max |d| of score, baseline, approach, completion (m); "
              "width-bin agreement")
        for row in results:
            acc = row.get("bf16_accuracy")
            if not acc:
                continue
            comp = acc.get("completion_m_max", math.nan)
            print(f"{row['size']:8} {row['variant']:14} score {acc['score_max']:.2e} "
                  f"baseline {acc['baseline_max']:.2e} approach {acc['approach_max']:.2e} "
                  f"completion {comp:.2e} bins {acc['width_bin_agree']:.3f}")
