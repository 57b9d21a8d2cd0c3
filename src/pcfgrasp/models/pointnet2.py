"""PointNet++ building blocks, channels-last: point-wise layers, set abstraction, feature propagation.

Every tensor is channels-last: points ``(B, N, 3)``, features ``(B, N, C)``, grouped neighbourhoods
``(B, M, K, C)``. The shared MLPs are :class:`torch.nn.Linear` over the last dimension (not ``Conv2d``
over ``(B, C, N, K)``), BatchNorm normalises the last dimension over all other dimensions (the same
statistics as ``BatchNorm2d`` over ``(B, C, N, K)``).

Two inference speed-ups live here (see :mod:`pcfgrasp.models.fast`):

- :meth:`PointConv.fold_bn` folds an eval-mode BatchNorm into the preceding linear layer.
- The first layer of every grouped MLP is linear in its input ``[p_j - p_i, f_j]``, so
  ``W [p_j - p_i, f_j] = (W_x p_j + W_f f_j) - W_x p_i``: with ``pregroup`` on, it is applied once per
  support point and once per centre, and the (narrower) result is grouped, instead of being applied to
  every one of the ``M * K`` grouped rows. It is the same function (equal within float rounding), in
  training too, because BatchNorm and ReLU come after the linear map either way. While training, a
  grouped MLP whose inputs need no gradient (the PCF-Layer's relative xyz) groups its inputs anyway:
  there the pregrouped gather's backward pass costs more than it saves.

At inference (no autograd, BatchNorm on running statistics or folded) the grouped MLPs run over chunks
of centres (:data:`CHUNK_ELEMENTS`), so that their intermediates stay cache-sized and their memory is
reused instead of freshly mapped for every layer.
With autograd on, max-pooling keeps the arg-max for a cheap scatter backward (for bf16, one packed
integer ``amax`` instead of the slower native ``max`` with indices), the last layer's ReLU moves behind
the max-pool (``relu(max x) = max relu(x)``: no full-size ReLU passes), the other ReLUs run in place on
the BatchNorm output, and subtraction is out of place (an in-place op on a view makes autograd copy whole
tensors).

A third, :meth:`PointConv.enable_fused` (called by :func:`~pcfgrasp.models.fast.prepare_for_inference`),
runs a folded single-part layer on the CPU as one oneDNN matrix product with the bias and ReLU fused into it
(:func:`fused_linear`), instead of a bias broadcast, a GEMM and a ReLU pass over the output.

For training, :func:`set_compiled` runs each grouped MLP's gather, layers and max-pool as one
``torch.compile`` graph (the same function, its element-wise passes fused; whether that is faster
depends on the machine).

Layers whose input is a concatenation (``[relative xyz, features]``, PCN's ``[local, tiled global]``)
keep one weight block per part (:class:`PointConv` with several ``in_channels``); this is the same
function as one linear layer over the concatenation and lets the parts be applied where it is cheapest.

Why these layouts and code paths: ``docs/measurements.md``, section "PointNet++ layers".
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from pcfgrasp.ops import (
    ball_query_multi,
    farthest_point_sample,
    group,
    three_nn_interpolate,
)
from pcfgrasp.ops._validate import check_index

#: Elements (rows x widest layer) of one chunk of neighbourhoods at inference (see GroupedMLP).
CHUNK_ELEMENTS: int = 1 << 21

__all__ = [
    "ChannelBatchNorm",
    "FeaturePropagation",
    "GroupedMLP",
    "PointConv",
    "SetAbstractionAll",
    "SetAbstractionMSG",
    "SharedMLP",
    "bn_relu_max_pool",
    "fold_batchnorm",
    "fused_linear",
    "fused_linear_available",
    "geometry_precision",
    "group_features",
    "max_pool",
    "relu_max_pool",
    "set_compiled",
    "set_pregroup",
]


def _tracks_grad(x: torch.Tensor) -> bool:
    return torch.is_grad_enabled() and x.requires_grad


def _mkldnn_linear_pointwise():  # the oneDNN linear with a fused epilogue that inductor uses on the CPU
    ops = getattr(torch.ops, "mkldnn", None)
    try:
        return ops._linear_pointwise if ops is not None and torch.backends.mkldnn.is_available() else None
    except (AttributeError, RuntimeError):
        return None


_FUSED_OP = _mkldnn_linear_pointwise()


def fused_linear_available() -> bool:
    """Whether :func:`fused_linear` can use the fused oneDNN kernel in this torch build."""
    return _FUSED_OP is not None


def fused_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, relu: bool) -> torch.Tensor:
    """``relu(x W^T + b)`` (or without the ReLU) as one fused oneDNN product on the CPU, no autograd.

    Same function as ``F.linear`` (+ ``F.relu``); used by :class:`PointConv` at inference. Falls back to
    the plain ops when the kernel is missing from the torch build or rejects the input.

    Args:
        x: ``(..., C_in)`` CPU float32 or bfloat16 input.
        weight: ``(C_out, C_in)`` weights, same dtype as ``x``.
        bias: ``(C_out,)`` bias, same dtype as ``x``.
        relu: apply a ReLU to the output.

    Returns:
        ``(..., C_out)`` in the dtype of ``x``.
    """
    global _FUSED_OP
    if _FUSED_OP is not None and x.device.type == "cpu":
        try:
            x2 = x.reshape(-1, x.shape[-1])
            out = _FUSED_OP(x2, weight, bias, "relu" if relu else "none", [], "")
            return out.reshape(*x.shape[:-1], weight.shape[0])
        except RuntimeError:  # pragma: no cover - a torch build whose kernel rejects the input
            _FUSED_OP = None
    out = F.linear(x, weight, bias)
    return F.relu(out, inplace=True) if relu else out


def max_pool(x: torch.Tensor, dim: int, nonnegative: bool = False) -> torch.Tensor:
    """Max over ``dim``. With autograd on, ``max`` (the gradient goes to one arg-max entry: a zero fill
    and a scatter) instead of ``amax`` (whose backward spreads it over ties with several full-size
    temporaries; why: ``docs/measurements.md``, section "PointNet++ layers"); for a non-negative bf16
    CPU tensor the same values and arg-max from one packed integer ``amax`` (``_PackedMax``).

    ``nonnegative``: the caller guarantees ``x >= 0`` (a ReLU output). A bf16 tensor without autograd
    is then reduced as int16 bit patterns, which order like the values for non-negative numbers
    (bit-exact; ``-0.0`` may come back as ``+0.0`` or the other way round), instead of bf16 ``amax``
    (why: ``docs/measurements.md``, section "PointNet++ layers").
    """
    if _tracks_grad(x):
        if nonnegative and _packs(x, dim):
            return _PackedMax.apply(x, dim, False)
        return x.max(dim=dim).values
    if nonnegative and x.dtype == torch.bfloat16:
        return x.view(torch.int16).amax(dim=dim).view(torch.bfloat16)
    return x.amax(dim=dim)


#: Longest reduced dimension :class:`_PackedMax` takes (its position code has 16 bits).
_PACKED_MAX_SIZE: int = 1 << 16


def _packs(x: torch.Tensor, dim: int) -> bool:
    """Whether :class:`_PackedMax` takes ``x``: a bf16 CPU tensor (where it was measured faster) whose
    ``dim`` has 1 to 65,536 entries."""
    return x.dtype == torch.bfloat16 and x.device.type == "cpu" and 0 < x.shape[dim] <= _PACKED_MAX_SIZE


def _packed_amax(x: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The packed integer ``amax`` of :class:`_PackedMax`: ``(maximum as float32, first arg-max)`` of a
    bf16 ``x`` over ``dim`` (a non-negative ``dim``); ``x`` is not modified."""
    k = x.shape[dim]
    shape = [1] * x.dim()
    shape[dim] = k
    code = torch.arange(k - 1, -1, -1, dtype=torch.int32, device=x.device).view(shape)
    best = x.float().view(torch.int32).bitwise_or_(code).amax(dim=dim)  # float() is a new tensor
    index = (k - 1) - best.bitwise_and(0xFFFF).long()
    return best.bitwise_and_(-65536).view(torch.float32), index


