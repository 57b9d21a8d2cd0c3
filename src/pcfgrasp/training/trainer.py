"""The training loops of both stages and their shared machinery.

:func:`train` runs one :class:`~pcfgrasp.training.config.TrainConfig`:

- **completion**: the completion network (PCN / FoldingNet) on (partial 1024 points -> whole-object
  surface samples), loss and validation metric the L1 Chamfer distance (METHOD.md section 2);
- **grasp**: the grasp network of one variant with the frozen completion network (weights from
  ``completion_checkpoint``; the ``pointnet`` variant has none). Labels are computed on
  ``output.points`` (the input points, or the completion points for ``on_completion``) with
  :func:`~pcfgrasp.training.labels.point_labels`; losses :func:`~pcfgrasp.training.losses.grasp_losses`;
  validation: every loss term, grasp precision and coverage, width-bin accuracy and width error
  (:mod:`pcfgrasp.training.metrics`).

Shared: AdamW (``lr``, ``weight_decay``), a per-step learning-rate schedule
(:func:`~pcfgrasp.training.config.lr_factor`), gradient-norm clipping, optional bf16 autocast of the
forward pass, data-parallel training (:mod:`pcfgrasp.training.distributed`), a data loader with worker
processes over the shards (:mod:`pcfgrasp.training.dataset`), validation every ``val_every`` epochs and
at the end of the run on the ``val`` split only, checkpoints (:mod:`pcfgrasp.training.checkpoint`):
``RUN/last`` at the end of every epoch, every ``checkpoint_every`` steps and at the end, ``RUN/best``
whenever the validation metric improves.

Reproducibility: the network initialisation is seeded by ``seed``; the data order, the augmentation
and the dropout masks depend only on ``(seed, epoch, view)`` and ``(seed, step, rank)``: the global
torch generator is re-seeded before every step. So ``--resume`` from a checkpoint continues exactly
as an uninterrupted run would (bit for bit on the CPU with the same thread count; on CUDA some kernels
accumulate in a non-deterministic order); the learning-rate schedule spans ``epochs`` whatever
``max_steps`` is, so stopping early and resuming changes nothing.

Run directory::

    RUN/last/, RUN/best/    checkpoints (the network itself: pcfgrasp.models.load_model(RUN/best))
    RUN/train.csv           step, epoch, lr, loss terms, grad norm, samples/s every log_every steps
    RUN/val.csv             step, epoch and every validation result
    RUN/tensorboard/        the same scalars (when the tensorboard package is installed)
    RUN/curves.png          training curves (written at the end)
    RUN/final.json          summary of the run's end (step, best result, throughput, per-rank digests)
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file
from torch import nn

from pcfgrasp._runtime import tune_allocator
from pcfgrasp.models.build import build_model, checkpoint_paths, load_model, read_config
from pcfgrasp.models.completion import CompletionNet
from pcfgrasp.models.config import CompletionConfig, GraspNetConfig
from pcfgrasp.models.fast import autocast_context, bf16_supported, compile_available
from pcfgrasp.models.pointnet2 import set_compiled
from pcfgrasp.models.pretrained import find_checkpoint, resolve_model_checkpoint
from pcfgrasp.training import distributed as dist_utils
from pcfgrasp.training.checkpoint import atomic_write_text, load_checkpoint, save_checkpoint
from pcfgrasp.training.config import TrainConfig, lr_factor
from pcfgrasp.training.dataset import (
    ShardBatchSampler,
    TrainingSamples,
    ViewBatch,
    ViewDataset,
    collate_views,
)
from pcfgrasp.training.labels import expand_contact_pairs, point_labels
from pcfgrasp.training.losses import grasp_losses
from pcfgrasp.training.metrics import batch_grasp_metrics, chamfer_l1, width_bin_counts

__all__ = ["TrainResult", "Trainer", "plot_comparison", "plot_curves", "train"]


@dataclass
class TrainResult:
    """What a finished (or stopped) run reports.

    Attributes:
        out_dir: the run directory.
        step: optimiser steps done in total.
        epoch: completed epochs.
        last_checkpoint: ``RUN/last``.
        best_checkpoint: ``RUN/best`` (None if no validation ran).
        best: ``{"metric", "mode", "value", "step", "epoch"}`` of the best validation, or None.
        history: every validation: ``{"step", "epoch", <results>}``.
        samples_per_second: training throughput of this invocation (views per second over all ranks,
            data loading included), or None if no step ran.
        digests: :func:`~pcfgrasp.training.distributed.state_digest` of every rank's network at the end.
        rank: the rank of the process that returns this result (0 for a single process).
        stopped_by: why the run stopped before its end: ``"max_minutes"``, a signal's name
            (``"SIGTERM"``, ``"SIGINT"``; :attr:`TrainConfig.stop_on_signal`), or None.
    """

    out_dir: Path
    step: int
    epoch: int
    last_checkpoint: Path
    best_checkpoint: Path | None
    best: dict[str, Any] | None
    history: list[dict[str, Any]]
    samples_per_second: float | None
    digests: list[str] = field(default_factory=list)
    rank: int = 0
    stopped_by: str | None = None


def _ignore_stop_signals(worker_id: int) -> None:
    """Data-loader workers ignore SIGTERM / SIGINT: Ctrl-C and a batch scheduler signal the whole process
    group, and a worker that died of it would break the main process's orderly stop (the workers end
    when the main process's loader does, or when it dies)."""
    for sig in _StopSignals.SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


