"""Typed, validated network configurations, serialisable to and from dicts, JSON and YAML.

Every number defaults to METHOD.md sections 1-2 (the paper plus the authors' code), i.e. the ``paper``
size. :meth:`GraspNetConfig.preset` also builds the ``compact`` size (every width and neighbourhood
size halved, point counts kept), the default for training on a CPU.

The configs are frozen dataclasses: derive variants with :func:`dataclasses.replace` or
:meth:`GraspNetConfig.preset` keyword overrides. ``to_dict()`` gives plain JSON/YAML types (lists for
tuples), ``from_dict()`` validates and rejects unknown keys, and every checkpoint stores its config
(:mod:`pcfgrasp.models.build`). Invalid values raise :class:`ValueError` naming the field.

Frames and units: every length is metres; the networks work in the mean-centred camera frame of the
1024 farthest-point-sampled object points.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from pcfgrasp.ops.grasp_frame import closing_bins
from pcfgrasp.validation import check_choice, check_int

#: The variants of the grasp network (the paper's Table III).
VARIANTS: tuple[str, ...] = ("pcf", "pointnet", "on_completion")
#: The two completion backends: PCN (the method) and a FoldingNet-style decoder (the paper's "PC r/b FDNet").
COMPLETION_BACKENDS: tuple[str, ...] = ("pcn", "foldingnet")
#: The size presets. ``custom`` labels a config whose numbers were changed by hand.
SIZES: tuple[str, ...] = ("paper", "compact", "custom")
#: The size :meth:`GraspNetConfig.preset` builds when none is named: the one that trains on a CPU.
DEFAULT_SIZE: str = "compact"
#: Orders of the PCF-Layer's 2048 support points (:attr:`PCFLayerConfig.support_order`).
SUPPORT_ORDERS: tuple[str, ...] = ("completion_first", "original_first", "interleaved")
#: Farthest point sampling implementations of :func:`pcfgrasp.ops.farthest_point_sample`.
FPS_MODES: tuple[str, ...] = ("exact", "fast")
#: Sources of the width-bin logits (:attr:`GraspNetConfig.width_head`).
WIDTH_HEADS: tuple[str, ...] = ("features", "local")

T = TypeVar("T")


# ----------------------------------------------------------------------------------------------- checks


def _int_tuple(value: Any, name: str, *, allow_empty: bool = False) -> tuple[int, ...]:
    try:
        out = tuple(value)
    except TypeError as exc:
        raise ValueError(f"{name}: expected a sequence of positive integers, got {value!r}") from exc
    if not out and not allow_empty:
        raise ValueError(f"{name}: expected at least one value")
    for v in out:
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"{name}: expected positive integers, got {value!r}")
    return out


def _float_tuple(value: Any, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a sequence of positive numbers, got {value!r}") from exc
    if not out:
        raise ValueError(f"{name}: expected at least one value")
    if any(not math.isfinite(v) or v <= 0 for v in out):
        raise ValueError(f"{name}: expected positive finite numbers, got {value!r}")
    return out


def _nested_int_tuple(value: Any, name: str) -> tuple[tuple[int, ...], ...]:
    try:
        rows = tuple(value)
    except TypeError as exc:
        raise ValueError(f"{name}: expected a sequence of width lists, got {value!r}") from exc
    if not rows:
        raise ValueError(f"{name}: expected at least one width list")
    return tuple(_int_tuple(r, f"{name}[{i}]") for i, r in enumerate(rows))


def _prob(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number in [0, 1), got {value!r}") from exc
    if not 0.0 <= v < 1.0:
        raise ValueError(f"{name}: expected a drop probability in [0, 1), got {value!r}")
    return v


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _halve(widths: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(max(1, w // 2) for w in widths)


# ------------------------------------------------------------------------------------------ the configs


class _Serialisable:
    """Dict / JSON / YAML round trip shared by the configs."""

    def to_dict(self) -> dict[str, Any]:
        """Plain Python types only (nested dicts, lists, numbers, strings, None)."""
        return _to_plain(self)

    @classmethod
    def from_dict(cls: type[T], data: dict[str, Any]) -> T:
        """Build and validate a config from :meth:`to_dict` output; unknown keys raise ValueError."""
        return _from_plain(cls, data, cls.__name__)

    def to_json(self, indent: int | None = 2) -> str:
        """JSON text of :meth:`to_dict`."""
        return json.dumps(self.to_dict(), indent=indent, sort_keys=False)

    @classmethod
    def from_json(cls: type[T], text: str) -> T:
        """Inverse of :meth:`to_json`."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"text: not valid JSON ({exc})") from exc
        return cls.from_dict(data)  # type: ignore[attr-defined]

    def to_yaml(self) -> str:
        """YAML text of :meth:`to_dict`."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls: type[T], text: str) -> T:
        """Inverse of :meth:`to_yaml` (``yaml.safe_load``: no arbitrary objects)."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"text: not valid YAML ({exc})") from exc
        return cls.from_dict(data)  # type: ignore[attr-defined]

    def save(self, path: str | Path) -> Path:
        """Write the config to ``path`` (``.yaml``/``.yml`` as YAML, anything else as JSON)."""
        path = Path(path)
        text = self.to_yaml() if path.suffix.lower() in (".yaml", ".yml") else self.to_json()
        path.write_text(text)
        return path

    @classmethod
    def load(cls: type[T], path: str | Path) -> T:
        """Read a config written by :meth:`save`."""
        path = Path(path)
        text = path.read_text()
        if path.suffix.lower() in (".yaml", ".yml"):
            return cls.from_yaml(text)  # type: ignore[attr-defined]
        return cls.from_json(text)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class CompletionConfig(_Serialisable):
    """The frozen point-completion network (METHOD.md section 2).

    Attributes:
        backend: ``"pcn"`` (PCN coarse decoder, the method) or ``"foldingnet"`` (a FoldingNet-style
            decoder folding a 2-D grid with the global code: the paper's completion ablation).
        num_coarse: number of completed points (1024), output (B, num_coarse, 3), same frame as the input.
        encoder1: widths of the first shared point MLP (3 -> 128 -> 256); BN + ReLU between layers, none
            after the last (as PCN).
        encoder2: widths of the second shared MLP applied to [point feature, tiled global max]
            (512 -> 512 -> 1024); its global max is the code (``encoder2[-1]`` = 1024 values).
        decoder: hidden widths of the PCN fully connected decoder (1024, 1024; ReLU, no BN), followed by
            a linear layer to ``3 * num_coarse``.
        folding: hidden widths of each of the two FoldingNet folds (512, 512; ReLU), each followed by a
            linear layer to 3. Only used by the ``foldingnet`` backend.
        grid_half_extent: the 2-D folding grid spans [-e, e]^2 (metres, about an object's half size).
    """

    backend: str = "pcn"
    num_coarse: int = 1024
    encoder1: tuple[int, ...] = (128, 256)
    encoder2: tuple[int, ...] = (512, 1024)
    decoder: tuple[int, ...] = (1024, 1024)
    folding: tuple[int, ...] = (512, 512)
    grid_half_extent: float = 0.1

    def __post_init__(self) -> None:
        check_choice(self.backend, "backend", COMPLETION_BACKENDS)
        check_int(self.num_coarse, "num_coarse")
        _set(self, "encoder1", _int_tuple(self.encoder1, "encoder1"))
        _set(self, "encoder2", _int_tuple(self.encoder2, "encoder2"))
        _set(self, "decoder", _int_tuple(self.decoder, "decoder", allow_empty=True))
        _set(self, "folding", _int_tuple(self.folding, "folding", allow_empty=True))
        ext = float(self.grid_half_extent)
        if not math.isfinite(ext) or ext <= 0:
            raise ValueError(f"grid_half_extent: expected a positive number, got {self.grid_half_extent!r}")
        _set(self, "grid_half_extent", ext)

    @property
    def code_size(self) -> int:
        """Length of the global shape code (``encoder2[-1]``)."""
        return self.encoder2[-1]

    def halved(self) -> CompletionConfig:
        """The ``compact`` version: every width halved, ``num_coarse`` kept."""
        return dataclasses.replace(
            self,
            encoder1=_halve(self.encoder1),
            encoder2=_halve(self.encoder2),
            decoder=_halve(self.decoder),
            folding=_halve(self.folding),
        )


