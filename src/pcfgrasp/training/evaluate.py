"""Offline evaluation of trained grasp networks on a data split, per object category.

Training validates on the ``val`` split with one precision and one coverage number. Comparing variants
the way the paper does (seen vs. unseen categories, METHOD.md section 4) needs the ``test`` split, whose
categories are the paper's ten test categories (apple, banana, bear, bowl and mouse never appear in
training), broken down per category. :func:`evaluate_grasp_network` runs a network on every
``view_stride``-th view of a split and returns, per category:

- ``precision@k`` for each ``k`` in ``top_k``: the share of each view's ``k`` highest-scored predicted
  grasps within ``max_distance`` and ``max_angle_deg`` of a successful label grasp of the view
  (:func:`pcfgrasp.training.metrics.grasp_precision`; ``precision@1`` is the grasp a planner would try
  first, before its collision and reachability filters);
- ``coverage@t`` for each ``t`` in ``score_thresholds``: the share of the label grasps matched by a
  prediction scoring above ``t`` (:func:`pcfgrasp.training.metrics.grasp_coverage`);
- ``width_accuracy``: the share of the positive network points (within ``label_radius`` of a label
  contact, as in training) whose argmax width bin is their label bin, and ``width_mae_mm``, the mean
  absolute error between the argmax bin's width and the label width in millimetres
  (:func:`pcfgrasp.training.metrics.width_bin_counts`); ``width_consistency``, from the labels alone: the
  share of those points whose label bin is the most common bin of all the label contacts within the radius
  (:func:`pcfgrasp.training.metrics.width_label_consistency`, an estimate of the width accuracy a network
  can reach when it cannot tell apart contacts closer than the radius); ``width_accuracy_aligned``, the
  width accuracy over the positive points whose predicted closing axis lies within ``max_angle_deg`` of
  their label's (the ``width_aligned_share`` of them), i.e. of the grasps the network proposes;
- ``views``, ``label_grasps`` and ``width_points`` (the counts behind them).

:func:`evaluate_completion_network` does the same for a completion network: ``chamfer_l1_mm``, the mean L1
Chamfer distance (PCN's CD-L1, as in training) between the completed points and the view's completion
target, millimetres, and ``views``.

Within a category the rates are micro averages (total hits over total counts); the ``unseen``, ``seen``
and ``all`` groups are the *means over their categories* (each category weighs the same, as in the
paper's tables). Labels are the table-free label grasps by default (as the grasp networks are trained,
:attr:`pcfgrasp.training.config.TrainConfig.label_table_free`).

Frames and units: every pose is a (4, 4) gripper pose in the view's centred camera frame, metres.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pcfgrasp.data.objects import UNSEEN_CATEGORIES
from pcfgrasp.data.shards import ShardReader
from pcfgrasp.models.fast import autocast_context
from pcfgrasp.training.dataset import TrainingSamples, ViewDataset, collate_views
from pcfgrasp.training.labels import DEFAULT_LABEL_RADIUS, expand_contact_pairs, point_labels
from pcfgrasp.training.metrics import (
    chamfer_l1,
    grasp_coverage,
    grasp_precision,
    label_grasp_poses,
    width_bin_counts,
    width_label_consistency,
)

__all__ = [
    "EvalConfig",
    "evaluate_completion_network",
    "evaluate_grasp_network",
    "format_table",
    "plot_evaluation",
    "save_results",
    "strided_view_indices",
    "view_categories",
]

GROUPS = ("unseen", "seen", "all")


def _floats(values: object, name: str, lo: float, hi: float) -> tuple[float, ...]:
    if isinstance(values, int | float) and not isinstance(values, bool):
        values = (values,)
    try:
        out = tuple(float(v) for v in values)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a sequence of numbers, got {values!r}") from None
    if not out or any(not (lo <= v <= hi) for v in out):
        raise ValueError(f"{name}: expected one or more numbers in [{lo}, {hi}], got {values!r}")
    return out


@dataclass(frozen=True)
class EvalConfig:
    """What :func:`evaluate_grasp_network` measures.

    Attributes:
        split: the data split (``"test"``: the paper's ten test categories; ``"val"``; ``"train"``).
        top_k: the ``k`` of each ``precision@k`` (positive integers).
        score_thresholds: the ``t`` of each ``coverage@t`` (in [0, 1]).
        max_distance: a prediction matches a label grasp within this distance of their gripper origins,
            metres (2 cm, as the training metrics).
        max_angle_deg: ... and this rotation angle, degrees (30; the gripper's 180-degree symmetry counts).
        table_free: compare with the table-free label grasps only (those the networks are trained on);
            ``False`` uses every stored label grasp (verified on the free-floating object).
        view_stride: evaluate every ``view_stride``-th view of each shard (1: all 48 of a scene's views).
        batch_size: views per forward pass.
        bf16: run the network under bf16 autocast (CPU with native bf16 or CUDA).
        label_radius: a network point is positive for the width metrics when a label contact lies closer
            than this, metres (as :attr:`pcfgrasp.training.config.TrainConfig.label_radius`).
    """

    split: str = "test"
    top_k: tuple[int, ...] = (1, 10)
    score_thresholds: tuple[float, ...] = (0.5, 0.2)
    max_distance: float = 0.02
    max_angle_deg: float = 30.0
    table_free: bool = True
    view_stride: int = 1
    batch_size: int = 16
    bf16: bool = False
    label_radius: float = DEFAULT_LABEL_RADIUS

    def __post_init__(self) -> None:
        if not isinstance(self.split, str) or not self.split:
            raise ValueError(f"split: expected a split name such as 'test', got {self.split!r}")
        ks = self.top_k if isinstance(self.top_k, Iterable) else (self.top_k,)
        ks = tuple(ks)
        if not ks or any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in ks):
            raise ValueError(f"top_k: expected one or more positive integers, got {self.top_k!r}")
        object.__setattr__(self, "top_k", ks)
        object.__setattr__(self, "score_thresholds", _floats(self.score_thresholds, "score_thresholds", 0, 1))
        if not (isinstance(self.max_distance, int | float) and 0 < self.max_distance < math.inf):
            raise ValueError(f"max_distance: expected a positive number of metres, got {self.max_distance!r}")
        if not (isinstance(self.max_angle_deg, int | float) and 0 < self.max_angle_deg <= 180):
            raise ValueError(f"max_angle_deg: expected degrees in (0, 180], got {self.max_angle_deg!r}")
        for name in ("view_stride", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if not (isinstance(self.label_radius, int | float) and 0 < self.label_radius < math.inf):
            raise ValueError(f"label_radius: expected a positive number of metres, got {self.label_radius!r}")
        for name in ("table_free", "bf16"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")


def view_categories(dataset: ViewDataset) -> list[str]:
    """The object category of every view of ``dataset``, in view-index order (length ``len(dataset)``)."""
    out: list[str] = []
    for path in dataset.shards:
        reader = ShardReader(path)
        objects = np.asarray(reader.views["object"], dtype=np.int64)
        out.extend(reader.categories[int(o)] for o in objects)
    if len(out) != len(dataset):
        raise ValueError(
            f"dataset: its shards changed while reading ({len(out)} views, {len(dataset)} expected)"
        )
    return out


def strided_view_indices(dataset: ViewDataset, stride: int) -> list[int]:
    """Every ``stride``-th view of each shard of ``dataset`` (global view indices)."""
    starts = np.concatenate([[0], np.cumsum(dataset.shard_sizes)]).astype(np.int64)
    return [int(i) for s in range(len(dataset.shard_sizes)) for i in range(starts[s], starts[s + 1], stride)]


def _rates(counts: Mapping[str, float], config: EvalConfig) -> dict[str, float]:
    out = {"views": float(counts["views"]), "label_grasps": float(counts["labels"])}
    wn = counts["width_count"]
    out["width_points"] = float(wn)
    out["width_accuracy"] = counts["width_hits"] / wn if wn else math.nan
    out["width_mae_mm"] = 1000.0 * counts["width_abs_error"] / wn if wn else math.nan
    out["width_consistency"] = counts["width_consistent"] / wn if wn else math.nan
    an = counts["width_aligned_count"]
    out["width_aligned_share"] = an / wn if wn else math.nan
    out["width_accuracy_aligned"] = counts["width_aligned_hits"] / an if an else math.nan
    for k in config.top_k:
        n = counts[f"pc@{k}"]
        out[f"precision@{k}"] = counts[f"ph@{k}"] / n if n else math.nan
    for t in config.score_thresholds:
        n = counts["labels"]
        out[f"coverage@{t:g}"] = counts[f"ch@{t:g}"] / n if n else math.nan
    return out


def _checked(model: object, data_root: str | Path, config: EvalConfig | None, kind: str) -> EvalConfig:
    """The config (default :class:`EvalConfig`) after checking the arguments of an evaluation."""
    config = config or EvalConfig()
    if not isinstance(config, EvalConfig):
        raise ValueError(f"config: expected an EvalConfig, got {type(config).__name__}")
    if not isinstance(model, nn.Module):
        raise ValueError(f"model: expected a {kind} network (torch.nn.Module), got {type(model).__name__}")
    if not (Path(data_root) / config.split).is_dir():
        raise ValueError(f"config.split: {data_root} has no {config.split!r} folder of shards")
    return config


def evaluate_grasp_network(
    model: nn.Module,
    data_root: str | Path,
    config: EvalConfig | None = None,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> dict[str, Any]:
    """Precision and coverage of a grasp network on a data split, per category (module docstring).

    Args:
        model: a :class:`~pcfgrasp.models.GraspNet` (plain or prepared for inference) taking (B, N, 3)
            centred camera-frame points, metres, with ``N`` the data's points per view; its outputs'
            ``poses`` (B, N, 4, 4) and ``score`` (B, N) are compared with the label grasps.
        data_root: a data directory with ``<split>/`` shards (``pcfgrasp data generate``).
        config: what to measure (default :class:`EvalConfig`).
        device: where the network runs.
        progress: show a progress bar.

    Returns:
        ``{"config": ..., "categories": {category: rates}, "groups": {"unseen" | "seen" | "all": rates}}``
        where ``rates`` holds ``views``, ``label_grasps``, ``precision@k`` and ``coverage@t``; a group
        without categories is left out.

    Raises:
        ValueError: bad ``model`` or ``config``, or no such split.
    """
    config = _checked(model, data_root, config, "grasp")
    dataset = ViewDataset(data_root, config.split, table_free=config.table_free)
    cats = view_categories(dataset)
    indices = strided_view_indices(dataset, config.view_stride)
    samples = TrainingSamples(dataset, augment=None)
    dev = torch.device(device)
    max_angle = math.radians(config.max_angle_deg)
    keys = ["views", "labels", *(f"{p}@{k}" for k in config.top_k for p in ("ph", "pc"))]
    keys += [f"ch@{t:g}" for t in config.score_thresholds]
    keys += ["width_hits", "width_count", "width_abs_error", "width_consistent", "width_aligned_hits",
             "width_aligned_count"]
    counts: dict[str, dict[str, float]] = {}
    was_training = model.training
    model.eval()
    batches = [indices[i : i + config.batch_size] for i in range(0, len(indices), config.batch_size)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(indices), unit="view", desc=f"evaluate {config.split}")
    try:
        for chunk in batches:
            batch = collate_views([samples[i] for i in chunk]).to(dev)
            with torch.no_grad(), autocast_context(config.bf16, dev):
                out = model(batch.points)
            poses, scores = out.poses.float(), out.score.float()
            baseline = getattr(out, "baseline", None)  # the aligned width accuracy needs the closing axes
            baseline = None if baseline is None else baseline.float()
            labels = label_grasp_poses(batch.contact_pairs.float(), batch.approach.float())
            contacts = expand_contact_pairs(batch.contact_pairs.float(), batch.approach.float(), batch.valid)
            point_lab = point_labels(out.points.float(), contacts, config.label_radius)
            for b, index in enumerate(chunk):
                c = counts.setdefault(cats[index], dict.fromkeys(keys, 0.0))
                lab = labels[b][batch.valid[b]]
                c["views"] += 1
                c["labels"] += int(lab.shape[0])
                width = width_bin_counts(
                    out.width_logits[b : b + 1].float(),
                    point_lab.width_bin[b : b + 1],
                    point_lab.width[b : b + 1],
                    point_lab.positive[b : b + 1],
                    None if baseline is None else baseline[b : b + 1],
                    None if baseline is None else point_lab.baseline[b : b + 1],
                    max_angle,
                )
                for key, value in width.items():
                    c[key] += value
                c["width_consistent"] += width_label_consistency(
                    out.points[b : b + 1].float(),
                    contacts.points[b : b + 1],
                    contacts.width[b : b + 1],
                    contacts.valid[b : b + 1],
                    point_lab.width_bin[b : b + 1],
                    point_lab.positive[b : b + 1],
                    config.label_radius,
                )["width_consistent"]
                for k in config.top_k:
                    hits, n = grasp_precision(poses[b], scores[b], lab, k, config.max_distance, max_angle)
                    c[f"ph@{k}"] += hits
                    c[f"pc@{k}"] += n
                for t in config.score_thresholds:
                    hits, _ = grasp_coverage(poses[b], scores[b], lab, t, config.max_distance, max_angle)
                    c[f"ch@{t:g}"] += hits
            if bar is not None:
                bar.update(len(chunk))
    finally:
        if bar is not None:
            bar.close()
        model.train(was_training)
    categories = {name: _rates(counts[name], config) for name in sorted(counts)}
    groups = _group_rates(categories, ("views", "label_grasps", "width_points"))
    return {"config": asdict(config), "categories": categories, "groups": groups}


def _group_rates(categories: Mapping[str, Mapping[str, float]], counted: Sequence[str]) -> dict[str, dict]:
    """The unseen / seen / all groups: sums of the ``counted`` keys, means over categories of the rest."""
    groups: dict[str, dict[str, float]] = {}
    for group in GROUPS:
        names = [
            n for n in categories
            if group == "all" or (n in UNSEEN_CATEGORIES) == (group == "unseen")
        ]
        if names:
            rows = [categories[n] for n in names]
            groups[group] = {
                k: float(sum(r[k] for r in rows)) if k in counted else float(np.nanmean([r[k] for r in rows]))
                for k in rows[0]
            }
            groups[group]["categories"] = float(len(names))
    return groups


def evaluate_completion_network(
    model: nn.Module,
    data_root: str | Path,
    config: EvalConfig | None = None,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> dict[str, Any]:
    """L1 Chamfer distance of a completion network on a data split, per category (module docstring).

    Args:
        model: a :class:`~pcfgrasp.models.CompletionNet` taking (B, N, 3) centred camera-frame points,
            metres, and returning (B, M, 3) completed points in the same frame.
        data_root: a data directory with ``<split>/`` shards whose views hold completion targets.
        config: ``split``, ``view_stride``, ``batch_size`` and ``bf16`` are used (default
            :class:`EvalConfig`).
        device: where the network runs.
        progress: show a progress bar.

    Returns:
        ``{"config": ..., "categories": {category: {"views", "chamfer_l1_mm"}}, "groups": {...}}``; the
        groups' ``chamfer_l1_mm`` is the mean over their categories.

    Raises:
        ValueError: bad ``model`` or ``config``, or no such split.
    """
    config = _checked(model, data_root, config, "completion")
    dataset = ViewDataset(data_root, config.split)
    cats = view_categories(dataset)
    indices = strided_view_indices(dataset, config.view_stride)
    samples = TrainingSamples(dataset, augment=None)
    dev = torch.device(device)
    sums: dict[str, list[float]] = {}
    was_training = model.training
    model.eval()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(indices), unit="view", desc=f"evaluate {config.split}")
    try:
        for i in range(0, len(indices), config.batch_size):
            chunk = indices[i : i + config.batch_size]
            batch = collate_views([samples[j] for j in chunk]).to(dev)
            with torch.no_grad(), autocast_context(config.bf16, dev):
                out = model(batch.points)
            dist = chamfer_l1(out.float(), batch.completion.float())
            for index, d in zip(chunk, dist.tolist(), strict=True):
                entry = sums.setdefault(cats[index], [0.0, 0.0])
                entry[0] += 1.0
                entry[1] += d
            if bar is not None:
                bar.update(len(chunk))
    finally:
        if bar is not None:
            bar.close()
        model.train(was_training)
    categories = {
        name: {"views": n, "chamfer_l1_mm": 1000.0 * total / n} for name, (n, total) in sorted(sums.items())
    }
    groups = _group_rates(categories, ("views",))
    return {"config": asdict(config), "categories": categories, "groups": groups}


def plot_evaluation(
    results: Mapping[str, Mapping[str, Any]], path: str | Path, metric: str = "precision@10"
) -> Path:
    """A bar chart (PNG) of one metric per category and group for several evaluated networks.

    Args:
        results: ``{label: evaluate_grasp_network(...) result}`` (one bar per label).
        path: the PNG to write.
        metric: a key of the rates, e.g. ``"precision@10"`` or ``"coverage@0.2"``.

    Returns:
        ``path``.
    """
    if not results:
        raise ValueError("results: expected at least one evaluated network")
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    first = next(iter(results.values()))
    cats = list(first["categories"])
    unseen = [c for c in cats if c in UNSEEN_CATEGORIES]
    seen = [c for c in cats if c not in UNSEEN_CATEGORIES]
    columns = unseen + seen + [g for g in GROUPS if g in first["groups"]]
    for label, res in results.items():
        if metric not in next(iter(res["categories"].values()), {}):
            raise ValueError(f"metric: {metric!r} was not measured for {label!r}")
    x = np.arange(len(columns))
    width = 0.8 / len(results)
    fig, ax = plt.subplots(figsize=(max(8.0, 0.75 * len(columns) + 2), 4.2))
    for i, (label, res) in enumerate(results.items()):
        values = [
            (res["groups"].get(c) if c in GROUPS else res["categories"].get(c, {})) or {} for c in columns
        ]
        ax.bar(x + (i - (len(results) - 1) / 2) * width, [v.get(metric, np.nan) for v in values], width,
               label=label)
    names = [c + ("*" if c in UNSEEN_CATEGORIES else "") if c not in GROUPS else f"[{c}]" for c in columns]
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel(metric)
    split = first.get("config", {}).get("split", "")
    ax.set_title(f"{metric} on the {split} split per category (* unseen in training; [group] = mean)")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def format_table(results: Mapping[str, Mapping[str, Any]], metrics: Sequence[str] | None = None) -> str:
    """A Markdown table: one row per evaluated network, one column per (group, metric)."""
    if not results:
        raise ValueError("results: expected at least one evaluated network")
    first = next(iter(results.values()))
    metrics = list(metrics) if metrics else [
        k
        for k in next(iter(first["groups"].values()))
        if k.startswith(("precision@", "coverage@", "width_acc", "width_cons", "chamfer"))
    ]
    groups = [g for g in GROUPS if g in first["groups"]]
    head = ["network", *(f"{g} {m}" for g in groups for m in metrics)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, res in results.items():
        cells = [f"{res['groups'][g][m]:.3f}" for g in groups for m in metrics]
        lines.append("| " + " | ".join([label, *cells]) + " |")
    return "\n".join(lines)


def save_results(results: Mapping[str, Any], path: str | Path) -> Path:
    """Write results as JSON (NaN as null)."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(dict(results)), indent=1))
    return path
