"""Network configs (validation, presets, round trips) and checkpoints (safetensors + JSON config)."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from pcfgrasp.models import (
    CompletionConfig,
    GraspNet,
    GraspNetConfig,
    PCFLayerConfig,
    build_model,
    load_model,
    prepare_for_inference,
    read_config,
    save_model,
)
from pcfgrasp.models.completion import PCN, FoldingNet


def _cloud(b: int = 1, n: int = 1024, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    p = (torch.rand(b, n, 3, generator=g) - 0.5) * torch.tensor([0.12, 0.08, 0.06])
    return p - p.mean(dim=1, keepdim=True)


def test_defaults_are_the_paper_numbers() -> None:
    cfg = GraspNetConfig()
    assert cfg.size == "paper" and cfg.variant == "pcf" and cfg.num_points == 1024
    assert cfg.first_layer.radii == (0.04, 0.08, 0.16) and cfg.first_layer.nsamples == (64, 64, 128)
    assert cfg.first_layer.mlps == ((32, 32, 64), (64, 64, 128), (64, 96, 128))
    assert cfg.first_layer.out_channels == 320
    assert cfg.sa2.npoint == 512 and cfg.sa2.radii == (0.04, 0.08, 0.16) and cfg.sa2.out_channels == 640
    assert cfg.sa3.npoint == 128 and cfg.sa3.radii == (0.08, 0.16, 0.32) and cfg.sa3.nsamples == (64, 64, 128)
    assert cfg.sa4 == (256, 512, 1024) and cfg.fp3 == (256, 256) and cfg.fp2 == (256, 128)
    assert cfg.fp1 == (128, 128, 128) and cfg.head_width == 128
    # keep-probability 0.7 / 0.5 of Contact-GraspNet = drop probability 0.3 / 0.5
    assert cfg.direction_dropout == pytest.approx(0.3) and cfg.score_dropout == pytest.approx(0.5)
    c = cfg.completion
    assert c.backend == "pcn" and c.num_coarse == 1024 and c.encoder1 == (128, 256)
    assert c.encoder2 == (512, 1024) and c.decoder == (1024, 1024)
    assert GraspNetConfig.paper() == cfg


def test_compact_halves_widths_and_nsamples_only() -> None:
    paper, compact = GraspNetConfig.paper(), GraspNetConfig.compact()
    assert compact.size == "compact"
    assert compact.first_layer.mlps == ((16, 16, 32), (32, 32, 64), (32, 48, 64))
    assert compact.first_layer.nsamples == (32, 32, 64)
    assert compact.first_layer.radii == paper.first_layer.radii
    assert compact.sa2.npoint == 512 and compact.sa3.npoint == 128 and compact.sa3.nsamples == (32, 32, 64)
    assert compact.sa4 == (128, 256, 512) and compact.fp1 == (64, 64, 64) and compact.head_width == 64
    assert compact.completion.encoder2 == (256, 512) and compact.completion.num_coarse == 1024
    assert GraspNetConfig.preset() == compact  # compact is the default size
    assert GraspNetConfig.preset("paper", "pointnet").variant == "pointnet"


@pytest.mark.parametrize(
    ("size", "variant", "total", "trainable"),
    [
        ("paper", "pcf", 8_379_825, 2_309_681),
        ("compact", "pcf", 2_889_697, 582_177),
        ("compact", "pointnet", 582_177, 582_177),
        ("compact", "on_completion", 2_889_697, 582_177),
    ],
)
def test_parameter_counts(size: str, variant: str, total: int, trainable: int) -> None:
    model = build_model(GraspNetConfig.preset(size, variant))
    assert sum(p.numel() for p in model.parameters()) == total
    assert sum(p.numel() for p in model.trainable_parameters()) == trainable


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"variant": "nope"}, "variant"),
        ({"size": "huge"}, "size"),
        ({"num_points": 0}, "num_points"),
        ({"direction_dropout": 1.0}, "direction_dropout"),
        ({"fps_mode": "slow"}, "fps_mode"),
        ({"sa4": (256, -1)}, "sa4"),
        ({"head_width": 1.5}, "head_width"),
        ({"pregroup": "yes"}, "pregroup"),
        ({"num_points": 256}, "sa2"),
    ],
)
def test_grasp_config_validation_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GraspNetConfig(**kwargs)


def test_sub_config_validation() -> None:
    with pytest.raises(ValueError, match="radii"):
        PCFLayerConfig(radii=(0.04, -0.08, 0.16))
    with pytest.raises(ValueError, match="nsamples"):
        PCFLayerConfig(nsamples=(64, 64))
    with pytest.raises(ValueError, match="support_order"):
        PCFLayerConfig(support_order="random")
    with pytest.raises(ValueError, match="backend"):
        CompletionConfig(backend="grnet")
    with pytest.raises(ValueError, match="mlps"):
        PCFLayerConfig(mlps=((32, 0, 64), (64, 64, 128), (64, 96, 128)))


@pytest.mark.parametrize("variant", ["pcf", "pointnet", "on_completion"])
def test_dict_json_yaml_round_trip(variant: str, tmp_path) -> None:
    cfg = GraspNetConfig.compact(variant, completion=CompletionConfig(backend="foldingnet").halved())
    assert GraspNetConfig.from_dict(cfg.to_dict()) == cfg
    assert GraspNetConfig.from_json(cfg.to_json()) == cfg
    assert GraspNetConfig.from_yaml(cfg.to_yaml()) == cfg
    json.dumps(cfg.to_dict())  # plain types only
    for name in ("c.yaml", "c.json"):
        assert GraspNetConfig.load(cfg.save(tmp_path / name)) == cfg


def test_from_dict_rejects_unknown_and_bad_nested_fields() -> None:
    data = GraspNetConfig.compact().to_dict()
    with pytest.raises(ValueError, match="typo"):
        GraspNetConfig.from_dict({**data, "typo": 1})
    data["first_layer"]["radius"] = 0.1
    with pytest.raises(ValueError, match="radius"):
        GraspNetConfig.from_dict(data)
    with pytest.raises(ValueError, match="text"):
        GraspNetConfig.from_json("{not json")


def test_build_model_dispatch() -> None:
    assert isinstance(build_model(CompletionConfig()), PCN)
    assert isinstance(build_model(CompletionConfig(backend="foldingnet")), FoldingNet)
    assert isinstance(build_model(GraspNetConfig.compact()), GraspNet)
    with pytest.raises(ValueError, match="config"):
        build_model({"variant": "pcf"})  # type: ignore[arg-type]


def test_save_load_round_trip_exact(tmp_path) -> None:
    torch.manual_seed(0)
    model = build_model(GraspNetConfig.compact("pcf"))
    with torch.no_grad():  # non-trivial BatchNorm statistics
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    path = save_model(model, tmp_path / "grasp")
    assert path.name == "model.safetensors" and (tmp_path / "grasp" / "config.json").is_file()
    assert read_config(tmp_path / "grasp") == model.config
    loaded = load_model(tmp_path / "grasp")
    assert not loaded.training and loaded.config == model.config
    x = _cloud()
    model.eval()
    with torch.no_grad():
        a, b = model(x), loaded(x)
    torch.testing.assert_close(a.poses, b.poses, rtol=0, atol=0)
    torch.testing.assert_close(a.score_logits, b.score_logits, rtol=0, atol=0)
    # a .safetensors file name writes a sibling .json
    p2 = save_model(model, tmp_path / "g2.safetensors")
    assert p2.with_suffix(".json").is_file()
    assert json.loads(p2.with_suffix(".json").read_text())["kind"] == "grasp_net"


def test_completion_checkpoint_is_loaded_and_replaces_weights(tmp_path) -> None:
    torch.manual_seed(1)
    ccfg = GraspNetConfig.compact().completion
    pcn = build_model(ccfg)
    with torch.no_grad():
        for p in pcn.parameters():
            p.add_(0.01)
    ckpt = save_model(pcn, tmp_path / "pcn.safetensors")
    cfg = dataclasses.replace(GraspNetConfig.compact(), completion_checkpoint=str(ckpt))
    net = build_model(cfg)
    for k, v in pcn.state_dict().items():
        torch.testing.assert_close(net.completion.state_dict()[k], v, rtol=0, atol=0)
    assert not any(p.requires_grad for p in net.completion.parameters())
    # the grasp checkpoint drops the path (the weights are inside) ...
    save_model(net, tmp_path / "net")
    assert read_config(tmp_path / "net").completion_checkpoint is None
    # ... and a separate completion checkpoint can replace the stored completion weights
    other = build_model(ccfg)
    ck2 = save_model(other, tmp_path / "other.safetensors")
    loaded = load_model(tmp_path / "net", completion_checkpoint=ck2)
    for k, v in other.state_dict().items():
        torch.testing.assert_close(loaded.completion.state_dict()[k], v, rtol=0, atol=0)
    with pytest.raises(ValueError, match="completion_checkpoint"):
        load_model(tmp_path / "net", completion_checkpoint=save_model(
            build_model(CompletionConfig()), tmp_path / "paper_pcn.safetensors"))


def test_loading_never_unpickles(tmp_path) -> None:
    bad = tmp_path / "model.safetensors"
    torch.save({"x": torch.zeros(1)}, bad)  # a pickle with the right name
    with pytest.raises(ValueError, match="path"):
        load_model(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing")


def test_prepared_model_cannot_be_saved(tmp_path) -> None:
    fast = prepare_for_inference(build_model(GraspNetConfig.compact("pointnet")))
    with pytest.raises(ValueError, match="model"):
        save_model(fast, tmp_path / "x")


def test_shipped_format_half_precision_without_completion(tmp_path):
    """float16 storage without the completion weights: half the size, loads back within fp16 rounding."""
    import torch

    from pcfgrasp.models import GraspNetConfig, build_model, load_model, save_model

    torch.manual_seed(0)
    net = build_model(GraspNetConfig.preset("compact", "pcf"))
    full = save_model(net, tmp_path / "full")
    comp = save_model(net.completion, tmp_path / "completion")
    small = save_model(net, tmp_path / "small", dtype="float16", include_completion=False)
    assert small.stat().st_size < 0.3 * full.stat().st_size
    with pytest.raises(ValueError, match="completion_checkpoint"):
        load_model(small)
    back = load_model(small, completion_checkpoint=comp)
    ref = net.state_dict()
    for k, v in back.state_dict().items():
        assert v.dtype == ref[k].dtype
        if v.is_floating_point():
            torch.testing.assert_close(v, ref[k], rtol=1e-3, atol=1e-4)
    with pytest.raises(ValueError, match="dtype"):
        save_model(net, tmp_path / "x", dtype="int8")
