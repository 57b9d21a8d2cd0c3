"""Farthest point sampling (FPS), exact and fast, batched, CPU and CUDA.

Definition (iterative FPS of PointNet++, Qi et al., NeurIPS 2017): start with index 0; then repeatedly
take the point whose squared distance to the nearest already-taken point is largest. Squared distances are
``dx*dx + dy*dy + dz*dz`` in the input dtype (float32 inputs: float32 arithmetic, as the CUDA kernel).

Conventions that make the result well defined for every input:

- **ties** (exactly equal distances: duplicate or symmetric points) go to the lowest index;
- **exhausted clouds**: once every point coincides with a taken one (all remaining distances are 0,
  possible only with duplicate points), the untaken indices follow in increasing order, so for
  ``n <= N`` the ``n`` indices are always distinct;
- **n > N**: the FPS order of all ``N`` points (a permutation) followed by its cyclic repeat,
  ``idx[i] = order[i % N]``, so callers always get exactly ``n`` indices.

Back-ends:

- ``mode="exact"``: CPU float32 uses :func:`fpsample.fps_sampling` (the plain O(nN) C++ loop) on the
  reversed cloud so that its "last index wins" tie rule becomes "lowest index wins"; CPU float64 (one
  cloud at a time) and CUDA (batched over ``B``) use a torch loop over the ``n`` iterations. Both give
  the same indices as a brute-force NumPy FPS in the input dtype.
- ``mode="fast"`` (CPU): :func:`fpsample.bucket_fps_kdline_sampling`, the bucket-based QuickFPS of
  Han et al. ("QuickFPS: Architecture and Algorithm Co-Design for Farthest Point Sampling in Large-Scale
  Point Clouds", IEEE TCAD 2023) with a kd-tree of height ``h`` chosen from ``N`` (:func:`kdline_height`),
  in float32. On CUDA ``"fast"`` runs the exact torch loop. QuickFPS prunes buckets with bounding boxes and
  is exact in exact arithmetic; in our comparisons it reproduced brute-force float32 FPS index for index,
  but ties may be broken differently and only the sampling quality (covering radius) is tested.

fpsample 1.0.2 caveat (worked around here): its bucket samplers build the kd-tree by permuting the points
in place and then start from ``points[start_idx]`` *of the permuted array*, so ``start_idx=0`` starts at
an arbitrary point (with ``start_idx=0`` on 20000 random points the first index was 16202, not 0). The
build is deterministic (mean splits, Hoare partitions), so :func:`_kdline_position_of_point0` replays it
along point 0's path and we pass the position where point 0 ends up. The result is checked (the first
index must be point 0, or a point with identical coordinates, whose ids are then swapped); should the
replay ever disagree with fpsample (a different fpsample version), the exact sampler is used instead, so
the first index is always 0.
"""

from __future__ import annotations

import math

import fpsample
import numpy as np
import torch

from pcfgrasp.ops._validate import check_int, check_points

__all__ = ["farthest_point_sample", "kdline_height"]

_MODES = ("exact", "fast")
# Below this many points the bucket sampler has nothing to gain over the plain loop.
_FAST_MIN_POINTS = 256


