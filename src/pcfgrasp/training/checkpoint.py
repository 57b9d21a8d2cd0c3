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
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch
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
    "save_checkpoint",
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
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = directory.with_name(f".{directory.name}.tmp-{os.getpid()}")
    old = directory.with_name(f".{directory.name}.old-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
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
