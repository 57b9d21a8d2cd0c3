from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal

import pytest
import torch
from safetensors.torch import load_file

from _helpers import tiny_completion, tiny_config, tiny_data
from pcfgrasp.cli import main
from pcfgrasp.models import bf16_supported, load_model
from pcfgrasp.models.fast import compile_available
from pcfgrasp.models.pointnet2 import GroupedMLP
from pcfgrasp.training import trainer as trainer_module
from pcfgrasp.training.config import ScheduleConfig
from pcfgrasp.training.trainer import Trainer, train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_data(tmp_path_factory.mktemp("trainer") / "data", train=3, val=1, views=4)


@pytest.fixture(scope="module")
def completion_run(data, tmp_path_factory):
    """A tiny completion network trained through the CLI: 4 epochs of 3 steps."""
    out = tmp_path_factory.mktemp("completion") / "run"
    cfg = tiny_config(
        "completion",
        data,
        out,
        epochs=4,
        lr=3e-3,
        plot=True,
        schedule=ScheduleConfig(name="constant", warmup_steps=0),
    )
    path = out.parent / "completion.yaml"
    path.write_text(cfg.to_yaml())
    assert main(["train", "completion", str(path), "--workers", "1"]) == 0
    return out


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_completion_run_outputs_and_best(completion_run) -> None:
    run = completion_run
    for name in ("last", "best", "train.csv", "val.csv", "curves.png", "final.json"):
        assert (run / name).exists(), name
    val = _rows(run / "val.csv")
    assert [int(r["step"]) for r in val] == [3, 6, 9, 12]
    chamfer = [float(r["chamfer_l1"]) for r in val]
    assert chamfer[-1] < chamfer[0]  # it learns
    state = json.loads((run / "best" / "state.json").read_text())["trainer"]
    assert state["best"]["value"] == pytest.approx(min(chamfer)) and state["best"]["metric"] == "chamfer_l1"
    assert state["step"] == 3 * (chamfer.index(min(chamfer)) + 1)
    final = json.loads((run / "final.json").read_text())
    assert final["step"] == 12 and final["samples_per_second"] > 0
    assert [int(r["step"]) for r in _rows(run / "train.csv")] == list(range(1, 13))
    assert load_model(run / "best").config == tiny_completion()


@pytest.mark.slow
def test_grasp_resume_is_exact_and_completion_stays_frozen(data, completion_run, tmp_path) -> None:
    common = dict(completion_checkpoint=str(completion_run), epochs=3)  # 3 batches per epoch, 9 steps
    straight = train(tiny_config("grasp", data, tmp_path / "a", max_steps=8, **common))
    assert straight.step == 8 and straight.epoch == 2
    half = train(tiny_config("grasp", data, tmp_path / "b", max_steps=4, workers=1, **common))
    assert half.step == 4 and half.epoch == 1  # stopped inside the second epoch
    with pytest.raises(ValueError, match="--resume"):
        train(tiny_config("grasp", data, tmp_path / "b", max_steps=8, **common))
    resumed = train(tiny_config("grasp", data, tmp_path / "b", max_steps=8, **common), resume=True)
    assert resumed.step == 8
    for name in ("model.safetensors", "optimizer.safetensors"):
        a = load_file(str(tmp_path / "a" / "last" / name))
        b = load_file(str(tmp_path / "b" / "last" / name))
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), (name, k)
    assert [int(r["step"]) for r in _rows(tmp_path / "b" / "train.csv")] == list(range(1, 9))
    # The frozen completion network is the trained one, unchanged by grasp training.
    comp = load_file(str(completion_run / "best" / "model.safetensors"))
    grasp = load_file(str(tmp_path / "b" / "last" / "model.safetensors"))
    for k, v in comp.items():
        assert torch.equal(grasp[f"completion.{k}"], v), k
    with pytest.raises(FileNotFoundError, match="resume"):
        train(tiny_config("grasp", data, tmp_path / "c", **common), resume=True)