class _StopSignals:
    """Turns the first SIGTERM / SIGINT into a stop request (``TrainConfig.stop_on_signal``).

    A context manager: while it is entered, :attr:`signum` is None until a signal arrives; a second one
    restores the previous handlers and is delivered again (SIGINT: ``KeyboardInterrupt``). Signal handlers
    can only be set in the main thread; elsewhere (or with ``enabled=False``) it does nothing.
    """

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopSignals:
        if self.enabled:
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        self._previous.clear()

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
            return
        self.__exit__()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signum)

    @property
    def name(self) -> str | None:
        """The first signal's name, or None."""
        return None if self.signum is None else signal.Signals(self.signum).name


@dataclass
class _State:
    epoch: int = 0
    batch_in_epoch: int = 0
    step: int = 0
    best: dict[str, Any] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)
    val_step: int = -1

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> _State:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def _step_seed(seed: int, step: int, rank: int) -> int:
    return int(np.random.SeedSequence([seed, step, rank, 0xD80]).generate_state(1, np.uint64)[0] >> 1)


# ------------------------------------------------------------------------------------------ the stages


class _CompletionStage:
    """Completion: L1 Chamfer distance to the whole-object surface samples."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config

    def losses(self, out: torch.Tensor, batch: ViewBatch) -> dict[str, torch.Tensor]:
        return {"total": chamfer_l1(out.float(), batch.completion).mean()}

    def val_sums(self, out: torch.Tensor, batch: ViewBatch) -> dict[str, float]:
        return {"chamfer_l1": float(chamfer_l1(out.float(), batch.completion).sum()), "n": float(len(batch))}

    def val_results(self, sums: dict[str, float]) -> dict[str, float]:
        n = sums.get("n", 0.0)
        return {"chamfer_l1": sums["chamfer_l1"] / n if n else math.nan, "views": n}


class _GraspStage:
    """Grasp network: Contact-GraspNet labels and losses; precision and coverage in validation."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config

    def losses(self, out: Any, batch: ViewBatch) -> dict[str, torch.Tensor]:
        contacts = expand_contact_pairs(batch.contact_pairs, batch.approach, batch.valid)
        labels = point_labels(out.points, contacts, self.config.label_radius)
        return grasp_losses(out, labels, self.config.loss)

    def val_sums(self, out: Any, batch: ViewBatch) -> dict[str, float]:
        b = float(len(batch))
        contacts = expand_contact_pairs(batch.contact_pairs, batch.approach, batch.valid)
        labels = point_labels(out.points, contacts, self.config.label_radius)
        sums = {f"loss_{k}": float(v) * b for k, v in grasp_losses(out, labels, self.config.loss).items()}
        sums.update(width_bin_counts(out.width_logits, labels.width_bin, labels.width, labels.positive))
        m = self.config.metrics
        counts = batch_grasp_metrics(
            out.poses,
            out.score,
            batch.contact_pairs,
            batch.approach,
            batch.valid,
            top_k=m.top_k,
            score_threshold=m.score_threshold,
            max_distance=m.max_distance,
            max_angle=math.radians(m.max_angle_deg),
        )
        sums.update({k: float(v) for k, v in counts.items()})
        sums["n"] = b
        return sums

    def val_results(self, sums: dict[str, float]) -> dict[str, float]:
        n = sums.get("n", 0.0)
        out = {k: (v / n if n else math.nan) for k, v in sums.items() if k.startswith("loss_")}
        pc, cc = sums.get("precision_count", 0.0), sums.get("coverage_count", 0.0)
        out["precision"] = sums.get("precision_hits", 0.0) / pc if pc else math.nan
        out["coverage"] = sums.get("coverage_hits", 0.0) / cc if cc else math.nan
        wc = sums.get("width_count", 0.0)
        out["width_accuracy"] = sums.get("width_hits", 0.0) / wc if wc else math.nan
        out["width_mae_mm"] = 1000.0 * sums.get("width_abs_error", 0.0) / wc if wc else math.nan
        out["views"] = n
        return out