@dataclass(frozen=True)
class PCFLayerConfig(_Serialisable):
    """Multi-scale grouping of the first layer: the PCF-Layer (METHOD.md section 1.5).

    For every query point (the original points; no FPS) each scale ball-queries the support points
    (completion + original for the PCF-Layer), takes neighbour xyz relative to the query, runs a shared
    MLP (Linear + BatchNorm + ReLU per layer) and max-pools over the neighbours; the scales' outputs are
    concatenated (64 + 128 + 128 = 320 channels). The ``pointnet`` and ``on_completion`` variants use the
    same numbers for their PointNet++ MSG first layer.

    Attributes:
        radii: ball radii, metres (0.04, 0.08, 0.16).
        nsamples: at most this many neighbours per ball (64, 64, 128).
        mlps: per-scale widths. The authors' code uses (64, 96, 128) for the last scale where the paper's
            text says (64, 64, 128); both give 320 channels. We follow the code (METHOD.md 1.5).
        support_order: order of the concatenated support set. The ball query keeps the first
            ``nsample`` neighbours in index order, so this decides which points the layer sees:
            ``"completion_first"`` is the authors' ``cat((coarse, points))``, and with it the balls' first
            ``nsample`` hits are nearly all completion points (97.5 / 99.8 / 100 % at the three radii on v2's
            val views, where the balls hold 45-51 % completion points), so the observed points enter the
            layer only as the ball centres; ``"original_first"`` is the reverse (0 %).
            ``"interleaved"`` (beyond the paper and the authors' code) merges the two sets by their
            relative position in each (completion and original points alternate when both have the
            same count), so every ball keeps both in about the proportion it holds them (47.5 / 52.0 /
            51.2 %): the layer sees the observed surface and the completed shape. (Measured:
            ``docs/measurements.md``, "The PCF-Layer's support order".)
    """

    radii: tuple[float, ...] = (0.04, 0.08, 0.16)
    nsamples: tuple[int, ...] = (64, 64, 128)
    mlps: tuple[tuple[int, ...], ...] = ((32, 32, 64), (64, 64, 128), (64, 96, 128))
    support_order: str = "completion_first"

    def __post_init__(self) -> None:
        _set(self, "radii", _float_tuple(self.radii, "radii"))
        _set(self, "nsamples", _int_tuple(self.nsamples, "nsamples"))
        _set(self, "mlps", _nested_int_tuple(self.mlps, "mlps"))
        if not len(self.radii) == len(self.nsamples) == len(self.mlps):
            raise ValueError(
                f"radii, nsamples, mlps: expected one entry per scale, got {len(self.radii)}, "
                f"{len(self.nsamples)} and {len(self.mlps)}"
            )
        check_choice(self.support_order, "support_order", SUPPORT_ORDERS)

    @property
    def out_channels(self) -> int:
        """Feature size per query point (sum of the scales' last widths; 320)."""
        return sum(m[-1] for m in self.mlps)

    def halved(self) -> PCFLayerConfig:
        """The ``compact`` version: widths and nsamples halved, radii kept."""
        return dataclasses.replace(
            self, nsamples=_halve(self.nsamples), mlps=tuple(_halve(m) for m in self.mlps)
        )


