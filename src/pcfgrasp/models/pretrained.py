"""Where trained networks live: the shipped-weights registry, training-checkpoint layout and resolution.

Shipped weights are package data, flat files in ``pcfgrasp/weights/`` (or another folder with the same
layout, :func:`weights_dir`)::

    <name>_grasp.safetensors        the grasp network (:func:`pcfgrasp.models.save_model`) and its config
    <name>_grasp.json               (for people); shipped without its frozen completion network, which is
    <name>_completion.safetensors   optional: a completion network (PCN) whose weights replace the ones
    <name>_completion.json          stored in the grasp network; absent, the completion weights that the
                                    grasp file names (``<other>_completion``, written by
                                    ``export_run(..., share_completion=other)``), else ``default_completion``

A training checkpoint is a directory (``RUN/last`` and ``RUN/best``, written by
:func:`pcfgrasp.training.checkpoint.save_checkpoint`) holding :data:`MODEL_FILE` (the network, loadable
by :func:`pcfgrasp.models.load_model`), :data:`OPTIMIZER_FILE`, :data:`STATE_FILE` and
:data:`TRAIN_CONFIG_FILE`. :func:`resolve_model_checkpoint` turns a run directory, a checkpoint directory
or a ``.safetensors`` file into the network file to load.
"""

from __future__ import annotations

import os
from pathlib import Path

from pcfgrasp.errors import PcfgraspError
from pcfgrasp.models.build import load_model, read_completion_weights, read_config
from pcfgrasp.models.grasp_net import GraspNet

__all__ = [
    "MODEL_FILE",
    "OPTIMIZER_FILE",
    "STATE_FILE",
    "TRAIN_CONFIG_FILE",
    "WeightsNotFoundError",
    "completion_source",
    "find_checkpoint",
    "is_checkpoint",
    "load_pretrained",
    "pretrained_files",
    "pretrained_paths",
    "resolve_model_checkpoint",
    "weights_dir",
]

#: Files of a training checkpoint directory.
MODEL_FILE = "model.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"
TRAIN_CONFIG_FILE = "train_config.yaml"

_TRAIN_HINT = (
    "train them with `pcfgrasp data generate DATA` and `pcfgrasp train` (the completion network first, "
    "then the grasp network), then save the grasp network with pcfgrasp.models.save_model as "
    "{path}; or pass a checkpoint explicitly (GraspPlanner.from_checkpoint / --checkpoint)"
)


class WeightsNotFoundError(PcfgraspError, FileNotFoundError):
    """The named pretrained weights are not installed; the message says where they were expected."""


# ------------------------------------------------------------------------------------------ shipped weights


def weights_dir(path: str | Path | None = None) -> Path:
    """The pretrained-weights folder: ``path``, else ``$PCFGRASP_WEIGHTS_DIR``, else ``pcfgrasp/weights``."""
    if path is not None:
        return Path(path).expanduser()
    env = os.environ.get("PCFGRASP_WEIGHTS_DIR")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parent.parent / "weights"


def pretrained_paths(name: str = "default", directory: str | Path | None = None) -> dict[str, Path]:
    """``{"grasp": <dir>/<name>_grasp.safetensors, "completion": <dir>/<name>_completion.safetensors}``.

    The files need not exist (see :func:`pretrained_files`).
    """
    if not isinstance(name, str) or not name or any(c in name for c in "/\\") or name.startswith("."):
        raise ValueError(f"name: expected a plain weights name such as 'default', got {name!r}")
    root = weights_dir(directory)
    return {part: root / f"{name}_{part}.safetensors" for part in ("grasp", "completion")}


def completion_source(
    name: str, directory: str | Path | None = None, shared: str | None = None
) -> tuple[Path, str | None]:
    """Where the completion network of the grasp weights ``name`` comes from, in order of precedence.

    ``<name>_completion.safetensors`` when present, else ``<shared>_completion.safetensors`` when
    ``shared`` names installed weights to share (the name a grasp file stores,
    :func:`pcfgrasp.models.build.read_completion_weights`), else the shared
    ``default_completion.safetensors``. Loading (:func:`pretrained_files`) and exporting
    (:func:`pcfgrasp.training.export.export_run`) both resolve it here.

    Returns:
        ``(path, shared name or None)``: the file (which may not exist, except the first) and the name to
        store in the grasp file (``None`` for its own file or the default one).
    """
    own = pretrained_paths(name, directory)["completion"]
    if own.is_file():
        return own, None
    if shared is not None:
        return pretrained_paths(shared, directory)["completion"], shared
    return pretrained_paths("default", directory)["completion"], None


