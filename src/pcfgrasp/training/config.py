"""Training configurations: typed, validated, YAML round trip, packaged presets.

A :class:`TrainConfig` fully describes one training run of one stage:

- ``stage="completion"``: the completion network (PCN / FoldingNet) alone, L1 Chamfer distance against
  the whole-object surface samples (METHOD.md section 2);
- ``stage="grasp"``: the grasp network with the frozen completion network loaded from
  ``completion_checkpoint`` (Contact-GraspNet losses, :mod:`pcfgrasp.training.losses`).

The config is saved next to every checkpoint (``train_config.yaml``) so a run can always be inspected,
resumed or repeated. ``from_dict`` rejects unknown keys; every invalid value raises :class:`ValueError`
naming the field.

The ``model`` entry of a YAML file is either a complete network config (as written by
:meth:`TrainConfig.to_dict`) or a short preset form::

    model: {preset: compact, variant: pcf}            # grasp stage: GraspNetConfig.preset(...)
    model: {preset: compact, backend: pcn}            # completion stage: CompletionConfig (halved)

with further network fields as overrides; a mapping for a nested config changes only the fields it names
(``first_layer: {support_order: interleaved}`` keeps the preset's radii and widths). Packaged configs
(``src/pcfgrasp/configs/*.yaml``) are found by name with :func:`load_train_config` (``"compact_pcf"``,
``"completion_compact"``, ...).

Learning-rate schedules (per optimiser step, :func:`lr_factor`):

- ``cosine`` (the compact default): linear warm-up from 0 over ``warmup_steps``, then a half cosine from
  ``lr`` down to ``lr * min_lr_ratio`` at the last step of the run;
- ``step``: the authors' StepLR: ``lr * gamma ** floor(epoch / step_epochs)`` (epoch = step /
  steps-per-epoch, so the drop happens at the same epochs whatever the batch size), after the warm-up;
- ``constant``: ``lr`` after the warm-up (the paper's text mentions no schedule).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from pcfgrasp.models.config import CompletionConfig, GraspNetConfig
from pcfgrasp.training.labels import DEFAULT_LABEL_RADIUS
from pcfgrasp.training.losses import LossConfig
from pcfgrasp.validation import check_choice, check_int

__all__ = [
    "SCHEDULES",
    "STAGES",
    "AugmentConfig",
    "MetricConfig",
    "ScheduleConfig",
    "TrainConfig",
    "load_train_config",
    "lr_factor",
    "packaged_config_names",
]

#: The two training stages, in the order they must run.
STAGES: tuple[str, ...] = ("completion", "grasp")
#: Learning-rate schedules (see the module docstring).
SCHEDULES: tuple[str, ...] = ("cosine", "step", "constant")
_MODES = ("min", "max")
#: Default model-selection metric per stage: (name, mode). Names are keys of the validation results.
DEFAULT_BEST: dict[str, tuple[str, str]] = {
    "completion": ("chamfer_l1", "min"),
    "grasp": ("loss_total", "min"),
}


# ---------------------------------------------------------------------------------------------- checks


def _opt_pos_int(value: Any, name: str) -> int | None:
    return None if value is None else check_int(value, name)


def _float(
    value: Any,
    name: str,
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number, got {value!r}") from exc
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if not math.isfinite(v) or bad_lo or bad_hi:
        left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
        raise ValueError(f"{name}: expected a finite number in {left}{lo}, {hi}{right}, got {value!r}")
    return v


def _bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return value


def _opt_str(value: Any, name: str) -> str | None:
    if value is None:
        return None
    if isinstance(value, Path):
        return str(value)
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name}: expected a non-empty string (a path) or null, got {value!r}")
    return value


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _check_keys(cls: type, data: Any, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(str(k) for k in set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}")
    return dict(data)


# ------------------------------------------------------------------------------------------ sub-configs


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time augmentation of one view (:mod:`pcfgrasp.training.augment`), applied in this order.

    Attributes:
        enabled: master switch (validation never augments).
        rotation_deg: rotate the view about the camera's optical axis (camera z) by an angle uniform in
            ``[-rotation_deg, rotation_deg]`` degrees; points, completion target, contacts, approach and
            baseline directions turn together (a camera roll: the labels stay exact).
        jitter_sigma: per-coordinate Gaussian noise on the input points only, metres (stands in for more
            depth noise; 0 disables).
        jitter_clip: the noise is clipped to ``+-jitter_clip`` metres.
        dropout_prob: probability that point dropout is applied to a view.
        dropout_max: when applied, a share uniform in ``[0, dropout_max]`` of the input points is dropped
            and replaced by duplicates of randomly chosen kept points (the count stays the same).
    """

    enabled: bool = True
    rotation_deg: float = 15.0
    jitter_sigma: float = 0.001
    jitter_clip: float = 0.005
    dropout_prob: float = 0.5
    dropout_max: float = 0.2

    def __post_init__(self) -> None:
        _bool(self.enabled, "augment.enabled")
        _set(self, "rotation_deg", _float(self.rotation_deg, "augment.rotation_deg", lo=0.0, hi=180.0))
        _set(self, "jitter_sigma", _float(self.jitter_sigma, "augment.jitter_sigma", lo=0.0))
        _set(self, "jitter_clip", _float(self.jitter_clip, "augment.jitter_clip", lo=0.0))
        _set(self, "dropout_prob", _float(self.dropout_prob, "augment.dropout_prob", lo=0.0, hi=1.0))
        _set(
            self, "dropout_max", _float(self.dropout_max, "augment.dropout_max", lo=0.0, hi=1.0, hi_open=True)
        )


