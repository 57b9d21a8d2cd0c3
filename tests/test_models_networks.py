"""The networks: shapes, decoding, freezing, and the inference fast path against the plain one."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
import torch.nn.functional as F

from pcfgrasp.geometry import WIDTH_BIN_VALUES, grasp_poses
from pcfgrasp.models import (
    CompletionConfig,
    GraspNetConfig,
    PCFLayer,
    PCFLayerConfig,
    bf16_supported,
    build_model,
    pointnet2,
    prepare_for_inference,
)
from pcfgrasp.models.fast import compile_available
from pcfgrasp.models.pointnet2 import (
    PointConv,
    SetAbstractionMSG,
    set_compiled,
    set_pregroup,
)
from pcfgrasp.ops.ball_query import ball_query_multi

VARIANTS = ("pcf", "pointnet", "on_completion")


def _view(b: int = 1, n: int = 1024, seed: int = 0) -> torch.Tensor:
    """A partial view of a 12 x 8 x 6 cm box (three faces), mean-centred: realistic neighbourhoods."""
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([0.12, 0.08, 0.06])
    out = []
    for _ in range(b):
        face = torch.randint(0, 3, (n,), generator=g)
        p = torch.rand(n, 3, generator=g) * size - size / 2
        p[torch.arange(n), face] = -size[face] / 2
        out.append(p - p.mean(0))
    return torch.stack(out)


def _randomise_bn(model: torch.nn.Module, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                n = m.num_features
                m.running_mean.copy_(torch.randn(n, generator=g) * 0.2)
                m.running_var.copy_(torch.rand(n, generator=g) + 0.3)
                m.weight.copy_(torch.rand(n, generator=g) + 0.5)
                m.bias.copy_(torch.randn(n, generator=g) * 0.2)


@pytest.fixture(scope="module")
def compact_nets() -> dict[str, torch.nn.Module]:
    torch.manual_seed(0)
    nets = {}
    for v in VARIANTS:
        net = build_model(GraspNetConfig.compact(v)).eval()
        _randomise_bn(net, seed=len(nets))
        nets[v] = net
    return nets


@pytest.mark.parametrize("variant", VARIANTS)
def test_output_shapes_and_decoding(variant: str, compact_nets) -> None:
    net = compact_nets[variant]
    x = _view(2)
    with torch.no_grad():
        out = net(x)
    b, n = 2, 1024
    assert out.points.shape == (b, n, 3)
    if variant == "pointnet":
        assert out.completion is None
    else:
        assert out.completion.shape == (b, 1024, 3)
    if variant == "on_completion":
        torch.testing.assert_close(out.points, out.completion)
    else:
        torch.testing.assert_close(out.points, x)
    for name, shape in [("baseline", (b, n, 3)), ("approach", (b, n, 3)), ("score_logits", (b, n)),
                        ("width_logits", (b, n, 10)), ("score", (b, n)), ("width_bin", (b, n)),
                        ("width", (b, n)), ("opening", (b, n)), ("poses", (b, n, 4, 4))]:
        t = getattr(out, name)
        assert t.shape == shape, name
        assert t.dtype == (torch.int64 if name == "width_bin" else torch.float32), name
    ones = torch.ones(b, n)
    torch.testing.assert_close(out.baseline.norm(dim=-1), ones)
    torch.testing.assert_close(out.approach.norm(dim=-1), ones)
    assert (out.baseline * out.approach).sum(-1).abs().max() < 1e-5
    values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=torch.float32)
    torch.testing.assert_close(out.width, values[out.width_logits.argmax(-1)])
    torch.testing.assert_close(out.opening, (out.width + 0.005).clamp(max=0.08))
    torch.testing.assert_close(out.poses, grasp_poses(out.points, out.approach, out.baseline, out.width))
    rot = out.poses[..., :3, :3]
    eye = torch.eye(3).expand(b, n, 3, 3)
    torch.testing.assert_close(rot.transpose(-1, -2) @ rot, eye, atol=1e-5, rtol=0)
    assert (torch.linalg.det(rot) - 1).abs().max() < 1e-5
    # the approach is the pose's z column, the baseline its x column
    torch.testing.assert_close(rot[..., 2], out.approach)
    torch.testing.assert_close(rot[..., 0], out.baseline)
    assert out.as_dict().keys() >= {"poses", "score", "width"}


def test_foldingnet_backend_in_the_grasp_network() -> None:
    torch.manual_seed(0)
    cfg = GraspNetConfig.compact("pcf", completion=CompletionConfig(backend="foldingnet").halved())
    net = build_model(cfg).eval()
    with torch.no_grad():
        out = net(_view(1))
    assert out.completion.shape == (1, 1024, 3) and out.poses.shape == (1, 1024, 4, 4)


def test_bad_input_raises_value_error(compact_nets) -> None:
    with pytest.raises(ValueError, match="points"):
        compact_nets["pcf"](torch.zeros(1024, 3))
    with pytest.raises(ValueError, match="points"):
        compact_nets["pcf"](torch.zeros(1, 1024, 2))


@pytest.mark.parametrize("backend", ["pcn", "foldingnet"])
def test_completion_networks_shape(backend: str) -> None:
    torch.manual_seed(0)
    for cfg in (CompletionConfig(backend=backend), CompletionConfig(backend=backend).halved()):
        net = build_model(cfg).eval()
        with torch.no_grad():
            assert net(_view(2)).shape == (2, 1024, 3)
            assert net(_view(1, n=300)).shape == (1, 1024, 3)  # any number of input points


@pytest.mark.slow
def test_pcf_layer_features() -> None:
    torch.manual_seed(0)
    layer = PCFLayer(PCFLayerConfig()).eval()
    _randomise_bn(layer)
    pts = _view(2)
    comp = _view(2, seed=5) * 1.1
    with torch.no_grad():
        f = layer(pts, comp)
        assert f.shape == (2, 1024, 320)
        # only relative coordinates enter: translating everything leaves the features unchanged
        shift = torch.tensor([0.5, -0.25, 0.125])
        torch.testing.assert_close(layer(pts + shift, comp + shift), f, atol=1e-4, rtol=1e-4)
        # the completion matters
        assert (layer(pts, comp * 0.5) - f).abs().max() > 1e-3
    with pytest.raises(ValueError, match="completion"):
        layer(pts, comp[:1])


def test_pcf_layer_support_orders() -> None:
    """The support set is a permutation of both point sets; ``interleaved`` alternates them (equal
    counts) or spreads them by fractional position (unequal counts)."""
    pts, comp = _view(1), _view(1, seed=5) * 1.1
    orders = {o: PCFLayer(PCFLayerConfig(support_order=o)) for o in ("completion_first", "original_first",
                                                                        "interleaved")}
    torch.testing.assert_close(orders["completion_first"].support(pts, comp), torch.cat([comp, pts], 1))
    torch.testing.assert_close(orders["original_first"].support(pts, comp), torch.cat([pts, comp], 1))
    mixed = orders["interleaved"].support(pts, comp)
    torch.testing.assert_close(mixed[:, 0::2], comp)
    torch.testing.assert_close(mixed[:, 1::2], pts)
    # 3 original and 6 completion points: each original point between the completion points around its
    # fractional position (1/6, 3/6, 5/6 among 1/12, 3/12, ...)
    a = torch.arange(3, dtype=torch.float32).view(1, 3, 1).expand(1, 3, 3)
    c = 10 + torch.arange(6, dtype=torch.float32).view(1, 6, 1).expand(1, 6, 3)
    got = orders["interleaved"].support(a, c)[0, :, 0].tolist()
    assert got == [10, 0, 11, 12, 1, 13, 14, 2, 15]


def test_pcf_layer_interleaved_balls_keep_both_point_sets() -> None:
    """Against a brute-force count: with the authors' order a ball's first hits are all completion points
    when the completion fills it; interleaved, both sets enter in about the ball's own proportion."""
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(1, 1024, 3, generator=g) * 0.1  # both sets fill the same 10 cm cube densely
    comp = torch.rand(1, 1024, 3, generator=g) * 0.1
    cfg = PCFLayerConfig()
    for order, lo, hi in (("completion_first", 0.99, 1.0), ("interleaved", 0.4, 0.6)):
        layer = PCFLayer(dataclasses.replace(cfg, support_order=order))
        support = layer.support(pts, comp)
        is_comp = torch.isin(support[0], comp[0]).all(-1)
        groups = ball_query_multi(pts, support, cfg.radii, cfg.nsamples)
        for r, idx in zip(cfg.radii, groups, strict=True):
            share = float(is_comp[idx[0]].float().mean())
            inside = (torch.cdist(pts[0], support[0]) < r).float()
            ball = float(((inside * is_comp).sum(1) / inside.sum(1)).mean())
            assert 0.45 < ball < 0.55  # the balls hold both sets alike
            assert lo <= share <= hi, (order, r, share)
    with pytest.raises(ValueError, match="support_order"):
        PCFLayerConfig(support_order="shuffled")