def farthest_point_sample(points: torch.Tensor, n: int, mode: str = "exact") -> torch.Tensor:
    """Indices of ``n`` farthest-point samples of every cloud, starting at index 0.

    Iterative farthest point sampling as in PointNet++ (Qi et al., "PointNet++: Deep Hierarchical Feature
    Learning on Point Sets in a Metric Space", NeurIPS 2017); ``mode="fast"`` uses bucket-based QuickFPS
    (Han et al., IEEE TCAD 2023) on the CPU. See the module documentation for ties, duplicate points and
    the back-ends.

    Args:
        points: ``(B, N, 3)`` float32/float64 point clouds, metres; ``N >= 1``; finite values.
        n: number of samples per cloud, ``>= 1``. If ``n > N`` the result is the FPS order of all ``N``
            points followed by its cyclic repeat (``idx[:, i] = idx[:, i % N]``).
        mode: ``"exact"`` (default; true FPS, identical to a brute-force reference) or ``"fast"`` (CPU
            QuickFPS via fpsample, several times faster for large ``N``; exact FPS on CUDA).

    Returns:
        ``(B, n)`` int64 indices into dim 1 of ``points`` on the device of ``points``;
        ``idx[:, 0] == 0``; for ``n <= N`` the indices of a cloud are distinct.

    Raises:
        ValueError: if ``points`` is not a ``(B, N, 3)`` float tensor with ``N >= 1`` and finite values,
            ``n`` is not an integer ``>= 1`` or ``mode`` is not ``"exact"`` / ``"fast"``.
    """
    check_points(points, "points", min_points=1)
    n = check_int(n, "n", minimum=1)
    if not isinstance(mode, str) or mode not in _MODES:
        raise ValueError(f"mode: expected one of {_MODES}, got {mode!r}")
    batch, num, _ = points.shape
    device = points.device
    if batch == 0:
        return torch.empty(0, n, dtype=torch.long, device=device)
    pts = points.detach()
    # NumPy on the CPU: a torch reduction here opens an OpenMP region, which is slow when the cores are
    # shared with other processes (why: docs/measurements.md, section "Farthest point sampling")
    finite = np.isfinite(pts.numpy()).all() if device.type == "cpu" else bool(torch.isfinite(pts).all())
    if not finite:
        raise ValueError("points: expected finite coordinates, got NaN or infinity")
    n_eff = min(n, num)
    if device.type != "cpu":
        idx = _fps_torch(pts, n_eff)
    elif mode == "fast" and num >= _FAST_MIN_POINTS:
        cloud = pts.to(torch.float32).numpy()
        idx = torch.from_numpy(np.stack([_fps_kdline(np.ascontiguousarray(c), n_eff) for c in cloud]))
    elif pts.dtype == torch.float32:
        cloud = pts.numpy()
        idx = torch.from_numpy(np.stack([_fps_plain(c, n_eff) for c in cloud]))
    else:
        # one cloud at a time on the CPU: (1, N) reductions stay single-threaded, which avoids OpenMP
        # hand-offs on every one of the n iterations (why: docs/measurements.md, section "Farthest point
        # sampling")
        idx = torch.cat([_fps_torch(pts[b : b + 1], n_eff) for b in range(batch)])
    if n > num:
        idx = idx[:, torch.arange(n, device=idx.device) % num]
    return idx.to(device=device, dtype=torch.long)


def kdline_height(num_points: int) -> int:
    """The kd-tree height ``h`` used by ``mode="fast"`` for a cloud of ``num_points`` points.

    Leaves of about 256-512 points (``h ~ log2(N / 350)``, at least 1, ``2**h <= N``) were fastest on the
    development machine for 1024 samples of 5000 and 20000 points (fpsample's README suggests h=3 for
    small, 5-7 for medium and 9 for large clouds).
    """
    num = max(int(num_points), 2)
    h = round(math.log2(num / 350.0))
    return max(1, min(h, num.bit_length() - 1))


# --------------------------------------------------------------------------------------------------------
# exhaustion fix shared by the back-ends


def _fill_exhausted(order: np.ndarray, valid: int, num: int) -> np.ndarray:
    """Keep ``order[:valid]`` and fill the rest with the untaken indices in increasing order."""
    taken = np.zeros(num, dtype=bool)
    taken[order[:valid]] = True
    rest = np.flatnonzero(~taken)[: len(order) - valid]
    out = order.copy()
    out[valid:] = rest
    return out


