"""Training checkpoints: safetensors + JSON only (nothing is ever unpickled), written atomically.

A checkpoint is a directory (``RUN/last`` and ``RUN/best``)::

    model.safetensors    network weights with the network config in the header (pcfgrasp.models.save_model,
                         so pcfgrasp.models.load_model opens it directly: it is also the trained model)
    config.json          the network config (for people)
    optimizer.safetensors  every tensor of the optimiser state (AdamW moments and step counts)
    state.json           the rest: optimiser hyper-parameters and non-tensor state, scheduler state,
                         data position (epoch, batches done in it, global step), the best validation
                         result so far, the validation history, format version
    train_config.yaml    the full training config (pcfgrasp.training.config.TrainConfig)

Atomicity: the directory is first written completely under a temporary name next to it (every file
flushed to disk), then moved into place with ``os.replace``: an existing checkpoint is first renamed to
``.NAME.old-PID``, the new one renamed to ``NAME``, and the old one deleted. At every moment either
``NAME`` or ``.NAME.old-PID`` is a complete checkpoint;
:func:`pcfgrasp.models.pretrained.find_checkpoint` falls back to the latter after a crash between the
two renames. Single files (YAML configs, CSV rewrites) use :func:`atomic_write_text` (temporary file +
``os.replace``). The file names are :mod:`pcfgrasp.models.pretrained`'s.

:func:`pack_run` / :func:`unpack_run` turn a run into a portable copy without the frozen completion
network's weights (for committing a run that is trained over several sessions) and back.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from torch import nn

from pcfgrasp._version import __version__
from pcfgrasp.models.build import save_model
from pcfgrasp.models.pretrained import (
    MODEL_FILE,
    OPTIMIZER_FILE,
    STATE_FILE,
    TRAIN_CONFIG_FILE,
    is_checkpoint,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "atomic_write_text",
    "load_checkpoint",
    "optimizer_state_from_tensors",
    "optimizer_state_to_tensors",
    "pack_run",
    "save_checkpoint",
    "unpack_run",
]

#: ``state.json`` format name and version.
CHECKPOINT_FORMAT: str = "pcfgrasp-train-checkpoint"
CHECKPOINT_VERSION: int = 1


def _fsync(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same directory and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# ------------------------------------------------------------------------------------ optimiser state


def _jsonable(value: Any, where: str) -> Any:
    try:
        json.dumps(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {value!r} cannot be stored as JSON ({exc})") from exc
    return value


def optimizer_state_to_tensors(state_dict: dict) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split an optimiser ``state_dict()`` into tensors (for safetensors) and JSON-able metadata.

    Returns:
        ``(tensors, meta)``: tensors keyed ``"state.<param id>.<name>"`` (contiguous CPU copies) and
        ``{"param_groups": [...], "values": {param id: {name: value}}}`` for non-tensor entries.
    """
    tensors: dict[str, torch.Tensor] = {}
    values: dict[str, dict[str, Any]] = {}
    for pid, entry in state_dict.get("state", {}).items():
        for name, value in entry.items():
            if "." in str(name):
                raise ValueError(f"state_dict: optimiser state name {name!r} contains a '.'")
            if isinstance(value, torch.Tensor):
                tensors[f"state.{int(pid)}.{name}"] = value.detach().cpu().contiguous().clone()
            else:
                values.setdefault(str(int(pid)), {})[name] = _jsonable(value, f"state[{pid}][{name}]")
    groups = [
        _jsonable({k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()}, "param_groups")
        for g in state_dict.get("param_groups", [])
    ]
    return tensors, {"param_groups": groups, "values": values}


