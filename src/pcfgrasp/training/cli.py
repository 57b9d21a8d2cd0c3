"""``pcfgrasp train``: the two training stages, and the packaged configs.

Usage::

    pcfgrasp train completion CONFIG [--data DIR] [--out DIR] [--resume] [--device auto|cpu|cuda[:N]]
                                     [--epochs N] [--max-steps N] [--batch-size N] [--workers N]
                                     [--lr X] [--seed N] [--bf16 | --no-bf16]
                                     [--compile | --no-compile] [--no-progress]
    pcfgrasp train grasp CONFIG [same options] [--completion-checkpoint RUN_OR_CHECKPOINT]
    pcfgrasp train configs            # list the packaged configs
    pcfgrasp train show CONFIG        # print a config as YAML (after the overrides)
    pcfgrasp train export RUN NAME    # a run's best network as shipped weights
    pcfgrasp train pack RUN DEST      # a resumable copy of RUN without the frozen completion weights
    pcfgrasp train curves [LABEL=]RUN... --out PNG   # validation curves of several runs side by side
    pcfgrasp train unpack DEST RUN [--completion PATH]   # back to a run: then `train grasp ... --resume`
    pcfgrasp train evaluate WEIGHTS... --data DIR [--split test] [--out DIR]   # per-category metrics
    pcfgrasp train refit-width WEIGHTS --data DIR --out DIR   # refit the width head on frozen features
    pcfgrasp train pipeline [--minutes M] [--data DIR] [--runs DIR] [--export-to DIR] ...
                                      # data, completion, grasp networks in resumable time-boxed calls

``CONFIG`` is a YAML file or a packaged config name (``completion_compact``, ``compact_pcf``, ...).
A first SIGTERM or Ctrl-C stops a training run after the current step and saves ``last`` (exit status
128 + the signal's number; continue with ``--resume``); a second one aborts.
Data-parallel: ``torchrun --nproc_per_node=N -m pcfgrasp train ...`` (``--batch-size`` is per process).
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from pcfgrasp.training.config import STAGES, TrainConfig, load_train_config, packaged_config_names
from pcfgrasp.training.labels import DEFAULT_LABEL_RADIUS


def _add_common(p: argparse.ArgumentParser, stage: str) -> None:
    p.add_argument(
        "config", metavar="CONFIG", help="YAML file or packaged config name (see `pcfgrasp train configs`)"
    )
    p.add_argument("--data", metavar="DIR", default=None, help="data directory with train/ and val/ shards")
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="run directory (default: the config's `out`, else runs/<name>)",
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument(
        "--init-from",
        metavar="WEIGHTS",
        default=None,
        help="start from these trained weights (run dir, checkpoint or .safetensors, e.g. the shipped "
        "default_grasp) with a fresh optimiser and schedule",
    )
    p.add_argument("--device", default=None, help="auto (default: CUDA if available), cpu, cuda, cuda:N")
    p.add_argument("--epochs", type=int, default=None, help="epochs (the schedule spans them)")
    p.add_argument(
        "--max-steps", type=int, default=None, help="stop after this many optimiser steps in total"
    )
    p.add_argument(
        "--max-minutes", type=float, default=None, help="stop (validate, save) after this many minutes"
    )
    p.add_argument("--batch-size", type=int, default=None, help="views per step and process")
    p.add_argument("--workers", type=int, default=None, help="data-loader worker processes per process")
    p.add_argument("--lr", type=float, default=None, help="base learning rate (with --init-from: the "
                   "fine-tuning rate, unless --finetune-lr is given)")
    p.add_argument("--finetune-lr", type=float, default=None, help="base learning rate with --init-from "
                   "(default: the config's finetune_lr, else its lr / 10)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--val-max-batches", type=int, default=None, help="validate on at most N batches")
    p.add_argument("--val-every-steps", type=int, default=None, metavar="N",
                   help="also validate and save every N steps (epochs of big data sets are long)")
    p.add_argument("--best-metric", default=None, metavar="NAME",
                   help="validation result that selects the best checkpoint (e.g. precision, loss_total)")
    bf = p.add_mutually_exclusive_group()
    bf.add_argument("--bf16", dest="bf16", action="store_true", default=None, help="bf16 autocast")
    bf.add_argument("--no-bf16", dest="bf16", action="store_false", help="fp32 only")
    co = p.add_mutually_exclusive_group()
    co.add_argument("--compile", dest="compile", action="store_true", default=None,
                    help="torch.compile the grouped MLPs for training (faster or slower by machine: "
                    "pcfgrasp bench train; the first step compiles)")
    co.add_argument("--no-compile", dest="compile", action="store_false", help="eager training steps")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    if stage == "grasp":
        p.add_argument(
            "--completion-checkpoint",
            metavar="PATH",
            default=None,
            help="trained completion run directory or checkpoint (frozen in the grasp network)",
        )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train completion``, ``train grasp``, ``train configs`` and ``train show``."""
    parser = subparsers.add_parser(
        "train",
        help="train the completion network, then the grasp network",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="train_command", metavar="STAGE")
    for stage in STAGES:
        what = (
            "the completion network (L1 Chamfer)"
            if stage == "completion"
            else "the grasp network with the frozen completion network"
        )
        p = sub.add_parser(stage, help=f"train {what}", description=f"Train {what}.")
        _add_common(p, stage)
        p.set_defaults(func=_run, stage=stage)
    c = sub.add_parser("configs", help="list the packaged configs")
    c.set_defaults(func=_list_configs)
    s = sub.add_parser("show", help="print a config as YAML (after overrides)")
    s.add_argument("config", metavar="CONFIG")
    s.add_argument("--data", default=None)
    s.add_argument("--out", default=None)
    s.set_defaults(func=_show)
    e = sub.add_parser(
        "export",
        help="write a run's best network as shipped weights (<name>_grasp/_completion.safetensors)",
        description="Export a trained run as pretrained weights loadable with "
        "GraspPlanner.from_pretrained(NAME). Grasp networks are stored without their frozen "
        "completion network, which is shared with the 'default' completion weights (the same network).",
    )
    e.add_argument("run", metavar="RUN", help="run directory (its best/, else last/) or checkpoint")
    e.add_argument("name", metavar="NAME", help="weights name, e.g. default or compact_pointnet")
    e.add_argument("--weights-dir", default=None, help="target folder (default: the package's weights/)")
    e.add_argument("--dtype", choices=("float16", "float32"), default="float16", help="storage type")
    e.add_argument("--own-completion", action="store_true", help="grasp networks: also write their frozen "
                   "completion network as NAME_completion (instead of sharing default_completion)")
    e.add_argument("--share-completion", default=None, metavar="OTHER",
                   help="grasp networks: share the installed completion weights OTHER_completion (export "
                   "them first: `train export COMPLETION_RUN OTHER`) instead of default_completion; the "
                   "name is stored in NAME_grasp")
    e.set_defaults(func=_export)
    pk = sub.add_parser(
        "pack",
        help="a portable, resumable copy of a run without its frozen completion weights",
        description="Copy RUN/last (weights, optimiser, schedule, data position) and RUN's logs to DEST, "
        "leaving out the frozen completion network's weights (their SHA-256 is kept): small enough to "
        "commit. `pcfgrasp train unpack DEST RUN --completion PATH` restores it; then resume with "
        "`pcfgrasp train grasp CONFIG --out RUN --resume`.",
    )
    pk.add_argument("run", metavar="RUN", help="run directory (its last/) or checkpoint directory")
    pk.add_argument("dest", metavar="DEST", help="packed run directory to write")
    pk.set_defaults(func=_pack)
    up = sub.add_parser(
        "unpack",
        help="restore a packed run (then resume it with --resume)",
        description="Restore a run written by `pcfgrasp train pack` into RUN (RUN/last must not exist), "
        "putting back the completion weights it was trained with (checked against the recorded SHA-256).",
    )
    up.add_argument("packed", metavar="DEST", help="packed run directory")
    up.add_argument("run", metavar="RUN", help="run directory to create")
    up.add_argument("--completion", metavar="PATH", default=None,
                    help="the completion weights the run was trained with (checkpoint, run or .safetensors; "
                    "default: the completion_checkpoint of the packed train_config.yaml)")
    up.set_defaults(func=_unpack)
    cu = sub.add_parser(
        "curves",
        help="validation curves of several runs side by side (PNG)",
        description="Draw the validation metrics (val.csv) of several runs against the optimiser step, one "
        "panel per metric and one line per run: runs with the same budget compared at every step.",
    )
    cu.add_argument("runs", metavar="RUN", nargs="+", help="[LABEL=]run directory (or packed run)")
    cu.add_argument("--out", metavar="PNG", required=True, help="the picture to write")
    cu.add_argument("--metrics", default="precision,coverage,width_accuracy,loss_total",
                    help="comma-separated val.csv columns (default: %(default)s)")
    cu.set_defaults(func=_curves)
    v = sub.add_parser(
        "evaluate",
        help="precision and coverage of grasp networks (or completion networks' Chamfer distance) per "
        "category on a data split (JSON, PNG)",
        description="Evaluate trained grasp networks on a split of a generated data set, per object "
        "category and for the unseen / seen groups (pcfgrasp.training.evaluate). WEIGHTS are shipped "
        "weights names (default, compact_pointnet, ...; a shipped name wins over a folder of the same "
        "name, write ./NAME for the folder), run directories or checkpoints, optionally as LABEL=WEIGHTS.",
    )
    v.add_argument("weights", metavar="WEIGHTS", nargs="+", help="[LABEL=]name, run directory or checkpoint")
    v.add_argument("--data", metavar="DIR", required=True, help="data directory with <split>/ shards")
    v.add_argument("--split", default="test", help="split to evaluate (default: test)")
    v.add_argument("--out", metavar="DIR", default=None, help="write evaluation.json and PNG charts here")
    v.add_argument("--view-stride", type=int, default=1, metavar="N", help="every N-th view of each shard")
    v.add_argument("--top-k", type=int, nargs="+", default=[1, 10], metavar="K", help="precision@K")
    v.add_argument(
        "--score-threshold", type=float, nargs="+", default=[0.5, 0.2], metavar="T", help="coverage@T"
    )
    v.add_argument("--all-labels", action="store_true", help="compare with every label grasp, not only "
                   "the table-free ones")
    v.add_argument("--batch-size", type=int, default=16, metavar="N")
    v.add_argument("--label-radius", type=float, default=DEFAULT_LABEL_RADIUS, metavar="M",
                   help="width metrics: a point is positive within this many metres of a label contact "
                   "(default: the paper's %(default)s; the compact configs train with 0.005)")
    v.add_argument("--bf16", action="store_true", help="bf16 autocast")
    v.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N")
    v.add_argument("--completion-checkpoint", metavar="PATH", default=None,
                   help="completion weights for grasp files saved without theirs (exported weights)")
    v.add_argument("--no-progress", action="store_true", help="no progress bar")
    v.set_defaults(func=_evaluate)

    r = sub.add_parser(
        "refit-width",
        help="refit a trained network's width head on its frozen features",
        description="Refit the width head of a trained grasp network on its own frozen per-point features "
        "(pcfgrasp.training.refit); every other weight stays the same. OUT becomes a checkpoint directory "
        "(model.safetensors + config.json: `pcfgrasp train evaluate OUT`, `pcfgrasp train export OUT NAME`) "
        "with OUT/refit.json (width accuracy before / after). --head local instead fits a new local width "
        "head on the grid counts of the points around each grasp (pcfgrasp.models.grasp_net.LocalWidthHead).",
    )
    r.add_argument("weights", metavar="WEIGHTS", help="shipped weights name, run directory or checkpoint")
    r.add_argument("--data", metavar="DIR", required=True, help="data directory with train/ and val/ shards")
    r.add_argument("--out", metavar="DIR", required=True, help="output checkpoint directory")
    r.add_argument("--loss", choices=("ce", "bce"), default="ce", help="softmax CE (default) or the "
                   "training loss's bin-weighted BCE")
    r.add_argument("--epochs", type=int, default=6)
    r.add_argument("--head", choices=("features", "local"), default="features",
                   help="refit the network's own width head (default) or fit a local width head")
    r.add_argument("--local-hidden", type=int, default=256, metavar="N", help="hidden width of a local head")
    r.add_argument("--closing-step", type=float, default=0.01, metavar="M",
                   help="closing-axis cell of a local head's grid, metres (default 0.01; must divide 0.12)")
    r.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate")
    r.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="keep the rate (default) or decay it to 0 over the epochs")
    r.add_argument("--train-stride", type=int, default=12, metavar="N", help="every N-th training view")
    r.add_argument("--val-stride", type=int, default=4, metavar="N", help="every N-th validation view")
    r.add_argument("--points-per-view", type=int, default=200, metavar="N")
    r.add_argument("--label-radius", type=float, default=0.005, metavar="M", help="positive radius, metres")
    r.add_argument("--completion-checkpoint", default=None, metavar="PATH",
                   help="completion weights for grasp files saved without theirs (exported weights)")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.set_defaults(func=_refit_width)

    pl = sub.add_parser(
        "pipeline",
        help="data, completion network and grasp networks in resumable, time-boxed calls",
        description="Generate the data set, train the completion network, then each grasp network, "
        "stopping when --minutes are spent; run the same command again to continue "
        "(pcfgrasp.training.pipeline). After each call the best networks so far are exported to --export-to.",
    )
    pl.add_argument("--minutes", type=float, default=9.0, help="budget of this call, every stage together "
                    "(default 9)")
    pl.add_argument("--reserve-minutes", type=float, default=1.0,
                    help="kept free for the final validation, checkpoint and export (default 1)")
    pl.add_argument("--data", default="data/grasp_v2", metavar="DIR", help="data set (generated when it has "
                    "no manifest.json; default data/grasp_v2)")
    pl.add_argument("--data-arg", action="append", default=[], metavar="ARG",
                    help="extra `pcfgrasp data generate` argument (repeatable, e.g. --data-arg=--limit "
                    "--data-arg=40)")
    pl.add_argument("--data-workers", type=int, default=None,
                    help="generation processes (default: every CPU)")
    pl.add_argument("--completion", default="completion_paper", metavar="CONFIG",
                    help="completion config (default completion_paper)")
    pl.add_argument("--grasp", default="paper_pcf,paper_pointnet,paper_on_completion", metavar="CONFIGS",
                    help="comma-separated grasp configs, trained in this order (default: the paper-size "
                    "three)")
    pl.add_argument("--runs", default="runs/pipeline", metavar="DIR", help="run directories (default "
                    "runs/pipeline)")
    pl.add_argument("--epochs", type=int, default=None, help="epochs of every stage (default: each config's)")
    pl.add_argument("--device", default="auto", help="auto (default: CUDA if available), cpu, cuda, cuda:N")
    pl.add_argument("--export-to", default=None, metavar="DIR", help="weights folder for the best networks")
    pl.add_argument("--no-progress", action="store_true", help="no progress bars")
    pl.set_defaults(func=_pipeline)
    parser.set_defaults(func=lambda args: parser.print_help() or 0)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    mapping = {
        "data": "data",
        "out": "out",
        "epochs": "epochs",
        "max_steps": "max_steps",
        "max_minutes": "max_minutes",
        "batch_size": "batch_size",
        "workers": "workers",
        "lr": "lr",
        "finetune_lr": "finetune_lr",
        "seed": "seed",
        "val_max_batches": "val_max_batches",
        "val_every_steps": "val_every_steps",
        "best_metric": "best_metric",
        "bf16": "bf16",
        "compile": "compile",
        "completion_checkpoint": "completion_checkpoint",
        "init_from": "init_from",
    }
    out = {
        field: getattr(args, attr) for attr, field in mapping.items() if getattr(args, attr, None) is not None
    }
    if getattr(args, "no_progress", False):
        out["progress"] = False
    return out


