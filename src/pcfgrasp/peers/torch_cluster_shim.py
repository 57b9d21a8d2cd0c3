"""A pure-PyTorch stand-in for the ``torch_cluster`` functions that Contact-GraspNet's PyTorch port needs.

``cgn-pytorch`` builds its PointNet++ from ``torch_geometric`` layers, and ``torch_geometric`` 2.7 calls the
compiled ``torch_cluster`` package for three operations: farthest point sampling (``fps``, in
``SAModule``), the radius neighbourhood (``radius``, in ``SAModule``) and k nearest neighbours (``knn``, in
``knn_interpolate`` of the feature propagation). ``torch_cluster`` is published on PyPI as source only and
takes very long to compile, so this module implements those three functions, with torch_cluster's
signatures and results, on pcfgrasp's own operators (:mod:`pcfgrasp.ops`), and :func:`install` registers
it under the name ``torch_cluster`` in :data:`sys.modules` when the real package cannot be imported (it
must happen before ``torch_geometric`` is first imported: ``torch_geometric.typing`` looks the package up
once, at import). The other names that ``torch_geometric`` imports from it (``knn_graph``,
``radius_graph``, ``nearest``, ``graclus_cluster``, ``grid_cluster``, ``random_walk``) exist but raise
:class:`NotImplementedError` when called; any other attribute raises :class:`AttributeError`.

Semantics (each tested against brute force in ``tests/test_peers_torch_cluster_shim.py``):

- :func:`fps`: per example ``ceil(N * ratio)`` indices (the product in float32, as torch_cluster computes
  it) of iterative farthest point sampling on squared Euclidean distances, starting at the example's first
  point, or with ``random_start`` at a point drawn with ``torch.randint`` (torch's global generator, so
  ``torch.manual_seed`` makes it repeatable; torch_cluster's CPU kernel draws with C ``rand()``). Ties of
  exactly equal distances go to the lowest index counted from the start point (torch_cluster: the lowest
  index).
- :func:`radius`: for every ``y`` the ``x`` points of its example whose squared distance is strictly less
  than ``r * r``, the first ``max_num_neighbors`` of them in increasing index order: the rule of
  torch_cluster's CUDA kernel. torch_cluster's CPU kernel takes them in kd-tree order instead, which
  ``torch_geometric`` documents as "biased towards certain quadrants"; a network trained on a GPU saw the
  CUDA rule.
- :func:`knn`: for every ``y`` the ``min(k, N_example)`` nearest ``x`` points of its example, nearest
  first (exactly equal distances in an unspecified order).

Results are ``(2, E)`` int64 ``[y index, x index]`` pairs (``radius``, ``knn``) ordered by ``y`` and then as
above, or ``(sum ceil(N_b * ratio),)`` int64 indices (``fps``), as torch_cluster returns them. Points are 3-D
(the only case the network uses), float32 or float64; batch vectors must be sorted, as torch_cluster
requires. ``num_workers`` is accepted and ignored (pcfgrasp's operators choose their own threads).
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import math
import sys
from types import ModuleType

import torch

from pcfgrasp.ops.ball_query import ball_query
from pcfgrasp.ops.fps import farthest_point_sample
from pcfgrasp.ops.knn import knn as _knn_points
from pcfgrasp.ops.knn import sqdist_pairs

__all__ = ["PROVIDED", "fps", "install", "knn", "radius"]

#: The torch_cluster functions this module provides.
PROVIDED: tuple[str, ...] = ("fps", "radius", "knn")

#: Reported as the package version while the stand-in is registered as ``torch_cluster``.
__version__ = "0.0.0+pcfgrasp-shim"


def _not_provided_message(name: str) -> str:
    return (f"torch_cluster.{name}: not provided by pcfgrasp's stand-in (pcfgrasp.peers.torch_cluster_shim "
            f"implements only {', '.join(PROVIDED)}); install the real torch-cluster for it")


def __getattr__(name: str) -> object:
    if name.startswith("__"):
        raise AttributeError(name)
    raise AttributeError(_not_provided_message(name))


def _refuse(name: str) -> object:
    """A function named ``name`` that raises :class:`NotImplementedError` when called."""

    def refused(*args: object, **kwargs: object) -> None:
        raise NotImplementedError(_not_provided_message(name))

    refused.__name__ = refused.__qualname__ = name
    refused.__doc__ = f"Not provided by the stand-in: calling it raises NotImplementedError ({name})."
    return refused


# torch_geometric imports these names when it is imported (``from torch_cluster import knn_graph`` in
# XConv, graclus_cluster, grid_cluster) or calls them through ``torch_cluster.<name>``; none is used by
# the network, so they exist only to refuse, with the message above, if anything calls them.
knn_graph = _refuse("knn_graph")
radius_graph = _refuse("radius_graph")
nearest = _refuse("nearest")
graclus_cluster = _refuse("graclus_cluster")
grid_cluster = _refuse("grid_cluster")
random_walk = _refuse("random_walk")


# ----------------------------------------------------------------------------------------------- checks


def _points(x: object, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape (N, 3), got {type(x).__name__}")
    if x.dim() == 1:
        raise ValueError(f"{name}: expected shape (N, 3), got {tuple(x.shape)} (3-D points only)")
    if x.dim() != 2 or x.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3) (3-D points), got {tuple(x.shape)}")
    if x.dtype not in (torch.float32, torch.float64):
        raise ValueError(f"{name}: expected dtype float32 or float64, got {x.dtype}")
    return x.detach().contiguous()


def _ptr(batch: torch.Tensor | None, n: int, name: str, batch_size: int | None) -> list[int]:
    """Example boundaries ``[0, n_0, n_0 + n_1, ..., n]`` of a sorted batch vector (one example if None)."""
    if batch is None:
        return [0, n] if batch_size is None else [0, n] + [n] * (int(batch_size) - 1)
    if not isinstance(batch, torch.Tensor) or batch.dim() != 1 or batch.numel() != n:
        got = tuple(batch.shape) if isinstance(batch, torch.Tensor) else type(batch).__name__
        raise ValueError(f"{name}: expected a ({n},) integer batch vector, got {got}")
    if batch.dtype.is_floating_point or batch.dtype == torch.bool:
        raise ValueError(f"{name}: expected an integer batch vector, got dtype {batch.dtype}")
    b = batch.detach().cpu().to(torch.int64)
    if n and (int(b.min()) < 0 or bool((b[1:] < b[:-1]).any())):
        raise ValueError(f"{name}: expected non-negative example ids sorted in ascending order")
    size = (int(b.max()) + 1 if n else 0) if batch_size is None else int(batch_size)
    counts = torch.bincount(b, minlength=size)[:size] if n else torch.zeros(size, dtype=torch.int64)
    return [0, *torch.cumsum(counts, 0).tolist()]


def _pair_ptrs(
    x: torch.Tensor, y: torch.Tensor, batch_x: torch.Tensor | None, batch_y: torch.Tensor | None,
    batch_size: int | None,
) -> tuple[list[int], list[int]]:
    if batch_size is None and (batch_x is not None or batch_y is not None):
        tops = [int(b.max()) + 1 for b in (batch_x, batch_y) if b is not None and b.numel()]
        batch_size = max(tops) if tops else 1
    px = _ptr(batch_x, len(x), "batch_x", batch_size)
    py = _ptr(batch_y, len(y), "batch_y", batch_size)
    return px, py


def _empty_pairs(device: torch.device) -> torch.Tensor:
    return torch.zeros(2, 0, dtype=torch.long, device=device)


# -------------------------------------------------------------------------------------------- functions


def fps(
    src: torch.Tensor,
    batch: torch.Tensor | None = None,
    ratio: float | torch.Tensor | None = None,
    random_start: bool = True,
    batch_size: int | None = None,
    ptr: torch.Tensor | list[int] | None = None,
) -> torch.Tensor:
    """Farthest point sampling of every example (torch_cluster's ``fps``; see the module docstring).

    Args:
        src: (N, 3) float32/float64 points, metres.
        batch: (N,) sorted example id of every point, or ``None`` (one example).
        ratio: share of each example's points to take, in (0, 1] (default 0.5); a Python float or a
            one-element tensor.
        random_start: start each example at a random point (``torch.randint``), else at its first point.
        batch_size: the number of examples (default: from ``batch``).
        ptr: example boundaries instead of ``batch`` (``[0, n_0, n_0 + n_1, ...]``).

    Returns:
        (sum_b ceil(N_b * ratio),) int64 indices into ``src``, example by example, each example's in the
        order taken.
    """
    pts = _points(src, "src")
    if ratio is None:
        ratio = 0.5
    if isinstance(ratio, torch.Tensor):
        if ratio.numel() != 1:
            raise ValueError(f"ratio: expected one sampling ratio, got shape {tuple(ratio.shape)}")
        ratio = float(ratio.item())
    r = float(ratio)
    if not (math.isfinite(r) and 0.0 < r <= 1.0):
        raise ValueError(f"ratio: expected a sampling ratio in (0, 1], got {ratio!r}")
    if ptr is not None:
        bounds = [int(v) for v in (ptr.tolist() if isinstance(ptr, torch.Tensor) else ptr)]
        if bounds[0] != 0 or bounds[-1] != len(pts) or any(b < a for a, b in itertools.pairwise(bounds)):
            raise ValueError(f"ptr: expected ascending example boundaries from 0 to {len(pts)}, got {bounds}")
    else:
        bounds = _ptr(batch, len(pts), "batch", batch_size)
    out: list[torch.Tensor] = []
    r32 = torch.tensor(r, dtype=torch.float32)
    for start, stop in itertools.pairwise(bounds):
        n = stop - start
        if n == 0:
            continue
        k = int(torch.ceil(torch.tensor(float(n), dtype=torch.float32) * r32))
        cloud = pts[start:stop]
        first = int(torch.randint(n, (1,))) if random_start else 0
        if first:
            cloud = torch.cat([cloud[first:], cloud[:first]])
        idx = farthest_point_sample(cloud[None], k)[0]
        out.append((idx + first) % n + start)
    if not out:
        return torch.zeros(0, dtype=torch.long, device=src.device)
    return torch.cat(out).to(src.device)


def radius(
    x: torch.Tensor,
    y: torch.Tensor,
    r: float,
    batch_x: torch.Tensor | None = None,
    batch_y: torch.Tensor | None = None,
    max_num_neighbors: int = 32,
    num_workers: int = 1,
    batch_size: int | None = None,
) -> torch.Tensor:
    """The ``x`` points within ``r`` of every ``y`` point (torch_cluster's ``radius``; module docstring).

    Args:
        x: (N, 3) float32/float64 points to search, metres.
        y: (M, 3) query points, same dtype, metres.
        r: radius in metres (> 0): a point counts when its squared distance is strictly below ``r * r``.
        batch_x: (N,) sorted example id of every ``x`` point, or ``None`` (one example).
        batch_y: (M,) sorted example id of every ``y`` point, or ``None``.
        max_num_neighbors: at most this many neighbours per ``y`` point (>= 1), the lowest indices first.
        num_workers: ignored.
        batch_size: the number of examples (default: from the batch vectors).

    Returns:
        (2, E) int64 ``[y index, x index]`` pairs, by ``y`` and then by increasing ``x`` index.
    """
    xs, ys = _points(x, "x"), _points(y, "y")
    if ys.dtype != xs.dtype:
        raise ValueError(f"y: expected dtype {xs.dtype} (the dtype of x), got {ys.dtype}")
    if isinstance(max_num_neighbors, bool) or not isinstance(max_num_neighbors, int) or max_num_neighbors < 1:
        raise ValueError(f"max_num_neighbors: expected an integer >= 1, got {max_num_neighbors!r}")
    rr = float(r)
    if not (math.isfinite(rr) and rr > 0):
        raise ValueError(f"r: expected a positive radius in metres, got {r!r}")
    px, py = _pair_ptrs(xs, ys, batch_x, batch_y, batch_size)
    r2 = float(torch.tensor(rr * rr, dtype=xs.dtype))  # r * r in double, rounded to the points' dtype
    rows: list[torch.Tensor] = []
    cols: list[torch.Tensor] = []
    for b in range(len(px) - 1):
        x0, x1, y0, y1 = px[b], px[b + 1], py[b], py[b + 1]
        if x1 == x0 or y1 == y0:
            continue
        idx = ball_query(ys[None, y0:y1], xs[None, x0:x1], rr, max_num_neighbors)[0]  # (M_b, K) local
        # ball_query pads short balls with their first hit and fills empty ones with the nearest point:
        # a slot is a real neighbour when it differs from slot 0 (hits are increasing) or, for slot 0,
        # when that point lies inside the ball
        first_in = sqdist_pairs(xs[x0:x1][idx[:, 0]], ys[y0:y1]) < r2
        real = idx != idx[:, :1]
        real[:, 0] = first_in
        q, _ = torch.nonzero(real, as_tuple=True)
        rows.append(q + y0)
        cols.append(idx[real] + x0)
    if not rows:
        return _empty_pairs(x.device)
    return torch.stack([torch.cat(rows), torch.cat(cols)]).to(x.device)


def knn(
    x: torch.Tensor,
    y: torch.Tensor,
    k: int,
    batch_x: torch.Tensor | None = None,
    batch_y: torch.Tensor | None = None,
    cosine: bool = False,
    num_workers: int = 1,
    batch_size: int | None = None,
) -> torch.Tensor:
    """The ``k`` nearest ``x`` points of every ``y`` point (torch_cluster's ``knn``; module docstring).

    Args:
        x: (N, 3) float32/float64 points to search, metres.
        y: (M, 3) query points, same dtype, metres.
        k: neighbours per query (>= 1); an example with fewer ``x`` points gives all of them.
        batch_x: (N,) sorted example id of every ``x`` point, or ``None`` (one example).
        batch_y: (M,) sorted example id of every ``y`` point, or ``None``.
        cosine: must be False (the Euclidean distance is the only one provided).
        num_workers: ignored.
        batch_size: the number of examples (default: from the batch vectors).

    Returns:
        (2, M * k) int64 ``[y index, x index]`` pairs (fewer where an example has fewer than ``k``
        points), by ``y`` and nearest first.
    """
    xs, ys = _points(x, "x"), _points(y, "y")
    if ys.dtype != xs.dtype:
        raise ValueError(f"y: expected dtype {xs.dtype} (the dtype of x), got {ys.dtype}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k: expected an integer >= 1, got {k!r}")
    if cosine:
        raise ValueError("cosine: the stand-in provides the Euclidean distance only (cosine=False)")
    px, py = _pair_ptrs(xs, ys, batch_x, batch_y, batch_size)
    rows: list[torch.Tensor] = []
    cols: list[torch.Tensor] = []
    for b in range(len(px) - 1):
        x0, x1, y0, y1 = px[b], px[b + 1], py[b], py[b + 1]
        if x1 == x0 or y1 == y0:
            continue
        kk = min(k, x1 - x0)
        _, idx = _knn_points(ys[None, y0:y1], xs[None, x0:x1], kk)
        idx = idx[0]
        rows.append(torch.arange(y0, y1, device=idx.device).repeat_interleave(kk))
        cols.append(idx.reshape(-1) + x0)
    if not rows:
        return _empty_pairs(x.device)
    return torch.stack([torch.cat(rows), torch.cat(cols)]).to(x.device)


# -------------------------------------------------------------------------------------------- install


def install() -> ModuleType:
    """Make ``import torch_cluster`` work: the real package where it imports, else this module.

    Call it before ``torch_geometric`` is first imported (``torch_geometric.typing`` decides at import
    whether torch_cluster exists). Idempotent.

    Returns:
        The module that ``import torch_cluster`` now gives.
    """
    current = sys.modules.get("torch_cluster")
    if current is not None:
        return current
    if importlib.util.find_spec("torch_cluster") is not None:
        try:
            return importlib.import_module("torch_cluster")
        except Exception:  # a broken compiled install: the stand-in takes its place
            sys.modules.pop("torch_cluster", None)
    me = sys.modules[__name__]
    sys.modules["torch_cluster"] = me
    return me


def is_shim(module: ModuleType | None) -> bool:
    """Whether ``module`` (e.g. ``sys.modules.get("torch_cluster")``) is this stand-in."""
    return module is sys.modules[__name__]
