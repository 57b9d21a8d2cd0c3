"""``ops.nearest_point`` against a float64 NumPy brute force: the same indices (lowest among ties) and the
same squared distances bit for bit, including near-ties that the expanded score cannot rank."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch

from pcfgrasp.ops import nearest_point, pairwise_sqdist

knn_module = importlib.import_module("pcfgrasp.ops.knn")  # the module (``pcfgrasp.ops.knn`` is the function)


def _brute(q: torch.Tensor, p: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    d2 = pairwise_sqdist(q, p).numpy()  # computed directly, in the input dtype
    return d2.min(axis=-1), d2.argmin(axis=-1)  # numpy: the first index among equal values


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(("batch", "m", "n"), [(1, 1, 1), (2, 37, 5), (3, 300, 4000)])
def test_matches_brute_force(dtype: torch.dtype, batch: int, m: int, n: int) -> None:
    g = torch.Generator().manual_seed(m + n)
    q = ((torch.rand(batch, m, 3, generator=g) - 0.5) * 0.3).to(dtype)
    p = ((torch.rand(batch, n, 3, generator=g) - 0.5) * 0.3 + 0.05).to(dtype)
    d, i = nearest_point(q, p)
    ref_d, ref_i = _brute(q, p)
    assert d.dtype == dtype and i.dtype == torch.long and d.shape == i.shape == (batch, m)
    np.testing.assert_array_equal(i.numpy(), ref_i)
    np.testing.assert_array_equal(d.numpy(), ref_d)


def test_duplicates_exact_hits_and_near_ties_take_the_lowest_index() -> None:
    g = torch.Generator().manual_seed(0)
    p = (torch.rand(2, 500, 3, generator=g) - 0.5) * 0.2
    p[:, 300] = p[:, 40]  # an exact duplicate: the lower index wins
    p[:, 301] = p[:, 41] + 1e-7  # closer than the expanded score can resolve
    q = (torch.rand(2, 200, 3, generator=g) - 0.5) * 0.2
    q[:, :10] = p[:, 40:50]  # queries on points (distance exactly 0)
    q[:, 10] = p[:, 41] + 5e-8
    d, i = nearest_point(q, p)
    ref_d, ref_i = _brute(q, p)
    np.testing.assert_array_equal(i.numpy(), ref_i)
    np.testing.assert_array_equal(d.numpy(), ref_d)
    assert (i[:, 0] == 40).all() and (d[:, :10] == 0).all()


def test_far_padding_points_and_a_far_query_cloud() -> None:
    """Points moved 1e6 m away (label padding) never win, and coordinates far from the origin work."""
    g = torch.Generator().manual_seed(1)
    p = (torch.rand(1, 800, 3, generator=g) - 0.5) * 0.2 + 3.0
    p[:, 500:] = 1.0e6
    q = (torch.rand(1, 400, 3, generator=g) - 0.5) * 0.2 + 3.0
    d, i = nearest_point(q, p)
    ref_d, ref_i = _brute(q, p)
    np.testing.assert_array_equal(i.numpy(), ref_i)
    np.testing.assert_array_equal(d.numpy(), ref_d)
    assert (i < 500).all()


def test_ambiguous_rows_go_to_brute_force_and_block_size_does_not_matter(monkeypatch) -> None:
    g = torch.Generator().manual_seed(2)
    q = (torch.rand(2, 333, 3, generator=g) - 0.5) * 0.3
    p = (torch.rand(2, 1000, 3, generator=g) - 0.5) * 0.3
    ref = nearest_point(q, p)
    monkeypatch.setattr(knn_module, "_EXPANSION_ERROR", 1.0e12)  # every row unsure: all brute force
    every = nearest_point(q, p)
    monkeypatch.setattr(knn_module, "_EXPANSION_ERROR", 24.0)
    monkeypatch.setattr(knn_module, "_CPU_BLOCK", 1000)  # one query row per block
    small = nearest_point(q, p)
    for got in (every, small):
        assert torch.equal(got[0], ref[0]) and torch.equal(got[1], ref[1])


def test_reduced_matmul_precision_falls_back_to_brute_force() -> None:
    g = torch.Generator().manual_seed(3)
    q = (torch.rand(1, 100, 3, generator=g) - 0.5) * 0.3
    p = (torch.rand(1, 700, 3, generator=g) - 0.5) * 0.3
    before = torch.get_float32_matmul_precision()
    try:
        torch.set_float32_matmul_precision("medium")
        d, i = nearest_point(q, p)
    finally:
        torch.set_float32_matmul_precision(before)
    ref_d, ref_i = _brute(q, p)
    np.testing.assert_array_equal(i.numpy(), ref_i)
    np.testing.assert_array_equal(d.numpy(), ref_d)


def test_empty_queries_and_validation() -> None:
    d, i = nearest_point(torch.zeros(2, 0, 3), torch.zeros(2, 5, 3))
    assert d.shape == i.shape == (2, 0)
    with pytest.raises(ValueError, match=r"^points"):
        nearest_point(torch.zeros(1, 4, 3), torch.zeros(1, 0, 3))
    with pytest.raises(ValueError, match=r"^query"):
        nearest_point(torch.zeros(1, 4, 2), torch.zeros(1, 5, 3))
    with pytest.raises(ValueError, match=r"^points"):
        nearest_point(torch.zeros(1, 4, 3), torch.zeros(1, 5, 3, dtype=torch.float64))


def test_many_exact_duplicates_give_the_first_copy() -> None:
    """Label contacts shared by several grasps: every copy ties, the first (lowest index) is the answer."""
    g = torch.Generator().manual_seed(4)
    base = (torch.rand(2, 300, 3, generator=g) - 0.5) * 0.2
    p = torch.cat([base, base, base], dim=1)[:, torch.randperm(900, generator=g)]
    q = (torch.rand(2, 500, 3, generator=g) - 0.5) * 0.2
    q[:, :50] = p[:, 100:150]
    d, i = nearest_point(q, p)
    ref_d, ref_i = _brute(q, p)
    np.testing.assert_array_equal(i.numpy(), ref_i)
    np.testing.assert_array_equal(d.numpy(), ref_d)


def test_later_duplicates_against_pairwise_equality() -> None:
    g = torch.Generator().manual_seed(5)
    p = torch.randint(0, 4, (3, 60, 3), generator=g).float()  # a coarse grid: many equal points
    p[0, 7] = torch.tensor([-0.0, 0.0, 0.0])  # -0.0 == 0.0: the same distances to every query
    got = knn_module._later_duplicates(p)
    equal = (p[:, :, None, :] == p[:, None, :, :]).all(-1)  # (B, N, N)
    earlier = torch.tril(torch.ones(60, 60, dtype=torch.bool), diagonal=-1)  # i < j
    assert torch.equal(got, (equal & earlier).any(-1))
