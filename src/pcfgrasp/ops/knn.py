"""k nearest neighbours and the exact squared-distance kernel shared by the other operators.

All distances in :mod:`pcfgrasp.ops` are computed *directly*, coordinate by coordinate, as
``(x1 - x2)**2 + (y1 - y2)**2 + (z1 - z2)**2`` in the input's dtype (the order of operations of the
PointNet++ CUDA kernels), never through the ``|a|^2 + |b|^2 - 2 a.b`` expansion: the expansion cancels
catastrophically for nearby points (a point's distance to itself is not exactly 0), which would make ball
query membership and nearest-neighbour choices differ from a brute-force reference. The one place that uses
the expansion, :func:`nearest_point`, only ranks candidates with it and proves each choice against a
rounding-error bound (brute force where the bound cannot decide), so its results are the exact ones.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch

from pcfgrasp.ops._validate import check_int, check_points, check_same

__all__ = ["knn", "nearest_point", "pairwise_sqdist"]

# Elements (B * rows * N) of one distance block: ~1 MiB of float32 on the CPU keeps a block in cache
# (why: docs/measurements.md, section "Distance blocks"); big blocks on accelerators.
_CPU_BLOCK = 1 << 18
_GPU_BLOCK = 1 << 26


def row_chunks(rows: int, batch: int, cols: int, device: torch.device) -> Iterator[tuple[int, int]]:
    """Yield ``(start, stop)`` ranges over ``rows`` so that one block holds about a cache's worth."""
    budget = _CPU_BLOCK if device.type == "cpu" else _GPU_BLOCK
    step = max(1, budget // max(1, batch * cols))
    for start in range(0, rows, step):
        yield start, min(rows, start + step)


def sqdist_block(
    a: torch.Tensor, b: torch.Tensor, out: torch.Tensor | None = None, tmp: torch.Tensor | None = None
) -> torch.Tensor:
    """Squared distances between all pairs, ``(B, M, 3) x (B, N, 3) -> (B, M, N)``, computed directly.

    ``out`` and ``tmp`` are optional ``(B, M, N)`` buffers. Not differentiable by design (used under
    ``torch.no_grad`` to find indices; differentiable values are recomputed with :func:`sqdist_pairs`).
    """
    d = torch.sub(a[..., 0:1], b[..., 0].unsqueeze(1), out=out)
    d.mul_(d)
    t = torch.sub(a[..., 1:2], b[..., 1].unsqueeze(1), out=tmp)
    t.mul_(t)
    d.add_(t)
    torch.sub(a[..., 2:3], b[..., 2].unsqueeze(1), out=t)
    t.mul_(t)
    d.add_(t)
    return d


def sqdist_pairs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared distances of matched points, ``(..., 3) x (..., 3) -> (...)``, differentiable.

    Uses the same operation order as :func:`sqdist_block`, so values agree bit for bit.
    """
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    dz = a[..., 2] - b[..., 2]
    return dx * dx + dy * dy + dz * dz


def pairwise_sqdist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """All pairwise squared Euclidean distances, computed exactly (no ``a.b`` expansion).

    Args:
        a: ``(B, M, 3)`` float32/float64 points, metres.
        b: ``(B, N, 3)`` points on the same device and with the same dtype, metres.

    Returns:
        ``(B, M, N)`` squared distances, square metres. Not differentiable (returned detached).
    """
    check_points(a, "a", min_points=0)
    check_points(b, "b", min_points=0)
    check_same(b, "b", a, "a")
    with torch.no_grad():
        return sqdist_block(a, b)


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` nearest points of every query point (exact, brute force, batched).

    Like PyTorch3D's ``knn_points`` for fixed-size clouds; the neighbour search used by PointNet++
    (Qi et al., "PointNet++: Deep Hierarchical Feature Learning on Point Sets in a Metric Space",
    NeurIPS 2017) for feature propagation.

    Args:
        query: ``(B, M, 3)`` float32/float64 query points, metres.
        points: ``(B, N, 3)`` points to search, same device and dtype as ``query``, metres.
        k: number of neighbours, ``1 <= k <= N``.

    Returns:
        A tuple ``(dists, idx)``:

        - ``dists``: ``(B, M, k)`` squared Euclidean distances in square metres, ascending along the last
          dim. Differentiable with respect to ``query`` and ``points`` (the neighbour choice is not).
        - ``idx``: ``(B, M, k)`` int64 indices into dim 1 of ``points``. Neighbours at exactly equal
          distance (duplicate points) come in an unspecified order.

    Raises:
        ValueError: on a bad shape, dtype or device (naming the argument), or ``k > N``.
    """
    check_points(query, "query", min_points=0)
    check_points(points, "points", min_points=1)
    check_same(points, "points", query, "query")
    k = check_int(k, "k", minimum=1)
    batch, m, _ = query.shape
    n = points.shape[1]
    if k > n:
        raise ValueError(f"k: expected k <= N = {n} (the number of points), got {k}")
    dists = query.new_empty(batch, m, k)
    idx = torch.empty(batch, m, k, dtype=torch.long, device=query.device)
    with torch.no_grad():
        q = query.detach()
        p = points.detach()
        for start, stop in row_chunks(m, batch, n, query.device):
            d2 = sqdist_block(q[:, start:stop], p)
            vals, ids = torch.topk(d2, k, dim=-1, largest=False, sorted=True)
            dists[:, start:stop] = vals
            idx[:, start:stop] = ids
    if torch.is_grad_enabled() and (query.requires_grad or points.requires_grad):
        from pcfgrasp.ops.group import group

        dists = sqdist_pairs(query.unsqueeze(2), group(points, idx))
    return dists, idx


#: Safety factor on the rounding-error bound of :func:`nearest_point`'s expanded scores (12 eps * scale).
_EXPANSION_ERROR = 24.0


def nearest_point(query: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The nearest point of every query point: exact, the lowest index among equidistant ones.

    The same result as ``pairwise_sqdist(query, points).min(-1)`` (squared distances computed directly;
    ties to the lowest index), found faster: the points are ranked by the expanded score
    ``s_j = |p_j|^2 - 2 q.p_j`` (one batched matrix product per cache-sized block of queries, coordinates
    centred on the queries' mean), and the best-ranked point ``j1`` is accepted when the runner-up's score
    exceeds it by more than a bound on the scores' rounding error: with ``e = 12 eps max(|q|^2, |p|^2)``
    per score (a sum of three squares, a three-term dot product and one addition) and the true nearest
    point no farther from the centre than ``|q| + |q - p_j1|``, a gap above ``e_j1 + e_nearest`` (times a
    safety factor of 2) leaves no other candidate. Queries whose gap is smaller (near-ties, duplicates)
    are searched by brute force. Distances returned are recomputed directly for the chosen pairs, so they
    equal the brute-force values bit for bit. Used to label network points from thousands of label
    contacts (:func:`pcfgrasp.training.labels.point_labels`), where it is about 3x faster than
    :func:`knn` with ``k = 1``. With ``torch.get_float32_matmul_precision()`` other than ``"highest"``
    (matrix products in reduced precision) float32 inputs are searched by brute force.

    Args:
        query: ``(B, M, 3)`` float32/float64 query points, metres.
        points: ``(B, N, 3)`` points to search (``N >= 1``), same device and dtype as ``query``, metres.

    Returns:
        A tuple ``(sqdist, idx)``: ``(B, M)`` squared distances to the nearest point (square metres, not
        differentiable) and ``(B, M)`` int64 indices into dim 1 of ``points``.

    Raises:
        ValueError: on a bad shape, dtype or device, naming the argument.
    """
    check_points(query, "query", min_points=0)
    check_points(points, "points", min_points=1)
    check_same(points, "points", query, "query")
    batch, m, _ = query.shape
    n = points.shape[1]
    idx = torch.zeros(batch, m, dtype=torch.long, device=query.device)
    if batch == 0 or m == 0:
        return query.new_zeros(batch, m), idx
    with torch.no_grad():
        q, p = query.detach(), points.detach()
        if q.dtype == torch.float32 and torch.get_float32_matmul_precision() != "highest":
            for start, stop in row_chunks(m, batch, n, q.device):
                idx[:, start:stop] = sqdist_block(q[:, start:stop], p).argmin(dim=-1)
        else:
            _ranked_nearest(q, p, idx)
        nearest = torch.gather(p, 1, idx.unsqueeze(-1).expand(-1, -1, 3))
        return sqdist_pairs(q, nearest), idx


def _ranked_nearest(q: torch.Tensor, p: torch.Tensor, idx: torch.Tensor) -> None:
    """:func:`nearest_point`'s search: ranked by the expanded score, proven or searched by brute force."""
    batch, m, _ = q.shape
    n = p.shape[1]
    eps = torch.finfo(q.dtype).eps
    centre = q.mean(dim=1, keepdim=True)
    qc, pc = q - centre, p - centre
    q_norm2 = qc.square().sum(-1)  # (B, M)
    big = torch.finfo(q.dtype).max
    # exact duplicates (label contacts shared by several grasps) would tie with their first copy and make
    # every query near them undecidable: only the first copy (the lowest index, the brute-force answer)
    # takes part in the ranking
    p_norm2 = pc.square().sum(-1).masked_fill(_later_duplicates(p), big)  # (B, N)
    pc_t = pc.transpose(1, 2)
    for start, stop in row_chunks(m, batch, n, q.device):
        score = torch.baddbmm(p_norm2.unsqueeze(1), qc[:, start:stop], pc_t, alpha=-2.0)  # (B, rows, N)
        best, j1 = score.min(dim=-1)
        if n > 1:
            runner_up = score.scatter_(-1, j1.unsqueeze(-1), big).amin(dim=-1)
        else:
            runner_up = torch.full_like(best, big)
        idx[:, start:stop] = j1
        qn2 = q_norm2[:, start:stop]
        pn2 = torch.gather(p_norm2, 1, j1)
        d1 = sqdist_pairs(qc[:, start:stop], torch.gather(pc, 1, j1.unsqueeze(-1).expand(-1, -1, 3)))
        reach = (qn2.sqrt() + d1.sqrt()).square()  # the true nearest lies within this squared radius
        bound = _EXPANSION_ERROR * eps * (torch.maximum(qn2, pn2) + torch.maximum(qn2, reach))
        unsure = ~(runner_up - best > bound)  # also catches NaN
        if bool(unsure.any()):
            bs, rs = torch.nonzero(unsure, as_tuple=True)
            d2 = sqdist_pairs(q[bs, start + rs].unsqueeze(1), p[bs])  # (U, N), computed directly
            idx[bs, start + rs] = d2.argmin(dim=-1)


def _later_duplicates(p: torch.Tensor) -> torch.Tensor:
    """``(B, N)`` bool: True where ``p[b, j]`` equals an earlier point ``p[b, i]``, ``i < j``, exactly.

    A stable lexicographic sort (z, then y, then x) puts identical points next to each other in index
    order; every point equal to its predecessor there is a later copy.
    """
    order = torch.arange(p.shape[1], device=p.device).expand(p.shape[0], -1)
    for axis in (2, 1, 0):
        key = torch.gather(p[..., axis], 1, order)
        order = torch.gather(order, 1, torch.sort(key, dim=1, stable=True).indices)
    sorted_p = torch.gather(p, 1, order.unsqueeze(-1).expand(-1, -1, 3))
    same = (sorted_p[:, 1:] == sorted_p[:, :-1]).all(dim=-1)
    later = torch.zeros(p.shape[:2], dtype=torch.bool, device=p.device)
    later[:, 1:] = same
    return torch.zeros_like(later).scatter_(1, order, later)
