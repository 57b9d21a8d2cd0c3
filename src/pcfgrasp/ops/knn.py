"""k nearest neighbours and the exact squared-distance kernel shared by the other operators.

All distances in :mod:`pcfgrasp.ops` are computed *directly*, coordinate by coordinate, as
``(x1 - x2)**2 + (y1 - y2)**2 + (z1 - z2)**2`` in the input's dtype (the order of operations of the
PointNet++ CUDA kernels), never through the ``|a|^2 + |b|^2 - 2 a.b`` expansion: the expansion cancels
catastrophically for nearby points (a point's distance to itself is not exactly 0), which would make ball
query membership and nearest-neighbour choices differ from a brute-force reference.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch

from pcfgrasp.ops._validate import check_int, check_points, check_same

__all__ = ["knn", "pairwise_sqdist"]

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