class _PackedMax(torch.autograd.Function):
    """Max over ``dim`` of a bf16 tensor, with the arg-max for the backward pass, in one integer ``amax``;
    optionally of its ReLU (``relu(max x) = max relu(x)``).

    A bf16 value widened to float32 has zero low 16 bits, and non-negative float32 values order like
    their int32 bit patterns (negative ones have negative patterns, below every non-negative one); so
    ``bits(float(x)) | (K - 1 - k)`` at position ``k`` orders non-negative values by value first and,
    among equal values, by the lowest position. One ``amax`` over that int32 tensor gives the maximum
    (high 16 bits) and its first position (low 16 bits). For non-negative ``x`` this is ``x.max(dim)``
    (value and, for ties, the first position) except that ``-0.0`` orders below ``+0.0`` (a zero whose
    gradient through a ReLU is zero either way) and a NaN with the sign bit set is never chosen. With
    ``relu``, ``x`` may have any sign: a negative maximum (every entry negative) gives 0 and no gradient,
    as a ReLU before the max would, without the ReLU's full-size forward and backward passes. The native
    ``max`` with indices was 2x slower than this on bf16 neighbourhoods (why: ``docs/measurements.md``,
    "Where a training step's time goes"). The backward pass scatters the gradient to the arg-max, as
    ``max`` does.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, dim: int, relu: bool) -> torch.Tensor:  # type: ignore[override]
        dim = dim % x.dim()
        value, index = _packed_amax(x, dim)
        if relu:
            keep = value > 0
            value = value.clamp_min_(0.0)  # also maps a negative maximum's bits (any order) to 0
            ctx.save_for_backward(index, keep)
        else:
            ctx.save_for_backward(index)
        ctx.dim, ctx.shape = dim, x.shape
        return value.to(torch.bfloat16)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:  # type: ignore[override]
        index = ctx.saved_tensors[0]
        if len(ctx.saved_tensors) == 2:
            grad = grad * ctx.saved_tensors[1]
        out = grad.new_zeros(ctx.shape)
        return out.scatter_(ctx.dim, index.unsqueeze(ctx.dim), grad.unsqueeze(ctx.dim)), None, None


#: Elements of one float32 block of :class:`_BatchNormReluMax`'s backward pass (cache-sized).
_BACKWARD_BLOCK: int = 1 << 19


class _BatchNormReluMax(torch.autograd.Function):
    """``max_k relu(BatchNorm(h))`` over dim 2 of a bf16 ``(B, M, K, C)`` linear response, in training
    mode (batch statistics; the running statistics are updated as :class:`torch.nn.BatchNorm1d` does).

    The forward pass is the native BatchNorm and :class:`_PackedMax`. The backward pass uses that the
    gradient reaching the BatchNorm output is zero except at each column's arg-max: with ``x^`` the
    normalised input, ``s = gamma / sigma`` and ``n`` rows, BatchNorm's input gradient
    ``s (g - mean(g) - x^ mean(g x^))`` is a per-channel affine function of ``h`` plus ``s g`` at the
    arg-max entries, and ``mean(g)``, ``mean(g x^)`` need only the ``B M C`` pooled entries. So the
    full-size tensor is read once and written once (in cache-sized float32 blocks), instead of a zero
    fill and a scatter followed by BatchNorm's own backward (two reads of the gradient and the input).
    Same gradients as the composition of the native ops, up to float rounding (tested).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, h: torch.Tensor, weight: torch.Tensor | None, bias: torch.Tensor | None, bn: ChannelBatchNorm
    ) -> torch.Tensor:
        b, m, k, c = h.shape
        w = weight if weight is not None else h.new_ones(c, dtype=torch.float32)
        bb = bias if bias is not None else h.new_zeros(c, dtype=torch.float32)
        y, mean, invstd = torch.ops.aten.native_batch_norm(
            h.reshape(-1, c), w, bb, bn.running_mean, bn.running_var, True, bn.running_update_factor(), bn.eps
        )
        value, index = _packed_amax(y.view(b, m, k, c), 2)  # (B, M, C) each
        del y
        keep = value > 0
        selected = h.gather(2, index.unsqueeze(2)).squeeze(2)  # h at each arg-max, (B, M, C)
        ctx.save_for_backward(h, index, keep, selected, mean, invstd, w)
        ctx.affine = (weight is not None, bias is not None)
        return value.clamp_min_(0.0).to(torch.bfloat16)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        h, index, keep, selected, mean, invstd, weight = ctx.saved_tensors
        b, m, k, c = h.shape
        n = b * m * k
        g = grad.float() * keep  # (B, M, C): the gradient at each arg-max (after the ReLU)
        xhat = (selected.float() - mean) * invstd
        sum_g = g.sum(dim=(0, 1))
        sum_gx = (g * xhat).sum(dim=(0, 1))
        scale = weight.float() * invstd  # (C,)
        slope = -scale * invstd * sum_gx / n  # the dense part: slope * (h - mean) + offset
        offset = -scale * sum_g / n
        sparse = g * scale  # plus s g at the arg-max entries
        out = torch.empty_like(h)
        rows = b * m
        hv, ov = h.view(rows, k, c), out.view(rows, k, c)
        iv, sv = index.view(rows, 1, c), sparse.view(rows, 1, c)
        step = max(1, _BACKWARD_BLOCK // (k * c))
        for start in range(0, rows, step):
            stop = min(rows, start + step)
            block = torch.addcmul(offset, hv[start:stop] - mean, slope)  # float32 (rows, K, C)
            block.scatter_add_(1, iv[start:stop], sv[start:stop])
            ov[start:stop] = block
        grad_weight = sum_gx if ctx.affine[0] else None
        grad_bias = sum_g if ctx.affine[1] else None
        return out, grad_weight, grad_bias, None


def bn_relu_max_pool(h: torch.Tensor, bn: ChannelBatchNorm, dim: int = 2) -> torch.Tensor:
    """``max_pool(relu(bn(h)), dim)`` for a ``(B, M, K, C)`` linear response ``h`` (the same function).

    With autograd on, ``bn`` in training mode, a bf16 CPU ``h`` (bf16 autocast training), ``dim`` 2 and
    at most 65,536 neighbours, one fused step (``_BatchNormReluMax``: the native BatchNorm, a packed
    ``amax`` and a backward pass that reads and writes the full-size tensor once); otherwise BatchNorm,
    then :func:`relu_max_pool`. The running statistics are updated as ``bn(h)`` would.
    """
    if _tracks_grad(h) and bn.training and h.dim() == 4 and dim % 4 == 2 and _packs(h, 2) and h.numel() > 0:
        return _BatchNormReluMax.apply(h.contiguous(), bn.weight, bn.bias, bn)
    return relu_max_pool(bn(h), dim)


def relu_max_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """``max_pool(relu(x), dim)``: the ReLU of the max over ``dim`` (the same function).

    With autograd on and a bf16 CPU ``x`` (bf16 autocast training) it is one packed ``amax`` (see
    ``_PackedMax``) and the ReLU costs nothing on the full-size tensor; otherwise ReLU, then
    :func:`max_pool`. ``x`` is not modified.
    """
    if _tracks_grad(x) and _packs(x, dim):
        return _PackedMax.apply(x, dim, True)
    return max_pool(F.relu(x), dim, nonnegative=True)


def geometry_precision(like: torch.Tensor) -> torch.autocast:
    """A context that turns autocast off, so point geometry (FPS, ball query, 3-NN) stays in fp32.

    Args:
        like: a tensor whose device type selects the autocast to disable.
    """
    return torch.autocast(device_type=like.device.type, enabled=False)


def group_features(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """:func:`pcfgrasp.ops.group` for any float dtype: ``(B, N, C)``, ``(B, M, K)`` -> ``(B, M, K, C)``.

    ``ops.group`` takes float32/float64. A bf16/fp16 tensor (bf16 autocast) that needs no gradient and
    has an even channel count is gathered bit-exactly as float32 pairs (a gather only copies bits); one
    that needs a gradient is gathered in its own dtype and its gradient summed in float32
    (``_HalfGather``); otherwise it is gathered in float32 and cast back.
    """
    if x.dtype in (torch.float32, torch.float64):
        return group(x, idx)
    if x.element_size() == 2 and x.shape[-1] % 2 == 0 and not _tracks_grad(x):
        packed = x.contiguous().view(torch.float32)  # (B, N, C / 2): two 16-bit values per element
        return group(packed, idx).view(x.dtype)
    if _tracks_grad(x) and x.dim() == 3 and idx.dim() == 3:
        check_index(idx, "idx", x, "x")
        return _HalfGather.apply(x, idx)
    return group(x.float(), idx).to(x.dtype)


class _HalfGather(torch.autograd.Function):
    """:func:`group` of a 16-bit float tensor with autograd: gathered in its own dtype, the backward pass
    summed in float32 (as a float32 gather of ``x.float()`` cast back would, without the two full-size
    float32 copies of the forward pass)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        batch, n, c = x.shape
        flat = (idx.reshape(batch, -1).long() + torch.arange(batch, device=x.device).mul_(n).unsqueeze(1))
        flat = flat.reshape(-1)
        ctx.save_for_backward(flat)
        ctx.shape = x.shape
        return x.reshape(batch * n, c).index_select(0, flat).reshape(*idx.shape, c)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:  # type: ignore[override]
        (flat,) = ctx.saved_tensors
        batch, n, c = ctx.shape
        total = grad.new_zeros(batch * n, c, dtype=torch.float32)
        total.index_add_(0, flat, grad.reshape(-1, c).float())
        return total.to(grad.dtype).reshape(batch, n, c), None


class ChannelBatchNorm(nn.BatchNorm1d):
    """BatchNorm over the last dimension of a channels-last tensor ``(..., C)``.

    Statistics are taken over every other dimension (all points, neighbours and batch entries).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return super().forward(x.reshape(-1, shape[-1])).reshape(shape)

    def running_update_factor(self) -> float:
        """Count one more training batch and return the running statistics' update factor, as
        :class:`torch.nn.BatchNorm1d` does in training mode (``momentum``, or the cumulative average's
        ``1 / batches`` when ``momentum`` is None)."""
        if self.num_batches_tracked is not None:
            self.num_batches_tracked.add_(1)
            if self.momentum is None:
                return 1.0 / float(self.num_batches_tracked)
        return 0.0 if self.momentum is None else float(self.momentum)


class PointConv(nn.Module):
    """One point-wise layer ``post(sum_i W_i x_i)``: linear (a 1x1 convolution), BatchNorm, ReLU.

    The input may come in parts (``in_channels`` a sequence): ``W_i`` is then the block of one linear
    layer over the concatenation ``[x_0, x_1, ...]`` that multiplies part ``i``. Parts may broadcast
    against each other (e.g. a per-cloud ``(B, 1, C)`` part against per-point ``(B, N, C)`` parts).

    Args:
        in_channels: input channels, or one count per part.
        out_channels: output channels.
        bn: BatchNorm after the linear map (then the linear map has no bias of its own).
        relu: ReLU at the end.

    Shapes: every part ``(..., C_i)`` -> ``(..., out_channels)``.
    """

    def __init__(
        self, in_channels: int | Sequence[int], out_channels: int, bn: bool = True, relu: bool = True
    ) -> None:
        super().__init__()
        sizes = (in_channels,) if isinstance(in_channels, int) else tuple(in_channels)
        if not sizes or any(int(c) <= 0 for c in sizes):
            raise ValueError(f"in_channels: expected positive channel counts, got {in_channels!r}")
        if int(out_channels) <= 0:
            raise ValueError(f"out_channels: expected a positive count, got {out_channels!r}")
        self.in_sizes = tuple(int(c) for c in sizes)
        self.out_channels = int(out_channels)
        self.relu = relu
        self.parts = nn.ModuleList(nn.Linear(c, out_channels, bias=False) for c in self.in_sizes)
        self.bn: ChannelBatchNorm | None = ChannelBatchNorm(out_channels) if bn else None
        self.bias: nn.Parameter | None = None if bn else nn.Parameter(torch.zeros(out_channels))
        self._fused = False
        self._bf16: tuple[torch.Tensor, torch.Tensor] | None = None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Initialise like one ``nn.Linear`` over the concatenated input (fan-in = all parts)."""
        bound = 1.0 / math.sqrt(sum(self.in_sizes))
        for lin in self.parts:
            nn.init.uniform_(lin.weight, -bound, bound)
        if self.bias is not None:
            nn.init.uniform_(self.bias, -bound, bound)

    @property
    def folded(self) -> bool:
        """True once :meth:`fold_bn` has removed the BatchNorm (or when there never was one)."""
        return self.bn is None

    def part(self, i: int, x: torch.Tensor, bias: bool = False) -> torch.Tensor:
        """``W_i x`` for part ``i`` (plus the bias when ``bias`` and the layer has one; no BatchNorm).

        Shapes: ``(..., C_i) -> (..., out)``.
        """
        return F.linear(x, self.parts[i].weight, self.bias if bias else None)

    def accumulate(self, h: torch.Tensor, i: int, x: torch.Tensor) -> torch.Tensor:
        """``h + W_i x`` (a new tensor), fused into one matrix product when no broadcasting is needed."""
        w = self.parts[i].weight
        if h.shape[:-1] == x.shape[:-1] and h.dtype == x.dtype:
            out = torch.addmm(h.reshape(-1, h.shape[-1]), x.reshape(-1, x.shape[-1]), w.t())
            return out.reshape(h.shape)
        return h + F.linear(x, w)

    def response(self, *xs: torch.Tensor) -> torch.Tensor:
        """The linear response ``sum_i W_i x_i + b`` (before BatchNorm and ReLU), parts broadcast."""
        if len(xs) != len(self.parts):
            raise ValueError(f"xs: expected {len(self.parts)} input part(s), got {len(xs)}")
        h = self.part(0, xs[0], bias=True)
        for i in range(1, len(xs)):
            h = self.accumulate(h, i, xs[i])
        return h

    def post(self, h: torch.Tensor, relu: bool = True) -> torch.Tensor:
        """BatchNorm and ReLU of a linear response ``h`` (``(..., out)``); may modify ``h`` in place.

        ``relu=False`` leaves out the layer's ReLU (a caller that applies it later, e.g. after a max-pool).
        """
        relu = self.relu and relu
        if self.bn is not None:
            if relu and _tracks_grad(h):
                # BatchNorm's backward needs its input, not its output: the ReLU may run in place on
                # the (not yet reshaped, so not a view) BatchNorm output
                shape = h.shape
                return F.relu_(nn.BatchNorm1d.forward(self.bn, h.reshape(-1, shape[-1]))).reshape(shape)
            h = self.bn(h)
        if relu:
            # In place only without autograd: an in-place op on a view (the reshaped BatchNorm or gather
            # output) makes autograd copy whole tensors in the backward pass.
            h = F.relu(h, inplace=not _tracks_grad(h))
        return h

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        """Apply the layer to its input parts (one tensor per part, broadcastable)."""
        if self._fused and len(xs) == 1 and not torch.is_grad_enabled():
            fast = self._fused_forward(xs[0])
            if fast is not None:
                return fast
        return self.post(self.response(*xs))

    def enable_fused(self) -> bool:
        """Run this layer with :func:`fused_linear` from now on (inference only; the weights must stay fixed).

        Only a single-part layer whose BatchNorm is folded (or absent) qualifies, and only CPU inputs
        without autograd take the fused path (under bf16 autocast with bf16 copies of the weights, made
        once). Returns whether the layer qualifies.
        """
        self._fused = len(self.parts) == 1 and self.bn is None and self.bias is not None
        self._bf16 = None
        return self._fused

    def _fused_forward(self, x: torch.Tensor) -> torch.Tensor | None:
        # enable_fused already required one part, a folded BatchNorm and a bias
        w, b = self.parts[0].weight, self.bias
        if x.device.type != "cpu" or w.device.type != "cpu":
            return None
        if torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16:
            if self._bf16 is None:
                self._bf16 = (w.detach().to(torch.bfloat16), b.detach().to(torch.bfloat16))
            w, b = self._bf16
            x = x.to(torch.bfloat16)
        elif x.dtype != w.dtype or x.dtype not in (torch.float32, torch.bfloat16):
            return None
        return fused_linear(x, w, b, self.relu)

    @torch.no_grad()
    def fold_bn(self) -> None:
        """Fold the BatchNorm's running statistics and affine map into the linear weights and a bias.

        Afterwards the layer computes, for inference (eval mode), the same function without a BatchNorm:
        ``W' = diag(s) W``, ``b' = beta - s * mean`` with ``s = gamma / sqrt(var + eps)``.
        """
        if self.bn is None:
            return
        bn = self.bn
        var = bn.running_var if bn.running_var is not None else torch.ones(self.out_channels)
        mean = bn.running_mean if bn.running_mean is not None else torch.zeros(self.out_channels)
        gamma = bn.weight if bn.weight is not None else torch.ones_like(var)
        beta = bn.bias if bn.bias is not None else torch.zeros_like(var)
        scale = gamma / torch.sqrt(var + bn.eps)
        for lin in self.parts:
            lin.weight.mul_(scale[:, None])
        self.bias = nn.Parameter(beta - scale * mean, requires_grad=False)
        self.bn = None

    def extra_repr(self) -> str:
        return f"in={self.in_sizes}, out={self.out_channels}, bn={self.bn is not None}, relu={self.relu}"


class SharedMLP(nn.Module):
    """A stack of :class:`PointConv` layers over the last dimension.

    Args:
        in_channels: input channels (or parts, for the first layer).
        widths: output channels of each layer.
        bn: BatchNorm in every layer (except the last when ``last_plain``).
        last_plain: the last layer is a plain linear map with a bias (no BatchNorm, no ReLU).
    """

    def __init__(
        self,
        in_channels: int | Sequence[int],
        widths: Sequence[int],
        bn: bool = True,
        last_plain: bool = False,
    ) -> None:
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if not widths:
            raise ValueError("widths: expected at least one layer width")
        layers = []
        cin: int | Sequence[int] = in_channels
        for i, w in enumerate(widths):
            plain = last_plain and i == len(widths) - 1
            layers.append(PointConv(cin, w, bn=bn and not plain, relu=not plain))
            cin = w
        self.layers = nn.ModuleList(layers)
        self.out_channels = widths[-1]

    @property
    def first(self) -> PointConv:
        """The first layer."""
        return self.layers[0]

    def rest(self, h: torch.Tensor) -> torch.Tensor:
        """Apply every layer after the first to ``h`` (the first layer's output)."""
        for layer in self.layers[1:]:
            h = layer(h)
        return h

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.rest(self.layers[0](*xs))


class GroupedMLP(nn.Module):
    """The shared MLP of one grouping scale, over ``[neighbour xyz - centre xyz, neighbour features]``.

    Args:
        in_features: feature channels of the support points (0: relative xyz only).
        widths: layer widths; every layer is Linear + BatchNorm + ReLU.
        pregroup: apply the first layer before grouping (same function, see the module docstring).

    :meth:`forward` takes the support points ``xyz (B, N, 3)``, their features ``(B, N, C)`` or None,
    the centres ``(B, M, 3)`` and neighbour indices ``(B, M, K)`` into the support points, and returns
    the max over the neighbours of the MLP output, ``(B, M, widths[-1])``.
    """

    def __init__(self, in_features: int, widths: Sequence[int], pregroup: bool = True) -> None:
        super().__init__()
        if in_features < 0:
            raise ValueError(f"in_features: expected >= 0, got {in_features}")
        self.in_features = int(in_features)
        parts = (3, in_features) if in_features else (3,)
        self.mlp = SharedMLP(parts, widths)
        self.pregroup = pregroup
        self.out_channels = self.mlp.out_channels
        self.compiled = False  # set_compiled: the training path runs as one torch.compile graph
        self._compiled_block: Callable[..., torch.Tensor] | None = None

    def _group_inputs(self, xyz: torch.Tensor, features: torch.Tensor | None) -> bool:
        """Whether to group the inputs even with ``pregroup`` on: while training under CPU bf16 autocast, when
        no input needs a gradient (the PCF-Layer's relative xyz) and the input is not wider than the
        first layer.

        Pregrouping then makes the backward pass scatter the gradient of every grouped row back onto
        the support points (an ``index_add``) only to reach the first layer's weights; grouping the
        3-channel input and applying the first layer to every row gets them from one matrix product.
        Measured 10-20 % faster per PCF-Layer scale in bf16, but up to 9 % slower in fp32
        (``docs/measurements.md``, "Where a training step's time goes"); the same function either way.
        """
        first = self.mlp.first
        device = xyz.device.type
        return (
            device == "cpu"
            and torch.is_grad_enabled()
            and torch.is_autocast_enabled(device)
            and torch.get_autocast_dtype(device) == torch.bfloat16
            and first.parts[0].weight.requires_grad
            and not xyz.requires_grad
            and (features is None or not features.requires_grad)
            and 3 + self.in_features <= first.out_channels
        )

    def can_chunk(self) -> bool:
        """Whether rows are independent here (no autograd, BatchNorm on running statistics or folded)."""
        if torch.is_grad_enabled():
            return False
        return not self.training or all(layer.bn is None for layer in self.mlp.layers)

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None,
        centers: torch.Tensor,
        idx: torch.Tensor,
    ) -> torch.Tensor:
        first = self.mlp.first
        if self.pregroup and not self._group_inputs(xyz, features):
            u = first.part(0, xyz, bias=True)  # (B, N, W): W_x p_j + b
            if self.in_features:
                u = first.accumulate(u, 1, features)  # + W_f f_j
            v = first.part(0, centers)  # (B, M, W): W_x p_i
        else:
            u = v = None
        b, m, k = idx.shape
        width = max(layer.out_channels for layer in self.mlp.layers)
        step = m
        if self.can_chunk():
            # Inference: run the neighbourhoods in chunks of centres, so that the (rows, width)
            # intermediates stay cache-sized and are reused instead of freshly mapped every layer.
            step = max(1, CHUNK_ELEMENTS // max(1, b * k * width))
        if step >= m:
            if self.compiled and torch.is_grad_enabled():
                return self._compiled(xyz, features, centers, idx, u, v)
            return self._block(xyz, features, centers, idx, u, v)
        out = None
        for start in range(0, m, step):
            stop = min(m, start + step)
            part = self._block(xyz, features, centers[:, start:stop], idx[:, start:stop], u,
                               None if v is None else v[:, start:stop])
            if out is None:
                out = part.new_empty(b, m, part.shape[-1])
            out[:, start:stop] = part
        return out

    def _compiled(self, *args: torch.Tensor | None) -> torch.Tensor:
        """:meth:`_block` as one ``torch.compile`` graph (eager if the compiler fails on the first call)."""
        global _COMPILE_FAILED
        if _COMPILE_FAILED:
            return self._block(*args)
        if self._compiled_block is not None:
            return self._compiled_block(*args)
        _raise_recompile_limit()
        block = torch.compile(self._block, dynamic=False)
        try:
            out = block(*args)
        except (ValueError, IndexError, TypeError):
            raise  # the caller's error, not the compiler's
        except Exception as exc:  # no C++ compiler, an unsupported build: the same function runs eagerly
            _COMPILE_FAILED = True
            warnings.warn(
                f"torch.compile failed ({type(exc).__name__}: {str(exc).splitlines()[0][:200]}); "
                f"the grouped MLPs run eagerly",
                RuntimeWarning,
                stacklevel=2,
            )
            return self._block(*args)
        self._compiled_block = block
        return out

    def _block(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None,
        centers: torch.Tensor,
        idx: torch.Tensor,
        u: torch.Tensor | None,
        v: torch.Tensor | None,
    ) -> torch.Tensor:
        first = self.mlp.first
        if u is not None and v is not None:
            h = group_features(u, idx)  # (B, M, K, W)
            h = h - v.unsqueeze(2) if _tracks_grad(h) else h.sub_(v.unsqueeze(2))
        else:
            with geometry_precision(xyz):
                rel = group(xyz, idx).sub_(centers.unsqueeze(2))  # (B, M, K, 3)
            h = first.part(0, rel.to(xyz.dtype), bias=True)
            if self.in_features:
                h = first.accumulate(h, 1, group_features(features, idx))
        layers = self.mlp.layers
        if layers[-1].relu and _tracks_grad(h):
            # training: the last ReLU after the max-pool (the same function; no full-size ReLU passes)
            for i, layer in enumerate(layers):
                if i:
                    h = layer.response(h)
                if i == len(layers) - 1:
                    if layer.bn is not None:
                        return bn_relu_max_pool(h, layer.bn, dim=2)
                    return relu_max_pool(layer.post(h, relu=False), dim=2)
                h = layer.post(h)
        h = self.mlp.rest(first.post(h))
        return max_pool(h, dim=2, nonnegative=layers[-1].relu)


_COMPILE_FAILED = False

#: The compiled blocks share one code object (``GroupedMLP._block``): each instance and shape is one
#: more entry of its cache, so the default limit of 8 would send the later layers back to eager.
_RECOMPILE_LIMIT = 64


def _raise_recompile_limit() -> None:
    config = torch._dynamo.config
    for name in ("recompile_limit", "cache_size_limit"):  # the name changed across torch releases
        if hasattr(config, name) and getattr(config, name) < _RECOMPILE_LIMIT:
            setattr(config, name, _RECOMPILE_LIMIT)


def set_compiled(module: nn.Module, enabled: bool) -> int:
    """Run every :class:`GroupedMLP` in ``module`` as a ``torch.compile`` graph when it trains, in place.

    With autograd on, a grouped MLP's gather, linear layers, BatchNorms, ReLUs and max-pool become one
    compiled graph whose element-wise work is fused (the eager version writes and reads back every
    ``(B, M, K, W)`` intermediate several times: BatchNorm, ReLU, their backward passes and the
    max-pool's scatter). Same function (equal within float rounding; tests compare values and
    gradients); whether it is faster depends on the machine (``pcfgrasp bench train``). The first step
    compiles each layer (tens of seconds); without autograd (validation, inference) the eager path
    runs. On a device without a compiler (:func:`pcfgrasp.models.fast.compile_available`) or if
    compilation fails, the eager path runs instead, with a warning.

    Returns:
        The number of grouped MLPs switched.
    """
    count = 0
    for m in module.modules():
        if isinstance(m, GroupedMLP):
            m.compiled = bool(enabled)
            m._compiled_block = None
            count += 1
    return count


def _check_points(x: torch.Tensor, name: str) -> None:
    if not isinstance(x, torch.Tensor) or x.dim() != 3 or x.shape[-1] != 3:
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name}: expected a tensor of shape (B, N, 3), got {shape}")


class SetAbstractionMSG(nn.Module):
    """PointNet++ set abstraction with multi-scale grouping (MSG), channels-last.

    Centres are ``npoint`` farthest-point samples of the support points, or given explicitly (the
    PCF-Layer's original points), or all support points (``npoint=None``). Each scale ball-queries the
    support points around every centre (one shared distance matrix,
    :func:`pcfgrasp.ops.ball_query_multi`), runs its :class:`GroupedMLP` and max-pools; the scales are
    concatenated.

    Args:
        in_features: feature channels of the support points (0 for xyz only).
        radii: ball radii per scale, metres.
        nsamples: neighbours per ball per scale.
        mlps: MLP widths per scale.
        npoint: number of FPS centres; None keeps every support point as a centre.
        fps_mode: ``"exact"`` or ``"fast"`` (see :func:`pcfgrasp.ops.farthest_point_sample`).
        pregroup: first layer before grouping (see the module docstring).
    """

    def __init__(
        self,
        in_features: int,
        radii: Sequence[float],
        nsamples: Sequence[int],
        mlps: Sequence[Sequence[int]],
        npoint: int | None = None,
        fps_mode: str = "exact",
        pregroup: bool = True,
    ) -> None:
        super().__init__()
        if not len(radii) == len(nsamples) == len(mlps) or not radii:
            raise ValueError("radii, nsamples, mlps: expected the same, non-zero number of scales")
        if npoint is not None and npoint <= 0:
            raise ValueError(f"npoint: expected a positive count or None, got {npoint}")
        self.radii = tuple(float(r) for r in radii)
        self.nsamples = tuple(int(k) for k in nsamples)
        self.npoint = npoint
        self.fps_mode = fps_mode
        self.in_features = int(in_features)
        self.scales = nn.ModuleList(GroupedMLP(in_features, m, pregroup) for m in mlps)
        self.out_channels = sum(s.out_channels for s in self.scales)

    @property
    def pregroup(self) -> bool:
        """Whether every scale applies its first layer before grouping."""
        return all(s.pregroup for s in self.scales)

    @pregroup.setter
    def pregroup(self, value: bool) -> None:
        for s in self.scales:
            s.pregroup = bool(value)

    def sample_centers(self, xyz: torch.Tensor) -> torch.Tensor:
        """The centres for support points ``xyz (B, N, 3)``: FPS ``(B, npoint, 3)`` or ``xyz`` itself."""
        if self.npoint is None:
            return xyz
        if self.npoint > xyz.shape[1]:
            raise ValueError(f"xyz: {xyz.shape[1]} points, fewer than npoint={self.npoint}")
        with geometry_precision(xyz):
            idx = farthest_point_sample(xyz, self.npoint, mode=self.fps_mode)
            return group(xyz, idx)

    def forward(
        self,
        xyz: torch.Tensor,
        features: torch.Tensor | None = None,
        centers: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Abstract the support points.

        Args:
            xyz: (B, N, 3) support points, metres.
            features: (B, N, in_features) support features, or None when ``in_features == 0``.
            centers: (B, M, 3) explicit centres in the same frame; None samples them (``npoint``).

        Returns:
            ``(centers (B, M, 3), features (B, M, out_channels))``.
        """
        _check_points(xyz, "xyz")
        if self.in_features:
            want = (*xyz.shape[:2], self.in_features)
            if features is None or tuple(features.shape) != want:
                got = None if features is None else tuple(features.shape)
                raise ValueError(f"features: expected shape {want}, got {got}")
        if centers is None:
            centers = self.sample_centers(xyz)
        else:
            _check_points(centers, "centers")
        with geometry_precision(xyz):
            idx_list = ball_query_multi(centers, xyz, self.radii, self.nsamples)
        outs = [scale(xyz, features, centers, idx) for scale, idx in zip(self.scales, idx_list, strict=True)]
        return centers, torch.cat(outs, dim=-1)


class SetAbstractionAll(nn.Module):
    """Group-all set abstraction: a shared MLP over ``[xyz, features]`` of every point, then a global max.

    Args:
        in_features: feature channels.
        widths: MLP widths (Linear + BatchNorm + ReLU each).

    :meth:`forward` maps ``xyz (B, N, 3)``, ``features (B, N, C)`` to ``(zeros (B, 1, 3), (B, 1, W))``
    (PointNet++ puts the single abstract point at the origin; the input is mean-centred). ``xyz`` enters
    as absolute coordinates, as PointNet++'s group-all.
    """

    def __init__(self, in_features: int, widths: Sequence[int]) -> None:
        super().__init__()
        self.mlp = SharedMLP((3, in_features), widths)
        self.out_channels = self.mlp.out_channels

    def forward(self, xyz: torch.Tensor, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.mlp(xyz, features)
        pooled = max_pool(h, dim=1, nonnegative=self.mlp.layers[-1].relu)
        return xyz.new_zeros(xyz.shape[0], 1, 3), pooled.unsqueeze(1)


class FeaturePropagation(nn.Module):
    """PointNet++ feature propagation: 3-NN inverse-distance interpolation, skip concat, shared MLP.

    Args:
        in_channels: ``(interpolated channels, skip channels)``; skip may be 0.
        widths: MLP widths (Linear + BatchNorm + ReLU each).

    :meth:`forward` takes the destination points ``(B, n, 3)``, source points ``(B, m, 3)``, the
    destination's skip features ``(B, n, C_skip)`` (or None) and the source features ``(B, m, C)``;
    returns ``(B, n, widths[-1])``. A single source point (after group-all) is broadcast to every
    destination point.
    """

    def __init__(self, in_channels: tuple[int, int], widths: Sequence[int]) -> None:
        super().__init__()
        c_interp, c_skip = (int(c) for c in in_channels)
        self.skip_channels = c_skip
        self.mlp = SharedMLP((c_interp, c_skip) if c_skip else (c_interp,), widths)
        self.out_channels = self.mlp.out_channels

    def forward(
        self,
        xyz_dst: torch.Tensor,
        xyz_src: torch.Tensor,
        feats_dst: torch.Tensor | None,
        feats_src: torch.Tensor,
    ) -> torch.Tensor:
        if xyz_src.shape[1] == 1:
            # One source point (after group-all): its part of the first layer is computed once and
            # broadcast to every destination point.
            first = self.mlp.first
            h = first.part(0, feats_src, bias=True)  # (B, 1, W)
            if self.skip_channels:
                h = h + first.part(1, feats_dst)
            else:
                h = h.expand(-1, xyz_dst.shape[1], -1).contiguous()
            return self.mlp.rest(first.post(h))
        with geometry_precision(xyz_dst):
            interp = three_nn_interpolate(xyz_dst, xyz_src, feats_src.float())
        interp = interp.to(feats_src.dtype)
        if self.skip_channels:
            return self.mlp(interp, feats_dst)
        return self.mlp(interp)


def fold_batchnorm(module: nn.Module) -> nn.Module:
    """Fold every :class:`PointConv`'s BatchNorm into its linear map, in place (call in eval mode)."""
    for m in module.modules():
        if isinstance(m, PointConv):
            m.fold_bn()
    return module


def set_pregroup(module: nn.Module, enabled: bool) -> nn.Module:
    """Turn the first-layer-before-grouping path on or off in every grouping layer, in place."""
    for m in module.modules():
        if isinstance(m, GroupedMLP):
            m.pregroup = bool(enabled)
    return module
