"""Refitting the width head on frozen features (pcfgrasp.training.refit, `pcfgrasp train refit-width`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from _helpers import tiny_data, tiny_grasp
from pcfgrasp.cli import main
from pcfgrasp.models import build_model, load_model, save_model
from pcfgrasp.training.evaluate import EvalConfig, evaluate_grasp_network
from pcfgrasp.training.refit import WidthRefitConfig, refit_width_head, width_features


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return tiny_data(tmp_path_factory.mktemp("refit_data"), train=2, val=1, views=4, seed=5)


@pytest.fixture(scope="module")
def net() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model(tiny_grasp("pointnet")).eval()


def _assert_evaluation_agrees(new: torch.nn.Module, data: Path, report: dict) -> None:
    """``train evaluate``'s width accuracy of the refitted network equals the refit's own val number."""
    res = evaluate_grasp_network(new, data, EvalConfig(split="val", table_free=False, label_radius=0.005))
    after = report["after"]["width_accuracy"]
    assert res["groups"]["all"]["width_accuracy"] == pytest.approx(after, abs=1e-6)


def test_features_are_the_heads_input_at_the_positive_points(data, net) -> None:
    rows = width_features(net, data, "val", stride=1, points_per_view=10_000, label_radius=0.005)
    assert rows.views == 4 and len(rows.bins) > 0
    assert rows.feats.shape == (len(rows.bins), net.heads.width.hidden.in_sizes[0])
    # the width head applied to the collected rows gives the network's own width logits at those points
    with torch.no_grad():
        from pcfgrasp.training.dataset import TrainingSamples, ViewDataset, collate_views
        from pcfgrasp.training.labels import expand_contact_pairs, point_labels

        ds = ViewDataset(data, "val")
        batch = collate_views([TrainingSamples(ds)[i] for i in range(len(ds))])
        out = net(batch.points)
        contacts = expand_contact_pairs(batch.contact_pairs, batch.approach, batch.valid)
        lab = point_labels(out.points, contacts, 0.005)
        expected = out.width_logits[lab.positive]
        assert torch.equal(lab.width_bin[lab.positive], rows.bins)
        torch.testing.assert_close(net.heads.width(rows.feats), expected, rtol=1e-4, atol=1e-5)
    few = width_features(net, data, "val", stride=2, points_per_view=3, label_radius=0.005)
    assert few.views == 2 and len(few.bins) <= 6


def test_refit_changes_only_the_width_head_and_fits_its_rows(data, net) -> None:
    # fit and report on the same split: the head must learn its own rows
    config = WidthRefitConfig(train_split="val", val_split="val", train_stride=1, val_stride=1,
                              points_per_view=10_000, epochs=150, batch_points=256, lr=1e-2)
    new, report = refit_width_head(net, data, config)
    assert report["after"]["width_accuracy"] > max(0.9, report["before"]["width_accuracy"])
    assert report["after"]["width_mae_mm"] < report["before"]["width_mae_mm"]
    assert len(report["history"]) == 150
    old, changed = net.state_dict(), new.state_dict()
    for key, value in old.items():
        same = torch.equal(value, changed[key])
        assert same != key.startswith("heads.width."), key  # every width-head tensor moved, nothing else
    # the network given is left as it was; the evaluation sees the new widths
    _assert_evaluation_agrees(new, data, report)
    with pytest.raises(ValueError, match="model"):
        refit_width_head(torch.nn.Linear(2, 2), data)


@pytest.mark.parametrize("variant", ("pointnet", "pcf"))
def test_local_head_is_fitted_on_grid_counts_and_nothing_else_moves(data, variant) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_grasp(variant)).eval()
    rows = width_features(model, data, "val", stride=1, points_per_view=10_000, label_radius=0.005,
                          local=True)
    clouds = 2 if variant == "pcf" else 1
    assert rows.feats.shape == (len(rows.bins), clouds * 96) and len(rows.bins) > 0
    assert torch.all(rows.feats >= 0) and rows.feats.sum() > 0  # log1p of counts
    config = WidthRefitConfig(train_split="val", val_split="val", train_stride=1, val_stride=1,
                              points_per_view=10_000, epochs=100, batch_points=256, lr=1e-2, head="local",
                              local_hidden=32, lr_schedule="cosine")
    new, report = refit_width_head(model, data, config)
    assert new.config.width_head == "local" and new.local_width is not None
    assert model.config.width_head == "features"  # the network given is left as it was
    assert report["after"]["width_accuracy"] > 0.8
    old, changed = model.state_dict(), new.state_dict()
    assert all(torch.equal(v, changed[k]) for k, v in old.items())
    assert {k for k in changed if k not in old} == {k for k in changed if k.startswith("local_width.")}
    # the evaluation runs the local head inside the network and sees the same accuracy
    _assert_evaluation_agrees(new, data, report)


def test_local_head_with_finer_closing_cells(data, tmp_path) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_grasp("pcf")).eval()
    coarse = width_features(model, data, "val", stride=1, points_per_view=10_000, label_radius=0.005,
                            local=True)
    fine = width_features(model, data, "val", stride=1, points_per_view=10_000, label_radius=0.005,
                          local=True, closing_step=0.005)
    assert fine.feats.shape == (len(coarse.bins), 2 * 192) and torch.equal(fine.bins, coarse.bins)
    # the same points, counted in cells half as long: pairs of fine cells add up to the coarse counts
    pairs = torch.expm1(fine.feats).reshape(-1, 2, 12, 2, 8).sum(3).reshape(-1, 2 * 96)
    torch.testing.assert_close(torch.log1p(pairs), coarse.feats)
    config = WidthRefitConfig(train_split="val", val_split="val", train_stride=1, val_stride=1,
                              points_per_view=10_000, epochs=60, batch_points=256, lr=1e-2, head="local",
                              local_hidden=32, local_closing_step=0.005)
    new, report = refit_width_head(model, data, config)
    assert new.config.local_width_closing_step == 0.005
    assert new.local_width.hidden1.in_sizes[0] == 2 * 192
    assert report["after"]["width_accuracy"] > 0.8
    _assert_evaluation_agrees(new, data, report)
    # the step is saved with the network and comes back with it
    again = load_model(save_model(new, tmp_path / "fine"))
    assert again.config.local_width_closing_step == 0.005
    with pytest.raises(ValueError, match="local_width_closing_step"):
        type(new.config)(**{**new.config.__dict__, "local_width_closing_step": 0.007})


@pytest.mark.parametrize(
    ("field", "value"),
    [("loss", "mse"), ("points_per_view", 0), ("head", "geometric"), ("local_hidden", 0),
     ("lr_schedule", "step"), ("local_closing_step", 0.007)],
)
def test_refit_config_rejects_bad_values(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        WidthRefitConfig(**{field: value})


def test_cli_writes_an_exportable_checkpoint_and_a_report(data, net, tmp_path, capsys) -> None:
    ckpt = save_model(net, tmp_path / "ckpt")
    out = tmp_path / "refit"
    rc = main(["train", "refit-width", str(ckpt), "--data", str(data), "--out", str(out), "--epochs", "2",
               "--train-stride", "1", "--val-stride", "1", "--no-progress"])
    assert rc == 0
    assert "val accuracy" in capsys.readouterr().out
    report = json.loads((out / "refit.json").read_text())
    assert report["config"]["loss"] == "ce" and len(report["history"]) == 2
    assert isinstance(load_model(out), type(net))
    # the output is a checkpoint the other commands take
    assert main(["train", "evaluate", str(out), "--data", str(data), "--split", "val", "--all-labels",
                 "--no-progress"]) == 0
    assert main(["train", "refit-width", str(ckpt), "--data", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert "split" in capsys.readouterr().err
    local = tmp_path / "local"
    assert main(["train", "refit-width", str(ckpt), "--data", str(data), "--out", str(local), "--epochs", "1",
                 "--head", "local", "--local-hidden", "8", "--train-stride", "1", "--val-stride", "1",
                 "--no-progress"]) == 0
    assert "local width head" in capsys.readouterr().out
    assert load_model(local).config.width_head == "local"
