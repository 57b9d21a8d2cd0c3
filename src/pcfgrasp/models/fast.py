"""Inference speed-ups: BatchNorm folding, first layer before grouping, fused layers, bf16 autocast.

- :func:`prepare_for_inference` returns an eval-mode copy of a network with every BatchNorm folded into
  the preceding linear layer (:meth:`~pcfgrasp.models.pointnet2.PointConv.fold_bn`) and the
  first-layer-before-grouping path on (``W(p_j - p_i) = W p_j - W p_i``,
  :class:`~pcfgrasp.models.pointnet2.GroupedMLP`). It computes the same function as the plain network
  in eval mode (tests check 1e-5). Its point-wise layers run as fused oneDNN products with bias and ReLU
  (:meth:`~pcfgrasp.models.pointnet2.PointConv.enable_fused`) on the CPU. The copy cannot be trained
  or saved (save the original).
- :func:`compile_available`: whether ``torch.compile`` (used by
  :func:`~pcfgrasp.models.pointnet2.set_compiled` for training) has a compiler on a device.
- :func:`autocast_context` / :func:`bf16_supported`: bf16 autocast on CPUs with native bf16 (AVX-512
  BF16 / AMX) or on CUDA; the point geometry (FPS, ball query, 3-NN weights) always stays in fp32.
  ``pcfgrasp bench models`` reports its accuracy against fp32.

Allocation is a first-order cost on CPU: the ``pcfgrasp`` CLI calls
:func:`pcfgrasp._runtime.tune_allocator` (glibc malloc keeps freed blocks); preloading tcmalloc is a
little faster still. Do the same in your own entry points.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import importlib.util
import os
import shutil

import torch
from torch import nn

from pcfgrasp.models.pointnet2 import PointConv, fold_batchnorm, set_pregroup

__all__ = ["autocast_context", "bf16_supported", "compile_available", "is_prepared", "prepare_for_inference"]

_PREPARED_ATTR = "_pcfgrasp_prepared"


@functools.lru_cache(maxsize=1)
def _cpu_bf16() -> bool:
    try:
        if bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()):
            return True
    except (AttributeError, RuntimeError):
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            flags = fh.read()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def bf16_supported(device: torch.device | str = "cpu") -> bool:
    """Whether ``device`` runs bf16 matrix products natively (CPU: AVX-512 BF16 or AMX; CUDA: sm80+)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return _cpu_bf16()
    return False


def compile_available(device: torch.device | str = "cpu") -> bool:
    """Whether :func:`~pcfgrasp.models.pointnet2.set_compiled` can be expected to work on ``device``.

    CPU: torch's inductor backend needs a C++ compiler (``$CXX``, ``c++``, ``g++`` or ``clang++`` on the
    ``PATH``); CUDA: it needs Triton. Even then a failing compilation falls back to eager (with a warning).
    """
    device = torch.device(device)
    if device.type == "cpu":
        cxx = os.environ.get("CXX")
        return any(shutil.which(c) for c in ([cxx] if cxx else []) + ["c++", "g++", "clang++"])
    if device.type == "cuda":
        return importlib.util.find_spec("triton") is not None
    return False


def autocast_context(enabled: bool, device: torch.device | str = "cpu") -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when ``enabled`` (and supported), else a no-op context.

    Raises:
        ValueError: ``enabled`` on a device without native bf16.
    """
    if not enabled:
        return contextlib.nullcontext()
    device = torch.device(device)
    if not bf16_supported(device):
        raise ValueError(f"enabled: bf16 is not supported natively on device {device}")
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def is_prepared(model: nn.Module) -> bool:
    """True for a network returned by :func:`prepare_for_inference`."""
    return bool(getattr(model, _PREPARED_ATTR, False))


def prepare_for_inference(model: nn.Module, inplace: bool = False) -> nn.Module:
    """An inference copy of ``model``: eval mode, BatchNorm folded, first layers before grouping.

    Args:
        model: a :class:`~pcfgrasp.models.GraspNet` or completion network (any module built from
            :mod:`pcfgrasp.models` blocks).
        inplace: modify ``model`` itself instead of a deep copy.

    Returns:
        The prepared module (no gradients; same outputs as ``model.eval()`` within float rounding).
    """
    if not isinstance(model, nn.Module):
        raise ValueError(f"model: expected a torch.nn.Module, got {type(model).__name__}")
    if is_prepared(model):
        return model
    out = model if inplace else copy.deepcopy(model)
    out.eval()
    fold_batchnorm(out)
    set_pregroup(out, True)
    out.requires_grad_(False)
    for layer in out.modules():
        if isinstance(layer, PointConv):
            layer.enable_fused()
    setattr(out, _PREPARED_ATTR, True)
    return out
