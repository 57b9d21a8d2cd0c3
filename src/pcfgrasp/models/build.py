"""Construct, save and load networks: ``build_model``, ``save_model``, ``load_model``.

A checkpoint is a safetensors file of the state dict plus the network config:

- ``<dir>/model.safetensors`` and ``<dir>/config.json`` when ``save_model`` is given a directory, or
- ``<name>.safetensors`` and ``<name>.json`` when it is given a ``.safetensors`` file name.

The config (``{"kind": "grasp_net" | "completion", "config": {...}}``) is also stored in the safetensors
header metadata, which is what :func:`load_model` reads (the JSON file is for people and is used only
when the metadata is missing). Loading uses :func:`safetensors.torch.load_file` only: no pickle, no
``torch.load``, so a checkpoint cannot run code.

A grasp-network checkpoint contains its frozen completion weights; ``load_model(...,
completion_checkpoint=...)`` replaces them with those of a separate completion checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from torch import nn

from pcfgrasp._version import __version__
from pcfgrasp.models.completion import CompletionNet, build_completion
from pcfgrasp.models.config import CompletionConfig, GraspNetConfig, config_from_dict, config_to_dict
from pcfgrasp.models.fast import is_prepared
from pcfgrasp.models.grasp_net import GraspNet

__all__ = [
    "FORMAT_VERSION",
    "build_model",
    "checkpoint_paths",
    "load_model",
    "read_completion_weights",
    "read_config",
    "save_model",
]

#: Version of the checkpoint layout written by :func:`save_model`.
FORMAT_VERSION: str = "1"
_META_CONFIG = "pcfgrasp_config"
_META_FORMAT = "pcfgrasp_format_version"
_META_VERSION = "pcfgrasp_version"
_META_DTYPE = "pcfgrasp_storage_dtype"
_META_COMPLETION = "pcfgrasp_completion_included"
_META_COMPLETION_WEIGHTS = "pcfgrasp_completion_weights"
_COMPLETION_PREFIX = "completion."
#: Storage types :func:`save_model` accepts; weights are always loaded as float32.
STORAGE_DTYPES: dict[str, torch.dtype] = {"float32": torch.float32, "float16": torch.float16}


def build_model(
    config: GraspNetConfig | CompletionConfig, completion: CompletionNet | None = None
) -> GraspNet | CompletionNet:
    """Build a network from its config: the single way to construct one.

    Args:
        config: a :class:`GraspNetConfig` (grasp network) or :class:`CompletionConfig` (PCN /
            FoldingNet, for pre-training).
        completion: for a grasp network, an existing completion module to freeze inside it (its config
            must equal ``config.completion``); otherwise, when ``config.completion_checkpoint`` is set,
            the completion weights are loaded from that checkpoint.

    Returns:
        A new network in training mode (the completion part of a grasp network in eval mode, frozen).
    """
    if isinstance(config, CompletionConfig):
        if completion is not None:
            raise ValueError("completion: only valid when building a grasp network")
        return build_completion(config)
    if not isinstance(config, GraspNetConfig):
        raise ValueError(
            f"config: expected a GraspNetConfig or CompletionConfig, got {type(config).__name__}"
        )
    if completion is None and config.uses_completion and config.completion_checkpoint:
        loaded = load_model(config.completion_checkpoint)
        if not isinstance(loaded, CompletionNet):
            raise ValueError(
                f"completion_checkpoint: {config.completion_checkpoint} is not a completion network"
            )
        if loaded.config != config.completion:
            raise ValueError(
                f"completion_checkpoint: its config {loaded.config} differs from config.completion "
                f"{config.completion}"
            )
        completion = loaded
    return GraspNet(config, completion=completion)


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """``(weights .safetensors, config .json)`` paths of a checkpoint named by a directory or file."""
    path = Path(path)
    if path.suffix == ".safetensors":
        return path, path.with_suffix(".json")
    return path / "model.safetensors", path / "config.json"


def _config_of(model: nn.Module) -> GraspNetConfig | CompletionConfig:
    config = getattr(model, "config", None)
    if not isinstance(config, (GraspNetConfig, CompletionConfig)):
        raise ValueError(f"model: {type(model).__name__} is not a pcfgrasp network (no config)")
    return config


def save_model(
    model: GraspNet | CompletionNet,
    path: str | Path,
    dtype: str = "float32",
    include_completion: bool = True,
    completion_weights: str | None = None,
) -> Path:
    """Save a network's weights (safetensors) and config (JSON, also in the safetensors metadata).

    Args:
        model: a network from :func:`build_model` (not one from ``prepare_for_inference``).
        path: a directory (created if needed) or a ``.safetensors`` file name.
        dtype: storage type of floating-point tensors: ``"float32"`` or ``"float16"`` (half the size,
            for shipped weights: relative rounding 5e-4; tensors beyond float16's range stay float32).
        include_completion: for a grasp network, also store the frozen completion network's weights.
            ``False`` stores only the grasp network's own weights; :func:`load_model` then needs a
            ``completion_checkpoint`` (the shipped weights share one completion network this way).
        completion_weights: with ``include_completion=False``, the name of the shipped completion
            weights (``<name>_completion.safetensors``, :mod:`pcfgrasp.models.pretrained`) that this grasp
            network was trained with and is to be loaded with; stored in the metadata and the JSON file
            (read back by :func:`read_completion_weights`). None: none named (the shared default).

    Returns:
        The path of the ``.safetensors`` file.
    """
    if dtype not in STORAGE_DTYPES:
        raise ValueError(f"dtype: expected one of {tuple(STORAGE_DTYPES)}, got {dtype!r}")
    if is_prepared(model):
        raise ValueError("model: an inference-prepared (BatchNorm-folded) network cannot be saved; "
                         "save the original network")
    config = _config_of(model)
    if completion_weights is not None and (not isinstance(completion_weights, str) or not completion_weights):
        raise ValueError(f"completion_weights: expected a weights name got {completion_weights!r}")
    if isinstance(config, GraspNetConfig) and config.completion_checkpoint is not None:
        # The weights are in this checkpoint; a path from another machine would only mislead.
        config = dataclasses.replace(config, completion_checkpoint=None)
    weights, meta_path = checkpoint_paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    with_completion = bool(include_completion) or not isinstance(model, GraspNet) or model.completion is None
    if not with_completion:
        state = {k: v for k, v in state.items() if not k.startswith(_COMPLETION_PREFIX)}
    elif completion_weights is not None:
        raise ValueError("completion_weights: only for a grasp network saved without its completion network "
                         "(include_completion=False)")
    target = STORAGE_DTYPES[dtype]
    for k, v in state.items():
        if v.is_floating_point() and v.dtype != target and (
            target != torch.float16 or float(v.abs().max() if v.numel() else 0) < 6e4
        ):
            state[k] = v.to(target)
    data = config_to_dict(config)
    data["format_version"] = FORMAT_VERSION
    data["pcfgrasp_version"] = __version__
    data["storage_dtype"] = dtype
    data["completion_included"] = with_completion
    metadata = {
        _META_CONFIG: json.dumps(config_to_dict(config)),
        _META_FORMAT: FORMAT_VERSION,
        _META_VERSION: __version__,
        _META_DTYPE: dtype,
        _META_COMPLETION: "1" if with_completion else "0",
    }
    if completion_weights is not None:
        data["completion_weights"] = completion_weights
        metadata[_META_COMPLETION_WEIGHTS] = completion_weights
    save_file(state, str(weights), metadata=metadata)
    meta_path.write_text(json.dumps(data, indent=2) + "\n")
    return weights


def _metadata(path: str | Path) -> tuple[Path, Path, dict[str, str]]:
    weights, meta_path = checkpoint_paths(path)
    if not weights.is_file():
        raise FileNotFoundError(f"path: no checkpoint weights at {weights}")
    try:
        with safe_open(str(weights), framework="pt") as fh:
            metadata = fh.metadata() or {}
    except Exception as exc:
        raise ValueError(f"path: {weights} is not a safetensors file ({exc})") from exc
    return weights, meta_path, metadata


def read_completion_weights(path: str | Path) -> str | None:
    """The shipped completion weights a grasp checkpoint names (``save_model(completion_weights=...)``).

    Returns:
        The weights name (``<name>_completion.safetensors`` holds the network), or None when the
        checkpoint names none (it holds its completion network, or shares the default one).
    """
    _, _, metadata = _metadata(path)
    return metadata.get(_META_COMPLETION_WEIGHTS) or None


def read_config(path: str | Path) -> GraspNetConfig | CompletionConfig:
    """The config stored with a checkpoint (directory or ``.safetensors`` file)."""
    weights, meta_path, metadata = _metadata(path)
    if _META_CONFIG in metadata:
        data = json.loads(metadata[_META_CONFIG])
    elif meta_path.is_file():
        data = json.loads(meta_path.read_text())
    else:
        raise ValueError(f"path: {weights} has no pcfgrasp config (metadata or {meta_path.name})")
    return config_from_dict({"kind": data.get("kind"), "config": data.get("config")})


def load_model(
    path: str | Path, completion_checkpoint: str | Path | None = None, device: str | torch.device = "cpu"
) -> GraspNet | CompletionNet:
    """Load a network saved by :func:`save_model` (safetensors only; nothing is unpickled).

    Args:
        path: the checkpoint directory or ``.safetensors`` file.
        completion_checkpoint: for a grasp network, a completion checkpoint whose weights replace the
            stored completion weights (its config must equal the grasp network's completion config).
        device: where to put the weights.

    Returns:
        The network in eval mode.
    """
    config = read_config(path)
    weights, _ = checkpoint_paths(path)
    if isinstance(config, GraspNetConfig):
        config = dataclasses.replace(config, completion_checkpoint=None)
    model = build_model(config)
    state = load_file(str(weights), device="cpu")
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    needs_completion = isinstance(model, GraspNet) and model.completion is not None and not any(
        k.startswith(_COMPLETION_PREFIX) for k in state
    )
    if needs_completion:
        if completion_checkpoint is None:
            raise ValueError(
                f"completion_checkpoint: {weights} holds the grasp network without its completion network; "
                "give the completion checkpoint it was trained with"
            )
        state.update({k: v.detach().clone() for k, v in model.state_dict().items()
                      if k.startswith(_COMPLETION_PREFIX)})  # placeholders, replaced below
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"path: weights in {weights} do not match the stored config ({exc})") from exc
    if completion_checkpoint is not None:
        if not isinstance(model, GraspNet) or model.completion is None:
            raise ValueError("completion_checkpoint: only valid for a grasp network with a completion module")
        comp = load_model(completion_checkpoint)
        if not isinstance(comp, CompletionNet):
            raise ValueError(f"completion_checkpoint: {completion_checkpoint} is not a completion network")
        if comp.config != model.completion.config:
            raise ValueError("completion_checkpoint: its config differs from the grasp network's completion")
        model.load_completion_state(comp.state_dict())
    model.to(device)
    return model.eval()