@dataclass(frozen=True)
class SetAbstractionConfig(_Serialisable):
    """A PointNet++ multi-scale-grouping set abstraction: FPS ``npoint`` centres, then as PCFLayerConfig.

    Attributes:
        npoint: number of FPS centres.
        radii: ball radii, metres.
        nsamples: neighbours per ball.
        mlps: per-scale shared MLP widths (the input is [relative xyz, input features]).
    """

    npoint: int = 512
    radii: tuple[float, ...] = (0.04, 0.08, 0.16)
    nsamples: tuple[int, ...] = (64, 64, 128)
    mlps: tuple[tuple[int, ...], ...] = ((64, 64, 128), (128, 128, 256), (128, 128, 256))

    def __post_init__(self) -> None:
        check_int(self.npoint, "npoint")
        _set(self, "radii", _float_tuple(self.radii, "radii"))
        _set(self, "nsamples", _int_tuple(self.nsamples, "nsamples"))
        _set(self, "mlps", _nested_int_tuple(self.mlps, "mlps"))
        if not len(self.radii) == len(self.nsamples) == len(self.mlps):
            raise ValueError(
                f"radii, nsamples, mlps: expected one entry per scale, got {len(self.radii)}, "
                f"{len(self.nsamples)} and {len(self.mlps)}"
            )

    @property
    def out_channels(self) -> int:
        """Feature size per centre (sum of the scales' last widths)."""
        return sum(m[-1] for m in self.mlps)

    def halved(self) -> SetAbstractionConfig:
        """The ``compact`` version: widths and nsamples halved, npoint and radii kept."""
        return dataclasses.replace(
            self, nsamples=_halve(self.nsamples), mlps=tuple(_halve(m) for m in self.mlps)
        )