def test_variants_bf16_and_completion_config_adoption(data, completion_run, tmp_path, capsys) -> None:
    quick = dict(max_steps=2, val_max_batches=1, completion_checkpoint=str(completion_run))
    # A grasp config whose completion entry differs adopts the checkpoint's completion network.
    cfg = tiny_config("grasp", data, tmp_path / "oc", variant="on_completion", **quick)
    other = dataclasses.replace(cfg.model, completion=dataclasses.replace(tiny_completion(), decoder=(32,)))
    res = train(cfg.replace(model=other))
    assert res.step == 2 and "using the completion config" in capsys.readouterr().err
    assert load_model(tmp_path / "oc" / "last").config.completion == tiny_completion()
    res = train(
        tiny_config("grasp", data, tmp_path / "pn", variant="pointnet", max_steps=2, val_max_batches=1)
    )
    assert res.step == 2 and res.history and "precision" in res.history[-1]
    # the width metrics survive the (all-)reduction of the validation sums (they were once dropped there)
    assert 0.0 <= res.history[-1]["width_accuracy"] <= 1.0
    assert res.history[-1]["width_mae_mm"] > 0
    with pytest.raises(ValueError, match="completion_checkpoint"):
        train(tiny_config("grasp", data, tmp_path / "x", max_steps=1))
    if bf16_supported("cpu"):
        res = train(tiny_config("grasp", data, tmp_path / "bf", bf16=True, **quick))
        assert all(v == v for v in res.history[-1].values())  # finite (not NaN) validation results


@pytest.mark.skipif(not compile_available(), reason="no C++ compiler for torch.compile")
def test_compiled_training_follows_the_eager_run(data, completion_run, tmp_path) -> None:
    quick = dict(max_steps=3, val_max_batches=1, completion_checkpoint=str(completion_run))
    eager = train(tiny_config("grasp", data, tmp_path / "eager", **quick))
    fast = train(tiny_config("grasp", data, tmp_path / "fast", compile=True, **quick))
    assert fast.step == eager.step == 3
    rows = (_rows(tmp_path / "eager" / "train.csv"), _rows(tmp_path / "fast" / "train.csv"))
    for a, b in zip(*rows, strict=True):
        assert float(b["loss_total"]) == pytest.approx(float(a["loss_total"]), rel=1e-3)
    wa = load_file(str(tmp_path / "eager" / "last" / "model.safetensors"))
    wb = load_file(str(tmp_path / "fast" / "last" / "model.safetensors"))
    for k, v in wa.items():
        torch.testing.assert_close(wb[k], v, atol=1e-4, rtol=1e-3, msg=k)


