"""The planner's CPU-thread policy under contention (:mod:`pcfgrasp._runtime`) and the contention and frame
modes of ``pcfgrasp bench pipeline``."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from pcfgrasp import _runtime
from pcfgrasp.bench.pipeline import busy_process
from pcfgrasp.cli import main
from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.planner import GraspPlanner


@pytest.mark.parametrize(("cores", "runnable", "expected"), [
    (2, 1, 2),   # only the reader runs: both cores free
    (2, 2, 1),   # one other task
    (2, 7, 1),   # overloaded: never below one
    (16, 4, 13),
    (1, 1, 1),
])
def test_free_cores_is_usable_minus_other_runnable_tasks(monkeypatch, cores, runnable, expected) -> None:
    monkeypatch.setattr(_runtime, "usable_cores", lambda: cores)
    monkeypatch.setattr(_runtime, "runnable_tasks", lambda: runnable)
    assert _runtime.free_cores(samples=2, interval=0.0) == expected


def test_free_cores_takes_the_least_busy_reading(monkeypatch) -> None:
    readings = iter([5, 2, 4])
    monkeypatch.setattr(_runtime, "usable_cores", lambda: 4)
    monkeypatch.setattr(_runtime, "runnable_tasks", lambda: next(readings))
    assert _runtime.free_cores(samples=3, interval=0.0) == 3


def test_free_cores_without_proc_counts_every_core(monkeypatch) -> None:
    monkeypatch.setattr(_runtime, "usable_cores", lambda: 8)
    monkeypatch.setattr(_runtime, "runnable_tasks", lambda: None)
    assert _runtime.free_cores() == 8


@pytest.mark.skipif(not os.path.exists("/proc/loadavg"), reason="needs Linux /proc/loadavg")
def test_runnable_tasks_reads_the_kernel_count() -> None:
    n = _runtime.runnable_tasks()
    assert isinstance(n, int) and n >= 1  # the reading thread itself is running
    assert 1 <= _runtime.free_cores() <= _runtime.usable_cores()


def test_torch_threads_sets_and_restores() -> None:
    before = torch.get_num_threads()
    with _runtime.torch_threads(1) as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError), _runtime.torch_threads(1):
        raise RuntimeError("boom")
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        _runtime.resolve_threads(-1)


def test_planner_config_threads_is_validated() -> None:
    assert PlannerConfig().threads == 0
    with pytest.raises(ValueError, match="threads"):
        PlannerConfig(threads=-2)
    with pytest.raises(ValueError, match="threads"):
        PlannerConfig(threads=1.5)  # type: ignore[arg-type]


def test_planner_uses_and_reports_its_threads(monkeypatch) -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(400, 3)) * 0.03 + np.array([0.0, 0.0, 0.7])
    before = torch.get_num_threads()
    planner = GraspPlanner.random_init("compact", "pcf", config=PlannerConfig(threads=1, collision=False))
    assert planner.plan(points).info["threads"] == 1
    assert torch.get_num_threads() == before
    monkeypatch.setattr(_runtime, "free_cores", lambda: 1)  # auto follows the free cores
    auto = planner.with_config(threads=0)
    assert auto.plan(points).info["threads"] == 1


@pytest.mark.skipif(not os.path.exists("/proc/loadavg") or not hasattr(os, "sched_getaffinity"),
                    reason="needs Linux")
def test_busy_process_spins_and_is_killed() -> None:
    with busy_process(seconds=30.0) as proc:
        assert proc.poll() is None  # running
        with open(f"/proc/{proc.pid}/stat") as fh:
            state = fh.read().split(")")[-1].split()[0]
        assert state in ("R", "S")  # running (or between time slices)
        assert os.sched_getaffinity(proc.pid) == {max(os.sched_getaffinity(0))}
    assert proc.poll() is not None  # gone with the block


def test_busy_process_stops_by_itself() -> None:
    with busy_process(seconds=0.05) as proc:
        proc.wait(timeout=10)
        assert proc.returncode == 0


@pytest.mark.slow
def test_bench_pipeline_busy_and_frame_modes(capsys, tmp_path) -> None:
    out = tmp_path / "bench.json"
    rc = main(["bench", "pipeline", "--sizes", "compact", "--dtypes", "fp32", "--repeats", "1", "--warmup",
               "0", "--no-cgn", "--busy", "--thread-policies", "auto,1", "--busy-seconds", "120", "--frame",
               "--max-grasps", "5", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "quiet and with a busy process" in text and "1280x720" in text
    res = json.loads(out.read_text())
    assert [r["policy"] for r in res["contention"]] == ["auto", "1"]
    for r in res["contention"]:
        assert r["quiet"] > 0 and r["busy"] > 0 and r["ratio"] == pytest.approx(r["busy"] / r["quiet"])
    assert res["contention"][1]["threads_busy"] == "1"
    frame = res["frame"][0]
    assert frame["frame"] == "1280x720" and 0 < frame["input"] < frame["total"]


def test_bench_pipeline_rejects_bad_policies(capsys) -> None:
    rc = main(["bench", "pipeline", "--busy", "--thread-policies", "fast"])
    assert rc != 0
    assert "--thread-policies" in capsys.readouterr().err
