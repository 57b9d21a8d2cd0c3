"""The grasp losses of Contact-GraspNet, as kept by PCF-Grasp (METHOD.md section 2).

With ``N`` network points per sample, positives from :func:`pcfgrasp.training.labels.point_labels` and
``n+ = max(#positives, min_positive_divisor)`` per sample:

- **score**: per-point sigmoid BCE of the score logit against the positive mask; the mean of the
  ``topk`` largest per sample (hard-negative / hard-positive mining), then over the batch.
- **width**: per-bin sigmoid BCE of the 10 width logits against the one-hot label, times the bin weights
  (:data:`pcfgrasp.geometry.WIDTH_BIN_WEIGHTS`), mean over bins, summed over positives / n+; or, beyond
  the paper (``LossConfig.width_loss = "ce"``), the softmax cross-entropy of the label bin.
- **adds** (weight 10): for every predicted grasp (all ``N`` points, decoded with the argmax bin's
  width), the smallest control-point distance ``||V_pred - V_label||_F`` (the five Panda control points
  stacked, a 15-vector) over all positive label grasps of the sample and their symmetric versions
  (the gripper turned 180 degrees about its approach), times the predicted score; mean over points.
  The label grasps are the labels moved to the network points, with the label bin's width.
- **adds_gt2pred** (weight 0, off as in the authors' config): the reverse direction, per positive label
  grasp the nearest prediction, weighted by that prediction's score.
- **baseline** / **approach**: cosine distances ``1 - <label, prediction>`` on positives, summed / n+; the
  approach label is first made orthogonal to the predicted baseline (Contact-GraspNet's).

Every term is returned separately and in the weighted ``total``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from pcfgrasp.geometry import WIDTH_BIN_VALUES, WIDTH_BIN_WEIGHTS, grasp_poses
from pcfgrasp.gripper import CONTROL_POINTS, SYMMETRIC_CONTROL_POINTS
from pcfgrasp.training.labels import PointLabels

__all__ = [
    "LOSS_NAMES",
    "WIDTH_LOSSES",
    "LossConfig",
    "adds_gt2pred_loss",
    "adds_loss",
    "approach_loss",
    "baseline_loss",
    "control_points",
    "grasp_losses",
    "label_poses",
    "score_loss",
    "width_loss",
]

#: The width losses of :class:`LossConfig` (``width_loss``).
WIDTH_LOSSES: tuple[str, ...] = ("bce", "ce")

#: Keys of :func:`grasp_losses`' result besides ``total``.
LOSS_NAMES: tuple[str, ...] = ("score", "width", "adds", "adds_gt2pred", "baseline", "approach")


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and options (defaults: Contact-GraspNet's, kept by the paper and the authors).

    Attributes:
        score_weight: weight of the top-k score BCE (1).
        width_weight: weight of the width-bin BCE (1).
        adds_weight: weight of the prediction-to-label ADD-S (10).
        adds_gt2pred_weight: weight of the label-to-prediction ADD-S (0: off, as the authors' config).
        baseline_weight: weight of the baseline cosine loss (1).
        approach_weight: weight of the approach cosine loss (1).
        topk: points per sample in the score loss. 512 is the authors' config (``topk_confidence``);
            the paper's text says 108. Clipped to ``N``.
        min_positive_divisor: lower bound of the per-sample positive count used as a divisor (1).
        width_bin_weights: the 10 per-bin weights of the width loss (``"bce"`` only).
        width_loss: ``"bce"`` (Contact-GraspNet's and the paper's: one bin-weighted sigmoid BCE per bin,
            averaged over the bins) or ``"ce"`` (beyond the paper: softmax cross-entropy over the 10 bins,
            which is what argmax accuracy asks for; the default of ``pcfgrasp train refit-width``, where it
            beat the BCE on frozen features, ``docs/measurements.md``, "Width head"). Both sum over the
            positives and divide by their count. The CE is larger (about ln 10 at the start), so the width
            head weighs more in the total at the same ``width_weight``.
    """

    score_weight: float = 1.0
    width_weight: float = 1.0
    adds_weight: float = 10.0
    adds_gt2pred_weight: float = 0.0
    baseline_weight: float = 1.0
    approach_weight: float = 1.0
    topk: int = 512
    min_positive_divisor: float = 1.0
    width_bin_weights: tuple[float, ...] = tuple(float(w) for w in WIDTH_BIN_WEIGHTS)
    width_loss: str = "bce"

    def __post_init__(self) -> None:
        if self.width_loss not in WIDTH_LOSSES:
            raise ValueError(
                f"width_loss: expected one of {', '.join(WIDTH_LOSSES)}, got {self.width_loss!r}"
            )
        for name in ("score_weight", "width_weight", "adds_weight", "adds_gt2pred_weight",
                     "baseline_weight", "approach_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}: expected a finite weight >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if isinstance(self.topk, bool) or not isinstance(self.topk, int) or self.topk <= 0:
            raise ValueError(f"topk: expected a positive integer, got {self.topk!r}")
        if not (isinstance(self.min_positive_divisor, (int, float)) and self.min_positive_divisor > 0):
            raise ValueError(
                f"min_positive_divisor: expected a positive number, got {self.min_positive_divisor!r}"
            )
        w = tuple(float(x) for x in self.width_bin_weights)
        if len(w) != len(WIDTH_BIN_VALUES) or any(not math.isfinite(x) or x < 0 for x in w):
            raise ValueError(f"width_bin_weights: expected {len(WIDTH_BIN_VALUES)} weights >= 0, got {w!r}")
        object.__setattr__(self, "width_bin_weights", w)

    def to_dict(self) -> dict[str, object]:
        """Plain types (for YAML / JSON)."""
        return {
            "score_weight": self.score_weight,
            "width_weight": self.width_weight,
            "adds_weight": self.adds_weight,
            "adds_gt2pred_weight": self.adds_gt2pred_weight,
            "baseline_weight": self.baseline_weight,
            "approach_weight": self.approach_weight,
            "topk": self.topk,
            "min_positive_divisor": self.min_positive_divisor,
            "width_bin_weights": list(self.width_bin_weights),
            "width_loss": self.width_loss,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> LossConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        if not isinstance(data, Mapping):
            raise ValueError(f"data: expected a mapping, got {type(data).__name__}")
        known = set(cls().to_dict())
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"data: unknown LossConfig field(s) {', '.join(unknown)}")
        return cls(**dict(data))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------- helpers


def control_points(poses: torch.Tensor, symmetric: bool = False) -> torch.Tensor:
    """The five gripper control points moved by poses, flattened: ``(..., 4, 4) -> (..., 15)``."""
    pts = SYMMETRIC_CONTROL_POINTS if symmetric else CONTROL_POINTS
    cp = torch.as_tensor(pts, dtype=poses.dtype, device=poses.device)  # (5, 3)
    moved = cp @ poses[..., :3, :3].transpose(-1, -2) + poses[..., None, :3, 3]  # (..., 5, 3)
    return moved.flatten(-2)


def label_poses(points: torch.Tensor, labels: PointLabels) -> torch.Tensor:
    """The label grasps moved to the network points ``(B, N, 4, 4)``, with the label bin's width value.

    Only meaningful at positives (negatives have zero directions and give degenerate matrices).
    """
    return grasp_poses(points, labels.approach, labels.baseline, labels.bin_width.to(points.dtype))


def _safe_norm(sq: torch.Tensor) -> torch.Tensor:
    """sqrt with an exact 0 and a finite (zero) gradient at 0."""
    pos = sq > 0
    return torch.where(pos, sq.clamp_min(1e-30), torch.ones_like(sq)).sqrt() * pos


def _divisor(positive: torch.Tensor, config: LossConfig) -> torch.Tensor:
    return positive.sum(dim=1).to(torch.float32).clamp_min(config.min_positive_divisor)


# ----------------------------------------------------------------------------------------------- losses


def score_loss(score_logits: torch.Tensor, positive: torch.Tensor, topk: int = 512) -> torch.Tensor:
    """Top-k sigmoid BCE of the grasp score.

    Args:
        score_logits: (B, N) logits.
        positive: (B, N) bool labels.
        topk: the ``k`` largest per-point losses per sample are averaged (clipped to N).

    Returns:
        Scalar loss.
    """
    bce = F.binary_cross_entropy_with_logits(score_logits.float(), positive.float(), reduction="none")
    k = min(int(topk), bce.shape[1])
    return bce.topk(k, dim=1, sorted=False).values.mean()


def width_loss(
    width_logits: torch.Tensor,
    labels: PointLabels,
    config: LossConfig | None = None,
) -> torch.Tensor:
    """Width-bin loss over positives: bin-weighted sigmoid BCE, or softmax CE (``config.width_loss``).

    Args:
        width_logits: (B, N, 10) logits.
        labels: the point labels (``width_one_hot``, ``width_bin``, ``positive``).
        config: the loss, bin weights and the positive divisor.

    Returns:
        Scalar loss: per sample the sum over positives divided by their count, mean over the batch.
    """
    config = config or LossConfig()
    logits = width_logits.float()
    if config.width_loss == "ce":
        per_point = F.cross_entropy(logits.transpose(1, 2), labels.width_bin, reduction="none")  # (B, N)
    else:
        weights = torch.as_tensor(config.width_bin_weights, dtype=torch.float32, device=logits.device)
        target = labels.width_one_hot.float()
        bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
        per_point = (bce * weights).mean(dim=-1)  # (B, N)
    masked = per_point * labels.positive.float()
    return (masked.sum(dim=1) / _divisor(labels.positive, config)).mean()


def baseline_loss(
    baseline: torch.Tensor, labels: PointLabels, config: LossConfig | None = None
) -> torch.Tensor:
    """Cosine distance ``1 - <b_label, b_pred>`` over positives (sum / n+, mean over the batch)."""
    config = config or LossConfig()
    cos = 1.0 - (labels.baseline.float() * baseline.float()).sum(-1)
    return ((cos * labels.positive.float()).sum(1) / _divisor(labels.positive, config)).mean()


def approach_loss(
    approach: torch.Tensor, baseline: torch.Tensor, labels: PointLabels, config: LossConfig | None = None
) -> torch.Tensor:
    """Cosine distance of the approach, the label made orthogonal to the predicted baseline first."""
    config = config or LossConfig()
    b = baseline.float()
    a_lab = labels.approach.float()
    a_lab = F.normalize(a_lab - (a_lab * b).sum(-1, keepdim=True) * b, dim=-1)
    cos = 1.0 - (a_lab * approach.float()).sum(-1)
    return ((cos * labels.positive.float()).sum(1) / _divisor(labels.positive, config)).mean()


def _nearest_distance(x: torch.Tensor, y: torch.Tensor, y_sym: torch.Tensor, y_valid: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """For every row of ``x`` the smallest distance to a valid row of ``y`` or ``y_sym``.

    ``x`` (B, N, D), ``y``/``y_sym`` (B, P, D), ``y_valid`` (B, P) bool. Returns the distance (B, N),
    differentiable in ``x`` and ``y`` (recomputed exactly for the chosen pair), and the chosen index into
    ``y`` (B, N).
    """
    with torch.no_grad():
        # One product for both label sets: argmin_j ||x - y_j||^2 = argmin_j (||y_j||^2 - 2 x.y_j) (||x||^2
        # is the same for every j); invalid rows of y get an infinite norm. Ties go to the lower index,
        # so to y before y_sym, as a strict comparison of the two minima would.
        y_d, y_sym_d, valid, order = y.detach(), y_sym.detach(), y_valid, None
        counts = y_valid.sum(dim=1)
        keep = int(counts.max()) if counts.numel() else 0
        if 0 < keep <= (3 * y.shape[1]) // 4:
            # only the valid rows (the positives): moved to the front in their order, so the search (and
            # its ties) are the same over fewer columns
            order = torch.argsort((~y_valid).to(torch.int8), dim=1, stable=True)[:, :keep]  # (B, keep)
            rows = order.unsqueeze(-1).expand(-1, -1, y.shape[-1])
            y_d, y_sym_d = torch.gather(y_d, 1, rows), torch.gather(y_sym_d, 1, rows)
            valid = torch.gather(y_valid, 1, order)
        p = y_d.shape[1]
        yy = torch.cat([y_d, y_sym_d], dim=1).float()  # (B, 2P, D)
        norms = yy.square().sum(-1).masked_fill(~valid.repeat(1, 2), math.inf)  # (B, 2P)
        score = torch.baddbmm(norms.unsqueeze(1), x.detach().float(), yy.transpose(1, 2), alpha=-2.0)
        best = score.argmin(dim=2)  # (B, N) into [y, y_sym]
        use_sym = best >= p
        idx = torch.where(use_sym, best - p, best)
        if order is not None:
            idx = torch.gather(order, 1, idx)  # back to rows of y
    gather = idx.unsqueeze(-1).expand(-1, -1, y.shape[-1])
    target = torch.where(use_sym.unsqueeze(-1), torch.gather(y_sym, 1, gather), torch.gather(y, 1, gather))
    sq = (x - target).square().sum(-1)
    return _safe_norm(sq), idx


def adds_loss(
    pred_poses: torch.Tensor,
    score: torch.Tensor,
    gt_poses: torch.Tensor,
    positive: torch.Tensor,
) -> torch.Tensor:
    """Symmetric ADD-S from predictions to labels, times the predicted score.

    Args:
        pred_poses: (B, N, 4, 4) predicted grasps (all points).
        score: (B, N) predicted success probabilities (``sigmoid(score_logits)``).
        gt_poses: (B, N, 4, 4) label grasps at the network points (only positives are used).
        positive: (B, N) bool.

    Returns:
        Scalar: mean over all points of ``score * min_j min(||V(pred) - V(gt_j)||, ||V(pred) - V'(gt_j)||)``
        over the sample's positives ``j`` (``V'``: the symmetric control points); samples without
        positives contribute 0.
    """
    x = control_points(pred_poses)
    y = control_points(gt_poses)
    y_sym = control_points(gt_poses, symmetric=True)
    dist, _ = _nearest_distance(x, y, y_sym, positive)
    has_pos = positive.any(dim=1, keepdim=True).float()
    return (score.float() * dist * has_pos).mean()


def adds_gt2pred_loss(
    pred_poses: torch.Tensor,
    score: torch.Tensor,
    gt_poses: torch.Tensor,
    positive: torch.Tensor,
    config: LossConfig | None = None,
) -> torch.Tensor:
    """Symmetric ADD-S from each positive label grasp to its nearest prediction, times that score."""
    config = config or LossConfig()
    y = control_points(gt_poses)  # labels as the query
    x = control_points(pred_poses)
    x_sym = control_points(pred_poses, symmetric=True)  # symmetric: equivalent on either side
    all_valid = torch.ones_like(positive)
    dist, idx = _nearest_distance(y, x, x_sym, all_valid)
    near_score = torch.gather(score.float(), 1, idx)
    masked = near_score * dist * positive.float()
    return (masked.sum(1) / _divisor(positive, config)).mean()


def grasp_losses(
    output: object,
    labels: PointLabels,
    config: LossConfig | None = None,
) -> dict[str, torch.Tensor]:
    """All grasp losses of one batch.

    Args:
        output: a :class:`pcfgrasp.models.GraspNetOutput` (or any object / mapping with ``points``,
            ``baseline``, ``approach``, ``score_logits``, ``width_logits`` and ``poses``).
        labels: labels of ``output.points`` (:func:`pcfgrasp.training.labels.point_labels`).
        config: weights and options.

    Returns:
        ``{"score", "width", "adds", "adds_gt2pred", "baseline", "approach", "total"}``, scalar tensors;
        ``total`` is the weighted sum (a term whose weight is 0 is reported but not computed: 0).
    """
    config = config or LossConfig()

    def get(name: str) -> torch.Tensor:
        value = output[name] if isinstance(output, Mapping) else getattr(output, name, None)
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"output: has no tensor {name!r}")
        return value

    points = get("points")
    if labels.positive.shape != points.shape[:2]:
        raise ValueError(
            f"labels: positive mask of shape {tuple(labels.positive.shape)} does not match the "
            f"{tuple(points.shape[:2])} network points"
        )
    score_logits = get("score_logits")
    score = torch.sigmoid(score_logits.float())
    zero = score_logits.new_zeros(())
    terms: dict[str, torch.Tensor] = {}
    terms["score"] = score_loss(score_logits, labels.positive, config.topk) if config.score_weight else zero
    terms["width"] = width_loss(get("width_logits"), labels, config) if config.width_weight else zero
    need_adds = config.adds_weight > 0 or config.adds_gt2pred_weight > 0
    gt = label_poses(points.float(), labels) if need_adds else None
    pred = get("poses").float() if need_adds else None
    terms["adds"] = adds_loss(pred, score, gt, labels.positive) if config.adds_weight else zero
    terms["adds_gt2pred"] = (
        adds_gt2pred_loss(pred, score, gt, labels.positive, config) if config.adds_gt2pred_weight else zero
    )
    baseline = get("baseline")
    terms["baseline"] = baseline_loss(baseline, labels, config) if config.baseline_weight else zero
    terms["approach"] = (
        approach_loss(get("approach"), baseline, labels, config) if config.approach_weight else zero
    )
    weights = {
        "score": config.score_weight,
        "width": config.width_weight,
        "adds": config.adds_weight,
        "adds_gt2pred": config.adds_gt2pred_weight,
        "baseline": config.baseline_weight,
        "approach": config.approach_weight,
    }
    terms["total"] = sum((weights[k] * terms[k] for k in LOSS_NAMES), start=zero)
    return terms
