"""Gathering per-point features by neighbour indices (PointNet++ "grouping")."""

from __future__ import annotations

import torch

from pcfgrasp.ops._validate import check_float_tensor, check_index

__all__ = ["group"]


def group(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``x`` by index, batched: ``out[b, m, k] = x[b, idx[b, m, k]]``.

    The grouping operation of PointNet++ (Qi et al., "PointNet++: Deep Hierarchical Feature Learning on
    Point Sets in a Metric Space", NeurIPS 2017), channels-last. It works for coordinates (``C = 3``,
    metres) and for features alike, and is implemented as one ``index_select`` on the flattened batch, so
    its backward is an ``index_add`` (no ``(B, M, K, C)`` index tensor is built).

    Args:
        x: ``(B, N, C)`` floating-point tensor (float32/float64; float16/bfloat16 accepted too): point
            coordinates (metres) or per-point features.
        idx: ``(B, M, K)`` (or ``(B, M)``) int64/int32 indices into dim 1 of ``x``, on the same device;
            every value must lie in ``[0, N)``.

    Returns:
        ``(B, M, K, C)`` (or ``(B, M, C)`` for a 2-D ``idx``) tensor with the dtype and device of ``x``,
        differentiable with respect to ``x`` (gradients of repeated indices are summed).

    Raises:
        ValueError: on a bad shape, dtype, device or out-of-range index, naming the argument. The
            checks are skipped while ``torch.compile`` traces the call (they read values back from the
            tensor, which would split the compiled graph); the networks that compile it pass their own
            ball-query indices.
    """
    if not torch.compiler.is_compiling():  # inside torch.compile the indices come from our own ops
        check_float_tensor(x, "x", any_float=True)
        check_index(idx, "idx", x, "x")
    batch, n, c = x.shape
    offsets = torch.arange(batch, device=x.device, dtype=torch.long).mul_(n)
    flat = idx.reshape(batch, -1).to(torch.long) + offsets.unsqueeze(1)
    out = x.reshape(batch * n, c).index_select(0, flat.reshape(-1))
    return out.reshape(*idx.shape, c)
