"""Point counts on a fixed grid in each grasp's own frame (the local width head's input).

A parallel-jaw grasp at a contact point ``c`` with a unit closing direction ``b`` (from the contact toward
the other finger) and a unit approach direction ``a`` (orthogonal to ``b``) spans the frame
``x = b``, ``y = a x b``, ``z = a`` at ``c``. :func:`grasp_frame_occupancy` counts, for every grasp, the
points of a cloud that fall into each cell of a box grid laid out in that frame:

- along ``x`` (the closing axis): :data:`CLOSING_BINS` cells of :data:`CLOSING_STEP` from
  :data:`CLOSING_START` (a little behind the contact to past the hand's 8 cm opening), or, with
  ``closing_step``, finer cells over the same 12 cm (:func:`grid_cells`);
- across (``|y|``, folded, since the two finger sides are symmetric): :data:`LATERAL_BINS` cells of
  :data:`LATERAL_STEP` from 0;
- along ``z`` (the approach axis): :data:`APPROACH_BINS` cells of :data:`APPROACH_STEP` from
  :data:`APPROACH_START`.

Cell ``(i, j, k)`` is channel ``(i * LATERAL_BINS + j) * APPROACH_BINS + k``. Points on a lower cell edge
belong to that cell; points outside the box are not counted. The counts say how far the object extends
along the closing axis between the fingers, which is what the grasp's contact width is (Contact-GraspNet
and the paper instead predict the width from the per-point network features alone; that this grid predicts
it better is measured in ``docs/measurements.md``, section "Width head").

Implementation: the three frame coordinates of every (grasp, point) pair are batched matrix products,
computed in float32 with autocast off (the counts must not depend on bf16 rounding), in chunks of grasps
sized like the distance blocks of :mod:`pcfgrasp.ops.knn`, in place; the counts are one ``bincount`` per
chunk, with one extra cell per grasp that takes the points outside the grid (cheaper than selecting the
inside points first).
"""

from __future__ import annotations

import torch

from pcfgrasp.ops._validate import check_points, check_same
from pcfgrasp.ops.knn import row_chunks
from pcfgrasp.validation import check_number

__all__ = [
    "APPROACH_BINS",
    "APPROACH_START",
    "APPROACH_STEP",
    "CLOSING_BINS",
    "CLOSING_SPAN",
    "CLOSING_START",
    "CLOSING_STEP",
    "GRID_CELLS",
    "LATERAL_BINS",
    "LATERAL_STEP",
    "closing_bins",
    "grasp_frame_occupancy",
    "grid_cells",
]

#: Closing-axis cells: 12 of 1 cm from -1 cm (behind the contact) to 11 cm.
CLOSING_START, CLOSING_STEP, CLOSING_BINS = -0.01, 0.01, 12
#: Lateral cells (|y|, folded): 2 of 1 cm (the Panda finger pad is about 2 cm wide).
LATERAL_STEP, LATERAL_BINS = 0.01, 2
#: Approach-axis cells: 4 of 1.5 cm from -3 cm to 3 cm around the contact.
APPROACH_START, APPROACH_STEP, APPROACH_BINS = -0.03, 0.015, 4
#: Channels of one cloud's counts (with the default closing step).
GRID_CELLS = CLOSING_BINS * LATERAL_BINS * APPROACH_BINS
#: Length of the closing-axis span, metres (``CLOSING_BINS * CLOSING_STEP``).
CLOSING_SPAN = CLOSING_BINS * CLOSING_STEP


def closing_bins(closing_step: float = CLOSING_STEP, name: str = "closing_step") -> int:
    """Number of closing-axis cells of ``closing_step`` metres over the grid's 12 cm span.

    Raises:
        ValueError: ``closing_step`` (called ``name`` in the message) is not positive or does not divide
            12 cm into whole cells.
    """
    closing_step = check_number(closing_step, name, 0.0, what="a positive length in metres", open_lo=True)
    n = round(CLOSING_SPAN / closing_step)
    if n < 1 or abs(n * closing_step - CLOSING_SPAN) > 1e-9:
        raise ValueError(f"{name}: expected a step that divides {CLOSING_SPAN:g} m into whole cells "
                         f"(0.01, 0.005, 0.004, ...), got {closing_step!r}")
    return n