def test_bf16_gather_is_bit_exact() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 50, 6, generator=g)
    x[x.abs() < 0.7] = 0.0  # many zeros (ReLU outputs), signed zeros and subnormals: packed subnormals
    x[0, :5, 1] = -0.0
    x[1, :5, 3] = 1e-40
    xb = x.bfloat16()
    idx = torch.randint(0, 50, (2, 20, 7), generator=g)
    out = pointnet2.group_features(xb, idx)
    ref = torch.stack([xb[b][idx[b]] for b in range(2)])
    assert out.dtype == torch.bfloat16
    assert torch.equal(out.view(torch.int16), ref.view(torch.int16))


def test_fold_bn_is_exact_for_one_layer() -> None:
    torch.manual_seed(0)
    layer = PointConv((3, 7), 16)
    _randomise_bn(layer)
    layer.eval()
    a, b = torch.randn(5, 9, 3), torch.randn(5, 9, 7)
    with torch.no_grad():
        ref = layer(a, b)
        layer.fold_bn()
        assert layer.bn is None and layer.bias is not None
        torch.testing.assert_close(layer(a, b), ref, atol=1e-6, rtol=1e-6)


def test_pregroup_equals_plain_in_training_with_gradients() -> None:
    torch.manual_seed(0)
    sa = SetAbstractionMSG(8, (0.04, 0.08), (16, 32), ((16, 32), (16, 24)), npoint=128, pregroup=False)
    xyz = _view(2, n=512)
    feats = torch.randn(2, 512, 8, requires_grad=True)
    sa.train()
    _, ref = sa(xyz, feats)
    (ref * torch.linspace(-1, 1, ref.shape[-1])).sum().backward()
    grads_ref = [p.grad.clone() for p in sa.parameters()]
    gf_ref = feats.grad.clone()
    for p in sa.parameters():
        p.grad = None
    feats.grad = None
    sa.pregroup = True
    _, out = sa(xyz, feats)
    (out * torch.linspace(-1, 1, out.shape[-1])).sum().backward()
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    for g, gr in zip([p.grad for p in sa.parameters()], grads_ref, strict=True):
        torch.testing.assert_close(g, gr, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(feats.grad, gf_ref, atol=1e-5, rtol=1e-5)


def _train_once(sa: SetAbstractionMSG, xyz: torch.Tensor, feats: torch.Tensor):
    feats = feats.clone().requires_grad_(True)
    _, out = sa(xyz, feats)
    (out * torch.linspace(-1, 1, out.shape[-1])).sum().backward()
    grads = {n: p.grad.clone() for n, p in sa.named_parameters()}
    buffers = {n: b.clone() for n, b in sa.named_buffers()}
    return out.detach(), grads, feats.grad, buffers


@pytest.mark.skipif(not compile_available(), reason="no C++ compiler for torch.compile")
@pytest.mark.parametrize("pregroup", [True, False])
def test_compiled_grouped_mlps_equal_eager_in_training(pregroup: bool) -> None:
    torch.manual_seed(0)
    eager = SetAbstractionMSG(8, (0.04, 0.08), (16, 32), ((16, 32), (16, 24)), npoint=128, pregroup=pregroup)
    compiled = copy.deepcopy(eager)
    assert set_compiled(compiled, True) == 2
    eager.train()
    compiled.train()
    xyz, feats = _view(2, n=512), torch.randn(2, 512, 8)
    ref = _train_once(eager, xyz, feats)
    got = _train_once(compiled, xyz, feats)
    assert all(m._compiled_block is not None for m in compiled.scales)  # the compiled path really ran
    torch.testing.assert_close(got[0], ref[0], atol=1e-5, rtol=1e-5)
    for name, g in got[1].items():  # sums over thousands of rows in another order: relative to the scale
        r = ref[1][name]
        torch.testing.assert_close(g, r, atol=2e-5 * float(r.abs().max()), rtol=1e-4, msg=name)
    torch.testing.assert_close(got[2], ref[2], atol=2e-5 * float(ref[2].abs().max()), rtol=1e-4)
    for name, b in got[3].items():  # BatchNorm running statistics updated alike
        torch.testing.assert_close(b, ref[3][name], atol=1e-5, rtol=1e-5, msg=name)
    # without autograd (validation, inference) the eager path runs: same function in eval mode
    eager.eval()
    compiled.eval()
    with torch.no_grad():
        torch.testing.assert_close(compiled(xyz, feats)[1], eager(xyz, feats)[1], atol=1e-5, rtol=1e-5)


def test_compile_failure_falls_back_to_eager(monkeypatch) -> None:
    def broken(fn, **kwargs):
        def call(*args):
            raise RuntimeError("no compiler here")
        return call

    monkeypatch.setattr(pointnet2.torch, "compile", broken)
    monkeypatch.setattr(pointnet2, "_COMPILE_FAILED", False)
    torch.manual_seed(1)
    eager = SetAbstractionMSG(8, (0.04,), (16,), ((16, 32),), npoint=64).train()
    compiled = copy.deepcopy(eager)
    set_compiled(compiled, True)
    xyz, feats = _view(1, n=256), torch.randn(1, 256, 8)
    ref = _train_once(eager, xyz, feats)
    with pytest.warns(RuntimeWarning, match="no compiler here"):
        got = _train_once(compiled, xyz, feats)
    assert pointnet2._COMPILE_FAILED
    torch.testing.assert_close(got[0], ref[0])
    for name, g in got[1].items():
        torch.testing.assert_close(g, ref[1][name], msg=name)


def _assert_same_outputs(a, b, atol: float = 1e-5) -> None:
    for name in ("baseline", "approach", "score_logits", "width_logits", "poses", "width", "opening"):
        torch.testing.assert_close(getattr(a, name).detach(), getattr(b, name).detach(), atol=atol, rtol=atol,
                                   msg=name)
    if a.completion is not None:
        torch.testing.assert_close(a.completion, b.completion, atol=atol, rtol=atol)


def test_inference_chunking_equals_one_block(monkeypatch) -> None:
    torch.manual_seed(3)
    sa = SetAbstractionMSG(8, (0.04, 0.08), (16, 32), ((16, 32), (16, 24)), npoint=256).eval()
    _randomise_bn(sa)
    xyz, feats = _view(2, n=512), torch.randn(2, 512, 8)
    with torch.no_grad():
        monkeypatch.setattr(pointnet2, "CHUNK_ELEMENTS", 1 << 40)
        _, whole = sa(xyz, feats)
        monkeypatch.setattr(pointnet2, "CHUNK_ELEMENTS", 5000)  # several chunks, the last one shorter
        _, chunked = sa(xyz, feats)
    torch.testing.assert_close(chunked, whole, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.slow
def test_prepared_network_equals_plain(variant: str, compact_nets) -> None:
    plain = set_pregroup(copy.deepcopy(compact_nets[variant]), False).eval()
    fast = prepare_for_inference(plain)
    assert all(m.bn is None for m in fast.modules() if isinstance(m, PointConv))
    assert not any(p.requires_grad for p in fast.parameters())
    assert plain.sa2.pregroup is False and fast.sa2.pregroup is True
    x = _view(2, seed=3)
    # the reference runs with autograd on: neither pre-grouping nor inference chunking
    with torch.enable_grad():
        ref = plain(x)
        c = plain.complete(x)
        f_ref = plain.backbone(*plain.point_features(x, c)).detach()
    with torch.no_grad():
        out = fast(x)
        # intermediate per-point features too (the heads squash differences)
        f_out = fast.backbone(*fast.point_features(x, c))
    _assert_same_outputs(out, ref)
    scale = f_ref.abs().max()
    assert ((f_out - f_ref).abs().max() / scale) < 1e-5


@pytest.mark.slow
def test_prepared_paper_network_equals_plain() -> None:
    torch.manual_seed(2)
    net = build_model(GraspNetConfig.paper("pcf")).eval()
    _randomise_bn(net, 7)
    plain = set_pregroup(net, False)
    fast = prepare_for_inference(plain)
    x = _view(1, seed=4)
    with torch.no_grad():
        out = fast(x)
    _assert_same_outputs(out, plain(x))  # reference with autograd: no chunking


def test_frozen_completion_gets_no_gradient_everything_else_does() -> None:
    torch.manual_seed(0)
    net = build_model(GraspNetConfig.compact("pcf"))
    net.train()
    assert net.training and not net.completion.training  # train() keeps the completion in eval mode
    stats = {k: v.clone() for k, v in net.completion.state_dict().items()}
    out = net(_view(2))
    g = torch.Generator().manual_seed(1)
    loss = (
        (out.baseline * torch.randn(out.baseline.shape, generator=g)).sum()
        + (out.approach * torch.randn(out.approach.shape, generator=g)).sum()
        + (out.score_logits * torch.randn(out.score_logits.shape, generator=g)).sum()
        + (out.width_logits * torch.randn(out.width_logits.shape, generator=g)).sum()
    )
    loss.backward()
    for name, p in net.named_parameters():
        if name.startswith("completion."):
            assert not p.requires_grad and p.grad is None, name
        else:
            assert p.grad is not None and p.grad.abs().sum() > 0, name
    for k, v in net.completion.state_dict().items():  # BatchNorm statistics untouched
        torch.testing.assert_close(v, stats[k], rtol=0, atol=0)
    assert {id(p) for p in net.trainable_parameters()} == {
        id(p) for n, p in net.named_parameters() if not n.startswith("completion.")
    }


def test_predict_restores_mode_and_matches_eval(compact_nets) -> None:
    net = compact_nets["pointnet"]
    net.train()
    try:
        out = net.predict(_view(1))
        assert net.training
    finally:
        net.eval()
    with torch.no_grad():
        _assert_same_outputs(out, net(_view(1)))


@pytest.mark.skipif(not bf16_supported("cpu"), reason="no native bf16 on this CPU")
@pytest.mark.parametrize("variant", VARIANTS)
def test_bf16_autocast_is_close_to_fp32(variant: str, compact_nets) -> None:
    fast = prepare_for_inference(compact_nets[variant])
    x = _view(1, seed=9)
    ref = fast.predict(x)
    low = fast.predict(x, bf16=True)
    assert low.poses.dtype == torch.float32
    assert (low.score - ref.score).abs().max() < 0.02
    assert (low.baseline - ref.baseline).abs().max() < 0.1
    assert (low.approach - ref.approach).abs().max() < 0.1
    assert (low.width_bin == ref.width_bin).float().mean() > 0.95


# ------------------------------------------------------------------------------ fused inference layers


@pytest.mark.parametrize("relu", [True, False])
def test_fused_linear_equals_linear_and_relu(relu: bool) -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 300, 17, 48, generator=g)
    w = torch.randn(40, 48, generator=g) / 7
    b = torch.randn(40, generator=g)
    ref = F.linear(x, w, b)
    ref = F.relu(ref) if relu else ref
    out = pointnet2.fused_linear(x, w, b, relu)
    assert out.shape == (2, 300, 17, 40) and out.dtype == torch.float32
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    if relu:
        assert (out >= 0).all() and (out == 0).any()
    if bf16_supported("cpu"):
        xb, wb, bb = x.bfloat16(), w.bfloat16(), b.bfloat16()
        refb = F.linear(xb, wb, bb)
        refb = F.relu(refb) if relu else refb
        outb = pointnet2.fused_linear(xb, wb, bb, relu)
        assert outb.dtype == torch.bfloat16
        torch.testing.assert_close(outb.float(), refb.float(), rtol=2e-2, atol=2e-2)


def test_point_conv_fused_path_matches_and_only_applies_at_inference() -> None:
    torch.manual_seed(0)
    layer = PointConv(24, 32).eval()
    _randomise_bn(layer, 1)
    multi = PointConv((3, 24), 32, bn=False)
    assert not multi.enable_fused()  # several parts: never fused
    assert not layer.enable_fused()  # BatchNorm not folded yet
    x = torch.randn(5, 64, 24)
    with torch.no_grad():
        ref = layer(x)
        layer.fold_bn()
        assert layer.enable_fused()
        out = layer(x)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    if bf16_supported("cpu"):
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            fused_b = layer(x)
            layer._fused = False
            plain_b = layer(x)
            layer._fused = True
        assert fused_b.dtype == plain_b.dtype == torch.bfloat16
        torch.testing.assert_close(fused_b.float(), plain_b.float(), rtol=2e-2, atol=2e-2)
    # with autograd the plain path runs (the fused kernel has no backward)
    layer.requires_grad_(True)
    y = layer(x.requires_grad_(True))
    assert y.requires_grad
    y.sum().backward()
    assert x.grad is not None and layer.parts[0].weight.grad is not None


def test_prepared_network_uses_fused_layers(compact_nets) -> None:
    fast = prepare_for_inference(compact_nets["pcf"])
    convs = [m for m in fast.modules() if isinstance(m, PointConv)]
    fused = [m for m in convs if m._fused]
    assert pointnet2.fused_linear_available() == bool(pointnet2._FUSED_OP)
    assert fused and all(len(m.parts) == 1 for m in fused)
    assert not any(m._fused for m in compact_nets["pcf"].modules() if isinstance(m, PointConv))


def test_max_pool_of_nonnegative_bf16_is_exact() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.relu(torch.randn(2, 37, 16, 24, generator=g)).bfloat16()
    x[0, 0] = 0.0  # a neighbourhood of zeros
    x[1, 3, 5] = 3.0e38  # large values keep their order too
    for dim in (1, 2):
        ref = x.amax(dim=dim)
        got = pointnet2.max_pool(x, dim, nonnegative=True)
        assert got.dtype == torch.bfloat16 and torch.equal(got, ref)
    # float32 and autograd take the plain paths
    xf = x.float().requires_grad_(True)
    out = pointnet2.max_pool(xf, 2, nonnegative=True)
    out.sum().backward()
    assert torch.equal(out.detach(), xf.detach().amax(2)) and xf.grad is not None


@pytest.mark.parametrize("variant", ("pcf", "pointnet"))
def test_local_width_head_replaces_the_best_scored_widths(variant: str, tmp_path) -> None:
    from pcfgrasp.models import load_model, save_model
    from pcfgrasp.models.grasp_net import LocalWidthHead
    from pcfgrasp.ops.grasp_frame import GRID_CELLS, grasp_frame_occupancy

    torch.manual_seed(1)
    config = GraspNetConfig.compact(variant, width_head="local", local_width_points=100)
    net = build_model(config).eval()
    _randomise_bn(net, seed=3)
    assert isinstance(net.local_width, LocalWidthHead)
    clouds = 2 if variant == "pcf" else 1
    assert net.local_width.hidden1.in_sizes == (clouds * GRID_CELLS,)
    x = _view(1, 1024, seed=2)
    with torch.no_grad():
        out = net(x)
        plain = net.heads(net.backbone(*net.point_features(x, net.complete(x))))
        best = out.score_logits.topk(100, dim=1).indices[0]
        rest = torch.ones(1024, dtype=torch.bool)
        rest[best] = False
        # the other points keep the features head's logits; the best 100 get the local head's, computed
        # from the grid counts of the input (and completion) points in their own predicted frames
        torch.testing.assert_close(out.width_logits[0, rest], plain[3][0, rest])
        pts = [x] if variant == "pointnet" else [x, out.completion]
        counts = [grasp_frame_occupancy(out.points[:, best], out.baseline[:, best], out.approach[:, best], c)
                  for c in pts]
        expected = net.local_width.classify(torch.log1p(torch.cat(counts, dim=-1)))
        torch.testing.assert_close(out.width_logits[0, best], expected[0])
        assert not torch.allclose(out.width_logits[0, best], plain[3][0, best])
        # the decoded widths follow the logits
        assert torch.equal(out.width_bin, out.width_logits.argmax(-1))
        # 0 = every point; training mode always covers every point
        every = copy.deepcopy(net)
        every.config = GraspNetConfig.compact(variant, width_head="local", local_width_points=0)
        all_out = every(x)
        torch.testing.assert_close(all_out.width_logits[0, best], out.width_logits[0, best])
    # saved and loaded with its config: the same outputs
    loaded = load_model(save_model(net, tmp_path / "net")).eval()
    assert loaded.config.width_head == "local" and loaded.config.local_width_points == 100
    with torch.no_grad():
        torch.testing.assert_close(loaded(x).width_logits, out.width_logits)
    # the folded fast path computes the same head (on the same grid; the grid itself is piecewise
    # constant in the directions, so 1e-7 changes in them may move a point across a cell edge)
    fast = prepare_for_inference(net)
    grid = torch.log1p(torch.rand(5, clouds * GRID_CELLS) * 3)
    with torch.no_grad():
        torch.testing.assert_close(fast.local_width.classify(grid), net.local_width.classify(grid),
                                   rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="width_head"):
        GraspNetConfig.compact(variant, width_head="geometric")
    with pytest.raises(ValueError, match="local_width_points"):
        GraspNetConfig.compact(variant, local_width_points=-1)
    with pytest.raises(ValueError, match="clouds"):
        LocalWidthHead(0)