def test_compile_without_a_compiler_trains_eagerly(
    data, completion_run, tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.setattr(trainer_module, "compile_available", lambda device: False)
    cfg = tiny_config("grasp", data, tmp_path / "nc", compile=True, max_steps=1,
                      completion_checkpoint=str(completion_run))
    t = Trainer(cfg)
    assert not t.compiled and "training eagerly" in capsys.readouterr().err
    assert not any(m.compiled for m in t.net.modules() if isinstance(m, GroupedMLP))


def test_refuses_validation_on_training_data(data, tmp_path) -> None:
    with pytest.raises(ValueError, match="val/ split"):
        train(tiny_config("completion", data / "train", tmp_path / "r", max_steps=1))


def test_max_minutes_stops_validates_and_resumes(data, completion_run, tmp_path) -> None:
    """A time-boxed run stops after the step that crosses the limit, validates, saves, and resumes."""
    cfg = tiny_config("grasp", data, tmp_path / "tb", max_minutes=1e-6, val_max_batches=1, epochs=3,
                      completion_checkpoint=str(completion_run))
    res = train(cfg)
    assert res.step == 1 and res.history and "loss_total" in res.history[-1]
    assert (tmp_path / "tb" / "last").is_dir()
    res2 = train(cfg.replace(max_minutes=None, max_steps=3), resume=True)
    assert res2.step == 3
    with pytest.raises(ValueError, match="max_minutes"):
        cfg.replace(max_minutes=0)


def _signal_after(monkeypatch, step: int, signum: int = signal.SIGTERM, times: int = 1) -> None:
    """Make the real signal arrive (``times`` times) right after training step ``step``."""
    original = Trainer.train_step

    def step_then_signal(self, batch):
        out = original(self, batch)
        if self.state.step + 1 == step:  # train_step runs before the loop counts the step
            for _ in range(times):
                os.kill(os.getpid(), signum)
        return out

    monkeypatch.setattr(Trainer, "train_step", step_then_signal)


@pytest.mark.slow
def test_sigterm_stops_saves_and_resumes_exactly(data, completion_run, tmp_path, monkeypatch, capsys) -> None:
    """A SIGTERM mid-epoch stops after that step, saves last without validating, restores the process's
    handler, and --resume continues bit for bit like an uninterrupted run."""
    common = dict(completion_checkpoint=str(completion_run), epochs=3, val_max_batches=1)
    straight = train(tiny_config("grasp", data, tmp_path / "a", max_steps=7, **common))
    before = signal.getsignal(signal.SIGTERM)
    with monkeypatch.context() as m:
        _signal_after(m, 4)
        stopped = train(tiny_config("grasp", data, tmp_path / "b", max_steps=7, **common))
    assert stopped.step == 4 and stopped.stopped_by == "SIGTERM"
    assert "SIGTERM: stopped at step 4" in capsys.readouterr().err
    assert [r["step"] for r in stopped.history] == [3]  # the epoch-end validation only, none at the stop
    assert json.loads((tmp_path / "b" / "final.json").read_text())["stopped_by"] == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before
    resumed = train(tiny_config("grasp", data, tmp_path / "b", max_steps=7, **common), resume=True)
    assert resumed.step == straight.step == 7 and resumed.stopped_by is None
    for name in ("model.safetensors", "optimizer.safetensors"):
        a = load_file(str(tmp_path / "a" / "last" / name))
        b = load_file(str(tmp_path / "b" / "last" / name))
        for k in a:
            assert torch.equal(a[k], b[k]), (name, k)


def test_signal_cli_exit_status_second_sigint_and_opt_out(
    data, completion_run, tmp_path, monkeypatch, capsys
) -> None:
    quick = dict(completion_checkpoint=str(completion_run), epochs=3, val_max_batches=1)
    path = tmp_path / "grasp.yaml"
    path.write_text(tiny_config("grasp", data, tmp_path / "cli", **quick).to_yaml())
    with monkeypatch.context() as m:
        _signal_after(m, 2)
        assert main(["train", "grasp", str(path)]) == 128 + signal.SIGTERM
    assert "stopped by SIGTERM" in capsys.readouterr().out
    assert json.loads((tmp_path / "cli" / "last" / "state.json").read_text())["trainer"]["step"] == 2
    # a second Ctrl-C aborts at once (KeyboardInterrupt), after putting the old handler back
    with monkeypatch.context() as m:
        _signal_after(m, 2, signal.SIGINT, times=2)
        with pytest.raises(KeyboardInterrupt):
            train(tiny_config("grasp", data, tmp_path / "ki", **quick))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # stop_on_signal=False leaves the handlers alone: the test's own handler sees the signal
    seen: list[int] = []
    handler = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with monkeypatch.context() as m:
            _signal_after(m, 1)
            cfg = tiny_config("grasp", data, tmp_path / "off", max_steps=2, stop_on_signal=False, **quick)
            res = train(cfg)
    finally:
        signal.signal(signal.SIGTERM, handler)
    assert res.step == 2 and res.stopped_by is None and seen == [signal.SIGTERM]
    with pytest.raises(ValueError, match="stop_on_signal"):
        tiny_config("grasp", data, tmp_path / "x", stop_on_signal="yes")


class _HandlerReport(torch.utils.data.Dataset):
    """Reports, from inside a data-loader worker, whether it ignores SIGTERM and SIGINT."""

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> bool:
        return all(signal.getsignal(s) == signal.SIG_IGN for s in (signal.SIGTERM, signal.SIGINT))


def test_loader_workers_leave_stop_signals_to_the_main_process(data, completion_run, tmp_path) -> None:
    cfg = tiny_config("grasp", data, tmp_path / "w", workers=1, max_steps=1,
                      completion_checkpoint=str(completion_run))
    for stop_on_signal, ignored in ((True, True), (False, False)):
        t = Trainer(cfg.replace(stop_on_signal=stop_on_signal))
        loader = t._loader(t.train_samples, t._train_sampler(0, 0))
        probe = torch.utils.data.DataLoader(_HandlerReport(), batch_size=None, num_workers=1,
                                            worker_init_fn=loader.worker_init_fn)
        assert list(probe) == [ignored]


def test_init_from_copies_trained_weights_with_a_fresh_optimiser(data, completion_run, tmp_path) -> None:
    """``init_from`` (run dir or exported grasp-only weights) starts a new run from trained weights."""
    from pcfgrasp.models import save_model
    from pcfgrasp.training.trainer import Trainer

    common = dict(completion_checkpoint=str(completion_run), val_max_batches=1)
    train(tiny_config("grasp", data, tmp_path / "a", max_steps=2, **common))
    trained = load_file(str(tmp_path / "a" / "last" / "model.safetensors"))
    exported = tmp_path / "a_grasp.safetensors"
    save_model(load_model(tmp_path / "a" / "last"), exported, include_completion=False)
    for source in (tmp_path / "a", exported):
        trainer = Trainer(tiny_config("grasp", data, tmp_path / f"b{len(str(source))}", init_from=str(source),
                                      **common))
        state = trainer.net.state_dict()
        assert state.keys() == trained.keys()
        for k, v in trained.items():
            assert torch.equal(state[k].cpu(), v), k
        assert trainer.state.step == 0 and not trainer.optimizer.state  # fresh optimiser
        # fine-tuning runs at a tenth of the base rate unless finetune_lr says otherwise
        assert trainer.config.effective_lr == pytest.approx(trainer.config.lr / 10)
        assert trainer.scheduler.base_lrs == [pytest.approx(trainer.config.lr / 10)]
    cfg = tiny_config("grasp", data, tmp_path / "d", init_from=str(exported), finetune_lr=3e-5, **common)
    assert Trainer(cfg).optimizer.param_groups[0]["initial_lr"] == pytest.approx(3e-5)
    assert cfg.replace(init_from=None).effective_lr == cfg.lr
    from pcfgrasp.training.cli import resolve_config

    explicit = resolve_config("v2_compact_pcf", "grasp", init_from=str(exported), lr=2e-5)
    assert explicit.effective_lr == pytest.approx(2e-5)  # an explicit --lr is the fine-tuning rate
    implicit = resolve_config("v2_compact_pcf", "grasp", init_from=str(exported))
    assert implicit.effective_lr == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="finetune_lr"):
        cfg.replace(finetune_lr=0.0)
    # A network of another variant cannot start from these weights.
    with pytest.raises(ValueError, match="init_from"):
        Trainer(tiny_config("grasp", data, tmp_path / "c", variant="on_completion", init_from=str(exported),
                            **common))


def test_val_every_steps_validates_within_an_epoch(data, completion_run, tmp_path) -> None:
    """``val_every_steps`` validates (and saves ``last``) inside an epoch; the run's end validates once."""
    cfg = tiny_config("grasp", data, tmp_path / "vs", max_steps=5, val_every_steps=2, val_max_batches=1,
                      epochs=10, completion_checkpoint=str(completion_run), best_metric="precision")
    res = train(cfg)
    # every 2 steps, at the end of the first epoch (3 steps: 12 training views, batch 4) and at the end
    assert [row["step"] for row in res.history] == [2, 3, 4, 5]
    assert [int(r["step"]) for r in _rows(tmp_path / "vs" / "val.csv")] == [2, 3, 4, 5]
    assert res.best is not None and res.best["metric"] == "precision" and res.best["mode"] == "max"
    with pytest.raises(ValueError, match="val_every_steps"):
        cfg.replace(val_every_steps=-1)