@dataclass(frozen=True)
class ScheduleConfig:
    """The learning-rate schedule (see the module docstring).

    Attributes:
        name: ``"cosine"``, ``"step"`` or ``"constant"``.
        warmup_steps: optimiser steps of linear warm-up from 0 (0: none).
        min_lr_ratio: ``cosine``: the final learning rate as a share of ``lr``.
        step_epochs: ``step``: epochs between two drops (the authors: 50).
        gamma: ``step``: factor of each drop (the authors: 0.7).
    """

    name: str = "cosine"
    warmup_steps: int = 200
    min_lr_ratio: float = 0.01
    step_epochs: int = 50
    gamma: float = 0.7

    def __post_init__(self) -> None:
        check_choice(self.name, "schedule.name", SCHEDULES)
        check_int(self.warmup_steps, "schedule.warmup_steps", 0)
        _set(self, "min_lr_ratio", _float(self.min_lr_ratio, "schedule.min_lr_ratio", lo=0.0, hi=1.0))
        check_int(self.step_epochs, "schedule.step_epochs")
        _set(self, "gamma", _float(self.gamma, "schedule.gamma", lo=0.0, hi=1.0, lo_open=True))


@dataclass(frozen=True)
class MetricConfig:
    """Grasp validation metrics (:mod:`pcfgrasp.training.metrics`).

    A predicted grasp *matches* a label grasp when their gripper-frame origins are within
    ``max_distance`` and their rotations within ``max_angle_deg`` (the gripper's 180-degree symmetry
    about its approach axis taken into account).

    Attributes:
        top_k: precision is the share of each view's ``top_k`` highest-scored predictions that match a
            successful label grasp.
        score_threshold: coverage is the share of label grasps matched by a prediction with a score above
            this threshold.
        max_distance: metres (2 cm).
        max_angle_deg: degrees (30).
    """

    top_k: int = 10
    score_threshold: float = 0.5
    max_distance: float = 0.02
    max_angle_deg: float = 30.0

    def __post_init__(self) -> None:
        check_int(self.top_k, "metrics.top_k")
        _set(self, "score_threshold", _float(self.score_threshold, "metrics.score_threshold", lo=0.0, hi=1.0))
        _set(self, "max_distance", _float(self.max_distance, "metrics.max_distance", lo=0.0, lo_open=True))
        _set(
            self,
            "max_angle_deg",
            _float(self.max_angle_deg, "metrics.max_angle_deg", lo=0.0, hi=180.0, lo_open=True),
        )


def lr_factor(step: int, total_steps: int, steps_per_epoch: int, schedule: ScheduleConfig) -> float:
    """The learning rate at optimiser step ``step`` (0-based) as a multiple of the base rate.

    Args:
        step: steps taken so far (the factor applies to the next update).
        total_steps: steps of the whole run (the cosine reaches its minimum there).
        steps_per_epoch: optimiser steps per epoch (``step`` schedule).
        schedule: the schedule.
    """
    w = schedule.warmup_steps
    if w > 0 and step < w:
        return (step + 1) / w
    if schedule.name == "constant":
        return 1.0
    if schedule.name == "step":
        epoch = step // max(1, steps_per_epoch)
        return schedule.gamma ** (epoch // schedule.step_epochs)
    span = max(1, total_steps - w - 1)
    t = min(1.0, max(0.0, (step - w) / span))
    lo = schedule.min_lr_ratio
    return lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * t))


