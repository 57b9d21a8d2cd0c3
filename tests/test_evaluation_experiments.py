"""Tiny versions of the simulation experiments: the harness runs, records, resumes and reports."""

from __future__ import annotations

import itertools
import json
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

from pcfgrasp.cli import main
from pcfgrasp.evaluation.cell import CellConfig
from pcfgrasp.evaluation.experiments import (
    EXPERIMENTS,
    METHODS,
    ExperimentConfig,
    make_planner,
    markdown_tables,
    method_fingerprint,
    run_experiment,
    run_trial,
    setup_id,
    trial_seed,
)

FAST = CellConfig(settle_time=0.3, hold_time=0.1, shake_cycles=1, lift_time=0.8)


def test_trial_seeds_are_stable_and_distinct():
    assert trial_seed(0, "opposite", "apple", 0) == trial_seed(0, "opposite", "apple", 0)
    seeds = {trial_seed(0, cam, cat, t) for cam in ("opposite", "right") for cat in ("apple", "box")
             for t in range(3)}
    assert len(seeds) == 12


def test_every_method_of_every_experiment_is_known():
    for methods in EXPERIMENTS.values():
        assert all(m in METHODS for m in methods)


def test_sim_cli_has_one_command_per_experiment():
    import argparse

    from pcfgrasp.evaluation.cli import register

    sub = argparse.ArgumentParser().add_subparsers()
    register(sub)
    sim = sub.choices["sim"]
    commands = next(a for a in sim._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert set(EXPERIMENTS) <= set(commands)
    assert set(commands) - set(EXPERIMENTS) == {"methods", "compare"}


@pytest.mark.slow
def test_same_scene_for_every_method():
    cfg = ExperimentConfig(methods=("random_pcf", "antipodal"), categories=("apple",), trials=1, workers=1,
                           cell=FAST)
    recs = run_trial(cfg, "opposite", "apple", 0)
    assert [r["method"] for r in recs] == ["random_pcf", "antipodal"]
    assert recs[0]["seed"] == recs[1]["seed"] and recs[0]["object"] == recs[1]["object"]
    for r in recs:
        assert r["outcome"] in ("success", "unreachable", "collision", "empty", "slipped", "no_grasp")
        assert r["plan_ms"] > 0


@pytest.mark.slow
def test_table1_tiny_runs_and_resumes(tmp_path):
    cfg = ExperimentConfig(experiment="table1", methods=("antipodal", "random_pcf", "pcf"),
                           categories=("apple", "bowl"), trials=1, workers=1, cell=FAST,
                           weights_dir=str(tmp_path / "no_weights"))
    s = run_experiment(cfg, tmp_path / "t1", progress=False, log=lambda m: None)
    assert s["methods"] == ["antipodal", "random_pcf"]
    assert "pcf" in s["unavailable"]  # no weights in that folder: skipped and reported, not faked
    lines = (tmp_path / "t1" / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 4
    for m in s["methods"]:
        assert s["results"][m]["n"] == 2
        assert sum(s["results"][m]["causes"].values()) == 2
    table = (tmp_path / "t1" / "table1_table.md").read_text()
    assert "| apple* |" in table and "mean unseen" in table
    assert (tmp_path / "t1" / "table1_chart.png").stat().st_size > 1000
    saved = json.loads((tmp_path / "t1" / "table1_summary.json").read_text())
    assert saved["config"]["seed"] == 0 and saved["config"]["cell"]["camera"] == "opposite"
    # resume: nothing is rerun
    s2 = run_experiment(cfg, tmp_path / "t1", progress=False, log=lambda m: None)
    assert len((tmp_path / "t1" / "trials.jsonl").read_text().splitlines()) == 4
    assert s2["results"]["antipodal"]["n"] == 2 and s2["n_new_trials"] == 0
    # another experiment in the same folder reuses the shared trials and only counts its own
    cfg3 = ExperimentConfig(experiment="table3", methods=("antipodal",), categories=("apple",), trials=1,
                            workers=1, cell=FAST)
    s3 = run_experiment(cfg3, tmp_path / "t1", progress=False, log=lambda m: None)
    assert s3["n_new_trials"] == 0 and s3["results"]["antipodal"]["n"] == 1
    assert (tmp_path / "t1" / "table3_table.md").is_file()
    # records made by another version of a method (another weights id) are rerun, never mixed in
    path = tmp_path / "t1" / "trials.jsonl"
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    assert {r["weights_id"] for r in recs if r["method"] == "antipodal"} == {"antipodal"}
    for r in recs:
        if r["method"] == "antipodal":
            r["weights_id"] = "older-version"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    s4 = run_experiment(cfg, tmp_path / "t1", progress=False, log=lambda m: None)
    assert s4["n_new_trials"] == 2 and s4["results"]["antipodal"]["n"] == 2
    assert s4["results"]["random_pcf"]["n"] == 2
    # so are trials run under other settings (here: another cell), while list changes share the id
    other = ExperimentConfig(**{**cfg.__dict__, "cell": replace(FAST, open_fully=True)})
    assert setup_id(other) != setup_id(cfg)
    assert setup_id(ExperimentConfig(**{**cfg.__dict__, "trials": 7, "workers": 2})) == setup_id(cfg)
    assert setup_id(ExperimentConfig(**{**cfg.__dict__, "opening": "predicted"})) != setup_id(cfg)
    s5 = run_experiment(other, tmp_path / "t1", progress=False, log=lambda m: None)
    assert s5["n_new_trials"] == 4 and s5["setup_id"] == setup_id(other)


def _weights_file(path, value: float, variant: str | None = None, completion_weights: str | None = None):
    """A tiny safetensors file: one tensor, and the pcfgrasp config metadata of a grasp ``variant``."""
    import torch
    from safetensors.torch import save_file

    from pcfgrasp.models.config import GraspNetConfig, config_to_dict

    meta = {}
    if variant is not None:
        cfg = GraspNetConfig.preset("compact", variant=variant)
        meta["pcfgrasp_config"] = json.dumps(config_to_dict(cfg))
    if completion_weights is not None:
        meta["pcfgrasp_completion_weights"] = completion_weights
    save_file({"w": torch.full((2,), value)}, str(path), metadata=meta or None)


def test_method_fingerprint_follows_the_weights(tmp_path):
    _weights_file(tmp_path / "default_grasp.safetensors", 1.0, "pcf")
    _weights_file(tmp_path / "default_completion.safetensors", 10.0)
    _weights_file(tmp_path / "compact_pointnet_grasp.safetensors", 2.0, "pointnet")
    pointnet = method_fingerprint("pointnet", str(tmp_path))
    first = method_fingerprint("pcf", str(tmp_path))
    assert len(first) == 12 and first == method_fingerprint("pcf_noscf", str(tmp_path))
    assert method_fingerprint("pointnet", str(tmp_path)) != first
    _weights_file(tmp_path / "default_grasp.safetensors", 3.0, "pcf")
    second = method_fingerprint("pcf", str(tmp_path))
    assert second != first
    _weights_file(tmp_path / "default_completion.safetensors", 11.0)  # the shared completion counts
    third = method_fingerprint("pcf", str(tmp_path))
    assert third not in (first, second)
    assert method_fingerprint("pointnet", str(tmp_path)) == pointnet  # it runs no completion network
    assert method_fingerprint("antipodal") == "antipodal"
    # a grasp file that names other completion weights is identified by those, not by the default ones
    _weights_file(tmp_path / "compact_on_completion_grasp.safetensors", 4.0, "on_completion", "v2")
    _weights_file(tmp_path / "v2_completion.safetensors", 20.0)
    named = method_fingerprint("on_completion", str(tmp_path))
    _weights_file(tmp_path / "default_completion.safetensors", 12.0)
    assert method_fingerprint("on_completion", str(tmp_path)) == named
    _weights_file(tmp_path / "v2_completion.safetensors", 21.0)
    assert method_fingerprint("on_completion", str(tmp_path)) != named
    # and its own completion file comes first
    _weights_file(tmp_path / "compact_on_completion_completion.safetensors", 30.0)
    own = method_fingerprint("on_completion", str(tmp_path))
    _weights_file(tmp_path / "v2_completion.safetensors", 22.0)
    assert method_fingerprint("on_completion", str(tmp_path)) == own != named


@pytest.mark.slow
def test_cameras_tiny(tmp_path):
    cfg = ExperimentConfig(experiment="cameras", methods=("antipodal", "antipodal_scf"), categories=("bowl",),
                           trials=1, workers=1, cell=FAST)
    s = run_experiment(cfg, tmp_path, progress=False, log=lambda m: None)
    assert set(s["results"]["antipodal"]["per_camera"]) == {"opposite", "right", "robot"}
    assert "| robot |" in (tmp_path / "cameras_table.md").read_text()


@pytest.mark.slow
def test_clutter_tiny(tmp_path):
    cfg = ExperimentConfig(experiment="clutter", methods=("antipodal",), categories=("apple", "bowl", "box"),
                           trials=1, scenarios=("close",), workers=1, cell=FAST)
    s = run_experiment(cfg, tmp_path, progress=False, log=lambda m: None)
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 1  # one scenario x one round x one method
    rec = json.loads(lines[0])
    assert rec["seed"] == trial_seed(0, "clutter", "close", 0)
    # The scene's count is the first draw of its generator; on this seed every object settles on the table.
    assert rec["n_objects"] == int(np.random.default_rng([rec["seed"], 7]).integers(6, 9))
    out = rec["outcomes"]
    assert rec["attempts"] == len(out) >= 1 and rec["successes"] == out.count("success")
    assert rec["cleared"] == rec["successes"] / rec["n_objects"]
    assert rec["attempts"] <= 2 * rec["n_objects"]
    # A round stops after two consecutive failures: never before its last attempt.
    assert not any(a != "success" and b != "success" for a, b in itertools.pairwise(out[:-1]))
    assert s["n_records"] == 1 and s["methods"] == ["antipodal"]
    e = s["clutter"]["antipodal"]["close"]
    assert e == dict(rounds=1, success_rate=rec["successes"] / rec["attempts"], cleared=rec["cleared"],
                     causes=dict(Counter(out)))
    table = (tmp_path / "clutter_table.md").read_text()
    assert "cleared %" in table
    assert f"| antipodal | close | 1 | {100 * e['success_rate']:.1f} | {100 * e['cleared']:.1f} |" in table


def test_markdown_of_a_hand_made_summary():
    cfg = ExperimentConfig(experiment="table1", methods=("antipodal",), categories=("apple", "box"), trials=2,
                           workers=1)
    recs = [dict(method="antipodal", camera="opposite", category=c, trial=t, outcome=o, plan_ms=10.0)
            for c, t, o in [("apple", 0, "success"), ("apple", 1, "slipped"), ("box", 0, "success"),
                            ("box", 1, "success")]]
    from pcfgrasp.evaluation.experiments import summarise

    s = summarise(cfg, recs, 1.0)
    assert s["results"]["antipodal"]["unseen"] == 0.5 and s["results"]["antipodal"]["seen"] == 1.0
    md = markdown_tables(s)
    assert "| apple* | 50.0 |" in md and "| box | 100.0 |" in md and "| **mean** | 75.0 |" in md


def test_cli_errors_are_one_line(capsys):
    assert main(["sim", "table1", "--methods", "nope", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "methods" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_opening_sets_the_trial_cell_and_the_planner():
    full = ExperimentConfig("table1", methods=("antipodal",), trials=1, workers=1, cell=FAST)
    assert full.opening == "full" and full.trial_cell("right").open_fully
    assert full.trial_cell("right").camera == "right" and not full.cell.open_fully
    pred = ExperimentConfig(**{**full.__dict__, "opening": "predicted"})
    assert not pred.trial_cell("opposite").open_fully
    assert ExperimentConfig(**{**pred.__dict__, "cell": replace(FAST, open_fully=True)}).trial_cell(
        "opposite").open_fully  # the cell's own override still wins
    with pytest.raises(ValueError, match="opening"):
        ExperimentConfig("table1", opening="half")
    assert make_planner(METHODS["random_pcf"], opening="full").config.opening == "full"
    assert make_planner(METHODS["random_pcf"], opening="predicted").config.opening == "predicted"
    auto = ExperimentConfig(**{**full.__dict__, "opening": "auto"})
    assert not auto.trial_cell("opposite").open_fully  # the planner's per-grasp opening is executed
    assert make_planner(METHODS["random_pcf"], opening="auto").config.opening == "auto"
    assert len({setup_id(c) for c in (full, pred, auto)}) == 3
    closing = ExperimentConfig(**{**full.__dict__, "closing_min_points": 5})
    assert setup_id(closing) != setup_id(full)
    assert make_planner(METHODS["random_pcf"], closing_min_points=5).config.closing_min_points == 5
    with pytest.raises(ValueError, match="closing_min_points"):
        ExperimentConfig("table1", closing_min_points=-1)
    hidden = ExperimentConfig(**{**full.__dict__, "completion_collision_min_points": 3})
    assert setup_id(hidden) != setup_id(full)
    assert make_planner(METHODS["random_pcf"], completion_collision_min_points=3).config \
        .completion_collision_min_points == 3
    with pytest.raises(ValueError, match="completion_collision_min_points"):
        ExperimentConfig("table1", completion_collision_min_points=-1)
    assert full.support_plane is True  # the planner's default
    plane = ExperimentConfig(**{**full.__dict__, "support_plane": False})
    assert setup_id(plane) != setup_id(full)
    assert make_planner(METHODS["random_pcf"], support_plane=False).config.support_plane is False
    with pytest.raises(ValueError, match="support_plane"):
        ExperimentConfig("table1", support_plane=1)
    hull = ExperimentConfig(**{**full.__dict__, "collision_hand": "hull"})
    assert setup_id(hull) != setup_id(full)
    assert make_planner(METHODS["random_pcf"], collision_hand="hull").config.collision_hand == "hull"
    with pytest.raises(ValueError, match="collision_hand"):
        ExperimentConfig("table1", collision_hand="sphere")