def _fix_duplicates(order: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """Make a sampler's output follow the exhaustion rule (only needed when it repeats an index).

    Before exhaustion every pick is a new location, so the number of distinct locations among the picks
    is the length of the valid prefix.
    """
    if len(np.unique(order)) == len(order):
        return order
    valid = len(np.unique(cloud[order], axis=0))
    return _fill_exhausted(order, valid, len(cloud))


# --------------------------------------------------------------------------------------------------------
# exact back-ends


def _fps_plain(cloud: np.ndarray, n: int) -> np.ndarray:
    """Exact FPS of one float32 ``(N, 3)`` cloud with fpsample's plain loop; lowest index wins ties."""
    num = len(cloud)
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    rev = np.ascontiguousarray(cloud[::-1])
    order = (num - 1) - fpsample.fps_sampling(rev, n, start_idx=num - 1).astype(np.int64)
    if order[0] != 0:  # pragma: no cover - fpsample contract changed
        raise RuntimeError("fpsample.fps_sampling did not start at the requested index")
    # After exhaustion (all distances 0) the loop keeps returning the last reversed index, i.e. point 0.
    again = np.flatnonzero(order[1:] == 0)
    if len(again):
        order = _fill_exhausted(order, int(again[0]) + 1, num)
    return order


def _fps_torch(points: torch.Tensor, n: int) -> torch.Tensor:
    """Exact FPS, a torch loop over the ``n`` picks batched over ``B`` (any device, input dtype)."""
    batch, num, _ = points.shape
    device = points.device
    x, y, z = (points[..., i].contiguous() for i in range(3))
    idx = torch.zeros(batch, n, dtype=torch.long, device=device)
    picked = torch.zeros(batch, n, dtype=points.dtype, device=device)  # min-distance of each pick
    mind = torch.full((batch, num), float("inf"), dtype=points.dtype, device=device)
    d = torch.empty_like(mind)
    t = torch.empty_like(mind)
    far = torch.zeros(batch, 1, dtype=torch.long, device=device)
    for i in range(1, n):
        torch.sub(x, x.gather(1, far), out=d)
        d.mul_(d)
        torch.sub(y, y.gather(1, far), out=t)
        t.mul_(t)
        d.add_(t)
        torch.sub(z, z.gather(1, far), out=t)
        t.mul_(t)
        d.add_(t)
        torch.minimum(mind, d, out=mind)
        best, far = torch.max(mind, dim=1, keepdim=True)  # first maximal index
        idx[:, i : i + 1] = far
        picked[:, i : i + 1] = best
    if n > 1:
        done = picked[:, 1:] == 0
        if bool(done.any()):
            # rows that ran out of distinct points: keep the valid prefix, then untaken indices ascending
            valid = torch.where(done.any(1), done.to(torch.int8).argmax(1) + 1, n)
            cols = torch.arange(n, device=device)
            keep = cols.unsqueeze(0) < valid.unsqueeze(1)
            taken = torch.zeros(batch, num, dtype=torch.bool, device=device)
            taken.scatter_(1, torch.where(keep, idx, 0), keep)
            taken[:, 0] = True
            key = torch.where(taken, num, torch.arange(num, device=device).expand(batch, num))
            rest = key.sort(dim=1).values[:, :n]
            shifted = rest.gather(1, (cols.unsqueeze(0) - valid.unsqueeze(1)).clamp(min=0))
            idx = torch.where(keep, idx, shifted)
    return idx


# --------------------------------------------------------------------------------------------------------
# fast back-end (fpsample QuickFPS with the start-index work-around)


def _kdline_position_of_point0(cloud: np.ndarray, height: int) -> int:
    """Position of point 0 in fpsample's kd-line point array after its in-place tree build.

    Replays the build (fpsample ``KDTreeBase``) along point 0's path only: a node splits along the widest
    bounding-box axis (first axis on ties) at the coordinate mean, a float32 sum in the node's current
    order divided by the node size in float32; a Hoare partition moves the points ``< mean`` to the front
    (the ``i``-th misplaced point from the left swaps with the ``i``-th misplaced point from the right;
    correctly placed points never move); an empty side still gets one point; leaves are nodes of depth
    ``height`` or of one point. The replay is O(N) NumPy work (its cost: ``docs/measurements.md``,
    section "Farthest point sampling").
    """
    cols = cloud.T.copy()  # (3, S): coordinates of the current node's points, in their current order
    order = np.arange(len(cloud))  # their ids
    base = 0  # position of the node's first point in the whole array
    pos = 0  # position of point 0 inside the node
    for _ in range(height):
        size = len(order)
        if size <= 1:
            break
        span = cols.max(axis=1) - cols.min(axis=1)
        dim = int(np.argmax(span))  # first maximum, like fpsample's strict ``>`` scan
        col = cols[dim]
        mean = np.cumsum(col, dtype=np.float32)[-1] / np.float32(size)  # sequential float32 sum
        below = col < mean
        k = int(np.count_nonzero(below))
        if 0 < k < size:
            bad_left = np.flatnonzero(~below[:k])
            if len(bad_left):
                bad_right = np.flatnonzero(below[k:])[::-1] + k
                src = np.concatenate([bad_left, bad_right])
                dst = np.concatenate([bad_right, bad_left])
                order[src] = order[dst]
                cols[:, src] = cols[:, dst]
            split = k
        else:  # nothing (or everything) below the mean: no swaps, one point goes to the small side
            split = 1 if k == 0 else size - 1
        if order[pos] != 0:
            pos = int(np.flatnonzero(order == 0)[0])
        if pos < split:
            order, cols = order[:split], cols[:, :split]
        else:
            order, cols = order[split:], cols[:, split:]
            base += split
            pos -= split
    return base + pos


def _fps_kdline(cloud: np.ndarray, n: int) -> np.ndarray:
    """FPS of one float32 ``(N, 3)`` cloud with fpsample's bucket kd-line sampler, starting at point 0."""
    num = len(cloud)
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    h = kdline_height(num)
    start = _kdline_position_of_point0(cloud, h)
    order = fpsample.bucket_fps_kdline_sampling(cloud, n, h, start_idx=start).astype(np.int64)
    if order[0] != 0 and start != 0 and order[0] == start:
        # a future fpsample that honours start_idx as an index into the input: just ask for point 0
        order = fpsample.bucket_fps_kdline_sampling(cloud, n, h, start_idx=0).astype(np.int64)
    first = int(order[0])
    if first != 0:
        if not np.array_equal(cloud[first], cloud[0]):
            return _fps_plain(cloud, n)  # prediction failed (not seen in tests): exact sampler
        # started at a copy of point 0: the same FPS with the two ids exchanged
        swapped = order.copy()
        swapped[order == first] = 0
        swapped[order == 0] = first
        order = swapped
    return _fix_duplicates(order, cloud)
