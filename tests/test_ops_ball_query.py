"""ball_query / ball_query_multi against a brute-force NumPy ball query, plus edge cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pcfgrasp.ops import ball_query, ball_query_multi

PCF_RADII = [0.04, 0.08, 0.16]
PCF_NSAMPLES = [64, 64, 128]


def ref_ball_query(centers: np.ndarray, points: np.ndarray, radius: float, nsample: int) -> np.ndarray:
    """Per centre: indices j (ascending) with squared distance < radius**2 (in the input dtype), the first
    nsample of them, padded with the first; no hit -> the nearest point (lowest index on ties)."""
    batch, m, _ = centers.shape
    out = np.zeros((batch, m, nsample), dtype=np.int64)
    r2 = np.asarray(radius * radius, dtype=points.dtype)
    for b in range(batch):
        p = points[b]
        for i in range(m):
            c = centers[b, i]
            d2 = (p[:, 0] - c[0]) * (p[:, 0] - c[0]) + (p[:, 1] - c[1]) * (p[:, 1] - c[1])
            d2 = d2 + (p[:, 2] - c[2]) * (p[:, 2] - c[2])
            hits = np.flatnonzero(d2 < r2)[:nsample].tolist()
            if not hits:
                hits = [int(np.argmin(d2))]
            out[b, i] = hits + [hits[0]] * (nsample - len(hits))
    return out


def _object_cloud(rng: np.random.Generator, num: int) -> np.ndarray:
    """Points on the surface of a 0.2 x 0.12 x 0.16 m box: object scale, as in the PCF-Layer."""
    dims = np.array([0.2, 0.12, 0.16])
    pts = rng.random((num, 3)) * dims
    face = rng.integers(0, 6, num)
    axis = face % 3
    pts[np.arange(num), axis] = np.where(face < 3, 0.0, dims[axis])
    return pts


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(("batch", "m", "num"), [(1, 1, 1), (2, 17, 50), (3, 40, 300), (2, 400, 350)])
def test_matches_bruteforce(dtype: torch.dtype, batch: int, m: int, num: int) -> None:
    rng = np.random.default_rng(batch * 1000 + num)
    points = torch.from_numpy(rng.random((batch, num, 3))).to(dtype)
    centers = torch.from_numpy(rng.random((batch, m, 3))).to(dtype)
    for radius, nsample in [(0.05, 4), (0.2, 16), (0.6, num + 5)]:
        got = ball_query(centers, points, radius, nsample)
        assert got.dtype == torch.int64 and got.shape == (batch, m, nsample)
        want = ref_ball_query(centers.numpy(), points.numpy(), radius, nsample)
        np.testing.assert_array_equal(got.numpy(), want)


def test_pcf_layer_configuration_matches_bruteforce() -> None:
    """1024 original points querying the 2048 concatenated points at the PCF radii."""
    rng = np.random.default_rng(1)
    points = torch.from_numpy(_object_cloud(rng, 2048).astype(np.float32))[None]
    centers = points[:, :1024]
    got = ball_query_multi(centers, points, PCF_RADII, PCF_NSAMPLES)
    assert [g.shape for g in got] == [(1, 1024, k) for k in PCF_NSAMPLES]
    for g, r, k in zip(got, PCF_RADII, PCF_NSAMPLES, strict=True):
        np.testing.assert_array_equal(g.numpy(), ref_ball_query(centers.numpy(), points.numpy(), r, k))


def test_prefix_search_shrinks_grows_and_falls_back_like_bruteforce(monkeypatch) -> None:
    """Blocks of centres whose balls fill within a short prefix of the points, then ones that need all of
    them (sparse balls, too few hits): the CPU prefix search adapts and gives the brute-force result."""
    import importlib

    bq = importlib.import_module("pcfgrasp.ops.ball_query")
    calls = {"prefix": 0}
    real = torch.searchsorted

    def counting(sorted_seq, values, **kw):
        calls["prefix"] += int(sorted_seq.shape[-1] < 3000)
        return real(sorted_seq, values, **kw)

    monkeypatch.setattr(bq.torch, "searchsorted", counting)
    rng = np.random.default_rng(7)
    dense = rng.random((1, 1500, 3)) * 0.05  # a 5 cm cluster first: balls fill early
    sparse = rng.random((1, 1500, 3)) * 1.0 + 1.0  # then points 1-2 m away
    points = torch.from_numpy(np.concatenate([dense, sparse], axis=1).astype(np.float32))
    centers = torch.cat([points[:, :600], points[:, 1500:2100], points[:, 100:400]], dim=1)
    radii, nsamples = [0.02, 0.08, 0.3], [16, 32, 64]
    got = ball_query_multi(centers, points, radii, nsamples)
    for g, r, k in zip(got, radii, nsamples, strict=True):
        np.testing.assert_array_equal(g.numpy(), ref_ball_query(centers.numpy(), points.numpy(), r, k))
    assert calls["prefix"] > 0  # the prefix path ran


def test_multi_equals_single_radius_calls() -> None:
    rng = np.random.default_rng(2)
    points = torch.from_numpy(rng.random((2, 500, 3)).astype(np.float32))
    centers = points[:, ::3]
    radii, ns = [0.3, 0.05, 0.15], [7, 33, 1]  # any order
    multi = ball_query_multi(centers, points, radii, ns)
    for got, r, k in zip(multi, radii, ns, strict=True):
        torch.testing.assert_close(got, ball_query(centers, points, r, k), rtol=0, atol=0)


def test_centre_in_the_set_finds_itself() -> None:
    rng = np.random.default_rng(3)
    points = torch.from_numpy(rng.random((2, 200, 3)))
    sel = torch.tensor([0, 5, 77, 199])
    centers = points[:, sel]
    # radius below the closest pair distance: the only hit is the centre itself
    d = torch.cdist(points, points) + torch.eye(200, dtype=points.dtype) * 10
    tiny = float(d.min()) * 0.5
    got = ball_query(centers, points, tiny, 3)
    assert (got == sel.view(1, -1, 1)).all()
    # with room for every hit, the centre is among them
    got = ball_query(centers, points, 0.2, 200)
    for b in range(2):
        for i, s in enumerate(sel.tolist()):
            assert s in got[b, i].tolist()


def test_empty_neighbourhood_gets_the_nearest_point() -> None:
    points = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0]]])
    centers = torch.tensor([[[5.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.1, 0.0, 0.0], [-9.0, -9.0, -9.0]]])
    got = ball_query(centers, points, 0.5, 4)
    assert got[0, 0].tolist() == [1, 1, 1, 1]  # nearest (tie between 1 and 3 -> lowest index)
    assert got[0, 1].tolist() == [2, 2, 2, 2]
    assert got[0, 2].tolist() == [0, 0, 0, 0]  # a real hit, padded with itself
    assert got[0, 3].tolist() == [0, 0, 0, 0]
    # the same rule per radius in the multi-radius query
    multi = ball_query_multi(centers, points, [0.5, 4.5], [2, 3])
    assert multi[0][0, 0].tolist() == [1, 1]
    assert multi[1][0, 0].tolist() == [1, 3, 1]


def test_radius_is_strict_on_squared_distance() -> None:
    # 0.5 and 0.25 are exact in binary: the point at distance exactly 0.5 is outside the 0.5 ball
    points = torch.tensor([[[0.5, 0.0, 0.0], [0.0, 0.4999, 0.0], [0.0, 0.0, -0.5]]])
    centers = torch.zeros(1, 1, 3)
    assert ball_query(centers, points, 0.5, 3)[0, 0].tolist() == [1, 1, 1]
    assert ball_query(centers, points, 0.50001, 3)[0, 0].tolist() == [0, 1, 2]


def test_duplicate_points_are_listed_in_index_order() -> None:
    p = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    got = ball_query(p[:, :1], p, 0.1, 5)
    assert got[0, 0].tolist() == [0, 2, 3, 0, 0]


def test_large_counts_use_wider_running_counts() -> None:
    """nsample (or N) beyond the int16 range switches the running counts to int32."""
    rng = np.random.default_rng(5)
    points = torch.from_numpy(rng.random((1, 50, 3)))
    centers = points[:, :3]
    got = ball_query(centers, points, 0.5, 40000)
    np.testing.assert_array_equal(got.numpy(), ref_ball_query(centers.numpy(), points.numpy(), 0.5, 40000))


def test_empty_centre_set() -> None:
    got = ball_query_multi(torch.zeros(2, 0, 3), torch.rand(2, 10, 3), [0.1, 0.2], [4, 8])
    assert [g.shape for g in got] == [(2, 0, 4), (2, 0, 8)]


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda c, p: ball_query(c, p, 0.0, 4), "radius"),
        (lambda c, p: ball_query(c, p, float("nan"), 4), "radius"),
        (lambda c, p: ball_query(c, p, "0.1", 4), "radius"),
        (lambda c, p: ball_query(c, p, 0.1, 0), "nsample"),
        (lambda c, p: ball_query(c, p, 0.1, 2.0), "nsample"),
        (lambda c, p: ball_query(c[0], p, 0.1, 4), "centers"),
        (lambda c, p: ball_query(c, p[:, :0], 0.1, 4), "points"),
        (lambda c, p: ball_query(c, p[:1], 0.1, 4), "points"),
        (lambda c, p: ball_query(c, p.double(), 0.1, 4), "points"),
        (lambda c, p: ball_query(c.half(), p.half(), 0.1, 4), "centers"),
        (lambda c, p: ball_query_multi(c, p, [0.1, 0.2], [4]), "nsamples"),
        (lambda c, p: ball_query_multi(c, p, [], []), "radii"),
        (lambda c, p: ball_query_multi(c, p, 0.1, [4]), "radii"),
        (lambda c, p: ball_query_multi(c, p, [0.1, -1.0], [4, 4]), r"radii\[1\]"),
        (lambda c, p: ball_query_multi(c, p, [0.1], [0]), r"nsamples\[0\]"),
    ],
)
def test_validation(call, name: str) -> None:
    c = torch.rand(2, 5, 3)
    p = torch.rand(2, 20, 3)
    with pytest.raises(ValueError, match=f"^{name}"):
        call(c, p)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:
    rng = np.random.default_rng(4)
    points = torch.from_numpy(_object_cloud(rng, 2048).astype(np.float32))[None].repeat(2, 1, 1)
    centers = points[:, :1024].clone()
    centers[1, :10] += 5.0  # some empty neighbourhoods
    cpu = ball_query_multi(centers, points, PCF_RADII, PCF_NSAMPLES)
    gpu = ball_query_multi(centers.cuda(), points.cuda(), PCF_RADII, PCF_NSAMPLES)
    for a, b in zip(cpu, gpu, strict=True):
        assert b.device.type == "cuda"
        torch.testing.assert_close(a, b.cpu(), rtol=0, atol=0)
