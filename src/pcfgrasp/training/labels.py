"""Per-point grasp labels from an object's grasp contacts (Contact-GraspNet's, METHOD.md section 2).

Every successful grasp gives two contact points ``c0, c1`` (where the finger pads touch the object).
Each contact carries the grasp's approach (the gripper's z axis), its baseline (the unit vector toward
the *other* contact) and the grasp width ``|c0 - c1|``. A network point is *positive* if its nearest
contact lies strictly within ``radius`` (paper: 2 mm; Contact-GraspNet: 5 mm) and then takes that
contact's labels. With these labels, ``grasp_poses(point, approach, baseline, width)`` is the labelled
grasp moved to the point (exactly the original grasp when the point is its contact ``c0``; the grasp
turned 180 degrees about its approach, the same physical grasp, at ``c1``).

Everything is torch, batched, in the frame of the network input (the mean-centred camera frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from pcfgrasp.geometry import WIDTH_BIN_VALUES, width_to_bin
from pcfgrasp.ops import nearest_point

__all__ = ["DEFAULT_LABEL_RADIUS", "ContactSet", "PointLabels", "expand_contact_pairs", "point_labels"]

#: Positive-label radius of the paper and the authors' config (``max_radius: 0.002``), metres.
#: Contact-GraspNet uses 0.005.
DEFAULT_LABEL_RADIUS: float = 0.002
_NUM_BINS = len(WIDTH_BIN_VALUES)
_FAR = 1.0e6  # metres: where padding contacts are moved so that no point can pick them


@dataclass
class ContactSet:
    """Per-contact labels of a batch of objects (each grasp contributes two contacts).

    Attributes:
        points: (B, C, 3) contact points, metres.
        approach: (B, C, 3) unit approach directions of their grasps.
        baseline: (B, C, 3) unit vectors toward the other contact of the same grasp.
        width: (B, C) grasp widths ``|c0 - c1|``, metres.
        valid: (B, C) bool: False for padding (objects with fewer grasps than others in the batch).
    """

    points: torch.Tensor
    approach: torch.Tensor
    baseline: torch.Tensor
    width: torch.Tensor
    valid: torch.Tensor


@dataclass
class PointLabels:
    """Per-point labels of the network points.

    Negative points get zero directions, zero width, bin 0 and an all-zero one-hot; the losses only
    use these fields at positives.

    Attributes:
        positive: (B, N) bool, the nearest contact is closer than the radius.
        baseline: (B, N, 3) unit baseline of the nearest contact (zeros at negatives).
        approach: (B, N, 3) unit approach of the nearest contact (zeros at negatives).
        width: (B, N) contact width, metres (0 at negatives).
        width_bin: (B, N) int64 width bin of ``width`` (0 at negatives).
        width_one_hot: (B, N, 10) float one-hot of ``width_bin`` (zeros at negatives).
        nearest: (B, N) int64 index of the nearest valid contact (-1 when a sample has none).
        distance: (B, N) distance to that contact, metres (inf when a sample has none).
    """

    positive: torch.Tensor
    baseline: torch.Tensor
    approach: torch.Tensor
    width: torch.Tensor
    width_bin: torch.Tensor
    width_one_hot: torch.Tensor
    nearest: torch.Tensor
    distance: torch.Tensor

    @property
    def bin_width(self) -> torch.Tensor:
        """(B, N) the width value of each point's bin (metres), as used for the label poses."""
        values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=self.width.dtype, device=self.width.device)
        return values[self.width_bin]

    @property
    def num_positive(self) -> torch.Tensor:
        """(B,) number of positive points per sample."""
        return self.positive.sum(dim=1)


def _check(x: torch.Tensor, name: str, shape: tuple[int | None, ...]) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if x.dim() != len(shape) or any(s is not None and x.shape[i] != s for i, s in enumerate(shape)):
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")
    return x


