"""The bf16 training path of the grouped MLPs against the plain composition of native ops.

``max_pool`` / ``relu_max_pool`` / ``bn_relu_max_pool`` (packed integer ``amax``, the last ReLU behind the
max-pool, a fused BatchNorm backward) and the grouping of inputs that need no gradient must compute the
same function and the same gradients as ``x.max(dim)``, ``relu`` and ``BatchNorm1d`` composed.
"""

from __future__ import annotations

import copy

import pytest
import torch

from pcfgrasp.models import pointnet2
from pcfgrasp.models.pointnet2 import ChannelBatchNorm, GroupedMLP, SetAbstractionMSG


def _ties(shape: tuple[int, ...], seed: int) -> torch.Tensor:
    """bf16 values on a coarse grid (many exact ties, zeros, negatives)."""
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(shape, generator=g) * 3).round().bfloat16()


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_packed_max_equals_native_max_values_and_gradients(dim: int) -> None:
    x = torch.relu(_ties((3, 9, 17, 12), 0))
    x[0, 0] = 0.0  # a whole slice of zeros
    x[1, 2, 3] = 3.0e38  # large values keep their order
    g = torch.randn(x.amax(dim).shape, generator=torch.Generator().manual_seed(1)).bfloat16()
    a = x.clone().requires_grad_(True)
    got = pointnet2.max_pool(a, dim, nonnegative=True)
    got.backward(g)
    b = x.clone().requires_grad_(True)
    ref = b.max(dim=dim).values
    ref.backward(g)
    assert got.dtype == torch.bfloat16 and torch.equal(got, ref)
    assert torch.equal(a.grad, b.grad)  # ties: the first position, as the native max


def test_relu_max_pool_equals_relu_then_max_for_any_sign() -> None:
    x = _ties((2, 7, 33, 10), 2)
    x[0, 1, :, 4] = -1.0  # a column with every entry negative: 0, no gradient
    g = torch.randn(2, 7, 10, generator=torch.Generator().manual_seed(3)).bfloat16()
    a = x.clone().requires_grad_(True)
    got = pointnet2.relu_max_pool(a, 2)
    got.backward(g)
    b = x.clone().requires_grad_(True)
    ref = torch.relu(b).max(dim=2).values
    ref.backward(g)
    assert torch.equal(got, ref) and torch.equal(a.grad, b.grad)
    assert got[0, 1, 4] == 0 and torch.all(a.grad[0, 1, :, 4] == 0)
    assert torch.equal(x, a.detach())  # the input is not modified