# ----------------------------------------------------------------------------------------- main config


@dataclass(frozen=True)
class TrainConfig:
    """One training run (see the module docstring).

    Attributes:
        stage: ``"completion"`` or ``"grasp"``.
        model: the network: a :class:`CompletionConfig` (completion stage) or :class:`GraspNetConfig`.
        name: a label for logs (the packaged configs use their file name).
        data: the data directory (``manifest.json`` + ``train/``, ``val/`` shard folders); None until set
            (the CLI's ``--data``).
        out: the run directory (checkpoints, logs); default ``runs/<name>``.
        completion_checkpoint: grasp stage with a completion network: the completion run directory or
            checkpoint directory to load and freeze. When its network config differs from
            ``model.completion`` the checkpoint's config is used.
        init_from: start the network's weights from this trained network (a run directory, a
            checkpoint directory or a ``.safetensors`` file, e.g. a shipped ``default_grasp``) instead
            of a random initialisation; its network config must equal ``model``. The optimiser, the
            schedule and the data order start fresh (unlike ``--resume``): for fine-tuning, or to
            continue training the shipped weights on a machine without the original run. The frozen
            completion network still comes from ``completion_checkpoint``.
        batch_size: views per optimiser step and process.
        val_batch_size: views per validation batch (default ``batch_size``).
        epochs: passes over the training split.
        max_steps: stop after this many optimiser steps in total, or None. The schedule still spans
            ``epochs``, so a run stopped early and resumed is the same as one uninterrupted run.
        max_minutes: also stop (validate, save) once this run has trained for this many wall-clock
            minutes, or None: for time-boxed training on a laptop; resume to continue.
        lr: base learning rate of AdamW (the paper: 1e-4).
        finetune_lr: the base learning rate instead of ``lr`` when ``init_from`` is set (fine-tuning
            trained weights); None: ``lr / 10``. Beyond the paper: a warm restart of the shipped weights at
            the full rate first destroyed most of their precision (0.006 after one epoch) before it
            recovered. :attr:`effective_lr` is the rate a run uses.
        weight_decay: AdamW's decoupled weight decay (the paper: 5e-4).
        betas: AdamW's moment coefficients.
        schedule: the learning-rate schedule.
        clip_grad_norm: clip the global gradient L2 norm to this value (None: no clipping).
        bf16: CPU / CUDA bf16 autocast of the forward pass (needs native bf16; losses stay fp32).
        compile: run every grouped MLP (gather, linear layers, BatchNorm, ReLU, max-pool) as a
            ``torch.compile`` graph while training (:func:`pcfgrasp.models.pointnet2.set_compiled`): the
            same function with its element-wise work fused. Whether it is faster depends on the machine
            (measure with ``pcfgrasp bench train``; ``docs/measurements.md``, "Where a training step's
            time goes"); the first step compiles. Without a compiler (no C++ compiler on the CPU, no
            Triton on CUDA) the run trains eagerly and says so. Validation always runs eagerly.
        seed: seeds the network initialisation, the data order, the augmentation and dropout.
        workers: data-loader worker processes per training process (0: load in the main process).
        shard_group: the training order shuffles shards, then views within groups of this many
            consecutive shards, so a worker reads few shards at a time (1: shard by shard).
        augment: the augmentation.
        label_radius: grasp stage: positive-label radius, metres (the paper: 2 mm).
        label_table_free: grasp stage: train and validate only on the label grasps whose open hand and
            10 cm approach stay above the scene's table (:func:`pcfgrasp.data.table.table_free_grasps`).
            The labels are verified on the free-floating object (as ACRONYM's), and on the generated data
            most of them are impossible once the object rests on the table (the share:
            ``docs/measurements.md``, section "Data generation"); Contact-GraspNet likewise trains only on
            the grasps that are free of its table-top scenes. The paper's code (single objects, no table)
            keeps all of them.
        loss: grasp stage: loss weights and options.
        metrics: grasp stage: validation metric settings.
        val_every: validate every this many epochs (always also at the end of the run).
        val_every_steps: also validate (and save ``last``) every this many steps (0: off); an epoch of
            data v2 is hours of CPU steps, so the curves and the ``best`` checkpoint need this.
        val_max_batches: validate on at most this many batches per process (None: the whole split).
        best_metric: validation result that selects the ``best`` checkpoint (default
            ``chamfer_l1`` for completion, ``loss_total`` for grasp).
        best_mode: ``"min"`` or ``"max"`` (default: that of the default metric; ``max`` for
            ``precision`` / ``coverage``).
        log_every: write a training log row every this many steps.
        checkpoint_every: also save the ``last`` checkpoint every this many steps (0: only at the end
            of each epoch and of the run).
        tensorboard: also log to TensorBoard (when the ``tensorboard`` package is installed).
        progress: show a progress bar (tqdm) on the main process.
        plot: write ``curves.png`` at the end.
        stop_on_signal: while :meth:`~pcfgrasp.training.trainer.Trainer.run` trains (in the main
            thread), the first SIGTERM or SIGINT (Ctrl-C; a cluster's pre-emption or time limit) stops
            the run after the current step and saves ``last`` without a final validation, so that it
            finishes within a batch scheduler's grace period; ``--resume`` continues it as if it had
            not stopped. A second signal aborts at once. False: leave the process's signal handlers alone.
    """

    stage: str
    model: GraspNetConfig | CompletionConfig
    name: str = "run"
    data: str | None = None
    out: str | None = None
    completion_checkpoint: str | None = None
    init_from: str | None = None
    batch_size: int = 8
    val_batch_size: int | None = None
    epochs: int = 100
    max_steps: int | None = None
    max_minutes: float | None = None
    lr: float = 1e-4
    finetune_lr: float | None = None
    weight_decay: float = 5e-4
    betas: tuple[float, float] = (0.9, 0.999)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    clip_grad_norm: float | None = 5.0
    bf16: bool = False
    compile: bool = False
    seed: int = 0
    workers: int = 2
    shard_group: int = 4
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    label_radius: float = DEFAULT_LABEL_RADIUS
    label_table_free: bool = True
    loss: LossConfig = field(default_factory=LossConfig)
    metrics: MetricConfig = field(default_factory=MetricConfig)
    val_every: int = 1
    val_every_steps: int = 0
    val_max_batches: int | None = None
    best_metric: str | None = None
    best_mode: str | None = None
    log_every: int = 10
    checkpoint_every: int = 0
    tensorboard: bool = True
    progress: bool = True
    plot: bool = True
    stop_on_signal: bool = True

    def __post_init__(self) -> None:
        check_choice(self.stage, "stage", STAGES)
        model = self.model
        if isinstance(model, dict):
            model = model_from_dict(self.stage, model)
            _set(self, "model", model)
        want = CompletionConfig if self.stage == "completion" else GraspNetConfig
        if not isinstance(model, want):
            raise ValueError(
                f"model: the {self.stage} stage needs a {want.__name__}, got {type(model).__name__}"
            )
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        _set(self, "data", _opt_str(self.data, "data"))
        _set(self, "out", _opt_str(self.out, "out"))
        _set(self, "completion_checkpoint", _opt_str(self.completion_checkpoint, "completion_checkpoint"))
        if self.stage == "completion" and self.completion_checkpoint is not None:
            raise ValueError("completion_checkpoint: only valid for the grasp stage")
        _set(self, "init_from", _opt_str(self.init_from, "init_from"))
        check_int(self.batch_size, "batch_size")
        _opt_pos_int(self.val_batch_size, "val_batch_size")
        check_int(self.epochs, "epochs")
        _opt_pos_int(self.max_steps, "max_steps")
        if self.max_minutes is not None and not (
            isinstance(self.max_minutes, int | float) and not isinstance(self.max_minutes, bool)
            and self.max_minutes > 0
        ):
            raise ValueError(f"max_minutes: expected a positive number of minutes, got {self.max_minutes!r}")
        _set(self, "lr", _float(self.lr, "lr", lo=0.0, lo_open=True))
        if self.finetune_lr is not None:
            _set(self, "finetune_lr", _float(self.finetune_lr, "finetune_lr", lo=0.0, lo_open=True))
        _set(self, "weight_decay", _float(self.weight_decay, "weight_decay", lo=0.0))
        try:
            betas = tuple(self.betas)
        except TypeError as exc:
            raise ValueError(f"betas: expected two numbers in [0, 1), got {self.betas!r}") from exc
        if len(betas) != 2:
            raise ValueError(f"betas: expected two numbers in [0, 1), got {self.betas!r}")
        _set(self, "betas", tuple(_float(b, "betas", lo=0.0, hi=1.0, hi_open=True) for b in betas))
        for name, kind in (
            ("schedule", ScheduleConfig),
            ("augment", AugmentConfig),
            ("metrics", MetricConfig),
        ):
            value = getattr(self, name)
            if isinstance(value, dict):
                value = kind(**_check_keys(kind, value, name))
                _set(self, name, value)
            if not isinstance(value, kind):
                raise ValueError(
                    f"{name}: expected a {kind.__name__} or a mapping, got {type(value).__name__}"
                )
        if isinstance(self.loss, dict):
            _set(self, "loss", LossConfig.from_dict(self.loss))
        if not isinstance(self.loss, LossConfig):
            raise ValueError(f"loss: expected a LossConfig or a mapping, got {type(self.loss).__name__}")
        if self.clip_grad_norm is not None:
            _set(self, "clip_grad_norm", _float(self.clip_grad_norm, "clip_grad_norm", lo=0.0, lo_open=True))
        _bool(self.bf16, "bf16")
        _bool(self.compile, "compile")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {self.seed!r}")
        check_int(self.workers, "workers", 0)
        check_int(self.shard_group, "shard_group")
        _set(self, "label_radius", _float(self.label_radius, "label_radius", lo=0.0, lo_open=True))
        _bool(self.label_table_free, "label_table_free")
        check_int(self.val_every, "val_every")
        check_int(self.val_every_steps, "val_every_steps", 0)
        _opt_pos_int(self.val_max_batches, "val_max_batches")
        default_metric, default_mode = DEFAULT_BEST[self.stage]
        metric = default_metric if self.best_metric is None else self.best_metric
        if not isinstance(metric, str) or not metric:
            raise ValueError(f"best_metric: expected a metric name, got {self.best_metric!r}")
        valid = completion_metric_names() if self.stage == "completion" else grasp_metric_names()
        if metric not in valid:
            raise ValueError(
                f"best_metric: expected one of {', '.join(valid)} for the {self.stage} stage, got {metric!r}"
            )
        _set(self, "best_metric", metric)
        if self.best_mode is None:
            mode = "max" if metric in ("precision", "coverage", "width_accuracy") else default_mode
            _set(self, "best_mode", mode)
        check_choice(self.best_mode, "best_mode", _MODES)
        check_int(self.log_every, "log_every")
        check_int(self.checkpoint_every, "checkpoint_every", 0)
        for name in ("tensorboard", "progress", "plot", "stop_on_signal"):
            _bool(getattr(self, name), name)

    # ------------------------------------------------------------------------------------ derived

    @property
    def out_dir(self) -> Path:
        """The run directory (``out`` or ``runs/<name>``)."""
        return Path(self.out) if self.out is not None else Path("runs") / self.name

    @property
    def eval_batch_size(self) -> int:
        """The validation batch size."""
        return self.val_batch_size or self.batch_size

    @property
    def effective_lr(self) -> float:
        """The base learning rate of the run: ``finetune_lr`` (default ``lr / 10``) with ``init_from``."""
        if self.init_from is None:
            return self.lr
        return self.finetune_lr if self.finetune_lr is not None else self.lr / 10.0

    def replace(self, **changes: Any) -> TrainConfig:
        """A validated copy with some fields changed (``dataclasses.replace``).

        A new ``best_metric`` without a ``best_mode`` gets that metric's own mode (``max`` for precision,
        coverage and width_accuracy), not the mode the old metric had.
        """
        if "best_metric" in changes and "best_mode" not in changes:
            changes = {**changes, "best_mode": None}
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """Plain types only; the network config is written in full (no preset shorthand)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (GraspNetConfig, CompletionConfig, LossConfig)):
                value = value.to_dict()
            elif dataclasses.is_dataclass(value) and not isinstance(value, type):
                value = dataclasses.asdict(value)
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build and validate from :meth:`to_dict` output (or a hand-written YAML mapping)."""
        data = _check_keys(cls, data, "config")
        for key in ("stage", "model"):
            if key not in data:
                raise ValueError(f"{key}: missing from the training config")
        return cls(**data)

    def to_yaml(self) -> str:
        """YAML text of :meth:`to_dict`."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str) -> TrainConfig:
        """Inverse of :meth:`to_yaml` (``yaml.safe_load``: no arbitrary objects)."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"config: not valid YAML ({' '.join(str(exc).split())})") from exc
        return cls.from_dict(data)

    def save(self, path: str | Path) -> Path:
        """Write the YAML to ``path`` (atomically: temporary file, then ``os.replace``)."""
        from pcfgrasp.training.checkpoint import atomic_write_text

        return atomic_write_text(path, self.to_yaml())

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        """Read a YAML config written by :meth:`save` or by hand."""
        return cls.from_yaml(Path(path).read_text())


