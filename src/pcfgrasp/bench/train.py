"""``pcfgrasp bench train``: training-step throughput (samples/s) of several trainer set-ups side by side.

Every set-up (a *variant*: fp32 or bf16 autocast, eager or compiled grouped MLPs,
:attr:`pcfgrasp.training.TrainConfig.compile`) is a real :class:`~pcfgrasp.training.trainer.Trainer`
of one packaged config (default ``v2_compact_pcf``) on the same batches of the same data: a synthetic
data set of boxes (:func:`~pcfgrasp.training.dataset.make_synthetic_dataset`, made in a temporary
folder) or ``--data DIR``. Each variant runs in a process of its own (so that no variant inherits
another's memory or compiler state), started one after the other; each first runs ``--warmup`` steps
(the compiled ones compile there). Then the variants take turns, ``--steps`` optimiser steps each per
round for ``--rounds`` rounds, one process computing at a time, so that a machine whose load changes
slows them alike. Data loading is in the trainer's process (``workers 0``) and timed with the step, as
in training.

``--against SRC`` adds the trainer of another pcfgrasp source tree (the ``src`` folder of an older
checkout, e.g. ``git worktree add /tmp/base <commit>``): each requested variant that is not compiled
runs once more there, in a process with ``PYTHONPATH=SRC`` and that tree's own config of the same name
(settings it does not know are left out).

Printed: per variant the warm-up seconds, the samples/s over all rounds and the ratio to the first
variant. Nothing is asserted. Timings depend on ``--threads`` (default 1: per core).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcfgrasp._runtime import tune_allocator
from pcfgrasp.bench import Column, format_table
from pcfgrasp.models import bf16_supported
from pcfgrasp.models.fast import compile_available
from pcfgrasp.training.config import load_train_config
from pcfgrasp.training.dataset import make_synthetic_dataset

VARIANT_NAMES: tuple[str, ...] = ("fp32", "bf16", "compile", "bf16+compile")

_COMPLETION = Path(__file__).resolve().parents[1] / "weights" / "default_completion.safetensors"

# The process of one variant (this tree's or --against's): only APIs every release with a Trainer has.
_CHILD = textwrap.dedent(
    """
    import dataclasses, itertools, json, sys, time, torch
    from pcfgrasp.training.config import load_train_config
    from pcfgrasp.training.trainer import Trainer
    a = json.loads(sys.argv[1])
    torch.set_num_threads(a["threads"])
    cfg = load_train_config(a["config"])
    known = {f.name for f in dataclasses.fields(cfg)}  # an older tree may lack newer fields
    cfg = cfg.replace(**{k: v for k, v in a["overrides"].items() if k in known})
    t = Trainer(cfg, device="cpu")
    batches = list(itertools.islice(t._loader(t.train_samples, t._train_sampler(0, 0)), a["batches"]))
    t0 = time.perf_counter()
    for b in batches[: a["warmup"]]:
        t.train_step(b)
    print(json.dumps({"warmup_s": time.perf_counter() - t0}), flush=True)
    i = a["warmup"]
    for line in sys.stdin:
        t0 = time.perf_counter()
        for _ in range(a["steps"]):
            t.train_step(batches[i % len(batches)])
            i += 1
        print(json.dumps({"round_s": time.perf_counter() - t0}), flush=True)
    """
)


@dataclass
class _Result:
    name: str
    warmup_s: float = 0.0
    seconds: float = 0.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pcfgrasp bench train``."""
    parser.add_argument("--config", default="v2_compact_pcf", help="packaged config or YAML (v2_compact_pcf)")
    parser.add_argument("--variants", default=",".join(VARIANT_NAMES),
                        help=f"comma-separated, first = reference of the ratios ({', '.join(VARIANT_NAMES)})")
    parser.add_argument("--against", metavar="SRC", default=None,
                        help="also time the eager variants with the trainer of another pcfgrasp source tree "
                             "(its src/ folder)")
    parser.add_argument("--data", metavar="DIR", default=None,
                        help="data directory with train/ and val/ shards (default: synthetic boxes)")
    parser.add_argument("--batch-size", type=int, default=None, help="views per step (the config's: 8)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps per variant first (2)")
    parser.add_argument("--steps", type=int, default=3, help="timed steps per variant and round (3)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds (3)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: per core)")
    parser.add_argument("--json", metavar="PATH", default=None, help="also write the results as JSON")