def optimizer_state_from_tensors(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict:
    """Inverse of :func:`optimizer_state_to_tensors` (a dict for ``optimizer.load_state_dict``)."""
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        head, pid, name = key.split(".", 2)
        if head != "state":
            raise ValueError(f"tensors: unexpected optimiser tensor {key!r}")
        state.setdefault(int(pid), {})[name] = value
    for pid, entry in meta.get("values", {}).items():
        state.setdefault(int(pid), {}).update(entry)
    groups = []
    for g in meta.get("param_groups", []):
        g = dict(g)
        for k, v in g.items():
            if k != "params" and isinstance(v, list):
                g[k] = tuple(v)
        groups.append(g)
    return {"state": state, "param_groups": groups}


# ------------------------------------------------------------------------------------ save and load


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if hasattr(model, "module") and isinstance(model.module, nn.Module) else model


def _write_dir_atomically(directory: Path, fill: Callable[[Path], None]) -> Path:
    """Fill a temporary directory next to ``directory`` with ``fill(tmp)``, then move it into place."""
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = directory.with_name(f".{directory.name}.tmp-{os.getpid()}")
    old = directory.with_name(f".{directory.name}.old-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir()
        fill(tmp)
        for f in tmp.iterdir():
            _fsync(f)
        _fsync(tmp)
        if directory.exists():
            os.replace(directory, old)
        os.replace(tmp, directory)
        _fsync(directory.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    if old.exists():
        shutil.rmtree(old)
    return directory


def save_checkpoint(
    directory: str | Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    state: dict[str, Any],
    train_config: Any,
) -> Path:
    """Write a complete training checkpoint to ``directory`` atomically (module docstring).

    Args:
        directory: the checkpoint directory (e.g. ``RUN/last``); its parent is created.
        model: the network (a DistributedDataParallel wrapper is unwrapped).
        optimizer: its optimiser.
        scheduler: its learning-rate scheduler (``state_dict()`` must be JSON-able), or None.
        state: trainer state (data position, best result, history): JSON-able.
        train_config: the :class:`~pcfgrasp.training.config.TrainConfig` (``to_yaml()``).

    Returns:
        ``directory``.
    """
    def fill(tmp: Path) -> None:
        save_model(_unwrap(model), tmp)
        tensors, optim_meta = optimizer_state_to_tensors(optimizer.state_dict())
        save_file(tensors, str(tmp / OPTIMIZER_FILE), metadata={"format": CHECKPOINT_FORMAT})
        sched = scheduler.state_dict() if scheduler is not None else None
        payload = {
            "format": CHECKPOINT_FORMAT,
            "format_version": CHECKPOINT_VERSION,
            "pcfgrasp_version": __version__,
            "optimizer": optim_meta,
            "scheduler": _jsonable(sched, "scheduler"),
            "trainer": _jsonable(state, "state"),
        }
        (tmp / STATE_FILE).write_text(json.dumps(payload, indent=1) + "\n")
        (tmp / TRAIN_CONFIG_FILE).write_text(train_config.to_yaml())

    return _write_dir_atomically(Path(directory), fill)


def load_checkpoint(
    directory: str | Path,
    model: nn.Module | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    scheduler: Any = None,
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """Restore what is given from a checkpoint written by :func:`save_checkpoint` (safetensors + JSON).

    Args:
        directory: the checkpoint directory.
        model: gets the weights (strict; a DDP wrapper is unwrapped).
        optimizer: gets its state (tensors moved to ``device``).
        scheduler: gets its state.
        device: where optimiser tensors go.

    Returns:
        The trainer state dict saved with it.
    """
    directory = Path(directory)
    if not is_checkpoint(directory):
        raise FileNotFoundError(f"directory: no complete training checkpoint at {directory}")
    try:
        payload = json.loads((directory / STATE_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"directory: {directory / STATE_FILE} is not valid JSON ({exc})") from exc
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"directory: {directory} is not a {CHECKPOINT_FORMAT} checkpoint")
    if int(payload.get("format_version", -1)) > CHECKPOINT_VERSION:
        raise ValueError(
            f"directory: checkpoint format {payload.get('format_version')} is newer than this "
            f"pcfgrasp ({CHECKPOINT_VERSION})"
        )
    if model is not None:
        weights = load_file(str(directory / MODEL_FILE), device="cpu")
        try:
            _unwrap(model).load_state_dict(weights, strict=True)
        except RuntimeError as exc:
            raise ValueError(
                f"directory: the weights in {directory} do not fit this network ({exc})"
            ) from exc
    if optimizer is not None:
        tensors = load_file(str(directory / OPTIMIZER_FILE), device=str(device))
        optimizer.load_state_dict(optimizer_state_from_tensors(tensors, payload["optimizer"]))
    if scheduler is not None and payload.get("scheduler") is not None:
        scheduler.load_state_dict(payload["scheduler"])
    return payload["trainer"]


# ------------------------------------------------------------------------------------ portable runs

#: What a packed run keeps besides ``last/``: the logs its curves are drawn from.
_RUN_LOGS: tuple[str, ...] = ("train.csv", "val.csv", "final.json")
_COMPLETION = "completion."


def _completion_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 of a completion network's tensors (keys without prefix, sorted; float32 bytes)."""
    import hashlib

    h = hashlib.sha256()
    for key in sorted(tensors):
        value = tensors[key].detach().cpu().contiguous()
        value = value.float() if value.is_floating_point() else value
        h.update(key.encode())
        h.update(str(tuple(value.shape)).encode())
        h.update(value.numpy().tobytes())
    return h.hexdigest()


def _checkpoint_of(run: Path) -> Path:
    if is_checkpoint(run):
        return run
    if is_checkpoint(run / "last"):
        return run / "last"
    raise FileNotFoundError(f"run: no training checkpoint at {run} or {run / 'last'}")


def _pack_checkpoint(src: Path, dest: Path, skip: tuple[str, ...] = ()) -> None:
    """Copy the checkpoint ``src`` to ``dest`` without its ``completion.*`` tensors (their digest kept)."""
    with safe_open(str(src / MODEL_FILE), framework="pt") as fh:
        metadata = dict(fh.metadata() or {})
    weights = load_file(str(src / MODEL_FILE), device="cpu")
    completion = {k[len(_COMPLETION):]: v for k, v in weights.items() if k.startswith(_COMPLETION)}
    if completion:
        metadata["packed_completion_sha256"] = _completion_digest(completion)
    own = {k: v for k, v in weights.items() if not k.startswith(_COMPLETION)}

    def fill(tmp: Path) -> None:
        save_file(own, str(tmp / MODEL_FILE), metadata=metadata)
        for f in src.iterdir():
            if f.is_file() and f.name != MODEL_FILE and f.name not in skip:
                shutil.copy2(f, tmp / f.name)

    _write_dir_atomically(dest, fill)


def _completion_tensors(completion: str | Path) -> tuple[Path, dict[str, torch.Tensor]]:
    """The completion network's tensors (keys without prefix) in a completion or grasp checkpoint/file."""
    from pcfgrasp.models.pretrained import resolve_model_checkpoint

    path = resolve_model_checkpoint(Path(completion))
    comp = load_file(str(path if path.suffix == ".safetensors" else path / MODEL_FILE), device="cpu")
    if any(k.startswith(_COMPLETION) for k in comp):  # a grasp checkpoint that holds one
        comp = {k[len(_COMPLETION):]: v for k, v in comp.items() if k.startswith(_COMPLETION)}
    return path, comp


def _unpack_checkpoint(
    src: Path, dest: Path, completion: tuple[Path, dict[str, torch.Tensor]] | None, packed: Path
) -> None:
    """Copy the packed checkpoint ``src`` to ``dest`` with the completion tensors put back (checked)."""
    with safe_open(str(src / MODEL_FILE), framework="pt") as fh:
        metadata = dict(fh.metadata() or {})
    weights = load_file(str(src / MODEL_FILE), device="cpu")
    digest = metadata.pop("packed_completion_sha256", None)
    if digest is not None:
        if completion is None:
            raise ValueError(
                f"completion: the run in {packed} was packed without its frozen completion network; pass "
                f"the completion weights it was trained with"
            )
        path, comp = completion
        if _completion_digest(comp) != digest:
            raise ValueError(
                f"completion: {path} holds other weights than the completion network this run was "
                f"trained with (SHA-256 differs)"
            )
        weights.update({_COMPLETION + k: v.float() if v.is_floating_point() else v for k, v in comp.items()})

    def fill(tmp: Path) -> None:
        save_file(weights, str(tmp / MODEL_FILE), metadata=metadata)
        for f in src.iterdir():
            if f.is_file() and f.name != MODEL_FILE:
                shutil.copy2(f, tmp / f.name)

    _write_dir_atomically(dest, fill)


def pack_run(run: str | Path, dest: str | Path) -> Path:
    """A portable, resumable copy of a training run without the frozen completion network's weights.

    A grasp network's training checkpoint holds its frozen completion network (2.3 M parameters, 9 MB of
    the pcf run's 16 MB). The packed copy drops those tensors and records their SHA-256 instead, so that a
    run can be committed next to the one completion file it shares with others and continued on any
    machine: :func:`unpack_run` puts the completion weights back (checked against the digest), then
    ``pcfgrasp train grasp CONFIG --out RUN --resume`` continues the schedule exactly.

    Args:
        run: a run directory (its ``last/`` is packed) or a checkpoint directory.
        dest: the packed run directory: ``dest/last/`` (model without ``completion.*`` tensors, optimiser,
            state, configs), ``dest/best/`` when the run has one (the best network so far and its state,
            without the optimiser: it is not resumed from) and the run's ``train.csv`` / ``val.csv`` /
            ``final.json`` where present.

    Returns:
        ``dest``.
    """
    run, dest = Path(run), Path(dest)
    src = _checkpoint_of(run)
    run_dir = src.parent if src.name in ("last", "best") else None
    if dest.resolve() in (src.resolve(), run.resolve()):
        raise ValueError(f"dest: {dest} is the run itself; pack into another directory")
    dest.mkdir(parents=True, exist_ok=True)
    _pack_checkpoint(src, dest / "last")
    best = run_dir / "best" if run_dir is not None else None
    if best is not None and (best / MODEL_FILE).is_file() and src.name == "last":
        _pack_checkpoint(best, dest / "best", skip=(OPTIMIZER_FILE,))
    for name in _RUN_LOGS:
        if run_dir is not None and (run_dir / name).is_file():
            shutil.copy2(run_dir / name, dest / name)
    return dest


def unpack_run(packed: str | Path, out: str | Path, completion: str | Path | None = None) -> Path:
    """Restore a run packed by :func:`pack_run` into ``out``, ready to resume.

    ``out/last/`` becomes the complete checkpoint again; ``out/best/`` (when packed) the best network with
    its state but no optimiser (``pcfgrasp train evaluate out/best``, ``pcfgrasp train export out/best``).

    Args:
        packed: the packed run directory.
        out: the run directory to create (``out/last`` must not exist yet).
        completion: the completion weights the run was trained with (a completion checkpoint, run
            directory or ``.safetensors`` file); required when the packed network had a completion
            network, and checked against the digest recorded when packing.

    Returns:
        ``out``.

    Raises:
        FileExistsError: ``out`` already holds a checkpoint.
        ValueError: ``completion`` is missing or holds other weights than the run was trained with.
    """
    packed, out = Path(packed), Path(out)
    src = _checkpoint_of(packed)
    if (out / "last").exists() or (out / "best").exists():
        raise FileExistsError(f"out: {out} already holds a last/ or best/ checkpoint; unpack into a new run "
                              f"directory")
    comp = _completion_tensors(completion) if completion is not None else None  # read once for both
    out.mkdir(parents=True, exist_ok=True)
    _unpack_checkpoint(src, out / "last", comp, packed)
    if (packed / "best" / MODEL_FILE).is_file():
        _unpack_checkpoint(packed / "best", out / "best", comp, packed)
    for name in _RUN_LOGS:
        if (packed / name).is_file():
            shutil.copy2(packed / name, out / name)
    return out