def grid_cells(closing_step: float = CLOSING_STEP) -> int:
    """Channels of one cloud's counts with closing-axis cells of ``closing_step`` metres."""
    return closing_bins(closing_step) * LATERAL_BINS * APPROACH_BINS


def grasp_frame_occupancy(
    contacts: torch.Tensor,
    baseline: torch.Tensor,
    approach: torch.Tensor,
    cloud: torch.Tensor,
    closing_step: float = CLOSING_STEP,
) -> torch.Tensor:
    """Count a cloud's points in the cells of a box grid in every grasp's frame (module docstring).

    Args:
        contacts: (B, N, 3) grasp contact points, metres, in the cloud's frame.
        baseline: (B, N, 3) unit closing directions (the frame's x axis), same frame.
        approach: (B, N, 3) unit approach directions orthogonal to ``baseline`` (the z axis).
        cloud: (B, M, 3) the points to count, metres, same frame.
        closing_step: length of a closing-axis cell, metres; it must divide the 12 cm span
            (:func:`closing_bins`).

    Returns:
        (B, N, :func:`grid_cells` ``(closing_step)``; :data:`GRID_CELLS` by default) float32 counts
        (whole numbers), on ``contacts``' device (zeros where
        ``N`` or ``M`` is 0).

    Raises:
        ValueError: a tensor of the wrong shape or dtype, mismatched batch sizes or devices, or a
            ``closing_step`` that does not divide the span.
    """
    n_closing = closing_bins(closing_step)
    cells = n_closing * LATERAL_BINS * APPROACH_BINS
    contacts = check_points(contacts, "contacts", min_points=0)
    baseline = check_points(baseline, "baseline", min_points=0)
    approach = check_points(approach, "approach", min_points=0)
    cloud = check_points(cloud, "cloud", min_points=0)
    for name, v in (("baseline", baseline), ("approach", approach)):
        if v.shape != contacts.shape:
            raise ValueError(f"{name}: expected the shape of contacts {tuple(contacts.shape)}, "
                             f"got {tuple(v.shape)}")
        check_same(v, name, contacts, "contacts")
    check_same(cloud, "cloud", contacts, "contacts")
    b, n, _ = contacts.shape
    m = cloud.shape[1]
    device = contacts.device
    out = torch.zeros(b, n, cells, dtype=torch.float32, device=device)
    if n == 0 or m == 0:
        return out
    with torch.autocast(device_type=device.type, enabled=False):
        c = contacts.float()
        x = baseline.float()
        z = approach.float()
        y = torch.cross(z, x, dim=-1)
        p = cloud.float()
        dump = cells  # one extra cell per grasp takes every point outside the grid
        for start, stop in row_chunks(n, b, m, device):
            rows = stop - start
            axes = torch.stack([x[:, start:stop], y[:, start:stop], z[:, start:stop]], dim=2)  # B,n,3,3
            # frame coordinates of every point: axes . (p - c) = axes . p - axes . c
            coords = torch.bmm(axes.reshape(b, rows * 3, 3), p.transpose(1, 2)).reshape(b, rows, 3, m)
            coords.sub_(axes @ c[:, start:stop, :, None])
            i = coords[:, :, 0].sub_(CLOSING_START).div_(closing_step).floor_()
            j = coords[:, :, 1].abs_().div_(LATERAL_STEP).floor_()
            k = coords[:, :, 2].sub_(APPROACH_START).div_(APPROACH_STEP).floor_()
            outside = (i < 0) | (i >= n_closing) | (j >= LATERAL_BINS) | (k < 0) | (k >= APPROACH_BINS)
            cell = i.mul_(LATERAL_BINS).add_(j).mul_(APPROACH_BINS).add_(k).masked_fill_(outside, dump)
            row = torch.arange(b * rows, device=device).reshape(b, rows, 1) * (dump + 1)  # int64: exact
            counts = torch.bincount((cell.long() + row).reshape(-1), minlength=b * rows * (dump + 1))
            out[:, start:stop] = counts.reshape(b, rows, dump + 1)[..., :dump].float()
    return out
