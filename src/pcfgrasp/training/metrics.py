"""Validation metrics: completion Chamfer, grasp pose errors, grasp precision and coverage, width bins.

Pose comparison. Two gripper poses ``T_a``, ``T_b`` (``(4, 4)``, gripper frame: origin at the hand
base, +z approach, +x closing; METHOD.md section 1) are compared by

- the **translation distance** ``|t_a - t_b|`` of their gripper-frame origins (metres), and
- the **rotation angle** of ``R_a^T R_b`` (radians, in ``[0, pi]``), the smaller of the angles to
  ``R_b`` and to ``R_b Rz(pi)``: the parallel-jaw gripper turned 180 degrees about its approach axis
  is the same physical grasp. The turn is about the gripper's z axis through its origin, so the origin,
  and hence the translation distance, is unchanged by it.

With column dot products ``d_k = <R_a e_k, R_b e_k>`` the traces are ``tr(R_a^T R_b) = d0 + d1 + d2``
and ``tr(R_a^T R_b Rz(pi)) = -d0 - d1 + d2``, so the symmetric angle is
``arccos((d2 + |d0 + d1| - 1) / 2)``.

A prediction *matches* a label grasp when the distance is at most ``max_distance`` (2 cm) and the angle
at most ``max_angle`` (30 degrees).

- **precision** (per view): the share of the ``top_k`` (10) highest-scored predictions that match at
  least one successful label grasp of the view (regardless of their scores: the grasps a planner would
  pick first). A view with fewer predictions uses them all; a view without label grasps counts all its
  selected predictions as misses.
- **coverage** (per view): the share of the view's label grasps matched by at least one prediction with
  a score above ``score_threshold`` (0.5).

Over a data set both are *micro* averages: total hits over total counts, which the functions here return
separately so that batches and processes can be summed before dividing.

- **width accuracy** (per positive network point): whether the argmax of the 10 width logits is the
  point's label bin (:func:`width_bin_counts`); with it the mean absolute error between the argmax bin's
  width and the label width. Positives are the network points within the label radius of a contact
  (:func:`pcfgrasp.training.labels.point_labels`), the points the width loss trains.
- **width label consistency** (per positive network point, labels only): whether the point's label bin
  (its nearest contact's) is the most common bin among *all* the label contacts within the label radius
  (:func:`width_label_consistency`). A network whose features cannot tell apart contacts closer than the
  radius can at best predict that most common bin, so this share estimates the ceiling of width accuracy
  for such a network; where it is low, the labels themselves disagree about the width at a point
  (contacts of grasps at several orientations).

Label grasps are the successful grasps of the view's object, rebuilt from their contact pairs
(:func:`label_grasp_poses`, exactly the stored grasps), in the same centred camera frame as the
predictions.
"""

from __future__ import annotations

import math

import torch

from pcfgrasp.geometry import WIDTH_BIN_VALUES, grasp_poses, width_to_bin
from pcfgrasp.ops import chamfer_distance

__all__ = [
    "batch_grasp_metrics",
    "chamfer_l1",
    "grasp_coverage",
    "grasp_precision",
    "label_grasp_poses",
    "match_matrix",
    "pose_errors",
    "width_bin_counts",
    "width_label_consistency",
]


def _check_poses(x: torch.Tensor, name: str) -> None:
    if not isinstance(x, torch.Tensor) or x.dim() < 2 or tuple(x.shape[-2:]) != (4, 4):
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name}: expected a tensor of poses (..., 4, 4), got {shape}")


