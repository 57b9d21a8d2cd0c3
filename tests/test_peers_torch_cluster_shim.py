"""The torch_cluster stand-in against brute-force NumPy references (needs neither torch_cluster nor cgn)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch

from pcfgrasp.peers import torch_cluster_shim as tc

# -------------------------------------------------------------------------------------- references


def _sqdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, N) squared distances in the inputs' dtype, ((dx*dx + dy*dy) + dz*dz) as the kernels do."""
    d = a[:, None, :] - b[None, :, :]
    return (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]


def _fps_ref(x: np.ndarray, k: int, start: int) -> list[int]:
    """Iterative farthest point sampling from ``start``; the first maximal distance wins."""
    out = [start]
    dist = _sqdist(x[start : start + 1], x)[0]
    for _ in range(k - 1):
        j = int(np.argmax(dist))
        out.append(j)
        dist = np.minimum(dist, _sqdist(x[j : j + 1], x)[0])
    return out


def _radius_ref(x: np.ndarray, y: np.ndarray, r: float, kmax: int) -> list[tuple[int, int]]:
    r2 = np.float32(r * r) if x.dtype == np.float32 else r * r
    d2 = _sqdist(y, x)
    pairs = []
    for i in range(len(y)):
        hits = np.flatnonzero(d2[i] < r2)[:kmax]
        pairs += [(i, int(j)) for j in hits]
    return pairs


def _knn_ref(x: np.ndarray, y: np.ndarray, k: int) -> list[tuple[int, int]]:
    d2 = _sqdist(y, x)
    return [(i, int(j)) for i in range(len(y)) for j in np.argsort(d2[i], kind="stable")[: min(k, len(x))]]


def _pairs(e: torch.Tensor) -> list[tuple[int, int]]:
    assert e.dtype == torch.long and e.dim() == 2 and e.shape[0] == 2
    return [(int(a), int(b)) for a, b in e.t().tolist()]


def _cloud(n: int, seed: int, dtype: np.dtype = np.float32) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3)).astype(dtype)


# ------------------------------------------------------------------------------------------------ fps


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_fps_matches_brute_force_per_example(dtype) -> None:
    sizes = (37, 80, 5)
    clouds = [_cloud(n, 10 + i, dtype) for i, n in enumerate(sizes)]
    x = torch.from_numpy(np.concatenate(clouds))
    batch = torch.repeat_interleave(torch.arange(3), torch.tensor(sizes))
    ratio = 0.3
    got = tc.fps(x, batch, ratio, random_start=False)
    want, offset = [], 0
    for c in clouds:
        k = math.ceil(np.float32(len(c)) * np.float32(ratio))  # torch_cluster's float32 product
        want += [offset + j for j in _fps_ref(c, k, 0)]
        offset += len(c)
    assert got.dtype == torch.long and got.tolist() == want
    # ptr instead of batch, and one example without a batch vector
    assert tc.fps(x, ptr=[0, 37, 117, 122], ratio=ratio, random_start=False).tolist() == want
    one = tc.fps(torch.from_numpy(clouds[1]), None, 0.25, random_start=False)
    assert one.tolist() == _fps_ref(clouds[1], 20, 0)


def test_fps_random_start_uses_torch_generator() -> None:
    c = _cloud(64, 3)
    x = torch.from_numpy(c)
    torch.manual_seed(7)
    a = tc.fps(x, None, 0.25, random_start=True)
    torch.manual_seed(7)
    b = tc.fps(x, None, 0.25, random_start=True)
    assert a.tolist() == b.tolist()
    torch.manual_seed(7)
    start = int(torch.randint(64, (1,)))
    assert a.tolist() == _fps_ref(c, 16, start)


def test_fps_ratio_one_is_a_permutation() -> None:
    idx = tc.fps(torch.from_numpy(_cloud(25, 1)), ratio=1.0, random_start=False)
    assert sorted(idx.tolist()) == list(range(25))


# --------------------------------------------------------------------------------------------- radius


@pytest.mark.parametrize("kmax", [1, 4, 1000])
def test_radius_matches_brute_force(kmax) -> None:
    x = _cloud(120, 4)
    y = np.concatenate([x[:10], _cloud(15, 5)])  # queries on points (distance 0) and elsewhere
    got = tc.radius(torch.from_numpy(x), torch.from_numpy(y), 0.2, max_num_neighbors=kmax)
    assert _pairs(got) == _radius_ref(x, y, 0.2, kmax)


