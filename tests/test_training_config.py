from __future__ import annotations

import dataclasses
import itertools
import math

import pytest
import yaml

from pcfgrasp.cli import main
from pcfgrasp.models.config import CompletionConfig, GraspNetConfig
from pcfgrasp.training.config import (
    ScheduleConfig,
    TrainConfig,
    load_train_config,
    lr_factor,
    packaged_config_names,
)

EXPECTED = {
    "completion_compact",
    "completion_paper",
    "completion_foldingnet",
    *(f"{s}_{v}" for s in ("compact", "paper") for v in ("pcf", "pointnet", "on_completion")),
}


def test_packaged_configs_load_round_trip_and_chain(tmp_path) -> None:
    assert EXPECTED <= set(packaged_config_names())
    completion = {s: load_train_config(f"completion_{s}") for s in ("compact", "paper")}
    assert completion["compact"].model == CompletionConfig().halved()
    assert completion["paper"].model == CompletionConfig() and completion["paper"].epochs == 300
    assert load_train_config("completion_foldingnet").model.backend == "foldingnet"
    for name in sorted(EXPECTED):
        cfg = load_train_config(name)
        assert cfg.name == name and cfg.lr == 1e-4 and cfg.weight_decay == 5e-4
        assert TrainConfig.from_yaml(cfg.to_yaml()) == cfg
        path = cfg.save(tmp_path / f"{name}.yaml")
        assert load_train_config(path) == cfg  # a path works as well as a name
        if cfg.stage == "grasp":
            size, variant = name.split("_", 1)
            assert cfg.model == GraspNetConfig.preset(size, variant)
            if variant == "pointnet":
                assert cfg.completion_checkpoint is None
            else:  # the grasp config picks up the completion run of the same size
                assert cfg.completion_checkpoint == completion[size].out
                assert cfg.model.completion == completion[size].model
    assert load_train_config("compact_pcf.yaml").name == "compact_pcf"


def test_preset_shorthand_and_overrides() -> None:
    cfg = TrainConfig.from_dict(
        {"stage": "grasp", "model": {"preset": "compact", "variant": "pointnet", "head_width": 32}}
    )
    assert cfg.model == GraspNetConfig.preset("compact", "pointnet", head_width=32)
    # a mapping for a nested config changes only the fields it names
    mixed = TrainConfig.from_dict(
        {"stage": "grasp", "model": {"preset": "compact", "first_layer": {"support_order": "interleaved"}}}
    ).model
    compact = GraspNetConfig.preset("compact", "pcf")
    assert mixed.first_layer == dataclasses.replace(compact.first_layer, support_order="interleaved")
    assert mixed.first_layer.nsamples == (32, 32, 64) and mixed.sa2 == compact.sa2
    assert load_train_config("v2s_compact_pcf_interleaved").model == mixed
    bad = {"stage": "grasp", "model": {"preset": "compact", "first_layer": {"radius": 1}}}
    with pytest.raises(ValueError, match=r"model\.first_layer: unknown field"):
        TrainConfig.from_dict(bad)
    comp = TrainConfig.from_dict({"stage": "completion", "model": {"preset": "paper", "num_coarse": 512}})
    assert comp.model == CompletionConfig(num_coarse=512)
    assert comp.best_metric == "chamfer_l1" and comp.best_mode == "min"
    assert cfg.best_metric == "loss_total"
    assert TrainConfig(stage="grasp", model=cfg.model, best_metric="coverage").best_mode == "max"
    assert cfg.replace(batch_size=2).batch_size == 2
    # a new metric brings its own mode (the loss's "min" would keep the worst precision as "best")
    assert cfg.best_mode == "min" and cfg.replace(best_metric="precision").best_mode == "max"
    assert cfg.replace(best_metric="precision", best_mode="min").best_mode == "min"
    assert cfg.replace(batch_size=2).best_mode == "min"
    assert str(TrainConfig(stage="completion", model=CompletionConfig(), name="x").out_dir) == "runs/x"


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"batch_size": 0}, "batch_size"),
        ({"lr": -1.0}, "lr"),
        ({"weight_decay": "a"}, "weight_decay"),
        ({"betas": [0.9]}, "betas"),
        ({"schedule": {"name": "linear"}}, "schedule.name"),
        ({"schedule": {"warmup": 3}}, "schedule"),
        ({"augment": {"dropout_max": 1.0}}, "augment.dropout_max"),
        ({"metrics": {"top_k": 0}}, "metrics.top_k"),
        ({"loss": {"topk": 0}}, "topk"),
        ({"best_metric": "accuracy"}, "best_metric"),
        ({"best_mode": "largest"}, "best_mode"),
        ({"stage": "grasp", "model": {"backend": "pcn"}}, "model"),
        ({"model": {"preset": "tiny"}}, "model.preset"),
        ({"completion_checkpoint": "runs/x"}, "completion_checkpoint"),
        ({"colour": "red"}, "colour"),
        ({"bf16": "yes"}, "bf16"),
        ({"workers": -1}, "workers"),
        ({"clip_grad_norm": 0}, "clip_grad_norm"),
    ],
)
def test_invalid_values_name_the_field(changes, field) -> None:
    data = {"stage": "completion", "model": {"preset": "compact"}, **changes}
    with pytest.raises(ValueError, match=field):
        TrainConfig.from_dict(data)