# ------------------------------------------------------------------------------------------- logging


def _tensorboard_writer(log_dir: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(log_dir=str(log_dir))


class _RunLogger:
    """CSV (and TensorBoard) logs of the main process; resuming drops rows after the checkpoint's step."""

    def __init__(self, out_dir: Path, tensorboard: bool, resume_step: int | None) -> None:
        self.out_dir = out_dir
        self.paths = {"train": out_dir / "train.csv", "val": out_dir / "val.csv"}
        for path in self.paths.values():
            if resume_step is None:
                path.unlink(missing_ok=True)
            elif path.is_file():
                self._truncate(path, resume_step)
        self.tb = _tensorboard_writer(out_dir / "tensorboard") if tensorboard else None
        self.tensorboard_missing = tensorboard and self.tb is None

    @staticmethod
    def _truncate(path: Path, step: int) -> None:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            return
        header, body = rows[0], rows[1:]
        col = header.index("step") if "step" in header else None
        keep = [r for r in body if col is None or (len(r) > col and int(float(r[col])) <= step)]
        lines = [header, *keep]
        from io import StringIO

        buf = StringIO()
        csv.writer(buf).writerows(lines)
        atomic_write_text(path, buf.getvalue())

    def log(self, kind: str, row: dict[str, Any]) -> None:
        path = self.paths[kind]
        new = not path.is_file() or path.stat().st_size == 0
        if not new:
            with open(path, newline="") as fh:
                header = next(csv.reader(fh), [])
        else:
            header = list(row)
        extra = [k for k in row if k not in header]
        if extra and not new:  # a new column: rewrite with the wider header
            with open(path, newline="") as fh:
                old = list(csv.DictReader(fh))
            header = header + extra
            from io import StringIO

            buf = StringIO()
            w = csv.DictWriter(buf, fieldnames=header)
            w.writeheader()
            w.writerows(old)
            atomic_write_text(path, buf.getvalue())
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=header)
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in header})
        if self.tb is not None:
            step = int(row["step"])
            for k, v in row.items():
                if k not in ("step", "epoch") and isinstance(v, (int, float)) and math.isfinite(v):
                    self.tb.add_scalar(f"{kind}/{k}", v, step)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def _read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            parsed = {}
            for k, v in row.items():
                try:
                    parsed[k] = float(v)
                except (TypeError, ValueError):
                    continue
            out.append(parsed)
    return out