def pose_errors(
    pred: torch.Tensor, label: torch.Tensor, symmetric: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pairwise translation distances and rotation angles between two sets of gripper poses.

    Args:
        pred: (P, 4, 4) poses (any common frame; metres).
        label: (L, 4, 4) poses in the same frame.
        symmetric: take the gripper's 180-degree symmetry about its approach axis into account.

    Returns:
        ``(distance (P, L) metres, angle (P, L) radians in [0, pi])`` in ``pred``'s float dtype.
    """
    _check_poses(pred, "pred")
    _check_poses(label, "label")
    if pred.dim() != 3 or label.dim() != 3:
        raise ValueError(
            f"pred, label: expected (P, 4, 4) and (L, 4, 4), got {tuple(pred.shape)} and {tuple(label.shape)}"
        )
    dtype = pred.dtype if pred.dtype.is_floating_point else torch.float32
    a = pred.to(dtype)
    b = label.to(device=pred.device, dtype=dtype)
    if a.shape[0] == 0 or b.shape[0] == 0:
        empty = a.new_zeros((a.shape[0], b.shape[0]))
        return empty, empty.clone()
    dist = torch.cdist(a[:, :3, 3], b[:, :3, 3])
    d = [a[:, :3, k] @ b[:, :3, k].T for k in range(3)]  # (P, L) column dot products
    trace = d[0] + d[1] + d[2]
    if symmetric:
        trace = torch.maximum(trace, d[2] - d[0] - d[1])
    angle = torch.arccos(((trace - 1.0) * 0.5).clamp(-1.0, 1.0))
    return dist, angle


def match_matrix(
    pred: torch.Tensor, label: torch.Tensor, max_distance: float = 0.02, max_angle: float = math.radians(30.0)
) -> torch.Tensor:
    """(P, L) bool, prediction ``i`` is within ``max_distance`` m and ``max_angle`` rad of label ``j``.

    The gripper's 180-degree symmetry is taken into account (:func:`pose_errors`).
    """
    if not (max_distance > 0 and math.isfinite(max_distance)):
        raise ValueError(f"max_distance: expected a positive number of metres, got {max_distance!r}")
    if not 0 < max_angle <= math.pi:
        raise ValueError(f"max_angle: expected an angle in (0, pi] radians, got {max_angle!r}")
    dist, angle = pose_errors(pred, label)
    return (dist <= max_distance) & (angle <= max_angle)


def _check_scores(scores: torch.Tensor, poses: torch.Tensor) -> None:
    if not isinstance(scores, torch.Tensor) or tuple(scores.shape) != tuple(poses.shape[:1]):
        shape = tuple(scores.shape) if isinstance(scores, torch.Tensor) else type(scores).__name__
        raise ValueError(f"scores: expected shape ({poses.shape[0]},) like pred_poses, got {shape}")


def grasp_precision(
    pred_poses: torch.Tensor,
    scores: torch.Tensor,
    label_poses: torch.Tensor,
    top_k: int = 10,
    max_distance: float = 0.02,
    max_angle: float = math.radians(30.0),
) -> tuple[int, int]:
    """Hits and count of the precision of one view's top-scored predictions.

    Args:
        pred_poses: (P, 4, 4) predicted grasps.
        scores: (P,) their scores.
        label_poses: (L, 4, 4) the successful label grasps (L may be 0).
        top_k: predictions considered (the ``min(top_k, P)`` highest scores).
        max_distance: metres.
        max_angle: radians.

    Returns:
        ``(hits, count)``: how many of the ``count = min(top_k, P)`` selected predictions match a label.
    """
    _check_poses(pred_poses, "pred_poses")
    _check_scores(scores, pred_poses)
    if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
        raise ValueError(f"top_k: expected a positive integer, got {top_k!r}")
    k = min(top_k, int(pred_poses.shape[0]))
    if k == 0:
        return 0, 0
    top = torch.topk(scores.float(), k).indices
    if label_poses.shape[0] == 0:
        return 0, k
    hit = match_matrix(pred_poses[top], label_poses, max_distance, max_angle).any(dim=1)
    return int(hit.sum()), k


def grasp_coverage(
    pred_poses: torch.Tensor,
    scores: torch.Tensor,
    label_poses: torch.Tensor,
    score_threshold: float = 0.5,
    max_distance: float = 0.02,
    max_angle: float = math.radians(30.0),
) -> tuple[int, int]:
    """Covered and count of one view's label grasps.

    Args:
        pred_poses: (P, 4, 4) predicted grasps.
        scores: (P,) their scores; only predictions with ``score > score_threshold`` count.
        label_poses: (L, 4, 4) successful label grasps.
        score_threshold: the score a prediction must exceed.
        max_distance: metres.
        max_angle: radians.

    Returns:
        ``(covered, L)``: how many label grasps have a matching prediction.
    """
    _check_poses(pred_poses, "pred_poses")
    _check_poses(label_poses, "label_poses")
    _check_scores(scores, pred_poses)
    n_label = int(label_poses.shape[0])
    keep = scores.float() > float(score_threshold)
    if n_label == 0 or not bool(keep.any()):
        return 0, n_label
    covered = match_matrix(pred_poses[keep], label_poses, max_distance, max_angle).any(dim=0)
    return int(covered.sum()), n_label


def label_grasp_poses(contact_pairs: torch.Tensor, approach: torch.Tensor) -> torch.Tensor:
    """The label grasps' gripper poses from their contact pairs.

    Args:
        contact_pairs: (..., G, 2, 3) the two finger contacts of each grasp, metres.
        approach: (..., G, 3) approach directions.

    Returns:
        (..., G, 4, 4) poses with contact 0 on the -x finger, baseline toward contact 1 and the
        contact distance as the width: the stored grasps.
    """
    c0, c1 = contact_pairs[..., 0, :], contact_pairs[..., 1, :]
    diff = c1 - c0
    width = torch.linalg.vector_norm(diff, dim=-1)
    return grasp_poses(c0, approach, diff, width)


def batch_grasp_metrics(
    poses: torch.Tensor,
    scores: torch.Tensor,
    contact_pairs: torch.Tensor,
    approach: torch.Tensor,
    valid: torch.Tensor,
    top_k: int = 10,
    score_threshold: float = 0.5,
    max_distance: float = 0.02,
    max_angle: float = math.radians(30.0),
) -> dict[str, int]:
    """Precision and coverage counts of a batch (sum them over batches, then divide).

    Args:
        poses: (B, N, 4, 4) predicted grasps (``GraspNetOutput.poses``).
        scores: (B, N) their scores.
        contact_pairs: (B, G, 2, 3) label grasps, same frame.
        approach: (B, G, 3) their approach directions.
        valid: (B, G) bool, False for padding.
        top_k, score_threshold, max_distance, max_angle: see :func:`grasp_precision` and
            :func:`grasp_coverage`.

    Returns:
        ``{"precision_hits", "precision_count", "coverage_hits", "coverage_count"}``.
    """
    labels = label_grasp_poses(contact_pairs.float(), approach.float())
    out = {"precision_hits": 0, "precision_count": 0, "coverage_hits": 0, "coverage_count": 0}
    for i in range(poses.shape[0]):
        lab = labels[i][valid[i]]
        h, c = grasp_precision(poses[i], scores[i], lab, top_k, max_distance, max_angle)
        out["precision_hits"] += h
        out["precision_count"] += c
        h, c = grasp_coverage(poses[i], scores[i], lab, score_threshold, max_distance, max_angle)
        out["coverage_hits"] += h
        out["coverage_count"] += c
    return out


def width_bin_counts(
    width_logits: torch.Tensor,
    label_bin: torch.Tensor,
    label_width: torch.Tensor,
    positive: torch.Tensor,
    baseline: torch.Tensor | None = None,
    label_baseline: torch.Tensor | None = None,
    max_angle: float = math.radians(30.0),
) -> dict[str, float]:
    """Width-bin hits and absolute width errors over the positive points (sum over batches, then divide).

    A point's label width is that of its nearest label contact, whose grasp may close along another axis
    than the one the network predicts there (a mug's rim point has a grasp across the wall and one across
    the whole mug). With ``baseline`` and ``label_baseline`` the hits are also counted over the positives
    whose predicted closing axis lies within ``max_angle`` of the label's (either sign): the width
    accuracy of the grasps the network actually proposes.

    Args:
        width_logits: (B, N, 10) predicted width-bin logits (``GraspNetOutput.width_logits``).
        label_bin: (B, N) int64 label width bin of every point (any value at negatives).
        label_width: (B, N) label contact width of every point, metres.
        positive: (B, N) bool, the points that carry a label.
        baseline: (B, N, 3) predicted unit closing directions, or None.
        label_baseline: (B, N, 3) the label contacts' unit closing directions
            (:attr:`pcfgrasp.training.labels.PointLabels.baseline`), or None.
        max_angle: the alignment tolerance, radians.

    Returns:
        ``{"width_hits", "width_count", "width_abs_error"}``: positives whose argmax bin is the label bin,
        the number of positives, and the sum over positives of ``|bin width of the argmax - label
        width|`` in metres (the bin widths of :data:`pcfgrasp.geometry.WIDTH_BIN_VALUES`); with both
        baselines also ``"width_aligned_hits"`` and ``"width_aligned_count"``.
    """
    if width_logits.dim() != 3 or width_logits.shape[-1] != len(WIDTH_BIN_VALUES):
        raise ValueError(
            f"width_logits: expected shape (B, N, {len(WIDTH_BIN_VALUES)}), got {tuple(width_logits.shape)}"
        )
    for name, t in (("label_bin", label_bin), ("label_width", label_width), ("positive", positive)):
        if t.shape != width_logits.shape[:2]:
            raise ValueError(f"{name}: expected shape {tuple(width_logits.shape[:2])}, got {tuple(t.shape)}")
    pos = positive.bool()
    pred = width_logits.argmax(dim=-1)[pos]
    values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=torch.float32, device=width_logits.device)
    err = (values[pred] - label_width[pos].float()).abs()
    hit = pred == label_bin[pos]
    out = {
        "width_hits": float(hit.sum()),
        "width_count": float(pos.sum()),
        "width_abs_error": float(err.sum()),
    }
    if (baseline is None) != (label_baseline is None):
        raise ValueError("baseline: give both baseline and label_baseline, or neither")
    if baseline is not None and label_baseline is not None:
        for name, t in (("baseline", baseline), ("label_baseline", label_baseline)):
            want = (*width_logits.shape[:2], 3)
            if t.shape != want:
                raise ValueError(f"{name}: expected shape {want}, got {tuple(t.shape)}")
        cos = (baseline[pos].float() * label_baseline[pos].float()).sum(-1).abs()
        aligned = cos >= math.cos(max_angle)
        out["width_aligned_hits"] = float((hit & aligned).sum())
        out["width_aligned_count"] = float(aligned.sum())
    return out


def width_label_consistency(
    points: torch.Tensor,
    contact_points: torch.Tensor,
    contact_width: torch.Tensor,
    contact_valid: torch.Tensor,
    label_bin: torch.Tensor,
    positive: torch.Tensor,
    radius: float,
) -> dict[str, float]:
    """How often a point's width label is the most common width bin of the label contacts around it.

    For every positive point, the width bins of all valid contacts closer than ``radius`` (strictly, as
    :func:`~pcfgrasp.training.labels.point_labels`) are counted; the point is consistent when its label bin
    is among the most common ones (ties count as consistent, so the share is an optimistic ceiling).

    Args:
        points: (B, N, 3) network points, metres.
        contact_points: (B, C, 3) label contacts, same frame (``ContactSet.points``).
        contact_width: (B, C) their grasp widths, metres.
        contact_valid: (B, C) bool, the contacts that exist.
        label_bin: (B, N) int64 label bin of every point (``PointLabels.width_bin``).
        positive: (B, N) bool, the labelled points (``PointLabels.positive``).
        radius: the label radius, metres (> 0).

    Returns:
        ``{"width_consistent", "width_count"}``: consistent positives and positives (sum over batches,
        then divide).
    """
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
    b, n = points.shape[:2]
    if contact_points.dim() != 3 or contact_points.shape[0] != b or contact_points.shape[-1] != 3:
        raise ValueError(f"contact_points: expected shape ({b}, C, 3), got {tuple(contact_points.shape)}")
    c = contact_points.shape[1]
    for name, t, shape in (("contact_width", contact_width, (b, c)), ("contact_valid", contact_valid, (b, c)),
                           ("label_bin", label_bin, (b, n)), ("positive", positive, (b, n))):
        if tuple(t.shape) != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {tuple(t.shape)}")
    if not float(radius) > 0:
        raise ValueError(f"radius: expected a positive number of metres, got {radius!r}")
    consistent = 0
    count = 0
    bins = len(WIDTH_BIN_VALUES)
    with torch.no_grad():
        for i in range(b):
            pos = positive[i].bool()
            if not pos.any():
                continue
            cv = contact_valid[i].bool()
            cp = contact_points[i][cv].float()
            cb = width_to_bin(contact_width[i][cv].float())
            p = points[i][pos].float()
            near = torch.cdist(p, cp) < float(radius)  # (P, C')
            hist = near.float() @ torch.nn.functional.one_hot(cb, bins).float()  # (P, bins)
            lab = label_bin[i][pos].long()
            best = hist.max(dim=1).values
            own = hist.gather(1, lab[:, None])[:, 0]
            consistent += int(((own >= best) & (best > 0)).sum())
            count += int(pos.sum())
    return {"width_consistent": float(consistent), "width_count": float(count)}


def chamfer_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-view L1 Chamfer distance ``(mean sqrt d1 + mean sqrt d2) / 2`` (PCN's CD-L1), metres.

    Args:
        pred: (B, M, 3) completed points.
        target: (B, Q, 3) target surface samples, same frame.

    Returns:
        (B,) float32 distances (:func:`pcfgrasp.ops.chamfer_distance` with ``kind="l1"``).
    """
    return chamfer_distance(pred.float(), target.float(), kind="l1")
