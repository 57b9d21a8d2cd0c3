"""PointNet++ ball query, single- and multi-radius (the PCF-Layer's hot path).

Semantics (those of the PointNet++ CUDA kernel ``query_ball_point``, with one deliberate change):

- a point belongs to a centre's ball when its squared distance is *strictly* below ``radius**2``:
  ``d2 < r2`` with ``d2 = dx*dx + dy*dy + dz*dz`` computed in the input dtype and ``r2 = radius * radius``
  computed in double precision and then rounded to the input dtype;
- the result holds the first ``nsample`` such points in increasing index order, and when fewer are found
  the remaining slots repeat the first index found;
- **change:** a centre with no point in its ball gets the index of its nearest point (the lowest index
  among equidistant ones) in every slot. The CUDA kernel leaves zeros there, which silently groups an
  unrelated point 0; the nearest point is the natural one-point neighbourhood and is what callers expect.
  A centre that is itself one of the points always finds itself (``d2 = 0 < r2``), so with PointNet++
  usage (centres sampled from the points) the rule never triggers.

Implementation: one exact squared-distance block per chunk of centres (cache sized), shared by all radii;
for every radius ``cs = cumsum(d2 < r2)`` along the points (int16 on the CPU) and
``searchsorted(cs, j)`` for ``j = 1..nsample`` gives the position of the ``j``-th hit directly; querying
hit 1 instead of a hit beyond a centre's count does the padding, and a position of ``N`` marks an empty
ball. On the CPU each radius first tries a prefix of the points (adapted from one block of centres to
the next): when every ball of the block has its ``nsample`` hits among the first ``L`` points, the counts
and the search run over those ``L`` columns only, with the same result; otherwise over all of them (why
not ``topk`` or ``nonzero`` compaction, and what the prefix saves: ``docs/measurements.md``, section
"Ball query").
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from pcfgrasp.ops._validate import check_int, check_points, check_radius, check_same, check_sequence
from pcfgrasp.ops.knn import row_chunks, sqdist_block

__all__ = ["ball_query", "ball_query_multi"]


#: Columns of the first prefix the CPU ball query tries per radius, and the shortest it adapts down to.
_FIRST_PREFIX = 256
_MIN_PREFIX = 64


def ball_query(centers: torch.Tensor, points: torch.Tensor, radius: float, nsample: int) -> torch.Tensor:
    """Indices of up to ``nsample`` points within ``radius`` of every centre (PointNet++ ball query).

    Implements the grouping query of PointNet++ (Qi et al., "PointNet++: Deep Hierarchical Feature
    Learning on Point Sets in a Metric Space", NeurIPS 2017): the first ``nsample`` point indices, in
    increasing index order, whose squared distance to the centre is strictly less than ``radius**2``;
    padded by repeating the first index found. A centre with no point inside the ball gets the index of its
    nearest point in every slot (the PointNet++ CUDA kernel leaves zeros). See the module documentation.

    Args:
        centers: ``(B, M, 3)`` float32/float64 ball centres, metres.
        points: ``(B, N, 3)`` points to search (``N >= 1``), same device and dtype as ``centers``, metres.
        radius: ball radius in metres, ``> 0``.
        nsample: number of indices per centre, ``>= 1`` (may exceed ``N``; slots are then padded).

    Returns:
        ``(B, M, nsample)`` int64 indices into dim 1 of ``points``.

    Raises:
        ValueError: on a bad shape, dtype, device, radius or nsample, naming the argument.
    """
    check_points(centers, "centers", min_points=0)
    check_points(points, "points", min_points=1)
    check_same(points, "points", centers, "centers")
    r = check_radius(radius, "radius")
    k = check_int(nsample, "nsample", minimum=1)
    return _ball_query(centers, points, [r], [k])[0]


def ball_query_multi(
    centers: torch.Tensor, points: torch.Tensor, radii: Sequence[float], nsamples: Sequence[int]
) -> list[torch.Tensor]:
    """:func:`ball_query` for several radii at once, sharing one exact distance computation.

    The multi-scale grouping of PointNet++ (Qi et al., NeurIPS 2017) as used by PCF-Grasp's PCF-Layer
    (radii 0.04, 0.08, 0.16 m with 64, 64, 128 samples). ``ball_query_multi(c, p, radii, ns)[i]`` is
    identical to ``ball_query(c, p, radii[i], ns[i])``.

    Args:
        centers: ``(B, M, 3)`` float32/float64 ball centres, metres.
        points: ``(B, N, 3)`` points to search (``N >= 1``), same device and dtype as ``centers``, metres.
        radii: ``S >= 1`` ball radii in metres, each ``> 0`` (any order).
        nsamples: ``S`` sample counts, each ``>= 1``, one per radius.

    Returns:
        A list of ``S`` int64 tensors, the ``i``-th of shape ``(B, M, nsamples[i])``.

    Raises:
        ValueError: on a bad shape, dtype, device, radius or count, or ``len(radii) != len(nsamples)``.
    """
    check_points(centers, "centers", min_points=0)
    check_points(points, "points", min_points=1)
    check_same(points, "points", centers, "centers")
    radii_l = check_sequence(radii, "radii")
    ns_l = check_sequence(nsamples, "nsamples")
    if len(radii_l) != len(ns_l):
        raise ValueError(
            f"nsamples: expected one count per radius ({len(radii_l)} radii), got {len(ns_l)} counts"
        )
    rs = [check_radius(r, f"radii[{i}]") for i, r in enumerate(radii_l)]
    ks = [check_int(k, f"nsamples[{i}]", minimum=1) for i, k in enumerate(ns_l)]
    return _ball_query(centers, points, rs, ks)


def _ball_query(
    centers: torch.Tensor, points: torch.Tensor, radii: list[float], ks: list[int]
) -> list[torch.Tensor]:
    batch, m, _ = centers.shape
    n = points.shape[1]
    device, dtype = centers.device, centers.dtype
    on_cpu = device.type == "cpu"
    # int16 running counts are measurably faster on the CPU; int32 elsewhere (and for big N / nsample).
    count_dtype = torch.int16 if on_cpu and max(n, *ks) <= torch.iinfo(torch.int16).max else torch.int32
    outs = [torch.empty(batch, m, k, dtype=torch.long, device=device) for k in ks]
    if batch == 0 or m == 0:
        return outs
    # r2 rounded to the input dtype, passed as a Python float (exact), not as a 0-dim tensor (why:
    # docs/measurements.md, section "Ball query")
    r2s = [float(torch.tensor(r * r, dtype=dtype)) for r in radii]
    ranks = [torch.arange(1, k + 1, dtype=count_dtype, device=device) for k in ks]
    with torch.no_grad():
        c_all = centers.detach()
        p = points.detach()
        bufs: dict[int, tuple[torch.Tensor, ...]] = {}
        # columns tried first per radius (CPU): a prefix of the points where every ball already has its
        # nsample hits; adapted from chunk to chunk
        prefix = [min(n, _FIRST_PREFIX) for _ in ks]
        for start, stop in row_chunks(m, batch, n, device):
            rows = stop - start
            if rows not in bufs:  # one set of buffers per chunk length (at most two lengths)
                bufs[rows] = (
                    torch.empty(batch, rows, n, dtype=dtype, device=device),
                    torch.empty(batch, rows, n, dtype=dtype, device=device),
                    torch.empty(batch, rows, n, dtype=torch.bool, device=device),
                    torch.empty(batch, rows, n, dtype=count_dtype, device=device),
                )
            d2_buf, tmp_buf, mask_buf, cs_buf = bufs[rows]
            d2 = sqdist_block(c_all[:, start:stop], p, out=d2_buf, tmp=tmp_buf)
            nearest: torch.Tensor | None = None
            for i, (out, r2, rank) in enumerate(zip(outs, r2s, ranks, strict=True)):
                if on_cpu and prefix[i] < n:
                    cols = prefix[i]
                    cs = torch.cumsum(torch.lt(d2[..., :cols], r2), dim=-1, dtype=count_dtype)
                    full = cs[..., -1] >= rank.shape[0]  # (B, rows): every hit wanted lies in the prefix
                    if bool(full.all()):
                        # the same positions as over all columns (no padding: each ball has its hits)
                        wanted = rank.expand(*cs.shape[:-1], -1).contiguous()
                        out[:, start:stop] = torch.searchsorted(cs, wanted)
                        half = cols // 2
                        if half >= _MIN_PREFIX and bool((cs[..., half - 1] >= rank.shape[0]).all()):
                            prefix[i] = half  # half the prefix would have done: try it next
                        continue
                    prefix[i] = min(n, 2 * cols)  # too short: all columns now, twice the prefix next
                mask = torch.lt(d2, r2, out=mask_buf)  # in the input dtype (torch casts the scalar)
                cs = torch.cumsum(mask, dim=-1, dtype=count_dtype, out=cs_buf)
                # the j-th hit sits at the first position whose running count reaches j; asking for hit 1
                # instead of a hit beyond the count pads with the first hit (and gives N if there is none)
                count = cs[..., -1:]
                pos = torch.searchsorted(cs, torch.where(rank <= count, rank, 1))
                empty = pos[..., :1] == n
                if not on_cpu or bool(empty.any()):
                    if nearest is None:
                        nearest = d2.argmin(dim=-1, keepdim=True)
                    pos = torch.where(empty, nearest, pos)
                out[:, start:stop] = pos
    return outs