def plot_curves(run_dir: str | Path, path: str | Path | None = None) -> Path | None:
    """Draw ``RUN/curves.png`` from ``train.csv`` and ``val.csv`` (matplotlib, Agg); None if no logs.

    Panels: training and validation loss against the step, the validation metrics (Chamfer distance,
    or precision and coverage), and the learning rate.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    train_rows, val_rows = _read_csv(run_dir / "train.csv"), _read_csv(run_dir / "val.csv")
    if not train_rows and not val_rows:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ax = axes[0]
    if train_rows:
        ax.plot(
            [r["step"] for r in train_rows],
            [r.get("loss_total", math.nan) for r in train_rows],
            label="train total loss",
            lw=1,
        )
    val_loss = "loss_total" if val_rows and "loss_total" in val_rows[0] else "chamfer_l1"
    if val_rows and val_loss in val_rows[0]:
        ax.plot([r["step"] for r in val_rows], [r[val_loss] for r in val_rows], "o-", label=f"val {val_loss}")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("loss")
    ax = axes[1]
    for key in ("chamfer_l1", "precision", "coverage", "width_accuracy"):
        if val_rows and key in val_rows[0]:
            ax.plot([r["step"] for r in val_rows], [r[key] for r in val_rows], "o-", label=key)
    ax.set_xlabel("step")
    ax.legend()
    ax.set_title("validation")
    ax = axes[2]
    if train_rows:
        ax.plot([r["step"] for r in train_rows], [r.get("lr", math.nan) for r in train_rows])
    ax.set_xlabel("step")
    ax.set_title("learning rate")
    fig.tight_layout()
    out = Path(path) if path is not None else run_dir / "curves.png"
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out)
    return out


def plot_comparison(
    runs: Mapping[str, str | Path],
    path: str | Path,
    metrics: Sequence[str] = ("precision", "coverage", "width_accuracy", "loss_total"),
) -> Path:
    """Draw the validation curves of several runs side by side: one panel per metric, one line per run.

    Args:
        runs: ``{label: run directory}``, each with a ``val.csv`` (the run's own, or a packed copy's).
        path: the PNG to write.
        metrics: ``val.csv`` columns to draw against the optimiser step (a run without one is skipped in
            that panel).

    Returns:
        ``path``.

    Raises:
        ValueError: no runs, a run without ``val.csv`` rows, or a metric that no run has.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("runs: expected at least one run directory")
    rows = {}
    for label, run in runs.items():
        rows[label] = _read_csv(Path(run) / "val.csv")
        if not rows[label]:
            raise ValueError(f"runs: {run} has no validation rows (val.csv)")
    metrics = list(metrics)
    for key in metrics:
        if not any(key in r[0] for r in rows.values()):
            raise ValueError(f"metrics: no run has the validation column {key!r}")
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8), squeeze=False)
    for ax, key in zip(axes[0], metrics, strict=True):
        for label, val in rows.items():
            if key in val[0]:
                ax.plot([r["step"] for r in val], [r.get(key, math.nan) for r in val], "o-", ms=3,
                        label=label)
        ax.set_xlabel("step")
        ax.set_title(f"val {key}")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------------------------- the trainer