def _check(args: argparse.Namespace) -> list[str]:
    for name in ("warmup", "steps", "rounds", "threads"):
        value = getattr(args, name)
        if value < (0 if name == "warmup" else 1):
            raise ValueError(f"--{name}: expected a {'non-negative' if name == 'warmup' else 'positive'} "
                             f"integer, got {value}")
    if args.batch_size is not None and args.batch_size < 1:
        raise ValueError(f"--batch-size: expected a positive integer, got {args.batch_size}")
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANT_NAMES]
    if bad or not variants:
        raise ValueError(f"--variants: expected names from {', '.join(VARIANT_NAMES)}, got {args.variants!r}")
    if any("bf16" in v for v in variants) and not bf16_supported("cpu"):
        raise ValueError("--variants: this CPU has no native bf16; leave out the bf16 variants")
    if args.against is not None and not (Path(args.against) / "pcfgrasp").is_dir():
        raise ValueError(f"--against: expected a source folder holding pcfgrasp/, got {args.against!r}")
    return variants


def _overrides(args: argparse.Namespace, data: Path, out: Path) -> dict[str, Any]:
    changes: dict[str, Any] = {
        "data": str(data),
        "out": str(out),
        "workers": 0,
        "progress": False,
        "tensorboard": False,
        "completion_checkpoint": str(_COMPLETION),
    }
    if args.batch_size is not None:
        changes["batch_size"] = args.batch_size
    return changes


def _start(src: Path, payload: dict[str, Any]) -> tuple[subprocess.Popen, float]:
    """Start one trainer process on the source tree ``src``; returns it and its warm-up seconds."""
    env = dict(os.environ, PYTHONPATH=str(src.resolve()))
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, json.dumps(payload)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=60)
        raise RuntimeError(f"the trainer of {src} did not start (exit code {proc.returncode})")
    return proc, float(json.loads(line)["warmup_s"])


def _round(proc: subprocess.Popen) -> float:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("round\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"a trainer process stopped (exit code {proc.wait(timeout=60)})")
    return float(json.loads(line)["round_s"])


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print its table; returns 0."""
    variants = _check(args)
    tune_allocator()
    base = load_train_config(args.config)
    if base.stage != "grasp":
        raise ValueError(f"--config: {args.config} is a {base.stage} config; expected a grasp config")
    own_src = Path(__file__).resolve().parents[2]
    jobs: list[tuple[str, Path, dict[str, Any]]] = []
    for name in variants:
        if "compile" in name and not compile_available("cpu"):
            print(f"bench train: {name}: no C++ compiler; skipped", file=sys.stderr)
            continue
        jobs.append((name, own_src, {"bf16": "bf16" in name, "compile": "compile" in name}))
    if args.against is not None:
        # the other tree's own config with each requested eager variant (keys it does not know are dropped)
        for name in variants:
            if "compile" not in name:
                jobs.append((f"{name} of {args.against}", Path(args.against), {"bf16": "bf16" in name}))
    results: dict[str, _Result] = {}
    procs: dict[str, subprocess.Popen] = {}
    with tempfile.TemporaryDirectory(prefix="pcfgrasp-bench-train-") as tmp:
        tmp_path = Path(tmp)
        if args.data is None:
            data = make_synthetic_dataset(tmp_path / "data", {"train": 6, "val": 1}, views_per_object=8,
                                          grasps_per_object=256)
        else:
            data = Path(args.data)
        try:
            for i, (name, src, extra) in enumerate(jobs):  # one at a time: warm-ups do not overlap
                payload = {
                    "config": args.config,
                    "threads": args.threads,
                    "overrides": {**_overrides(args, data, tmp_path / f"run{i}"), **extra},
                    "batches": args.warmup + args.steps * args.rounds,
                    "warmup": args.warmup,
                    "steps": args.steps,
                }
                procs[name], warm = _start(src, payload)
                results[name] = _Result(name, warmup_s=warm)
            for _ in range(args.rounds):
                for name, proc in procs.items():
                    results[name].seconds += _round(proc)
        finally:
            for proc in procs.values():
                if proc.stdin:
                    proc.stdin.close()
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
    batch = base.batch_size if args.batch_size is None else args.batch_size
    steps = args.rounds * args.steps
    rows = []
    ref = None
    for res in results.values():
        sps = steps * batch / res.seconds if res.seconds > 0 else float("nan")
        ref = sps if ref is None else ref
        rows.append({"variant": res.name, "warmup_s": res.warmup_s, "samples_s": sps, "ratio": sps / ref,
                     "steps": steps})
    print(f"training steps of {args.config}, batch {batch}, {args.threads} thread(s), "
          f"{args.rounds} rounds of {args.steps} steps per variant, data "
          f"{'synthetic boxes' if args.data is None else args.data}")
    print(format_table(
        [
            Column("variant", 28),
            Column("warmup_s", 9, ">", ".1f", title="warm-up s"),
            Column("samples_s", 10, ">", ".2f", title="samples/s"),
            Column("ratio", 6, ">", ".2f", title="x"),
        ],
        rows,
    ))
    if args.json:
        Path(args.json).write_text(json.dumps({"config": args.config, "threads": args.threads, "batch": batch,
                                               "rows": rows}, indent=2))
    return 0