def expand_contact_pairs(
    contact_pairs: torch.Tensor, approach: torch.Tensor, valid: torch.Tensor | None = None
) -> ContactSet:
    """Per-contact labels from grasps given as contact pairs.

    Args:
        contact_pairs: (B, G, 2, 3) the two contacts of each successful grasp, metres.
        approach: (B, G, 3) approach directions of the grasps (the gripper z axis; normalised here).
        valid: (B, G) bool, False for padding grasps; None means all valid.

    Returns:
        A :class:`ContactSet` with ``C = 2G`` contacts: all first contacts, then all second contacts.
        Contact 0's baseline points toward contact 1 and vice versa.
    """
    _check(contact_pairs, "contact_pairs", (None, None, 2, 3))
    b, g = contact_pairs.shape[:2]
    _check(approach, "approach", (b, g, 3))
    if valid is None:
        valid = torch.ones(b, g, dtype=torch.bool, device=contact_pairs.device)
    _check(valid, "valid", (b, g))
    c0, c1 = contact_pairs[:, :, 0], contact_pairs[:, :, 1]
    diff = c1 - c0
    width = torch.linalg.vector_norm(diff, dim=-1)
    base = diff / width.clamp_min(1e-12).unsqueeze(-1)
    a = F.normalize(approach.to(contact_pairs.dtype), dim=-1)
    return ContactSet(
        points=torch.cat([c0, c1], dim=1),
        approach=torch.cat([a, a], dim=1),
        baseline=torch.cat([base, -base], dim=1),
        width=torch.cat([width, width], dim=1),
        valid=torch.cat([valid, valid], dim=1).bool(),
    )


def point_labels(
    points: torch.Tensor,
    contacts: ContactSet,
    radius: float = DEFAULT_LABEL_RADIUS,
) -> PointLabels:
    """Label every network point from its nearest contact.

    Args:
        points: (B, N, 3) network points (the grasp contacts the network predicts at), same frame as the
            contacts, metres.
        contacts: the object's contacts (:func:`expand_contact_pairs`), ``C >= 0`` per sample.
        radius: a point is positive when its nearest valid contact is closer than this (strictly), metres.

    Returns:
        :class:`PointLabels` (no gradient).
    """
    _check(points, "points", (None, None, 3))
    b, n = points.shape[:2]
    c = contacts.points.shape[1] if isinstance(contacts.points, torch.Tensor) else -1
    _check(contacts.points, "contacts.points", (b, None, 3))
    _check(contacts.approach, "contacts.approach", (b, c, 3))
    _check(contacts.baseline, "contacts.baseline", (b, c, 3))
    _check(contacts.width, "contacts.width", (b, c))
    _check(contacts.valid, "contacts.valid", (b, c))
    try:
        r = float(radius)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"radius: expected a positive number of metres, got {radius!r}") from exc
    if not r > 0:
        raise ValueError(f"radius: expected a positive number of metres, got {radius!r}")
    dtype, device = points.dtype, points.device
    with torch.no_grad():
        valid = contacts.valid.to(device=device, dtype=torch.bool)
        has_any = valid.any(dim=1)  # (B,)
        if c == 0:
            sq = torch.full((b, n), float("inf"), dtype=dtype, device=device)
            nearest = torch.zeros((b, n), dtype=torch.long, device=device)
        else:
            cpts = contacts.points.to(device=device, dtype=dtype)
            cpts = torch.where(valid.unsqueeze(-1), cpts, torch.full_like(cpts, _FAR))
            sq, nearest = nearest_point(points.detach(), cpts)
        positive = has_any[:, None] & (sq < r * r)
        dist = torch.where(has_any[:, None], sq.clamp_min(0).sqrt(), torch.full_like(sq, float("inf")))
        nearest_out = torch.where(has_any[:, None], nearest, torch.full_like(nearest, -1))
        zero = torch.zeros((), dtype=dtype, device=device)

        def take(x: torch.Tensor) -> torch.Tensor:
            x = x.to(device=device, dtype=dtype)
            if c == 0:
                return x.new_zeros((b, n, *x.shape[2:]))
            index = nearest.reshape(b, n, *([1] * (x.dim() - 2))).expand(b, n, *x.shape[2:])
            return torch.gather(x, 1, index)

        pos3 = positive.unsqueeze(-1)
        baseline = torch.where(pos3, take(contacts.baseline), zero)
        approach = torch.where(pos3, take(contacts.approach), zero)
        width = torch.where(positive, take(contacts.width), zero)
        width_bin = torch.where(positive, width_to_bin(width), torch.zeros_like(nearest))
        one_hot = F.one_hot(width_bin, _NUM_BINS).to(dtype) * pos3.to(dtype)
    return PointLabels(
        positive=positive,
        baseline=baseline,
        approach=approach,
        width=width,
        width_bin=width_bin,
        width_one_hot=one_hot,
        nearest=nearest_out,
        distance=dist,
    )