def test_radius_with_batches_stays_in_each_example() -> None:
    x0, x1 = _cloud(50, 6), _cloud(30, 7) + np.float32(0.05)
    y0, y1 = _cloud(8, 8), _cloud(6, 9)
    x = torch.from_numpy(np.concatenate([x0, x1]))
    y = torch.from_numpy(np.concatenate([y0, y1]))
    bx = torch.tensor([0] * 50 + [1] * 30)
    by = torch.tensor([0] * 8 + [1] * 6)
    got = _pairs(tc.radius(x, y, 0.3, bx, by, max_num_neighbors=7))
    want = _radius_ref(x0, y0, 0.3, 7) + [(i + 8, j + 50) for i, j in _radius_ref(x1, y1, 0.3, 7)]
    assert got == want


def test_radius_boundary_is_strict_and_empty_balls_give_nothing() -> None:
    x = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [2.0, 0.0, 0.0]])
    y = torch.tensor([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    # the point at exactly r = 0.5 is not inside; the far query has no neighbour at all
    assert _pairs(tc.radius(x, y, 0.5)) == [(0, 0)]
    assert tc.radius(x, y[1:], 0.5).shape == (2, 0)


# ------------------------------------------------------------------------------------------------ knn


def test_knn_matches_brute_force_nearest_first() -> None:
    x, y = _cloud(90, 11), _cloud(12, 12)
    got = tc.knn(torch.from_numpy(x), torch.from_numpy(y), 3)
    assert _pairs(got) == _knn_ref(x, y, 3)


def test_knn_with_an_example_smaller_than_k() -> None:
    x0, x1 = _cloud(20, 13), _cloud(2, 14)
    y0, y1 = _cloud(4, 15), _cloud(3, 16)
    x = torch.from_numpy(np.concatenate([x0, x1]))
    y = torch.from_numpy(np.concatenate([y0, y1]))
    got = _pairs(tc.knn(x, y, 3, torch.tensor([0] * 20 + [1] * 2), torch.tensor([0] * 4 + [1] * 3)))
    want = _knn_ref(x0, y0, 3) + [(i + 4, j + 20) for i, j in _knn_ref(x1, y1, 3)]
    assert got == want


# ---------------------------------------------------------------------------------- interface, errors


def test_signature_details_torch_geometric_relies_on() -> None:
    # torch_geometric.typing: WITH_TORCH_CLUSTER_BATCH_SIZE = 'batch_size' in torch_cluster.knn.__doc__
    assert "batch_size" in (tc.knn.__doc__ or "")
    for name in ("knn_graph", "radius_graph", "nearest", "graclus_cluster", "grid_cluster", "random_walk"):
        with pytest.raises(NotImplementedError, match=f"torch_cluster.{name}: not provided"):
            getattr(tc, name)(torch.zeros(1, 3))
    with pytest.raises(AttributeError, match=r"only fps, radius, knn"):
        tc.spline_basis  # noqa: B018


def test_errors_name_the_argument() -> None:
    x = torch.zeros(4, 3)
    with pytest.raises(ValueError, match=r"^x: expected shape"):
        tc.radius(torch.zeros(4, 2), x, 0.1)
    with pytest.raises(ValueError, match=r"^y: expected dtype"):
        tc.knn(x, x.double(), 1)
    with pytest.raises(ValueError, match=r"^ratio"):
        tc.fps(x, ratio=0.0)
    with pytest.raises(ValueError, match=r"^r: expected a positive radius"):
        tc.radius(x, x, -1.0)
    with pytest.raises(ValueError, match=r"^batch_x: expected non-negative example ids sorted"):
        tc.radius(x, x, 0.1, torch.tensor([1, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"^cosine"):
        tc.knn(x, x, 1, cosine=True)
    with pytest.raises(ValueError, match=r"^max_num_neighbors"):
        tc.radius(x, x, 0.1, max_num_neighbors=0)


def test_install_registers_the_stand_in_only_without_the_real_package() -> None:
    current = sys.modules.get("torch_cluster")
    if current is not None and not tc.is_shim(current):
        pytest.skip("a real torch_cluster is imported")
    import importlib.util

    if current is None and importlib.util.find_spec("torch_cluster") is not None:
        pytest.skip("a real torch_cluster is installed")
    sys.modules.pop("torch_cluster", None)
    try:
        mod = tc.install()
        assert tc.is_shim(mod) and sys.modules["torch_cluster"] is mod
        assert tc.install() is mod  # idempotent
        import torch_cluster  # the name now resolves to the stand-in

        assert torch_cluster.fps is tc.fps
    finally:
        if current is None:
            sys.modules.pop("torch_cluster", None)
        else:
            sys.modules["torch_cluster"] = current
