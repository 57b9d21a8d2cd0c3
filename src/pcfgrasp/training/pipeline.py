"""Training in time-boxed, resumable calls: the data set, the completion network, the grasp networks, and
their exported weights after every call.

``pcfgrasp train pipeline`` runs the stages in order and stops when its budget (``--minutes``) is spent; the
next call with the same arguments continues where the last one stopped:

1. ``data``: ``pcfgrasp data generate DATA`` in a child process (its own resumption: objects already
   written are skipped), killed when the budget is spent; the data set is ready once its ``manifest.json``
   exists, which the generator writes only when it has finished.
2. ``completion``: the completion config trained into ``RUNS/<name>`` with ``max_minutes`` set to what is
   left of the budget; a later call resumes it from ``RUNS/<name>/last`` (the schedule goes on).
3. one stage per grasp config, each trained with the frozen, finished completion network of stage 2.

A stage starts only when the stages before it have finished. After every call the best checkpoint of each
run trained so far is exported (:func:`pcfgrasp.training.export.export_run`) into ``export_dir`` as
``<grasp config name>_grasp.safetensors`` with that run's completion network as
``<grasp config name>_completion.safetensors``, loadable with ``GraspPlanner.from_pretrained(name,
weights_dir=export_dir)``. The state of the pipeline (what finished, each call's times) is
``RUNS/pipeline.json``.

This is how the paper-size networks are trained on a machine lent for minutes at a time (a GPU machine
whose commands may run at most ten minutes each): ``scripts/gpu_train.sh`` calls it there.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcfgrasp.training.checkpoint import atomic_write_text
from pcfgrasp.training.config import TrainConfig, load_train_config

__all__ = [
    "PipelineConfig",
    "StageReport",
    "data_ready",
    "run_finished",
    "run_pipeline",
    "run_timeboxed",
]

STATE_FILE = "pipeline.json"
#: PipelineConfig fields that must not change between the calls of one pipeline (the budget, the device,
#: the export folder and the progress bars may).
FIXED_FIELDS = ("data", "data_args", "completion", "grasp", "epochs")


@dataclass(frozen=True)
class PipelineConfig:
    """What the pipeline trains, where, and for how long per call.

    Attributes:
        data: the data directory; generated there when it has no ``manifest.json``.
        data_args: extra ``pcfgrasp data generate`` arguments (e.g. ``("--limit", "40")``); the same in
            every call, since the generator refuses a folder made with another config.
        data_workers: data-generation worker processes (None: every CPU of the machine).
        completion: the completion config (packaged name or YAML path).
        grasp: the grasp configs, trained one after the other in this order.
        runs: the folder of the run directories (``RUNS/<config name>``) and ``pipeline.json``.
        epochs: when set, every stage trains this many epochs instead of its config's (the schedule spans
            them); the same in every call.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:N"``.
        minutes: the budget of one call, wall clock, every stage together.
        reserve_minutes: kept free of training in every call for the stopped run's validation and
            checkpoint and for the export.
        export_dir: the weights folder the best networks are exported into after each call (None: no
            export).
        progress: progress bars.
    """

    # --- data
    data: str = "data/grasp_v2"
    data_args: tuple[str, ...] = ()
    data_workers: int | None = None
    # --- training
    completion: str = "completion_paper"
    grasp: tuple[str, ...] = ("paper_pcf", "paper_pointnet", "paper_on_completion")
    runs: str = "runs/pipeline"
    epochs: int | None = None
    device: str = "auto"
    # --- budget of one call
    minutes: float = 9.0
    reserve_minutes: float = 1.0
    # --- output
    export_dir: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "data_args", tuple(str(a) for a in self.data_args))
        object.__setattr__(self, "grasp", tuple(self.grasp))
        if self.data_workers is not None and (isinstance(self.data_workers, bool) or self.data_workers < 1):
            raise ValueError(f"data_workers: expected a positive integer or None, got {self.data_workers!r}")
        if self.epochs is not None and (isinstance(self.epochs, bool) or self.epochs < 1):
            raise ValueError(f"epochs: expected a positive integer or None, got {self.epochs!r}")
        if not self.minutes > 0:
            raise ValueError(f"minutes: expected a positive number, got {self.minutes!r}")
        if not 0 <= self.reserve_minutes < self.minutes:
            raise ValueError(
                f"reserve_minutes: expected 0 <= reserve_minutes < minutes ({self.minutes}), "
                f"got {self.reserve_minutes!r}"
            )
        if len(set(self.grasp)) != len(self.grasp):
            raise ValueError(f"grasp: configs must differ, got {self.grasp}")
        # load every config now, so that a typo fails before any minute is spent
        completion = load_train_config(self.completion)
        if completion.stage != "completion":
            raise ValueError(f"completion: {self.completion} is a {completion.stage} config")
        for spec in self.grasp:
            if load_train_config(spec).stage != "grasp":
                raise ValueError(f"grasp: {spec} is not a grasp config")

    def to_dict(self) -> dict[str, Any]:
        """Plain types (for ``pipeline.json``)."""
        d = dataclasses.asdict(self)
        d["data_args"], d["grasp"] = list(self.data_args), list(self.grasp)
        return d


@dataclass
class StageReport:
    """What one call did with one stage.

    Attributes:
        name: ``"data"``, the completion config's name, or a grasp config's name.
        status: ``"finished"`` (done before or in this call), ``"stopped"`` (ran out of budget; the next
            call continues), ``"waiting"`` (an earlier stage has not finished) or ``"failed"``.
        minutes: wall-clock minutes this call spent on it.
        detail: steps / epochs, the best validation result, or the reason.
    """

    name: str
    status: str
    minutes: float = 0.0
    detail: str = ""


def data_ready(data: str | Path) -> bool:
    """True when ``data`` holds a finished data set: ``pcfgrasp data generate`` writes ``manifest.json``
    only at its end; synthetic and hand-made sets have one too."""
    return (Path(data) / "manifest.json").is_file()


def run_finished(run_dir: str | Path, epochs: int) -> bool:
    """True when the run in ``run_dir`` has trained ``epochs`` epochs (its ``last`` checkpoint says so)."""
    state = Path(run_dir) / "last" / "state.json"
    if not state.is_file():
        return False
    trainer = json.loads(state.read_text()).get("trainer", {})
    return int(trainer.get("epoch", 0)) >= int(epochs)


def run_timeboxed(command: Sequence[str], seconds: float, log: Path | None = None) -> int | None:
    """Run ``command`` in its own process group; kill the whole group after ``seconds``.

    Args:
        command: the program and its arguments.
        seconds: wall-clock limit.
        log: append its stdout and stderr here (None: inherit this process's).

    Returns:
        Its exit status, or None when it was killed at the limit.
    """
    out = open(log, "ab") if log is not None else None
    try:
        proc = subprocess.Popen(list(command), stdout=out, stderr=out, start_new_session=True)
        try:
            return proc.wait(timeout=max(seconds, 0.0))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            return None
    finally:
        if out is not None:
            out.close()


def _read_state(path: Path) -> dict[str, Any]:
    if path.is_file():
        return json.loads(path.read_text())
    return {"calls": []}


def _train_stage(
    config: TrainConfig,
    cfg: PipelineConfig,
    minutes_left: float,
    completion_run: Path | None,
    train_fn: Callable[..., Any],
) -> StageReport:
    run = Path(cfg.runs) / config.name
    epochs = cfg.epochs or config.epochs
    if run_finished(run, epochs):
        return StageReport(config.name, "finished", 0.0, f"{epochs} epochs (earlier call)")
    if minutes_left <= 0:
        return StageReport(config.name, "stopped", 0.0, "no budget left in this call")
    changes: dict[str, Any] = {
        "data": str(cfg.data),
        "out": str(run),
        "epochs": epochs,
        "max_minutes": minutes_left,
        "progress": cfg.progress,
    }
    if config.stage == "grasp":
        changes["completion_checkpoint"] = (
            str(completion_run) if getattr(config.model, "variant", "pointnet") != "pointnet" else None
        )
    t0 = time.perf_counter()
    result = train_fn(config.replace(**changes), resume=(run / "last").is_dir(), device=cfg.device)
    minutes = (time.perf_counter() - t0) / 60.0
    best = result.best
    best_txt = f", best {best['metric']} {best['value']:.5g} (step {best['step']})" if best else ""
    detail = f"{result.step} steps, {result.epoch}/{epochs} epochs{best_txt}"
    status = "finished" if result.epoch >= epochs else "stopped"
    return StageReport(config.name, status, minutes, detail)


def _export_all(cfg: PipelineConfig, grasp: list[TrainConfig]) -> list[str]:
    from pcfgrasp.models.pretrained import find_checkpoint
    from pcfgrasp.training.export import export_run

    if cfg.export_dir is None:
        return []
    done = []
    for config in grasp:
        run = Path(cfg.runs) / config.name
        if find_checkpoint(run, "best") is None and find_checkpoint(run, "last") is None:
            continue
        export_run(run, config.name, cfg.export_dir, own_completion=True)
        done.append(config.name)
    return done


def run_pipeline(cfg: PipelineConfig, train_fn: Callable[..., Any] | None = None) -> list[StageReport]:
    """One call of the pipeline (module docstring): every stage that the budget allows, then the export.

    Args:
        cfg: the pipeline.
        train_fn: the trainer (default :func:`pcfgrasp.training.trainer.train`; tests pass their own).

    Returns:
        One :class:`StageReport` per stage, in order; also appended to ``RUNS/pipeline.json``.
    """
    if train_fn is None:
        from pcfgrasp.training.trainer import train as train_fn
    t_start = time.perf_counter()
    runs = Path(cfg.runs)
    state_path = runs / STATE_FILE
    state = _read_state(state_path)
    if "config" in state:  # what is trained must stay the same from call to call
        old, new = state["config"], cfg.to_dict()
        diff = sorted(k for k in FIXED_FIELDS if old.get(k) != new.get(k))
        if diff:
            raise ValueError(
                f"runs: {runs} holds a pipeline with other settings ({', '.join(diff)} differ); use the same "
                "ones or another --runs folder"
            )
    runs.mkdir(parents=True, exist_ok=True)

    def left() -> float:
        return cfg.minutes - cfg.reserve_minutes - (time.perf_counter() - t_start) / 60.0

    reports: list[StageReport] = []
    # 1. data
    if data_ready(cfg.data):
        reports.append(StageReport("data", "finished", 0.0, f"{cfg.data} (manifest.json)"))
    else:
        workers = cfg.data_workers or os.cpu_count() or 1
        cmd = [sys.executable, "-m", "pcfgrasp", "data", "generate", str(cfg.data), "--workers", str(workers)]
        cmd += list(cfg.data_args)
        t0 = time.perf_counter()
        rc = run_timeboxed(cmd, left() * 60.0, log=runs / "data_generate.log") if left() > 0 else None
        minutes = (time.perf_counter() - t0) / 60.0
        if rc == 0 and data_ready(cfg.data):
            reports.append(StageReport("data", "finished", minutes, str(cfg.data)))
        elif rc is None:
            reports.append(StageReport("data", "stopped", minutes, "budget spent; the next call resumes"))
        else:
            log = runs / "data_generate.log"
            reports.append(StageReport("data", "failed", minutes, f"exit status {rc}; see {log}"))
    # 2. completion, 3. grasp networks, each only after the one before it has finished
    completion, *grasp = (load_train_config(spec) for spec in (cfg.completion, *cfg.grasp))
    completion_run = runs / completion.name
    for config in (completion, *grasp):
        if reports[-1].status != "finished":
            reports.append(StageReport(config.name, "waiting", 0.0, f"after {reports[-1].name}"))
            continue
        reports.append(_train_stage(config, cfg, left(), completion_run, train_fn))
    exported = _export_all(cfg, grasp)
    # the call's record
    state["config"] = cfg.to_dict()
    state["calls"].append(
        {
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "minutes": round((time.perf_counter() - t_start) / 60.0, 3),
            "stages": [dataclasses.asdict(r) for r in reports],
            "exported": exported,
        }
    )
    state["finished"] = all(r.status == "finished" for r in reports)
    atomic_write_text(state_path, json.dumps(state, indent=1) + "\n")
    return reports