def resolve_config(spec: str, stage: str | None = None, **overrides: Any) -> TrainConfig:
    """Load ``spec`` (path or packaged name), check its stage and apply overrides (validated)."""
    config = load_train_config(spec)
    if stage is not None and config.stage != stage:
        raise ValueError(
            f"config: {spec} is a {config.stage} config; use `pcfgrasp train {config.stage} {spec}`"
        )
    if "lr" in overrides and "finetune_lr" not in overrides:
        init_from = overrides.get("init_from", config.init_from)
        if init_from is not None:  # an explicit --lr for a fine-tune is the rate it runs at
            overrides = {**overrides, "finetune_lr": overrides["lr"]}
    return config.replace(**overrides) if overrides else config


def _run(args: argparse.Namespace) -> int:
    from pcfgrasp.training.trainer import train

    config = resolve_config(args.config, args.stage, **_overrides(args))
    result = train(config, resume=args.resume, device=args.device)
    if result.rank == 0:
        best = result.best
        best_txt = (
            f"best {best['metric']} {best['value']:.5g} at step {best['step']}" if best else "no validation"
        )
        sps = f", {result.samples_per_second:.2f} views/s" if result.samples_per_second else ""
        stop = f", stopped by {result.stopped_by}" if result.stopped_by else ""
        print(
            f"{config.stage} {config.name}: {result.step} steps, {result.epoch} epochs, {best_txt}{sps}"
            f"{stop}; checkpoints in {result.out_dir}"
        )
    if result.stopped_by not in (None, "max_minutes"):  # the shell's code for "terminated by signal N"
        return 128 + int(signal.Signals[result.stopped_by])
    return 0