def _sa2() -> SetAbstractionConfig:
    return SetAbstractionConfig(npoint=512, radii=(0.04, 0.08, 0.16))


def _sa3() -> SetAbstractionConfig:
    return SetAbstractionConfig(npoint=128, radii=(0.08, 0.16, 0.32))


@dataclass(frozen=True)
class GraspNetConfig(_Serialisable):
    """The grasp network: first layer -> SA2 -> SA3 -> SA4 -> FP3 -> FP2 -> FP1 -> four heads.

    The field defaults are the ``paper`` size (METHOD.md 1.5-1.6). Build presets with
    :meth:`preset` (``compact`` is the CPU-trainable default size).

    Attributes:
        variant: ``"pcf"`` (the method: PCF-Layer over completion + original points),
            ``"pointnet"`` (the paper's "Baseline" / "w/o PCF": a PointNet++ MSG layer over the original
            points, no completion network at all) or ``"on_completion"`` ("b/o completion": the grasp
            network runs on the 1024 completion points, which become the grasp contacts).
        size: ``"paper"``, ``"compact"`` or ``"custom"``; a label only (the numbers are the fields).
        num_points: input points per object (1024, the FPS sample size). The network itself accepts
            any ``N >= sa2.npoint`` points; this field documents what it was trained with.
        completion: the frozen completion network (ignored by ``pointnet``).
        first_layer: the PCF-Layer (or the MSG layer replacing it) numbers.
        sa2, sa3: the multi-scale set abstractions (FPS 512 and 128 centres).
        sa4: widths of the group-all set abstraction (256, 512, 1024).
        fp3, fp2, fp1: feature propagation widths ((256, 256), (256, 128), (128, 128, 128)).
        head_width: hidden width of each head (128).
        direction_dropout: drop probability in the baseline and approach heads. Contact-GraspNet's
            keep-probability 0.7 means ``Dropout(p=0.3)``; the authors' ``nn.Dropout(0.7)`` (p = 0.7) is a
            bug we do not copy (METHOD.md section 5).
        score_dropout: drop probability in the score head (keep 0.5 -> p = 0.5).
        width_dropout: drop probability in the width head (Contact-GraspNet has none: 0).
        width_head: where the width-bin logits come from: ``"features"`` (the paper's and
            Contact-GraspNet's head on the per-point features) or ``"local"`` (beyond the paper:
            :class:`~pcfgrasp.models.grasp_net.LocalWidthHead`, an MLP over the counts of the observed and
            completion points in a grid in each grasp's own frame,
            :func:`pcfgrasp.ops.grasp_frame.grasp_frame_occupancy`; why: ``docs/measurements.md``,
            section "Width head"). The ``"features"`` head is kept either way.
        local_width_hidden: hidden width of the two layers of the ``"local"`` width head.
        local_width_closing_step: length of the ``"local"`` head's grid cells along the closing axis,
            metres; it must divide the grid's 12 cm (1 cm, the default, for every head fitted before
            2026-12-25; a finer step resolves widths below the 8 mm width bins).
        local_width_points: in eval mode the ``"local"`` head predicts the widths of this many
            highest-scored points (the grasps a planner tries) and the ``"features"`` head those of the
            rest, because the grid costs a pass over every (grasp, point) pair; 0 = every point (as in
            training mode, where it always covers every point).
        fps_mode: ``"exact"`` or ``"fast"`` farthest point sampling in SA2 / SA3.
        pregroup: run each grouped MLP's first layer before grouping (``W(p_j - p_i) = Wp_j - Wp_i``): the
            same function, less work; :func:`pcfgrasp.models.fast.prepare_for_inference` always turns it
            on. Also valid in training (BatchNorm follows the linear layer either way).
        completion_checkpoint: optional path of a trained completion checkpoint, loaded by
            :func:`pcfgrasp.models.build.build_model` into a new grasp network. Ignored when loading a
            grasp-network checkpoint (which contains the completion weights).
    """

    variant: str = "pcf"
    size: str = "paper"
    num_points: int = 1024
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    first_layer: PCFLayerConfig = field(default_factory=PCFLayerConfig)
    sa2: SetAbstractionConfig = field(default_factory=_sa2)
    sa3: SetAbstractionConfig = field(default_factory=_sa3)
    sa4: tuple[int, ...] = (256, 512, 1024)
    fp3: tuple[int, ...] = (256, 256)
    fp2: tuple[int, ...] = (256, 128)
    fp1: tuple[int, ...] = (128, 128, 128)
    head_width: int = 128
    direction_dropout: float = 0.3
    score_dropout: float = 0.5
    width_dropout: float = 0.0
    width_head: str = "features"
    local_width_hidden: int = 256
    local_width_closing_step: float = 0.01
    local_width_points: int = 512
    fps_mode: str = "exact"
    pregroup: bool = True
    completion_checkpoint: str | None = None

    def __post_init__(self) -> None:
        check_choice(self.variant, "variant", VARIANTS)
        check_choice(self.size, "size", SIZES)
        check_int(self.num_points, "num_points")
        for name, kind in (
            ("completion", CompletionConfig),
            ("first_layer", PCFLayerConfig),
            ("sa2", SetAbstractionConfig),
            ("sa3", SetAbstractionConfig),
        ):
            value = getattr(self, name)
            if isinstance(value, dict):
                value = _from_plain(kind, value, name)
                _set(self, name, value)
            if not isinstance(value, kind):
                raise ValueError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
        for name in ("sa4", "fp3", "fp2", "fp1"):
            _set(self, name, _int_tuple(getattr(self, name), name))
        check_int(self.head_width, "head_width")
        for name in ("direction_dropout", "score_dropout", "width_dropout"):
            _set(self, name, _prob(getattr(self, name), name))
        check_choice(self.width_head, "width_head", WIDTH_HEADS)
        check_int(self.local_width_hidden, "local_width_hidden")
        closing_bins(self.local_width_closing_step, "local_width_closing_step")  # divides the grid
        check_int(self.local_width_points, "local_width_points", minimum=0)
        check_choice(self.fps_mode, "fps_mode", FPS_MODES)
        if not isinstance(self.pregroup, bool):
            raise ValueError(f"pregroup: expected a bool, got {self.pregroup!r}")
        if self.completion_checkpoint is not None and not isinstance(self.completion_checkpoint, str):
            raise ValueError(f"completion_checkpoint: expected a path string or None, got "
                             f"{self.completion_checkpoint!r}")
        if self.sa2.npoint > self.num_points:
            raise ValueError(f"sa2: npoint {self.sa2.npoint} exceeds num_points {self.num_points}")
        if self.sa3.npoint > self.sa2.npoint:
            raise ValueError(f"sa3: npoint {self.sa3.npoint} exceeds sa2.npoint {self.sa2.npoint}")
        if self.variant == "on_completion" and self.sa2.npoint > self.completion.num_coarse:
            raise ValueError(
                f"sa2: npoint {self.sa2.npoint} exceeds completion.num_coarse {self.completion.num_coarse}"
            )

    @property
    def uses_completion(self) -> bool:
        """Whether the variant runs the completion network (all but ``pointnet``)."""
        return self.variant != "pointnet"

    @classmethod
    def preset(cls, size: str = DEFAULT_SIZE, variant: str = "pcf", **overrides: Any) -> GraspNetConfig:
        """A config of a named size.

        Args:
            size: ``"paper"`` (every width and nsample as METHOD.md) or ``"compact"`` (widths and
                nsamples halved, point counts and radii kept; about 2.8 M parameters with the PCN).
            variant: see :attr:`variant`.
            **overrides: further fields to replace (e.g. ``completion=CompletionConfig(...)``).
        """
        check_choice(size, "size", ("paper", "compact"))
        cfg = cls(variant=variant, size="paper")
        if size == "compact":
            cfg = dataclasses.replace(
                cfg,
                size="compact",
                completion=cfg.completion.halved(),
                first_layer=cfg.first_layer.halved(),
                sa2=cfg.sa2.halved(),
                sa3=cfg.sa3.halved(),
                sa4=_halve(cfg.sa4),
                fp3=_halve(cfg.fp3),
                fp2=_halve(cfg.fp2),
                fp1=_halve(cfg.fp1),
                head_width=max(1, cfg.head_width // 2),
            )
        if overrides:
            cfg = dataclasses.replace(cfg, **overrides)
        return cfg

    @classmethod
    def paper(cls, variant: str = "pcf", **overrides: Any) -> GraspNetConfig:
        """Shorthand for ``preset("paper", variant, **overrides)``."""
        return cls.preset("paper", variant, **overrides)

    @classmethod
    def compact(cls, variant: str = "pcf", **overrides: Any) -> GraspNetConfig:
        """Shorthand for ``preset("compact", variant, **overrides)``."""
        return cls.preset("compact", variant, **overrides)


# ------------------------------------------------------------------------------------ (de)serialisation


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [_to_plain(v) for v in obj]
    return obj




def _from_plain(cls: type[T], data: Any, where: str) -> T:
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(map(str, unknown))} for {cls.__name__}")
    kwargs = dict(data)
    nested = {"completion": CompletionConfig, "first_layer": PCFLayerConfig,
              "sa2": SetAbstractionConfig, "sa3": SetAbstractionConfig}
    if cls is GraspNetConfig:
        for key, kind in nested.items():
            if key in kwargs:
                kwargs[key] = _from_plain(kind, kwargs[key], f"{where}.{key}")
    try:
        return cls(**kwargs)
    except TypeError as exc:  # pragma: no cover - guarded by the unknown-key check
        raise ValueError(f"{where}: {exc}") from exc


def config_from_dict(data: dict[str, Any]) -> CompletionConfig | GraspNetConfig:
    """Rebuild a network config from ``{"kind": ..., "config": {...}}`` as stored in checkpoints."""
    if not isinstance(data, dict) or "kind" not in data or "config" not in data:
        raise ValueError("data: expected a mapping with 'kind' and 'config'")
    kind = data["kind"]
    if kind == "grasp_net":
        return GraspNetConfig.from_dict(data["config"])
    if kind == "completion":
        return CompletionConfig.from_dict(data["config"])
    raise ValueError(f"data: unknown network kind {kind!r} (expected 'grasp_net' or 'completion')")


def config_to_dict(config: CompletionConfig | GraspNetConfig) -> dict[str, Any]:
    """Inverse of :func:`config_from_dict`."""
    if isinstance(config, GraspNetConfig):
        return {"kind": "grasp_net", "config": config.to_dict()}
    if isinstance(config, CompletionConfig):
        return {"kind": "completion", "config": config.to_dict()}
    raise ValueError(f"config: expected a GraspNetConfig or CompletionConfig, got {type(config).__name__}")