def completion_metric_names() -> tuple[str, ...]:
    """Validation result names of the completion stage."""
    return ("chamfer_l1",)


def grasp_metric_names() -> tuple[str, ...]:
    """Validation result names of the grasp stage (``loss_*`` for every loss term, and the metrics)."""
    from pcfgrasp.training.losses import LOSS_NAMES

    return (
        *(f"loss_{n}" for n in (*LOSS_NAMES, "total")),
        "precision",
        "coverage",
        "width_accuracy",
        "width_mae_mm",
    )


def model_from_dict(stage: str, data: dict[str, Any]) -> GraspNetConfig | CompletionConfig:
    """The network config of a ``model:`` mapping (full form or ``preset`` shorthand, module docstring)."""
    try:
        return _model_from_dict(stage, data)
    except ValueError as exc:
        text = str(exc)
        raise ValueError(text if text.startswith("model") else f"model: {text}") from exc


def _model_from_dict(stage: str, data: dict[str, Any]) -> GraspNetConfig | CompletionConfig:
    if not isinstance(data, dict):
        raise ValueError(f"model: expected a mapping, got {type(data).__name__}")
    data = dict(data)
    preset = data.pop("preset", None)
    if stage == "completion":
        if preset is None:
            return CompletionConfig.from_dict(data)
        check_choice(preset, "model.preset", ("compact", "paper"))
        names = {f.name for f in dataclasses.fields(CompletionConfig)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"model: unknown field(s) {', '.join(unknown)} for CompletionConfig")
        base = CompletionConfig(backend=data.pop("backend", "pcn"))
        if preset == "compact":
            base = base.halved()
        return dataclasses.replace(base, **data) if data else base
    if preset is None:
        return GraspNetConfig.from_dict(data)
    check_choice(preset, "model.preset", ("compact", "paper"))
    names = {f.name for f in dataclasses.fields(GraspNetConfig)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"model: unknown field(s) {', '.join(unknown)} for GraspNetConfig")
    variant = data.pop("variant", "pcf")
    base = GraspNetConfig.preset(preset, variant)
    for name, value in list(data.items()):  # a mapping for a nested config changes only the fields it names
        nested = getattr(base, name)
        if isinstance(value, dict) and dataclasses.is_dataclass(nested):
            fields = {f.name for f in dataclasses.fields(nested)}
            unknown = sorted(set(value) - fields)
            if unknown:
                raise ValueError(
                    f"model.{name}: unknown field(s) {', '.join(unknown)} for {type(nested).__name__}"
                )
            data[name] = dataclasses.replace(nested, **value)
    return dataclasses.replace(base, **data) if data else base