def _list_configs(args: argparse.Namespace) -> int:
    for name in packaged_config_names():
        cfg = load_train_config(name)
        model = cfg.model
        what = (
            f"{model.backend}"
            if cfg.stage == "completion"
            else f"{getattr(model, 'size', '?')} {getattr(model, 'variant', '?')}"
        )
        print(f"{name:28s} {cfg.stage:10s} {what}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from pcfgrasp.models.pretrained import resolve_model_checkpoint
    from pcfgrasp.training.export import export_run

    src = resolve_model_checkpoint(args.run)
    for out in export_run(src, args.name, args.weights_dir, args.dtype, own_completion=args.own_completion,
                          share_completion=args.share_completion):
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) from {src}")
    return 0


def _pack(args: argparse.Namespace) -> int:
    from pcfgrasp.training.checkpoint import pack_run

    dest = pack_run(args.run, args.dest)
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    print(f"packed {args.run} into {dest} ({size / 1e6:.1f} MB)")
    return 0


def _curves(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pcfgrasp.training.trainer import plot_comparison

    runs: dict[str, str] = {}
    for item in args.runs:
        label, _, run = item.rpartition("=") if "=" in item else ("", "", item)
        label = label or Path(run).name
        if label in runs:
            raise ValueError(f"runs: the label {label!r} is given twice (use LABEL=RUN)")
        runs[label] = run
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    out = plot_comparison(runs, args.out, metrics)
    print(f"wrote {out}")
    return 0


def _unpack(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pcfgrasp.models.pretrained import TRAIN_CONFIG_FILE
    from pcfgrasp.training.checkpoint import unpack_run

    completion = args.completion
    if completion is None:
        cfg_path = Path(args.packed) / "last" / TRAIN_CONFIG_FILE
        if cfg_path.is_file():
            saved = TrainConfig.load(cfg_path)
            model = getattr(saved, "model", None)
            completion = getattr(model, "completion_checkpoint", None) or saved.completion_checkpoint
    out = unpack_run(args.packed, args.run, completion)
    print(f"unpacked {args.packed} into {out}; continue with "
          f"`pcfgrasp train STAGE CONFIG --out {out} --resume`")
    return 0


def _load_plain_grasp_network(spec: str, completion: str | None) -> Any:
    """A trainable (not inference-prepared) grasp network from a shipped name, run or checkpoint."""
    from pathlib import Path

    from pcfgrasp.models import GraspNet, load_model
    from pcfgrasp.models.pretrained import load_pretrained, pretrained_paths, resolve_model_checkpoint

    plain = bool(spec) and not any(c in spec for c in "/\\") and not spec.startswith((".", "~"))
    if (plain and pretrained_paths(spec)["grasp"].is_file()) or not Path(spec).expanduser().exists():
        # a shipped weights name wins over a folder of the same name (write ./NAME for that folder)
        return load_pretrained(spec)
    path = resolve_model_checkpoint(Path(spec).expanduser())
    net = load_model(path, completion_checkpoint=completion)
    if not isinstance(net, GraspNet):
        raise ValueError(f"weights: {path} holds a completion network, not a grasp network")
    return net


def _refit_width(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from pcfgrasp.models import save_model
    from pcfgrasp.training.refit import WidthRefitConfig, refit_width_head

    config = WidthRefitConfig(
        loss=args.loss,
        epochs=args.epochs,
        train_stride=args.train_stride,
        val_stride=args.val_stride,
        points_per_view=args.points_per_view,
        label_radius=args.label_radius,
        head=args.head,
        local_hidden=args.local_hidden,
        local_closing_step=args.closing_step,
        lr=args.lr,
        lr_schedule=args.lr_schedule,
    )
    net = _load_plain_grasp_network(args.weights, args.completion_checkpoint)
    new, report = refit_width_head(net, args.data, config, progress=not args.no_progress)
    out = Path(args.out)
    save_model(new, out)
    report["weights"] = args.weights
    (out / "refit.json").write_text(json.dumps(report, indent=1) + "\n")
    b, a = report["before"], report["after"]
    print(
        f"{args.head} width head of {args.weights}: val accuracy {b['width_accuracy']:.3f} -> "
        f"{a['width_accuracy']:.3f}, error {b['width_mae_mm']:.1f} -> {a['width_mae_mm']:.1f} mm "
        f"({report['train_points']} training points of {report['train_views']} views); wrote the checkpoint "
        f"{out} and {out / 'refit.json'}"
    )
    return 0


def _load_completion_network(spec: str) -> Any:
    """The completion network in a run, checkpoint or ``.safetensors`` file; None for anything else."""
    from pathlib import Path

    from pcfgrasp.models import CompletionNet, load_model
    from pcfgrasp.models.build import read_config
    from pcfgrasp.models.config import CompletionConfig
    from pcfgrasp.models.pretrained import resolve_model_checkpoint

    path = Path(spec).expanduser()
    if not path.exists():
        return None
    try:
        path = resolve_model_checkpoint(path)
    except FileNotFoundError:
        return None
    if not isinstance(read_config(path), CompletionConfig):
        return None
    net = load_model(path)
    assert isinstance(net, CompletionNet)
    return net


def _load_grasp_network(spec: str, device: str, completion: str | None) -> Any:
    """A prepared grasp network from a shipped weights name, a run directory or a checkpoint."""
    from pcfgrasp.models import prepare_for_inference

    return prepare_for_inference(_load_plain_grasp_network(spec, completion), inplace=True).to(device)


def _evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pcfgrasp.training.evaluate import (
        EvalConfig,
        evaluate_completion_network,
        evaluate_grasp_network,
        format_table,
        plot_evaluation,
        save_results,
    )

    config = EvalConfig(
        split=args.split,
        top_k=tuple(args.top_k),
        score_thresholds=tuple(args.score_threshold),
        table_free=not args.all_labels,
        view_stride=args.view_stride,
        batch_size=args.batch_size,
        bf16=args.bf16,
        label_radius=args.label_radius,
    )
    specs: dict[str, str] = {}
    for item in args.weights:
        label, _, spec = item.rpartition("=") if "=" in item else ("", "", item)
        if not label:  # a run or checkpoint directory's name, a file's stem, or the weights name
            path = Path(spec)
            label = (path.parent.name if path.stem == "model" else path.stem) if path.is_file() else path.name
            label = label or spec
        if label in specs:
            raise ValueError(f"weights: the label {label!r} is given twice (use LABEL=WEIGHTS)")
        specs[label] = spec
    results = {}
    completions = {label: _load_completion_network(spec) for label, spec in specs.items()}
    kinds = {"completion" if net is not None else "grasp" for net in completions.values()}
    if len(kinds) > 1:
        raise ValueError("weights: evaluate grasp networks and completion networks in separate calls")
    for label, spec in specs.items():
        completion = completions[label]
        if completion is not None:
            results[label] = evaluate_completion_network(
                completion.to(args.device), args.data, config, args.device, not args.no_progress
            )
        else:
            net = _load_grasp_network(spec, args.device, args.completion_checkpoint)
            results[label] = evaluate_grasp_network(
                net, args.data, config, device=args.device, progress=not args.no_progress
            )
        results[label]["weights"] = spec
    print(format_table(results))
    if args.out:
        out = Path(args.out)
        save_results({"config": next(iter(results.values()))["config"], "networks": results},
                     out / "evaluation.json")
        if kinds == {"completion"}:
            charts = [plot_evaluation(results, out / "evaluation_chamfer_l1_mm.png", "chamfer_l1_mm")]
        else:
            charts = [plot_evaluation(results, out / f"evaluation_precision{k}.png", f"precision@{k}")
                      for k in config.top_k]
            charts += [plot_evaluation(results, out / f"evaluation_coverage{t:g}.png", f"coverage@{t:g}")
                       for t in config.score_thresholds]
        print(f"wrote {out / 'evaluation.json'} and {len(charts)} chart(s)")
    return 0


def _pipeline(args: argparse.Namespace) -> int:
    from pcfgrasp.training.pipeline import PipelineConfig, run_pipeline

    cfg = PipelineConfig(
        data=args.data,
        data_args=tuple(args.data_arg),
        data_workers=args.data_workers,
        completion=args.completion,
        grasp=tuple(g for g in args.grasp.split(",") if g),
        runs=args.runs,
        epochs=args.epochs,
        device=args.device,
        minutes=args.minutes,
        reserve_minutes=args.reserve_minutes,
        export_dir=args.export_to,
        progress=not args.no_progress,
    )
    reports = run_pipeline(cfg)
    for r in reports:
        print(f"{r.name:24s} {r.status:9s} {r.minutes:6.2f} min  {r.detail}")
    if any(r.status == "failed" for r in reports):
        return 1
    print("pipeline finished" if all(r.status == "finished" for r in reports)
          else "pipeline not finished: run the same command again to continue")
    return 0


def _show(args: argparse.Namespace) -> int:
    config = resolve_config(args.config, None, **_overrides(args))
    sys.stdout.write(config.to_yaml())
    return 0
