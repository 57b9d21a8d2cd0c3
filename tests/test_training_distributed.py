"""Data-parallel training with two CPU processes (torchrun, gloo): both ranks end with identical networks."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

import pcfgrasp
from _helpers import tiny_config, tiny_data
from pcfgrasp.models import build_model
from pcfgrasp.training.distributed import DistContext, all_reduce_sums, choose_device, state_digest

SRC = Path(pcfgrasp.__file__).resolve().parents[1]


@pytest.mark.slow
def test_two_cpu_ranks_hold_identical_weights(tmp_path) -> None:
    data = tiny_data(tmp_path / "data", train=3, val=1, views=4)
    # 12 training views, 4 per rank and step: 2 steps per epoch; stop inside the second epoch.
    cfg = tiny_config("grasp", data, tmp_path / "run", variant="pointnet", epochs=2, max_steps=3, workers=1)
    cfg_path = tmp_path / "ddp.yaml"
    cfg_path.write_text(cfg.to_yaml())
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        PYTHONPATH=os.pathsep.join([str(SRC), *filter(None, [os.environ.get("PYTHONPATH")])]),
    )
    env.pop("WORLD_SIZE", None)
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "pcfgrasp",
        "train",
        "grasp",
        str(cfg_path),
    ]
    # Known open bug (2026-12-25): in about one run in five under pytest a rank dies of a C++ std::terminate
    # ("terminate called without an active exception", SIGABRT, no Python traceback); 22 runs of the same
    # command outside pytest passed. Until it is found, that one signature gets one more try (with a
    # warning); any other failure, or the abort twice, fails the test.
    for attempt in range(2):
        shutil.rmtree(tmp_path / "run", ignore_errors=True)
        try:
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240, cwd=tmp_path)
        except subprocess.TimeoutExpired:
            pytest.fail("torchrun with two CPU processes did not finish within 240 s")
        aborted = proc.returncode != 0 and "terminate called without an active exception" in proc.stderr
        if not aborted or attempt == 1:
            break
        warnings.warn("a torchrun rank aborted (std::terminate); one more try", stacklevel=1)
    assert proc.returncode == 0, proc.stdout[-2000:] + "\n" + proc.stderr[-3000:]
    assert proc.stdout.count("checkpoints in") == 1  # only rank 0 reports
    final = json.loads((tmp_path / "run" / "final.json").read_text())
    assert final["world_size"] == 2 and final["step"] == 3
    digests = final["rank_digests"]
    assert len(digests) == 2 and digests[0] == digests[1]
    # The saved weights are those ranks' weights, and training changed them.
    torch.manual_seed(cfg.seed)
    net = build_model(cfg.model)
    initial = state_digest(net)
    net.load_state_dict(load_file(str(tmp_path / "run" / "last" / "model.safetensors")))
    assert state_digest(net) == digests[0] != initial
    with open(tmp_path / "run" / "val.csv", newline="") as fh:
        val = list(csv.DictReader(fh))
    assert [float(r["views"]) for r in val] == [4.0, 4.0]  # two validations, each over all 4 val views


def test_single_process_helpers() -> None:
    ctx = DistContext()
    assert ctx.is_main and not ctx.distributed and ctx.device == torch.device("cpu")
    assert all_reduce_sums({"a": 2, "b": 0.5}, ctx) == {"a": 2.0, "b": 0.5}
    assert choose_device("cpu") == torch.device("cpu")
    assert choose_device("auto").type in ("cpu", "cuda")
    with pytest.raises(ValueError, match="device"):
        choose_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA"):
            choose_device("cuda")
