"""The time-boxed training pipeline and the weights export (tiny networks on a synthetic data set)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from _helpers import tiny_config, tiny_data
from pcfgrasp.cli import main
from pcfgrasp.models import load_model
from pcfgrasp.models.pretrained import load_pretrained
from pcfgrasp.training.export import export_run
from pcfgrasp.training.pipeline import PipelineConfig, data_ready, run_finished, run_pipeline, run_timeboxed
from pcfgrasp.training.trainer import train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_data(tmp_path_factory.mktemp("pipeline") / "data", train=3, val=1, views=4)


@pytest.fixture(scope="module")
def configs(data, tmp_path_factory):
    """Tiny YAML configs: a completion network and two grasp networks (pcf, pointnet)."""
    root = tmp_path_factory.mktemp("configs")
    common = dict(val_max_batches=1, epochs=2)
    specs = {
        "completion": tiny_config("completion", data, root / "unused", name="t_completion", **common),
        "pcf": tiny_config("grasp", data, root / "unused", name="t_pcf", **common),
        "pointnet": tiny_config("grasp", data, root / "unused", name="t_pointnet", variant="pointnet",
                                **common),
    }
    paths = {}
    for key, cfg in specs.items():
        paths[key] = root / f"{key}.yaml"
        paths[key].write_text(cfg.to_yaml())
    return {k: str(v) for k, v in paths.items()}


def _pipeline(data, configs, tmp_path, **kw) -> PipelineConfig:
    base = dict(data=str(data), completion=configs["completion"],
                grasp=(configs["pcf"], configs["pointnet"]),
                runs=str(tmp_path / "runs"), device="cpu", export_dir=str(tmp_path / "weights"),
                progress=False)
    base.update(kw)
    return PipelineConfig(**base)


def test_config_validation(data, configs, tmp_path) -> None:
    for kw, match in [
        (dict(minutes=0), "minutes"),
        (dict(minutes=2, reserve_minutes=2), "reserve_minutes"),
        (dict(data_workers=0), "data_workers"),
        (dict(epochs=0), "epochs"),
        (dict(completion=configs["pcf"]), "completion"),
        (dict(grasp=(configs["completion"],)), "grasp"),
        (dict(grasp=(configs["pcf"], configs["pcf"])), "grasp"),
    ]:
        with pytest.raises(ValueError, match=match):
            _pipeline(data, configs, tmp_path, **kw)
    with pytest.raises((ValueError, FileNotFoundError)):
        _pipeline(data, configs, tmp_path, completion="no_such_config")


def test_run_timeboxed_kills_the_whole_process_group(tmp_path) -> None:
    assert run_timeboxed([sys.executable, "-c", "import sys; sys.exit(3)"], 30) == 3
    marker = tmp_path / "child_pid"
    # a parent that starts a child and both sleep: both must be gone after the limit
    code = (
        "import subprocess, sys, time; "
        "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        f"open({str(marker)!r}, 'w').write(str(c.pid)); time.sleep(60)"
    )
    t0 = time.perf_counter()
    assert run_timeboxed([sys.executable, "-c", code], 3, log=tmp_path / "log") is None
    assert time.perf_counter() - t0 < 30
    child = int(marker.read_text())
    time.sleep(0.5)
    ps = subprocess.run(["ps", "-o", "stat=", "-p", str(child)], capture_output=True, text=True)
    alive = ps.stdout.strip()
    assert alive == "" or alive.startswith("Z"), f"child still running: {alive!r}"  # gone, or a zombie


def test_pipeline_stops_resumes_finishes_and_exports(data, configs, tmp_path) -> None:
    # call 1: a budget of about 20 ms: the completion run stops after its first step, the grasp runs wait
    first = run_pipeline(_pipeline(data, configs, tmp_path, minutes=1.0, reserve_minutes=1.0 - 3e-4))
    assert [r.name for r in first] == ["data", "t_completion", "t_pcf", "t_pointnet"]
    assert [r.status for r in first] == ["finished", "stopped", "waiting", "waiting"]
    runs = tmp_path / "runs"
    assert not run_finished(runs / "t_completion", 2)
    # call 2: enough time; the completion run resumes (its schedule goes on), then both grasp runs train
    second = run_pipeline(_pipeline(data, configs, tmp_path, minutes=30.0))
    assert [r.status for r in second] == ["finished"] * 4, second
    for name in ("t_completion", "t_pcf", "t_pointnet"):
        assert run_finished(runs / name, 2)
    # the same as one uninterrupted completion run
    straight = train(tiny_config("completion", data, tmp_path / "straight", name="t_completion",
                                 val_max_batches=1, epochs=2))
    resumed = load_model(runs / "t_completion" / "last").state_dict()
    state = json.loads((runs / "t_completion" / "last" / "state.json").read_text())
    assert straight.step == state["trainer"]["step"]
    for k, v in load_model(tmp_path / "straight" / "last").state_dict().items():
        assert torch.allclose(v, resumed[k], atol=1e-6), k
    # the exported weights load as shipped weights: pcf with its own completion network, pointnet without
    weights = tmp_path / "weights"
    assert sorted(p.name for p in weights.glob("*.safetensors")) == [
        "t_pcf_completion.safetensors", "t_pcf_grasp.safetensors", "t_pointnet_grasp.safetensors"]
    pcf = load_pretrained("t_pcf", weights)
    trained = load_model(runs / "t_pcf" / "best")
    for k, v in trained.state_dict().items():
        assert torch.allclose(v.float(), pcf.state_dict()[k].float(), rtol=2e-3, atol=2e-4), k
    assert load_pretrained("t_pointnet", weights).completion is None
    state = json.loads((runs / "pipeline.json").read_text())
    assert len(state["calls"]) == 2 and state["finished"] is True
    assert state["calls"][1]["exported"] == ["t_pcf", "t_pointnet"]

    # call 3: nothing left to train; the trainer is not called
    def no_training(*a, **k):
        raise AssertionError("trained a finished run")

    third = run_pipeline(_pipeline(data, configs, tmp_path, minutes=2.0), train_fn=no_training)
    assert all(r.status == "finished" and r.minutes == 0.0 for r in third)
    # another schedule or another set of networks in the same runs folder is refused, by name
    with pytest.raises(ValueError, match="epochs"):
        run_pipeline(_pipeline(data, configs, tmp_path, epochs=3), train_fn=no_training)
    with pytest.raises(ValueError, match="grasp"):
        run_pipeline(_pipeline(data, configs, tmp_path, grasp=(configs["pcf"],)), train_fn=no_training)


def test_data_stage_failure_stops_the_pipeline_through_the_cli(configs, tmp_path, capsys) -> None:
    missing = tmp_path / "new_data"
    assert not data_ready(missing)
    rc = main(["train", "pipeline", "--data", str(missing), "--data-arg=--n-train", "--data-arg=-1",
               "--completion", configs["completion"], "--grasp", configs["pointnet"], "--runs",
               str(tmp_path / "runs"), "--minutes", "2", "--device", "cpu", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "failed" in out and "waiting" in out
    assert "n_train" in (tmp_path / "runs" / "data_generate.log").read_text()
    # bad arguments are reported by name, without a traceback
    assert main(["train", "pipeline", "--minutes", "0"]) == 2
    assert "minutes" in capsys.readouterr().err


def test_export_run_shares_or_writes_the_completion_network(data, configs, tmp_path, capsys) -> None:
    run_pipeline(_pipeline(data, configs, tmp_path, minutes=30.0, export_dir=None))
    runs, out = tmp_path / "runs", tmp_path / "w"
    # a completion run exports as NAME_completion; a pcf run trained with it may then share it
    export_run(runs / "t_completion", "shared", out, dtype="float32")
    assert main(["train", "export", str(runs / "t_pcf"), "shared", "--weights-dir", str(out),
                 "--dtype", "float32"]) == 0
    assert "shared_grasp.safetensors" in capsys.readouterr().out
    assert load_pretrained("shared", out).completion is not None
    # another completion network is refused, by name, unless the run brings its own
    other = train(tiny_config("completion", data, tmp_path / "other", name="o", max_steps=1, seed=7,
                              val_max_batches=1))
    export_run(other.out_dir, "mixed", out, dtype="float32")
    with pytest.raises(ValueError, match="differs"):
        export_run(runs / "t_pcf", "mixed", out)
    export_run(runs / "t_pcf", "mixed", out, own_completion=True)
    assert load_pretrained("mixed", out).completion is not None
    with pytest.raises(FileNotFoundError, match="completion"):
        export_run(runs / "t_pcf", "lonely", tmp_path / "empty")


def test_export_run_shares_named_completion_weights(data, configs, tmp_path, capsys) -> None:
    """Several grasp networks can share completion weights other than ``default_completion``: the grasp
    file names them, loading uses them (not the default), and a missing or different network is refused."""
    import torch
    from safetensors.torch import load_file

    from pcfgrasp.models import load_model
    from pcfgrasp.models.build import read_completion_weights
    from pcfgrasp.models.pretrained import WeightsNotFoundError, pretrained_files, resolve_model_checkpoint

    run_pipeline(_pipeline(data, configs, tmp_path, minutes=30.0, export_dir=None))
    runs, out = tmp_path / "runs", tmp_path / "w"
    other = train(tiny_config("completion", data, tmp_path / "other", name="o", max_steps=1, seed=7,
                              val_max_batches=1))
    export_run(other.out_dir, "default", out)                   # a default that is not the run's network
    export_run(runs / "t_completion", "v2", out)                # float16, as shipped
    assert main(["train", "export", str(runs / "t_pcf"), "net", "--weights-dir", str(out),
                 "--share-completion", "v2"]) == 0
    capsys.readouterr()
    grasp, completion = pretrained_files("net", out)
    assert read_completion_weights(grasp) == "v2" and completion == out / "v2_completion.safetensors"
    assert not (out / "net_completion.safetensors").exists()
    # the loaded network is the run's own (completion rounded to float16 by the v2 file)
    loaded = load_pretrained("net", out).state_dict()
    trained = load_model(resolve_model_checkpoint(runs / "t_pcf")).state_dict()
    v2 = load_file(str(out / "v2_completion.safetensors"))
    for k, v in trained.items():
        if k.startswith("completion."):
            assert torch.equal(loaded[k], v2[k.removeprefix("completion.")].float())
            if v.is_floating_point():
                torch.testing.assert_close(loaded[k], v, rtol=1e-3, atol=1e-4)
    # a network trained with another completion network is refused; so is asking for both ways
    export_run(other.out_dir, "v3", out)
    with pytest.raises(ValueError, match="differs"):
        export_run(runs / "t_pcf", "net3", out, share_completion="v3")
    with pytest.raises(ValueError, match="share_completion"):
        export_run(runs / "t_pcf", "net4", out, own_completion=True, share_completion="v2")
    with pytest.raises(ValueError, match="share_completion"):
        export_run(runs / "t_pointnet", "net5", out, share_completion="v2")
    # the named weights missing: a clear error naming them, not a silent fall-back to the default
    (out / "v2_completion.safetensors").unlink()
    with pytest.raises(WeightsNotFoundError, match="'v2'"):
        load_pretrained("net", out)


def test_training_commands_need_no_pybullet() -> None:
    """GPU training machines may lack PyBullet (the simulation's engine): `pcfgrasp train` needs none."""
    code = (
        "import sys; sys.modules['pybullet'] = None; sys.modules['pybullet_data'] = None\n"
        "from pcfgrasp.cli import main\n"
        "import pcfgrasp.training.pipeline, pcfgrasp.training.trainer, pcfgrasp.data.generate\n"
        "sys.exit(main(['train', 'configs']))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "paper_pcf" in res.stdout


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_gpu_train_script_runs_one_call_and_fills_out(data, configs, tmp_path) -> None:
    """scripts/gpu_train.sh on this machine (its requirements are installed here, so no wheels are needed)."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "gpu_train.sh"
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "OUT": str(out), "MINUTES": "5", "RUNS": str(tmp_path / "runs"), "DATA": str(data)}
    res = subprocess.run(["bash", str(script), "--completion", configs["completion"], "--grasp",
                          configs["pointnet"], "--device", "cpu"], env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "pipeline finished" in res.stdout
    assert (out / "weights" / "t_pointnet_grasp.safetensors").is_file()
    assert json.loads((out / "pipeline.json").read_text())["finished"] is True