# ------------------------------------------------------------------------------------ packaged configs


def _config_dir() -> Any:
    return resources.files("pcfgrasp").joinpath("configs")


def packaged_config_names() -> list[str]:
    """Names of the configs shipped in the package (``compact_pcf``, ``completion_compact``, ...)."""
    d = _config_dir()
    try:
        return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".yaml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def load_train_config(spec: str | Path) -> TrainConfig:
    """A training config from a YAML file path or a packaged config name.

    Args:
        spec: a path to a ``.yaml`` file, or the name of a packaged config (with or without
            ``.yaml``), see :func:`packaged_config_names`.

    Returns:
        The validated config; a packaged config without a ``name`` gets its file name.
    """
    path = Path(spec)
    if path.is_file():
        text, name = path.read_text(), path.stem
    else:
        key = str(spec)
        key = key[:-5] if key.endswith(".yaml") else key
        entry = _config_dir().joinpath(f"{key}.yaml")
        if "/" in key or not entry.is_file():
            names = ", ".join(packaged_config_names()) or "none"
            raise ValueError(f"config: {spec!s} is neither a YAML file nor a packaged config ({names})")
        text, name = entry.read_text(), key
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"config: {spec!s} is not valid YAML ({' '.join(str(exc).split())})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"config: {spec!s} does not hold a mapping")
    data.setdefault("name", name)
    return TrainConfig.from_dict(data)
