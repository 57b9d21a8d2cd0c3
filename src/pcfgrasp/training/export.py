"""Trained runs as shipped-style weights: ``<name>_grasp.safetensors`` / ``<name>_completion.safetensors``."""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = ["export_run"]


def export_run(
    run: str | Path,
    name: str,
    weights_dir: str | Path | None = None,
    dtype: str = "float16",
    own_completion: bool = False,
    share_completion: str | None = None,
) -> list[Path]:
    """Write a run's best network (else its last) as weights loadable with
    ``GraspPlanner.from_pretrained(name, weights_dir=weights_dir)``.

    A completion network is written as ``<name>_completion.safetensors``. A grasp network is written as
    ``<name>_grasp.safetensors`` without its frozen completion network, which comes from
    ``<name>_completion.safetensors`` when that is in ``weights_dir`` (or is written now), else from
    ``<share_completion>_completion.safetensors`` when ``share_completion`` is given (the name is stored in
    the grasp file), else from the shared ``default_completion.safetensors``; each must hold exactly the
    network it was trained with (to the storage precision of that file).

    Args:
        run: a run directory (its ``best/``, else ``last/``) or a checkpoint directory.
        name: the weights name (e.g. ``default``, ``compact_pointnet``, ``paper_pcf``).
        weights_dir: the target folder (None: the package's ``weights/``).
        dtype: storage type, ``"float16"`` (shipped weights) or ``"float32"``.
        own_completion: for a grasp network with a completion network, also write that network as
            ``<name>_completion.safetensors`` (for networks trained with a completion network other than
            the shared default one, e.g. the paper-size ones).
        share_completion: for a grasp network with a completion network, the name of installed
            completion weights in ``weights_dir`` to share instead of ``default_completion`` (for several
            networks trained with one completion network other than the default one; export that network
            first as ``share_completion``). Not with ``own_completion``.

    Returns:
        The files written.

    Raises:
        FileNotFoundError: no checkpoint in ``run``, or no completion weights to share.
        ValueError: the grasp network's frozen completion network differs from the one it would share,
            or both ``own_completion`` and ``share_completion`` are given.
    """
    from safetensors.torch import load_file

    from pcfgrasp.models import CompletionNet, GraspNet, load_model, read_config, save_model
    from pcfgrasp.models.pretrained import completion_source, pretrained_paths, resolve_model_checkpoint

    if own_completion and share_completion is not None:
        raise ValueError("share_completion: not with own_completion (a network has its own or shares one)")
    if share_completion is not None:
        pretrained_paths(share_completion, weights_dir)  # a plain weights name, or a clear error

    src = resolve_model_checkpoint(run)
    model = load_model(src)
    paths = pretrained_paths(name, weights_dir)
    if isinstance(model, CompletionNet):
        return [save_model(model, paths["completion"], dtype=dtype)]
    if not isinstance(model, GraspNet):
        raise ValueError(f"run: {src} holds neither a grasp nor a completion network")
    written: list[Path] = []
    named: str | None = None
    if model.completion is None and share_completion is not None:
        raise ValueError(f"share_completion: {src} has no completion network to share")
    if model.completion is not None and own_completion:
        written.append(save_model(model.completion, paths["completion"], dtype=dtype))
    elif model.completion is not None:
        shared, named = completion_source(name, weights_dir, share_completion)
        if not shared.is_file():
            raise FileNotFoundError(
                f"run: no completion weights to share at {shared}; export those first or pass own_completion"
            )
        stored = load_file(str(shared))
        mine = model.completion.state_dict()
        # compare at the shared file's precision (a float16 file holds the network rounded to float16)
        same = (
            read_config(shared) == model.completion.config
            and set(stored) == set(mine)
            and all(torch.equal(v, mine[k].to(v.dtype)) for k, v in stored.items())
        )
        if not same:
            raise ValueError(
                f"run: its frozen completion network differs from {shared}; train it with that "
                f"completion checkpoint, or export it with its own completion network ({name}_completion)"
            )
    written.append(
        save_model(model, paths["grasp"], dtype=dtype, include_completion=False, completion_weights=named)
    )
    return written
