"""Packed runs (`pcfgrasp train pack` / `unpack`): resumable copies without the frozen completion weights."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import load_file

from _helpers import tiny_completion, tiny_config, tiny_data
from pcfgrasp.cli import main
from pcfgrasp.models import build_model, load_model, save_model
from pcfgrasp.training.checkpoint import pack_run, unpack_run
from pcfgrasp.training.config import ScheduleConfig
from pcfgrasp.training.trainer import train


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_data(tmp_path_factory.mktemp("pack") / "data", train=3, val=1, views=4)


@pytest.fixture(scope="module")
def completion_file(tmp_path_factory):
    """A (randomly initialised) completion network as a plain weights file, as a repository holds one."""
    torch.manual_seed(3)
    return save_model(build_model(tiny_completion()), tmp_path_factory.mktemp("c") / "completion.safetensors")


def _same_files(a, b, names=("model.safetensors", "optimizer.safetensors")) -> None:
    for name in names:
        x, y = load_file(str(a / name)), load_file(str(b / name))
        assert x.keys() == y.keys(), name
        for k in x:
            assert x[k].dtype == y[k].dtype and torch.equal(x[k], y[k]), (name, k)


@pytest.mark.slow
def test_packed_run_resumes_exactly_like_the_straight_run(data, completion_file, tmp_path) -> None:
    common = dict(completion_checkpoint=str(completion_file), epochs=3, val_max_batches=1,
                  schedule=ScheduleConfig(name="cosine", warmup_steps=2))
    straight = train(tiny_config("grasp", data, tmp_path / "a", max_steps=7, **common))
    assert straight.step == 7
    train(tiny_config("grasp", data, tmp_path / "b", max_steps=4, **common))
    packed = tmp_path / "packed"
    assert main(["train", "pack", str(tmp_path / "b"), str(packed)]) == 0
    weights = load_file(str(packed / "last" / "model.safetensors"))
    assert weights and not any(k.startswith("completion.") for k in weights)
    full = load_file(str(tmp_path / "b" / "last" / "model.safetensors"))
    assert set(weights) == {k for k in full if not k.startswith("completion.")}
    assert (packed / "train.csv").is_file() and (packed / "val.csv").is_file()
    # unpack without --completion finds the completion file named in the packed train_config.yaml
    best = load_file(str(packed / "best" / "model.safetensors"))
    assert best and not any(k.startswith("completion.") for k in best)
    assert not (packed / "best" / "optimizer.safetensors").exists()  # best/ is not resumed from
    assert main(["train", "unpack", str(packed), str(tmp_path / "c")]) == 0
    _same_files(tmp_path / "b" / "last", tmp_path / "c" / "last")
    _same_files(tmp_path / "b" / "best", tmp_path / "c" / "best", names=("model.safetensors",))
    assert load_model(tmp_path / "c" / "best").config == load_model(tmp_path / "b" / "best").config
    resumed = train(tiny_config("grasp", data, tmp_path / "c", max_steps=7, **common), resume=True)
    assert resumed.step == 7
    _same_files(tmp_path / "a" / "last", tmp_path / "c" / "last")
    steps = [line.split(",")[0] for line in (tmp_path / "c" / "train.csv").read_text().splitlines()[1:]]
    assert steps == [str(i) for i in range(1, 8)]  # the log goes on where the packed one ended


def test_unpack_checks_the_completion_weights(data, completion_file, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    train(tiny_config("grasp", data, run, max_steps=1, val_max_batches=1,
                      completion_checkpoint=str(completion_file)))
    packed = pack_run(run, tmp_path / "packed")
    with pytest.raises(ValueError, match=r"completion: .*pass the completion weights"):
        unpack_run(packed, tmp_path / "u1")
    torch.manual_seed(4)
    other = save_model(build_model(tiny_completion()), tmp_path / "other.safetensors")
    with pytest.raises(ValueError, match=r"SHA-256 differs"):
        unpack_run(packed, tmp_path / "u2", other)
    unpack_run(packed, tmp_path / "u3", completion_file)
    with pytest.raises(FileExistsError, match=r"out: .*already holds"):
        unpack_run(packed, tmp_path / "u3", completion_file)
    with pytest.raises(ValueError, match=r"dest: .*the run itself"):
        pack_run(run, run)
    assert main(["train", "unpack", str(packed), str(tmp_path / "u4"), "--completion", str(other)]) == 2
    assert "SHA-256 differs" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match=r"run: no training checkpoint"):
        pack_run(tmp_path / "nothing", tmp_path / "p2")


def test_pack_keeps_a_run_without_completion_whole(data, tmp_path) -> None:
    run = tmp_path / "pn"
    train(tiny_config("grasp", data, run, variant="pointnet", max_steps=1, val_max_batches=1))
    packed = pack_run(run, tmp_path / "packed")
    unpack_run(packed, tmp_path / "back")  # nothing to put back: no completion needed
    _same_files(run / "last", tmp_path / "back" / "last")


def test_curves_of_several_runs(tmp_path, capsys) -> None:
    for name, scale in (("a", 1.0), ("b", 2.0)):
        run = tmp_path / name
        run.mkdir()
        rows = [f"{s},{0.1 * s * scale},{0.05 * s},{1 / s}" for s in (1, 2, 3)]
        rows.insert(0, "step,precision,coverage,loss_total")
        (run / "val.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "cmp.png"
    assert main(["train", "curves", f"pcf={tmp_path / 'a'}", str(tmp_path / "b"), "--out", str(out),
                 "--metrics", "precision,loss_total"]) == 0
    assert out.stat().st_size > 0 and "wrote" in capsys.readouterr().out
    assert main(["train", "curves", str(tmp_path / "a"), "--out", str(out), "--metrics", "nope"]) == 2
    assert "no run has the validation column 'nope'" in capsys.readouterr().err
    assert main(["train", "curves", str(tmp_path / "a"), str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "has no validation rows" in capsys.readouterr().err
    assert main(["train", "curves", f"x={tmp_path / 'a'}", f"x={tmp_path / 'b'}", "--out", str(out)]) == 2
    assert "given twice" in capsys.readouterr().err