def pretrained_files(name: str = "default", directory: str | Path | None = None) -> tuple[Path, Path | None]:
    """The installed files of the shipped weights ``name``: ``(grasp file, completion file or None)``.

    The completion file is ``<name>_completion.safetensors`` when present, else the completion weights
    the grasp file names (:func:`pcfgrasp.models.build.read_completion_weights`; several grasp networks
    trained with one completion network share it this way), else (for variants with a completion network)
    the shared ``default_completion.safetensors`` when present, else ``None`` (the weights stored in the
    grasp file are used).

    Raises:
        WeightsNotFoundError: no ``<name>_grasp.safetensors`` (the message says how to get one), or the
            completion weights it names are not installed.
    """
    paths = pretrained_paths(name, directory)
    grasp = paths["grasp"]
    if not grasp.is_file():
        raise WeightsNotFoundError(
            f"name: pretrained weights {name!r} are not installed (no {grasp}); "
            + _TRAIN_HINT.format(path=grasp)
        )
    named = None if paths["completion"].is_file() else read_completion_weights(grasp)
    completion, _ = completion_source(name, directory, named)
    if named is not None:
        if not completion.is_file():
            raise WeightsNotFoundError(
                f"name: the pretrained weights {name!r} are to be loaded with the completion network "
                f"{named!r}, which is not installed (no {completion})"
            )
        return grasp, completion
    if completion != paths["completion"] and getattr(read_config(grasp), "variant", "pointnet") == "pointnet":
        return grasp, None  # the shared default completion network is for variants that have one
    return grasp, (completion if completion.is_file() else None)


def load_pretrained(name: str = "default", directory: str | Path | None = None) -> GraspNet:
    """The grasp network of the shipped weights ``name`` (with its completion network), on the CPU.

    Raises:
        WeightsNotFoundError: the weights are not installed.
        ValueError: the grasp file holds a completion network.
    """
    grasp, completion = pretrained_files(name, directory)
    model = load_model(grasp, completion_checkpoint=completion)
    if not isinstance(model, GraspNet):
        raise ValueError(f"name: {grasp} is a completion network, not a grasp network")
    return model


# -------------------------------------------------------------------------------------- training checkpoints


def is_checkpoint(path: str | Path) -> bool:
    """True if ``path`` is a complete training checkpoint directory (network, optimiser and state)."""
    path = Path(path)
    return all((path / f).is_file() for f in (STATE_FILE, MODEL_FILE, OPTIMIZER_FILE))


def find_checkpoint(run_dir: str | Path, name: str = "last") -> Path | None:
    """The complete checkpoint ``run_dir/name``, or its ``.name.old-*`` copy left by a crash, or None."""
    run_dir = Path(run_dir)
    path = run_dir / name
    if is_checkpoint(path):
        return path
    for old in sorted(run_dir.glob(f".{name}.old-*")):
        if is_checkpoint(old):
            return old
    return None


def resolve_model_checkpoint(path: str | Path) -> Path:
    """The network checkpoint meant by ``path``: a run directory (its ``best``, else ``last``), a
    checkpoint directory, or a ``.safetensors`` file.

    Raises:
        FileNotFoundError: nothing usable there.
    """
    path = Path(path)
    if path.is_file() and path.suffix == ".safetensors":
        return path
    if (path / MODEL_FILE).is_file():
        return path
    for name in ("best", "last"):
        found = find_checkpoint(path, name)
        if found is not None:
            return found
    raise FileNotFoundError(
        f"path: no trained network at {path} (expected a run directory with best/ or "
        f"last/, a checkpoint directory or a .safetensors file)"
    )