@pytest.mark.parametrize("momentum", [0.1, None])
@pytest.mark.parametrize("affine", [True, False])
def test_bn_relu_max_pool_equals_batchnorm_relu_max(momentum: float | None, affine: bool) -> None:
    torch.manual_seed(0)
    bn = ChannelBatchNorm(24, momentum=momentum, affine=affine)
    if affine:
        with torch.no_grad():
            bn.weight.uniform_(-1.0, 2.0)  # negative scales too
            bn.bias.uniform_(-0.5, 0.5)
    ref_bn = copy.deepcopy(bn)
    h = (torch.randn(2, 30, 17, 24) * 2 + 0.5).bfloat16()
    g = torch.randn(2, 30, 24).bfloat16()
    for step in range(2):  # twice: the running statistics and the batch count advance alike
        a = h.clone().requires_grad_(True)
        got = pointnet2.bn_relu_max_pool(a, bn)
        got.backward(g)
        b = h.clone().requires_grad_(True)
        ref = torch.relu(ref_bn(b)).max(dim=2).values
        ref.backward(g)
        assert torch.equal(got, ref)
        scale = float(b.grad.float().abs().max())
        torch.testing.assert_close(a.grad.float(), b.grad.float(), atol=1e-2 * scale, rtol=1e-2)
        # exactly where the gradient is large (the arg-max entries), closely elsewhere
        if affine:
            torch.testing.assert_close(bn.weight.grad, ref_bn.weight.grad, atol=1e-4, rtol=1e-3)
            torch.testing.assert_close(bn.bias.grad, ref_bn.bias.grad, atol=1e-4, rtol=1e-3)
            bn.weight.grad = bn.bias.grad = ref_bn.weight.grad = ref_bn.bias.grad = None
        torch.testing.assert_close(bn.running_mean, ref_bn.running_mean, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(bn.running_var, ref_bn.running_var, atol=1e-6, rtol=1e-5)
        assert int(bn.num_batches_tracked) == int(ref_bn.num_batches_tracked) == step + 1


def test_bn_relu_max_pool_backward_sums_like_batchnorm() -> None:
    """BatchNorm's input gradient sums to zero per channel (the mean is subtracted): the fused one too."""
    torch.manual_seed(1)
    bn = ChannelBatchNorm(16)
    h = (torch.randn(4, 20, 32, 16) * 0.3 + 2.0).bfloat16().requires_grad_(True)
    pointnet2.bn_relu_max_pool(h, bn).backward(torch.ones(4, 20, 16, dtype=torch.bfloat16))
    sums = h.grad.float().sum(dim=(0, 1, 2))
    assert float(sums.abs().max()) < 1e-3 * float(h.grad.float().abs().sum(dim=(0, 1, 2)).max())


def test_fused_paths_fall_back_outside_bf16_training() -> None:
    torch.manual_seed(2)
    bn = ChannelBatchNorm(8)
    h = torch.randn(2, 5, 9, 8, requires_grad=True)  # float32: the native ops
    out = pointnet2.bn_relu_max_pool(h, bn)
    assert out.grad_fn is not None and "BatchNormReluMax" not in type(out.grad_fn).__name__
    bn.eval()  # running statistics: the native ops, even for bf16
    hb = h.detach().bfloat16().requires_grad_(True)
    out = pointnet2.bn_relu_max_pool(hb, bn)
    torch.testing.assert_close(out, torch.relu(bn(hb)).max(dim=2).values)
    assert "BatchNormReluMax" not in type(out.grad_fn).__name__


def test_group_inputs_only_while_training_under_bf16_without_input_gradients() -> None:
    mlp = GroupedMLP(0, (16, 16, 32)).train()
    xyz = torch.rand(1, 64, 3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert mlp._group_inputs(xyz, None)
        assert not mlp._group_inputs(xyz.requires_grad_(True), None)
        with torch.no_grad():
            assert not mlp._group_inputs(xyz.detach(), None)
    assert not mlp._group_inputs(xyz.detach(), None)  # float32: pregrouping is faster there
    wide = GroupedMLP(40, (16, 16, 32)).train()  # an input wider than the first layer
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert not wide._group_inputs(xyz.detach(), torch.randn(1, 64, 40))


def _reference_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The plain composition: native max with indices, BatchNorm then ReLU, pregrouped gathers."""
    monkeypatch.setattr(pointnet2, "_PACKED_MAX_SIZE", 0)
    monkeypatch.setattr(GroupedMLP, "_group_inputs", lambda self, xyz, features: False)


@pytest.mark.parametrize("in_features", [0, 8])
def test_bf16_training_step_of_a_set_abstraction_matches_the_plain_ops(monkeypatch, in_features: int) -> None:
    torch.manual_seed(0)
    fast = SetAbstractionMSG(in_features, (0.04, 0.08), (16, 32), ((16, 32), (16, 24)), npoint=128).train()
    ref = copy.deepcopy(fast)
    g = torch.Generator().manual_seed(4)
    xyz = (torch.rand(2, 512, 3, generator=g) - 0.5) * 0.2
    feats = torch.randn(2, 512, in_features, generator=g) if in_features else None

    def step(sa: SetAbstractionMSG):
        f = None if feats is None else feats.clone().requires_grad_(True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            _, out = sa(xyz, f)
        (out.float() * torch.linspace(-1, 1, out.shape[-1])).sum().backward()
        return out.detach().float(), {n: p.grad for n, p in sa.named_parameters()}, f

    got_out, got_grads, got_f = step(fast)
    with monkeypatch.context() as m:
        _reference_paths(m)
        ref_out, ref_grads, ref_f = step(ref)
    # bf16: the same function; a different rounding order in the fused backward and the grouped inputs
    torch.testing.assert_close(got_out, ref_out, atol=0.05 * float(ref_out.abs().max()), rtol=0.02)
    for name, r in ref_grads.items():
        torch.testing.assert_close(got_grads[name], r, atol=0.05 * float(r.abs().max()), rtol=0.05, msg=name)
    if got_f is not None:
        torch.testing.assert_close(got_f.grad.float(), ref_f.grad.float(),
                                   atol=0.05 * float(ref_f.grad.float().abs().max()), rtol=0.05)
    for (name, b), (_, rb) in zip(fast.named_buffers(), ref.named_buffers(), strict=True):
        torch.testing.assert_close(b.float(), rb.float(), atol=1e-2, rtol=1e-2, msg=name)


def test_bf16_gather_with_gradients_equals_the_float32_gather_bit_for_bit() -> None:
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 50, 6, generator=g).bfloat16().requires_grad_(True)
    idx = torch.randint(0, 50, (2, 30, 16), generator=g)  # repeated indices: gradients are summed
    grad = torch.randn(2, 30, 16, 6, generator=g).bfloat16()
    got = pointnet2.group_features(x, idx)
    got.backward(grad)
    got_grad = x.grad.clone()
    x.grad = None
    ref = pointnet2.group(x.float(), idx).to(torch.bfloat16)  # float32 gather, summed in float32
    ref.backward(grad)
    assert got.dtype == torch.bfloat16 and torch.equal(got, ref) and torch.equal(got_grad, x.grad)
    with pytest.raises(ValueError, match=r"^idx"):
        pointnet2.group_features(x, torch.full((2, 3, 4), 50))


def test_bn_relu_max_pool_takes_a_non_contiguous_input() -> None:
    torch.manual_seed(3)
    bn = ChannelBatchNorm(8)
    ref_bn = copy.deepcopy(bn)
    base = torch.randn(2, 9, 5, 16).bfloat16()
    h = base[..., ::2].requires_grad_(True)  # every other channel: not contiguous
    g = torch.randn(2, 9, 8).bfloat16()
    pointnet2.bn_relu_max_pool(h, bn).backward(g)
    href = base[..., ::2].clone().requires_grad_(True)
    torch.relu(ref_bn(href)).max(dim=2).values.backward(g)
    scale = float(href.grad.float().abs().max())
    torch.testing.assert_close(h.grad.float(), href.grad.float(), atol=1e-2 * scale, rtol=1e-2)