def test_lr_factor_schedules() -> None:
    cos = ScheduleConfig(name="cosine", warmup_steps=10, min_lr_ratio=0.1)
    assert lr_factor(0, 110, 10, cos) == pytest.approx(0.1) and lr_factor(9, 110, 10, cos) == 1.0
    assert lr_factor(10, 110, 10, cos) == pytest.approx(1.0)
    assert lr_factor(109, 110, 10, cos) == pytest.approx(0.1)
    assert lr_factor(60, 110, 10, cos) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 50 / 99)))
    values = [lr_factor(s, 110, 10, cos) for s in range(10, 110)]
    assert all(a >= b for a, b in itertools.pairwise(values))
    step = ScheduleConfig(name="step", warmup_steps=0, step_epochs=50, gamma=0.7)
    assert lr_factor(49 * 20, 10**6, 20, step) == 1.0 and lr_factor(50 * 20, 10**6, 20, step) == 0.7
    assert lr_factor(100 * 20, 10**6, 20, step) == pytest.approx(0.49)
    assert lr_factor(5, 10, 1, ScheduleConfig(name="constant", warmup_steps=0)) == 1.0


def _one_line_error(capsys, argv: list[str], match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err


def test_cli_configs_show_and_errors(capsys, tmp_path) -> None:
    assert main(["train", "configs"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in EXPECTED)
    assert main(["train", "show", "compact_pcf", "--data", str(tmp_path)]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["data"] == str(tmp_path) and shown["model"]["variant"] == "pcf"
    _one_line_error(capsys, ["train", "completion", "no_such_config"], "neither a YAML file")
    _one_line_error(capsys, ["train", "grasp", "completion_compact"], "is a completion config")
    bad = tmp_path / "bad.yaml"
    bad.write_text("stage: completion\nmodel: {preset: compact}\nbatch_size: -3\n")
    _one_line_error(capsys, ["train", "completion", str(bad)], "batch_size")
    bad.write_text("stage: completion\nmodel: [1, 2\n")
    _one_line_error(capsys, ["train", "completion", str(bad)], "not valid YAML")
    _one_line_error(
        capsys, ["train", "completion", "completion_compact", "--out", str(tmp_path / "r")], "data"
    )
    _one_line_error(
        capsys,
        [
            "train",
            "completion",
            "completion_compact",
            "--data",
            str(tmp_path / "none"),
            "--out",
            str(tmp_path / "r"),
        ],
        "no data directory",
    )
    _one_line_error(capsys, ["train", "completion", "completion_compact", "--epochs", "0"], "epochs")