class Trainer:
    """One training run (use :func:`train`); see the module docstring.

    Args:
        config: the run.
        resume: continue from ``RUN/last`` (which must exist); without it ``RUN/last`` must not exist.
        device: ``"auto"`` (default: CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:N"``.
    """

    def __init__(self, config: TrainConfig, resume: bool = False, device: str | None = None) -> None:
        if not isinstance(config, TrainConfig):
            raise ValueError(f"config: expected a TrainConfig, got {type(config).__name__}")
        if config.data is None:
            raise ValueError("data: no data directory; set `data:` in the config or pass --data DIR")
        tune_allocator()
        self.ctx = dist_utils.setup(device)
        if config.bf16 and not bf16_supported(self.ctx.device):
            raise ValueError(f"bf16: not supported natively on {self.ctx.device}; set bf16: false")
        self.out_dir = config.out_dir
        last = find_checkpoint(self.out_dir, "last")
        if resume and last is None:
            raise FileNotFoundError(f"resume: no checkpoint to resume in {self.out_dir / 'last'}")
        if not resume and last is not None:
            raise ValueError(
                f"out: {self.out_dir} already holds a run; pass --resume to continue it or "
                f"choose another --out"
            )
        self.resume_from = last if resume else None
        saved = TrainConfig.load(last / "train_config.yaml") if self.resume_from is not None else None
        self.config = self._resolve_model(config, saved)
        self.stage = (
            _CompletionStage(self.config) if self.config.stage == "completion" else _GraspStage(self.config)
        )

        table_free = self.config.stage == "grasp" and self.config.label_table_free
        self.train_set = ViewDataset(self.config.data, "train", table_free=table_free)
        self.val_set = ViewDataset(self.config.data, "val", table_free=table_free)
        if set(self.train_set.shards) & set(self.val_set.shards):
            raise ValueError(
                f"data: {self.config.data} has no separate val/ split (validation would run on "
                f"training data); expected train/ and val/ folders of shards"
            )
        self.train_samples = TrainingSamples(self.train_set, self.config.augment, self.config.seed)
        self.val_samples = TrainingSamples(self.val_set, None, self.config.seed)

        torch.manual_seed(self.config.seed)
        net = self._build_network(self.resume_from is not None)
        self.net = net
        self.compiled = False
        if self.config.compile:
            if compile_available(self.ctx.device):
                self.compiled = set_compiled(net, True) > 0
            else:
                self._note(f"compile: no compiler for {self.ctx.device} (a C++ compiler on the CPU, "
                           f"Triton on CUDA); training eagerly")
        loss = self.config.loss
        find_unused = self.config.stage == "grasp" and any(
            w == 0 for w in (loss.score_weight, loss.width_weight, loss.baseline_weight, loss.approach_weight)
        )
        self.model = dist_utils.wrap_model(net, self.ctx, find_unused_parameters=find_unused)
        params = (
            net.trainable_parameters() if hasattr(net, "trainable_parameters") else list(net.parameters())
        )
        self.params = [p for p in params if p.requires_grad]
        self.optimizer = torch.optim.AdamW(
            self.params,
            lr=self.config.effective_lr,
            betas=self.config.betas,
            weight_decay=self.config.weight_decay,
        )
        self.steps_per_epoch = self._train_sampler(0, 0).total_batches()
        total = self.config.epochs * self.steps_per_epoch
        schedule, spe = self.config.schedule, self.steps_per_epoch
        self.total_steps = total
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(s, total, spe, schedule)
        )
        self.state = _State()
        if self.resume_from is not None:
            saved_state = load_checkpoint(
                self.resume_from, self.model, self.optimizer, self.scheduler, device=self.ctx.device
            )
            self.state = _State.from_dict(saved_state)

    # ------------------------------------------------------------------------------ set-up helpers

    def _resolve_model(self, config: TrainConfig, saved: TrainConfig | None) -> TrainConfig:
        """Adopt the completion checkpoint's completion config; on resume the checkpoint's network."""
        if saved is not None:
            if saved.stage != config.stage:
                raise ValueError(f"resume: {self.out_dir} holds a {saved.stage} run, not {config.stage}")
            given = config.model
            if isinstance(given, GraspNetConfig) and isinstance(saved.model, GraspNetConfig):
                given = dataclasses.replace(
                    given,
                    completion=saved.model.completion,
                    completion_checkpoint=saved.model.completion_checkpoint,
                )
            if given != saved.model:
                raise ValueError(
                    f"model: differs from the network of the checkpoint in {self.out_dir}; "
                    f"resume with the same network config"
                )
            return config.replace(model=saved.model)
        model = config.model
        if isinstance(model, GraspNetConfig) and model.uses_completion:
            if config.completion_checkpoint is None:
                raise ValueError(
                    f"completion_checkpoint: the {model.variant!r} variant needs a trained "
                    f"completion network; train one first (pcfgrasp train completion ...) and "
                    f"pass --completion-checkpoint RUN_DIR"
                )
            path = resolve_model_checkpoint(config.completion_checkpoint)
            comp = read_config(path)
            if not isinstance(comp, CompletionConfig):
                raise ValueError(f"completion_checkpoint: {path} is not a completion network")
            if comp != model.completion:
                self._note(
                    f"using the completion config of {path} ({comp.backend}, "
                    f"encoder {list(comp.encoder2)}) instead of the config's"
                )
            model = dataclasses.replace(model, completion=comp, completion_checkpoint=str(path))
            return config.replace(model=model)
        if config.completion_checkpoint is not None and isinstance(model, GraspNetConfig):
            self._note(f"completion_checkpoint ignored: the {model.variant!r} variant has no completion")
        return config

    def _build_network(self, resuming: bool) -> nn.Module:
        model_cfg = self.config.model
        if isinstance(model_cfg, CompletionConfig):
            net = build_model(model_cfg)
        elif resuming or not model_cfg.uses_completion:  # weights come from the training checkpoint
            net = build_model(dataclasses.replace(model_cfg, completion_checkpoint=None))
        else:
            comp = load_model(model_cfg.completion_checkpoint)
            assert isinstance(comp, CompletionNet)
            net = build_model(dataclasses.replace(model_cfg, completion_checkpoint=None), completion=comp)
        if self.config.init_from is not None and not resuming:
            self._init_weights(net)
        return net

    def _init_weights(self, net: nn.Module) -> None:
        """Copy the trained weights of ``config.init_from`` into ``net`` (the frozen completion stays).

        The file is read directly: no second network is built and the completion is not loaded again.
        """
        path = resolve_model_checkpoint(self.config.init_from)

        def plain(cfg: GraspNetConfig | CompletionConfig) -> GraspNetConfig | CompletionConfig:
            if isinstance(cfg, GraspNetConfig):
                return dataclasses.replace(cfg, completion_checkpoint=None)
            return cfg

        if plain(read_config(path)) != plain(self.config.model):
            raise ValueError(
                f"init_from: the network in {path} differs from the run's model config; start from "
                f"weights of the same network"
            )
        frozen = getattr(net, "completion", None) is not None

        def trained(key: str) -> bool:
            return not (frozen and key.startswith("completion."))

        weights, _ = checkpoint_paths(path)
        state = {
            k: (v.float() if v.is_floating_point() else v)
            for k, v in load_file(str(weights), device="cpu").items()
            if trained(k)
        }
        missing, unexpected = net.load_state_dict(state, strict=False)
        bad = [k for k in missing if trained(k)] + list(unexpected)
        if bad:
            raise ValueError(f"init_from: weights in {path} do not fit the network ({bad[:3]} ...)")
        self._note(f"weights initialised from {path}; fine-tuning at lr {self.config.effective_lr:g}")

    def _note(self, text: str) -> None:
        if self.ctx.is_main:
            print(f"pcfgrasp train: {text}", file=sys.stderr)

    def _train_sampler(self, epoch: int, start_batch: int) -> ShardBatchSampler:
        c = self.config
        return ShardBatchSampler(
            self.train_set.shard_sizes,
            c.batch_size,
            epoch=epoch,
            seed=c.seed,
            shuffle=True,
            group=c.shard_group,
            rank=self.ctx.rank,
            world_size=self.ctx.world_size,
            pad=True,
            start_batch=start_batch,
        )

    def _loader(self, samples: TrainingSamples, sampler: ShardBatchSampler) -> torch.utils.data.DataLoader:
        workers = self.config.workers
        # Under torchrun the process already runs gloo / NCCL and OpenMP threads; a worker forked from it
        # can inherit a lock held by one of them and hang before its first batch (seen, rarely, as an
        # idle two-rank CPU run). Distributed runs therefore start their workers from a clean fork server.
        context = "forkserver" if workers and self.ctx.distributed else None
        return torch.utils.data.DataLoader(
            samples,
            batch_sampler=sampler,
            num_workers=workers,
            collate_fn=collate_views,
            pin_memory=self.ctx.device.type == "cuda",
            generator=torch.Generator(),
            prefetch_factor=2 if workers else None,
            persistent_workers=False,
            multiprocessing_context=context,
            worker_init_fn=_ignore_stop_signals if self.config.stop_on_signal else None,
        )

    # ------------------------------------------------------------------------------------ steps

    def _forward(self, model: nn.Module, batch: ViewBatch) -> Any:
        with autocast_context(self.config.bf16, self.ctx.device):
            return model(batch.points)

    def train_step(self, batch: ViewBatch) -> tuple[dict[str, float], float, float]:
        """One optimiser step on a batch.

        Returns:
            ``(loss terms, gradient norm before clipping, learning rate used)``.
        """
        self.model.train()
        torch.manual_seed(_step_seed(self.config.seed, self.state.step, self.ctx.rank))
        batch = batch.to(self.ctx.device, non_blocking=True)
        out = self._forward(self.model, batch)
        losses = self.stage.losses(out, batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        clip = self.config.clip_grad_norm if self.config.clip_grad_norm is not None else math.inf
        gnorm = float(torch.nn.utils.clip_grad_norm_(self.params, clip))
        if not math.isfinite(gnorm):
            raise FloatingPointError(
                f"step {self.state.step}: non-finite gradient norm ({gnorm}); losses "
                f"{ {k: float(v) for k, v in losses.items()} }"
            )
        lr = float(self.optimizer.param_groups[0]["lr"])
        self.optimizer.step()
        self.scheduler.step()
        return {k: float(v.detach()) for k, v in losses.items()}, gnorm, lr

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Validation results on the ``val`` split (all ranks together)."""
        net = self.net
        dist_utils.average_buffers(net, self.ctx)
        net.eval()
        c = self.config
        sampler = ShardBatchSampler(
            self.val_set.shard_sizes,
            c.eval_batch_size,
            shuffle=False,
            rank=self.ctx.rank,
            world_size=self.ctx.world_size,
            pad=False,
            max_batches=c.val_max_batches,
            spread=True,  # a val_max_batches subset spans every object of the split, not its first shards
        )
        sums: dict[str, float] = {}
        if len(sampler):
            for batch in self._loader(self.val_samples, sampler):
                batch = batch.to(self.ctx.device, non_blocking=True)
                out = self._forward(net, batch)
                for k, v in self.stage.val_sums(out, batch).items():
                    sums[k] = sums.get(k, 0.0) + v
        keys = ["n"] + (
            ["chamfer_l1"]
            if c.stage == "completion"
            else [
                f"loss_{k}"
                for k in ("score", "width", "adds", "adds_gt2pred", "baseline", "approach", "total")
            ]
            + ["precision_hits", "precision_count", "coverage_hits", "coverage_count"]
            + ["width_hits", "width_count", "width_abs_error"]
        )
        sums = dist_utils.all_reduce_sums({k: sums.get(k, 0.0) for k in keys}, self.ctx)
        net.train()
        return self.stage.val_results(sums)

    # --------------------------------------------------------------------------------- the loop

    def _save(self, name: str) -> Path:
        path = self.out_dir / name
        dist_utils.average_buffers(self.net, self.ctx)
        if self.ctx.is_main:
            save_checkpoint(path, self.net, self.optimizer, self.scheduler, self.state.to_dict(), self.config)
        dist_utils.barrier(self.ctx)
        return path

    def _validate_and_select(self, logger: _RunLogger | None) -> None:
        results = self.validate()
        st = self.state
        row = {"step": st.step, "epoch": st.epoch, **results}
        st.history.append(row)
        st.val_step = st.step
        if logger is not None:
            logger.log("val", row)
        c = self.config
        value = results.get(c.best_metric, math.nan)
        better = math.isfinite(value) and (
            st.best is None
            or (value < st.best["value"] if c.best_mode == "min" else value > st.best["value"])
        )
        if better:
            st.best = {
                "metric": c.best_metric,
                "mode": c.best_mode,
                "value": value,
                "step": st.step,
                "epoch": st.epoch,
            }
            self._save("best")

    def run(self) -> TrainResult:
        """Train until ``epochs`` (or ``max_steps``) are done; returns the :class:`TrainResult`."""
        c, st, ctx = self.config, self.state, self.ctx
        main = ctx.is_main
        if main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        logger = (
            _RunLogger(self.out_dir, c.tensorboard, st.step if self.resume_from else None) if main else None
        )
        if logger is not None and logger.tensorboard_missing:
            self._note("TensorBoard logging is off: the `tensorboard` package is not installed")
        end_step = self.total_steps if c.max_steps is None else min(self.total_steps, c.max_steps)
        bar = None
        if main and c.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=end_step,
                initial=min(st.step, end_step),
                unit="step",
                dynamic_ncols=True,
                desc=f"{c.stage} {c.name}",
                file=sys.stderr,
            )
        saved_step = st.step if self.resume_from is not None else -1
        t_run, steps_run, samples_run = time.perf_counter(), 0, 0
        t_log, n_log = time.perf_counter(), 0
        acc: dict[str, float] = {}

        signals = _StopSignals(c.stop_on_signal)
        stopped_by: str | None = None

        def out_of_time() -> bool:
            """Stop now: ``max_minutes`` reached (rank 0 decides) or a stop signal on any rank, so that
            every rank stops at the same step. Sets ``stopped_by``. Every call trains at least one step."""
            nonlocal stopped_by
            if stopped_by is not None:
                return True
            late = c.max_minutes is not None and (time.perf_counter() - t_run) / 60.0 >= c.max_minutes
            sig = signals.name
            if ctx.world_size > 1 and (c.max_minutes is not None or c.stop_on_signal):
                flags = dist_utils.all_gather_objects((late, sig), ctx)
                late = bool(flags[0][0])
                sig = next((f[1] for f in flags if f[1] is not None), None)
            stopped_by = sig if sig is not None else ("max_minutes" if late else None)
            return stopped_by is not None

        try:
            signals.__enter__()
            while st.epoch < c.epochs and st.step < end_step and not (steps_run and out_of_time()):
                sampler = self._train_sampler(st.epoch, st.batch_in_epoch)
                epoch_batches = sampler.total_batches()
                for batch in self._loader(self.train_samples, sampler):
                    losses, gnorm, lr = self.train_step(batch)
                    st.step += 1
                    st.batch_in_epoch += 1
                    steps_run += 1
                    samples_run += len(batch) * ctx.world_size
                    n_log += 1
                    for k, v in losses.items():
                        acc[k] = acc.get(k, 0.0) + v
                    acc["grad_norm"] = acc.get("grad_norm", 0.0) + gnorm
                    if bar is not None:
                        bar.update(1)
                    if st.step % c.log_every == 0 or st.step == end_step:
                        dt = time.perf_counter() - t_log
                        row = {"step": st.step, "epoch": st.epoch, "lr": lr}
                        row.update(
                            {(f"loss_{k}" if k != "grad_norm" else k): v / n_log for k, v in acc.items()}
                        )
                        row["samples_per_s"] = n_log * len(batch) * ctx.world_size / max(dt, 1e-9)
                        if logger is not None:
                            logger.log("train", row)
                        if bar is not None:
                            bar.set_postfix(loss=f"{row['loss_total']:.4g}", lr=f"{row['lr']:.2g}")
                        acc, n_log, t_log = {}, 0, time.perf_counter()
                    if c.val_every_steps and st.step % c.val_every_steps == 0 and st.step < end_step:
                        self._validate_and_select(logger)
                        self._save("last")
                        saved_step = st.step
                    elif c.checkpoint_every and st.step % c.checkpoint_every == 0:
                        self._save("last")
                        saved_step = st.step
                    if st.step >= end_step or out_of_time():
                        break
                if out_of_time() and st.batch_in_epoch < epoch_batches:
                    break
                if st.batch_in_epoch >= epoch_batches:
                    st.epoch += 1
                    st.batch_in_epoch = 0
                    if st.epoch % c.val_every == 0 or st.epoch == c.epochs:
                        self._validate_and_select(logger)
                    self._save("last")
                    saved_step = st.step
            signalled = stopped_by not in (None, "max_minutes")
            if signalled:
                self._note(f"{stopped_by}: stopped at step {st.step}, saving last (continue with --resume)")
            elif st.val_step != st.step:
                self._validate_and_select(logger)
            dist_utils.average_buffers(self.net, ctx)
            digests = [str(d) for d in dist_utils.all_gather_objects(dist_utils.state_digest(self.net), ctx)]
            if saved_step != st.step:
                self._save("last")
        finally:
            signals.__exit__()
            if bar is not None:
                bar.close()
            if logger is not None:
                logger.close()
        elapsed = time.perf_counter() - t_run
        sps = samples_run / elapsed if steps_run else None
        best_path = find_checkpoint(self.out_dir, "best") if st.best is not None else None
        result = TrainResult(
            out_dir=self.out_dir,
            step=st.step,
            epoch=st.epoch,
            last_checkpoint=self.out_dir / "last",
            best_checkpoint=best_path,
            best=st.best,
            history=list(st.history),
            samples_per_second=sps,
            digests=digests,
            rank=ctx.rank,
            stopped_by=stopped_by,
        )
        if main:
            summary = {
                "stage": c.stage,
                "name": c.name,
                "step": st.step,
                "epoch": st.epoch,
                "best": st.best,
                "samples_per_second": sps,
                "elapsed_s": elapsed,
                "world_size": ctx.world_size,
                "device": str(ctx.device),
                "rank_digests": digests,
                "stopped_by": stopped_by,
            }
            atomic_write_text(self.out_dir / "final.json", json.dumps(summary, indent=1) + "\n")
            if c.plot:
                plot_curves(self.out_dir)
        dist_utils.barrier(ctx)
        return result


def train(config: TrainConfig, resume: bool = False, device: str | None = None) -> TrainResult:
    """Run one training config (see the module docstring); joins and leaves the process group under torchrun.

    Args:
        config: the run.
        resume: continue from ``RUN/last``.
        device: ``"auto"`` / None, ``"cpu"``, ``"cuda"``, ``"cuda:N"``.

    Returns:
        The :class:`TrainResult` (the same on every rank, apart from timings).
    """
    owns_group = not (dist.is_available() and dist.is_initialized())
    trainer = None
    try:
        trainer = Trainer(config, resume=resume, device=device)
        return trainer.run()
    finally:
        if owns_group and trainer is not None:
            dist_utils.cleanup(trainer.ctx)
        elif owns_group and dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
