from __future__ import annotations

import pickle
import shutil

import pytest
import torch

from _helpers import tiny_completion
from pcfgrasp.models import build_model, load_model
from pcfgrasp.models.pretrained import find_checkpoint, resolve_model_checkpoint
from pcfgrasp.training.checkpoint import (
    atomic_write_text,
    load_checkpoint,
    optimizer_state_from_tensors,
    optimizer_state_to_tensors,
    save_checkpoint,
)
from pcfgrasp.training.config import TrainConfig


def _setup(seed: int = 0):
    torch.manual_seed(seed)
    model = build_model(tiny_completion())
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=5e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.9**s)
    return model, opt, sched


def _steps(model, opt, sched, n: int, seed: int = 1) -> None:
    g = torch.Generator().manual_seed(seed)
    for _ in range(n):
        x = torch.randn(2, 64, 3, generator=g) * 0.05
        loss = model(x).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()


def _config() -> TrainConfig:
    return TrainConfig(stage="completion", model=tiny_completion(), name="ckpt")


def test_optimizer_state_round_trip() -> None:
    model, opt, sched = _setup()
    _steps(model, opt, sched, 3)
    tensors, meta = optimizer_state_to_tensors(opt.state_dict())
    assert tensors and all(k.startswith("state.") for k in tensors)
    restored = optimizer_state_from_tensors(tensors, meta)
    ref = opt.state_dict()
    assert restored["param_groups"] == ref["param_groups"]
    for pid, entry in ref["state"].items():
        for name, value in entry.items():
            assert torch.equal(restored["state"][pid][name], value)


def test_save_load_resumes_identically_without_pickle(tmp_path, monkeypatch) -> None:
    model, opt, sched = _setup()
    _steps(model, opt, sched, 2)
    state = {"epoch": 1, "step": 2, "best": None, "history": [{"step": 2, "chamfer_l1": 0.1}]}
    path = save_checkpoint(tmp_path / "run" / "last", model, opt, sched, state, _config())
    assert sorted(p.name for p in path.iterdir()) == [
        "config.json",
        "model.safetensors",
        "optimizer.safetensors",
        "state.json",
        "train_config.yaml",
    ]
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["last"]  # no temporary left behind
    assert TrainConfig.load(path / "train_config.yaml") == _config()

    def no_unpickling(*args, **kwargs):
        raise AssertionError("a checkpoint must load without unpickling")

    monkeypatch.setattr(torch, "load", no_unpickling)
    monkeypatch.setattr(pickle, "load", no_unpickling)
    monkeypatch.setattr(pickle, "loads", no_unpickling)
    model2, opt2, sched2 = _setup(seed=5)
    assert load_checkpoint(path, model2, opt2, sched2) == state
    assert sched2.last_epoch == sched.last_epoch and sched2.get_last_lr() == sched.get_last_lr()
    _steps(model, opt, sched, 2, seed=9)
    _steps(model2, opt2, sched2, 2, seed=9)
    for a, b in zip(model.state_dict().values(), model2.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert isinstance(load_model(path), type(model))  # the checkpoint is also a plain network checkpoint


def test_atomic_replacement_and_recovery(tmp_path) -> None:
    model, opt, sched = _setup()
    run = tmp_path / "run"
    save_checkpoint(run / "last", model, opt, sched, {"step": 1}, _config())
    save_checkpoint(run / "last", model, opt, sched, {"step": 2}, _config())  # replaces the first
    assert load_checkpoint(run / "last")["step"] == 2
    assert [p.name for p in run.iterdir()] == ["last"]

    class Broken:
        def to_yaml(self) -> str:
            raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        save_checkpoint(run / "last", model, opt, sched, {"step": 3}, Broken())
    assert load_checkpoint(run / "last")["step"] == 2  # the previous checkpoint is intact
    assert [p.name for p in run.iterdir()] == ["last"]
    # A crash between the two renames leaves only the old copy: it is found.
    shutil.move(run / "last", run / ".last.old-4242")
    assert find_checkpoint(run, "last") == run / ".last.old-4242"
    assert find_checkpoint(run, "best") is None
    with pytest.raises(FileNotFoundError, match="directory"):
        load_checkpoint(run / "last")
    p = atomic_write_text(tmp_path / "a" / "b.txt", "hello")
    assert p.read_text() == "hello" and [q.name for q in p.parent.iterdir()] == ["b.txt"]


def test_resolve_model_checkpoint(tmp_path) -> None:
    model, opt, sched = _setup()
    run = tmp_path / "run"
    save_checkpoint(run / "last", model, opt, sched, {}, _config())
    assert resolve_model_checkpoint(run) == run / "last"
    save_checkpoint(run / "best", model, opt, sched, {}, _config())
    assert resolve_model_checkpoint(run) == run / "best"
    assert resolve_model_checkpoint(run / "last") == run / "last"
    assert resolve_model_checkpoint(run / "last" / "model.safetensors") == run / "last" / "model.safetensors"
    with pytest.raises(FileNotFoundError, match="path"):
        resolve_model_checkpoint(tmp_path / "nothing")
