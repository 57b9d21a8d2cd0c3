"""Refit the width head of a trained grasp network on its own frozen per-point features, or fit a local one.

The width head (:class:`pcfgrasp.models.grasp_net.GraspHeads`, ``width``: one hidden point-wise layer and a
10-bin output) reads the per-point features of the backbone. Training the whole network is hours per epoch
on a CPU; the width head alone can be refitted in minutes: run the frozen network once over a split
(eval mode, no augmentation, no autograd), keep the features and the label width bin of (up to
``points_per_view``) positive points per view, and train a copy of the head on those rows. Every other
weight stays bit for bit the same, so the scores and the approach and closing directions are unchanged; the
predicted widths change, and with them the openings and the grasp poses (the gripper centre lies half a
width from the contact point along the closing axis, :func:`pcfgrasp.models.grasp_net.decode_grasps`).

Positives and width labels are those of training (:func:`pcfgrasp.training.labels.point_labels` with
``label_radius``, the nearest contact's width and its bin). The loss is ``ce`` (softmax cross-entropy over
the 10 bins, what argmax accuracy asks for) or ``bce`` (the training loss: Contact-GraspNet's bin-weighted
sigmoid BCE, :func:`pcfgrasp.training.losses.width_loss`). Beyond the paper: the paper trains the width
head only jointly with the rest of the network.

With ``head="local"`` the rows are instead the grid counts of the observed and completion points in each
positive point's predicted grasp frame (:class:`pcfgrasp.models.grasp_net.LocalWidthHead`, beyond the
paper), and a new :class:`~pcfgrasp.models.grasp_net.LocalWidthHead` is trained on them; the returned
network's config has ``width_head="local"`` and every other weight unchanged (the ``"features"`` head
included).

Frames and units: features are per network point; widths in metres; accuracy as in
:func:`pcfgrasp.training.metrics.width_bin_counts`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pcfgrasp.geometry import WIDTH_BIN_VALUES, WIDTH_BIN_WEIGHTS
from pcfgrasp.models.grasp_net import GraspNet, LocalWidthHead
from pcfgrasp.ops.grasp_frame import CLOSING_STEP, closing_bins
from pcfgrasp.training.dataset import TrainingSamples, ViewDataset, collate_views
from pcfgrasp.training.evaluate import strided_view_indices
from pcfgrasp.training.labels import DEFAULT_LABEL_RADIUS, expand_contact_pairs, point_labels

__all__ = ["WidthFeatures", "WidthRefitConfig", "refit_width_head", "width_features"]

WIDTH_REFIT_LOSSES: tuple[str, ...] = ("ce", "bce")
WIDTH_REFIT_HEADS: tuple[str, ...] = ("features", "local")
WIDTH_REFIT_SCHEDULES: tuple[str, ...] = ("constant", "cosine")


@dataclass(frozen=True)
class WidthRefitConfig:
    """How :func:`refit_width_head` collects features and trains the head.

    Attributes:
        train_split, val_split: the data splits to fit on and to report on.
        train_stride, val_stride: use every n-th view of each shard of that split.
        points_per_view: at most this many positive points per view (a random subset, seeded).
        label_radius: a network point is positive within this many metres of a label contact (the compact
            configs train with 5 mm).
        loss: ``"ce"`` (softmax cross-entropy) or ``"bce"`` (the training loss), see the module docstring.
        epochs: passes over the collected rows.
        batch_points: rows per optimiser step.
        lr, weight_decay: AdamW.
        lr_schedule: ``"constant"`` (``lr`` throughout) or ``"cosine"`` (from ``lr`` to 0 over all steps).
        seed: seeds the point subsets, the row order and nothing else.
        batch_views: views per forward pass while collecting features.
        head: ``"features"`` (refit the network's own width head on its per-point features) or
            ``"local"`` (fit a :class:`~pcfgrasp.models.grasp_net.LocalWidthHead` on grid counts).
        local_hidden: hidden width of the ``"local"`` head.
        local_closing_step: closing-axis cell length of the ``"local"`` head's grid, metres
            (:attr:`pcfgrasp.models.config.GraspNetConfig.local_width_closing_step`).
    """

    # data
    train_split: str = "train"
    val_split: str = "val"
    train_stride: int = 12
    val_stride: int = 4
    points_per_view: int = 200
    label_radius: float = 0.005
    # training
    loss: str = "ce"
    epochs: int = 6
    batch_points: int = 4096
    lr: float = 1e-3
    lr_schedule: str = "constant"
    weight_decay: float = 5e-4
    seed: int = 0
    # collection
    batch_views: int = 8
    # which head
    head: str = "features"
    local_hidden: int = 256
    local_closing_step: float = 0.01

    def __post_init__(self) -> None:
        for name in ("train_split", "val_split"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"{name}: expected a split name, got {getattr(self, name)!r}")
        counts = ("train_stride", "val_stride", "points_per_view", "epochs", "batch_points", "batch_views",
                  "local_hidden")
        for name in counts:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        for name in ("label_radius", "lr"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 < v < math.inf):
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        if not (isinstance(self.weight_decay, int | float) and 0 <= self.weight_decay < math.inf):
            raise ValueError(f"weight_decay: expected a number >= 0, got {self.weight_decay!r}")
        if self.lr_schedule not in WIDTH_REFIT_SCHEDULES:
            raise ValueError(f"lr_schedule: expected one of {WIDTH_REFIT_SCHEDULES}, "
                             f"got {self.lr_schedule!r}")
        if self.head not in WIDTH_REFIT_HEADS:
            raise ValueError(f"head: expected one of {WIDTH_REFIT_HEADS}, got {self.head!r}")
        closing_bins(self.local_closing_step, "local_closing_step")
        if self.loss not in WIDTH_REFIT_LOSSES:
            raise ValueError(f"loss: expected one of {WIDTH_REFIT_LOSSES}, got {self.loss!r}")


@dataclass
class WidthFeatures:
    """Rows of positive network points: ``feats`` (R, C) float32 backbone features (or, collected with
    ``local=True``, :meth:`~pcfgrasp.models.grasp_net.LocalWidthHead.grid_counts` rows), ``bins`` (R,) int64
    label width bins, ``widths`` (R,) float32 label widths in metres, ``views`` the views they came from."""

    feats: torch.Tensor
    bins: torch.Tensor
    widths: torch.Tensor
    views: int


def _check_network(model: nn.Module) -> None:
    for attr in ("complete", "point_features", "backbone", "heads"):
        if not hasattr(model, attr):
            raise ValueError(f"model: expected a pcfgrasp GraspNet, got {type(model).__name__}")
    head = getattr(model.heads, "width", None)
    if head is None or getattr(getattr(head, "out", None), "out_channels", None) != len(WIDTH_BIN_VALUES):
        raise ValueError(f"model: expected a width head with {len(WIDTH_BIN_VALUES)} outputs")


@torch.no_grad()
def width_features(
    model: nn.Module,
    data_root: str | Path,
    split: str,
    stride: int,
    points_per_view: int,
    label_radius: float = DEFAULT_LABEL_RADIUS,
    seed: int = 0,
    batch_views: int = 8,
    progress: bool = False,
    local: bool = False,
    closing_step: float = CLOSING_STEP,
) -> WidthFeatures:
    """Run the frozen network over every ``stride``-th view of ``split`` and keep positive points' features.

    Args:
        model: a :class:`~pcfgrasp.models.GraspNet` (run in eval mode; its mode is restored).
        data_root: a data directory with ``<split>/`` shards.
        split, stride: which views.
        points_per_view: at most this many positive points per view (seeded random subset).
        label_radius: positive radius, metres.
        seed: seeds the subsets.
        batch_views: views per forward pass.
        progress: show a progress bar.
        local: keep the grid counts of the observed (and completion) points in each point's predicted
            grasp frame instead of its backbone features.
        closing_step: the grid's closing-axis cell length with ``local``, metres.

    Returns:
        :class:`WidthFeatures` (on the CPU).
    """
    _check_network(model)
    if not (Path(data_root) / split).is_dir():
        raise ValueError(f"split: {data_root} has no {split!r} folder of shards")
    dataset = ViewDataset(data_root, split, table_free=False)
    samples = TrainingSamples(dataset, augment=None)
    indices = strided_view_indices(dataset, stride)
    rng = np.random.default_rng(seed)
    device = next(model.parameters()).device
    feats, bins, widths = [], [], []
    was_training = model.training
    model.eval()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(indices), unit="view", desc=f"features {split}")
    try:
        for k in range(0, len(indices), batch_views):
            chunk = indices[k : k + batch_views]
            batch = collate_views([samples[i] for i in chunk]).to(device)
            points = batch.points.float()
            completion = model.complete(points)
            xyz0, f0 = model.point_features(points, completion)
            f = model.backbone(xyz0, f0).float()
            if local:
                baseline, approach, _, _ = model.heads(f)
                clouds = [points] if completion is None else [points, completion]
            contacts = expand_contact_pairs(batch.contact_pairs.float(), batch.approach.float(), batch.valid)
            labels = point_labels(xyz0.float(), contacts, label_radius)
            for b in range(points.shape[0]):
                pos = torch.nonzero(labels.positive[b]).squeeze(1).cpu().numpy()
                if len(pos) > points_per_view:
                    pos = np.sort(rng.choice(pos, points_per_view, replace=False))
                idx = torch.as_tensor(pos, dtype=torch.long, device=f.device)
                if local:
                    grid = LocalWidthHead.grid_counts(
                        xyz0[b : b + 1, idx].float(), baseline[b : b + 1, idx], approach[b : b + 1, idx],
                        [c[b : b + 1] for c in clouds], closing_step,
                    )
                    feats.append(grid[0].cpu())
                else:
                    feats.append(f[b, idx].cpu())
                bins.append(labels.width_bin[b, idx].cpu())
                widths.append(labels.width[b, idx].float().cpu())
            if bar is not None:
                bar.update(len(chunk))
    finally:
        if bar is not None:
            bar.close()
        model.train(was_training)
    if not feats:
        return WidthFeatures(torch.zeros(0, 0), torch.zeros(0, dtype=torch.long), torch.zeros(0), 0)
    return WidthFeatures(torch.cat(feats), torch.cat(bins), torch.cat(widths), len(indices))


class _Classify(nn.Module):
    """A local width head as a module on grid-count rows (what the refit loop trains)."""

    def __init__(self, head: LocalWidthHead) -> None:
        super().__init__()
        self.head = head

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        return self.head.classify(grid)


def _with_local_head(model: nn.Module, hidden: int, closing_step: float = CLOSING_STEP) -> GraspNet:
    """A CPU copy of ``model`` whose config asks for a new (untrained) local width head."""
    config = dataclasses.replace(model.config, width_head="local", local_width_hidden=hidden,
                                 local_width_closing_step=closing_step)
    completion = copy.deepcopy(model.completion) if model.completion is not None else None
    net = GraspNet(config, completion=completion)
    missing, unexpected = net.load_state_dict(
        {k: v for k, v in model.state_dict().items() if not k.startswith("local_width.")}, strict=False
    )
    if unexpected or any(not k.startswith("local_width.") for k in missing):
        raise ValueError(f"model: its weights do not fit a {config.variant!r} network "
                         f"(unexpected {unexpected[:3]}, missing {missing[:3]})")
    return net.cpu().eval()


@torch.no_grad()
def _head_metrics(head: nn.Module | None, rows: WidthFeatures) -> dict[str, Any]:
    """Accuracy of ``head`` on ``rows`` (``None``: nothing to measure yet, a new local head)."""
    if head is None:
        return {"width_accuracy": math.nan, "width_mae_mm": math.nan, "points": float(len(rows.bins))}
    if len(rows.bins) == 0:
        return {"width_accuracy": math.nan, "width_mae_mm": math.nan, "points": 0.0}
    was = head.training
    head.eval()
    pred = torch.cat([head(rows.feats[i : i + 65536]).argmax(-1) for i in range(0, len(rows.bins), 65536)])
    head.train(was)
    values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=torch.float32)
    return {
        "width_accuracy": float((pred == rows.bins).float().mean()),
        "width_mae_mm": 1000.0 * float((values[pred] - rows.widths).abs().mean()),
        "points": float(len(rows.bins)),
        "bins_predicted": [int(c) for c in torch.bincount(pred, minlength=len(WIDTH_BIN_VALUES))],
    }


def refit_width_head(
    model: nn.Module,
    data_root: str | Path,
    config: WidthRefitConfig | None = None,
    progress: bool = False,
) -> tuple[nn.Module, dict[str, Any]]:
    """A copy of ``model`` whose width head is refitted on the frozen features (module docstring).

    Args:
        model: a trained :class:`~pcfgrasp.models.GraspNet` (not inference-prepared); left unchanged.
        data_root: a generated data directory (``pcfgrasp data generate``).
        config: what to collect and how to train (default :class:`WidthRefitConfig`).
        progress: progress bars.

    Returns:
        ``(network, report)``: the copy with the new width head (eval mode), and ``{"config", "before",
        "after", "history"}``: width accuracy, width error (mm) and predicted-bin counts on the val split
        before and after, and the val accuracy after every epoch.
    """
    config = config or WidthRefitConfig()
    if not isinstance(config, WidthRefitConfig):
        raise ValueError(f"config: expected a WidthRefitConfig, got {type(config).__name__}")
    _check_network(model)
    local = config.head == "local"
    common = dict(label_radius=config.label_radius, seed=config.seed, batch_views=config.batch_views,
                  local=local, closing_step=config.local_closing_step)
    train_rows = width_features(
        model, data_root, config.train_split, config.train_stride, config.points_per_view, **common,
        progress=progress,
    )
    val_rows = width_features(
        model, data_root, config.val_split, config.val_stride, config.points_per_view, **common,
        progress=progress,
    )
    if len(train_rows.bins) == 0:
        raise ValueError(f"data_root: the {config.train_split!r} split has no positive point to fit on")
    if local:
        before = _head_metrics(None, val_rows)
        net = _with_local_head(model, config.local_hidden, config.local_closing_step)
        head: nn.Module = _Classify(net.local_width)
    else:
        net = copy.deepcopy(model).cpu().eval()
        head = net.heads.width
        before = _head_metrics(head, val_rows)
    gen = torch.Generator().manual_seed(config.seed)
    opt = torch.optim.AdamW(head.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    total_steps = config.epochs * math.ceil(len(train_rows.bins) / config.batch_points)
    sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=total_steps)
             if config.lr_schedule == "cosine" else None)
    bin_weights = torch.as_tensor(WIDTH_BIN_WEIGHTS, dtype=torch.float32)
    history = []
    n = len(train_rows.bins)
    for epoch in range(config.epochs):
        head.train()
        order = torch.randperm(n, generator=gen)
        for start in range(0, n, config.batch_points):
            i = order[start : start + config.batch_points]
            logits = head(train_rows.feats[i]).float()
            if config.loss == "ce":
                loss = F.cross_entropy(logits, train_rows.bins[i])
            else:
                target = F.one_hot(train_rows.bins[i], len(WIDTH_BIN_VALUES)).float()
                bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
                loss = (bce * bin_weights).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
        m = _head_metrics(head, val_rows)
        m.pop("bins_predicted", None)
        history.append({"epoch": epoch + 1, "loss": float(loss.detach()), **m})
    net.eval()
    report = {
        "config": asdict(config),
        "train_points": n,
        "train_views": train_rows.views,
        "val_views": val_rows.views,
        "before": before,
        "after": _head_metrics(head, val_rows),
        "history": history,
    }
    return net, report
