from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from _helpers import TINY_COMPLETION, TINY_POINTS, tiny_data
from pcfgrasp.training.augment import (
    augment_sample,
    center_sample,
    dropout_points,
    jitter_points,
    rotate_about_camera_axis,
    rotation_z,
)
from pcfgrasp.training.config import AugmentConfig
from pcfgrasp.training.dataset import (
    ShardBatchSampler,
    TrainingSamples,
    ViewDataset,
    collate_views,
    find_shards,
)
from pcfgrasp.training.metrics import label_grasp_poses


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_data(tmp_path_factory.mktemp("views") / "data", train=3, val=1, views=4)


def test_rotation_turns_points_and_labels_together(data) -> None:
    s = ViewDataset(data, "train")[5]
    angle = 0.3
    r = rotate_about_camera_axis(s, angle)
    rot = rotation_z(angle)
    np.testing.assert_allclose(r["points"], s["points"] @ rot.T, atol=1e-6)
    np.testing.assert_allclose(r["completion"], s["completion"] @ rot.T, atol=1e-6)
    assert r["points"].dtype == np.float32 and np.allclose(r["points"][:, 2], s["points"][:, 2], atol=1e-6)
    # The label grasps move rigidly with the view: T' = [Rz 0; 0 1] T.
    before = label_grasp_poses(
        torch.from_numpy(s["contact_points"]).double(), torch.from_numpy(s["approach"]).double()
    )
    after = label_grasp_poses(
        torch.from_numpy(r["contact_points"]).double(), torch.from_numpy(r["approach"]).double()
    )
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.from_numpy(rot)
    torch.testing.assert_close(after, T @ before, atol=1e-5, rtol=0)
    np.testing.assert_allclose(r["baseline"], s["baseline"] @ rot.T, atol=1e-6)
    np.testing.assert_array_equal(r["width"], s["width"])


def test_jitter_dropout_and_centring() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(1024, 3)).astype(np.float32)
    j = jitter_points(pts, rng, 0.001, 0.0015)
    assert j.shape == pts.shape and j.dtype == np.float32
    assert 0 < np.abs(j - pts).max() <= 0.0015 + 1e-6
    d = dropout_points(pts, rng, 0.25)
    assert d.shape == pts.shape
    rows = {tuple(p) for p in pts}
    assert all(tuple(p) in rows for p in d)  # only duplicates of existing points
    assert len({tuple(p) for p in d}) == 1024 - 256
    assert dropout_points(pts[:2], rng, 0.99).shape == (2, 3)  # never drops every point
    s = {"points": pts, "completion": pts[:10] * 2, "contact_points": pts[:6].reshape(3, 2, 3)}
    c = center_sample(s)
    np.testing.assert_allclose(c["points"].mean(0), 0, atol=1e-6)
    np.testing.assert_allclose(c["completion"], s["completion"] - c["mean"], atol=1e-6)
    np.testing.assert_allclose(c["contact_points"], s["contact_points"] - c["mean"], atol=1e-6)


def test_augment_sample_is_seeded_and_keeps_the_target(data) -> None:
    s = ViewDataset(data, "train")[0]
    cfg = AugmentConfig(rotation_deg=20.0, jitter_sigma=0.002, dropout_prob=1.0, dropout_max=0.3)
    a = augment_sample(s, cfg, np.random.default_rng(7))
    b = augment_sample(s, cfg, np.random.default_rng(7))
    for k in ("points", "completion", "contact_points", "approach"):
        np.testing.assert_array_equal(a[k], b[k])
    assert a["points"].shape == s["points"].shape
    # The completion target and the contacts are only rotated (no jitter): distances are preserved.
    dc = np.linalg.norm(a["completion"][:, None] - a["contact_points"].reshape(1, -1, 3), axis=-1)
    ds = np.linalg.norm(s["completion"][:, None] - s["contact_points"].reshape(1, -1, 3), axis=-1)
    np.testing.assert_allclose(dc, ds, atol=1e-5)
    off = augment_sample(s, AugmentConfig(enabled=False), np.random.default_rng(0))
    np.testing.assert_array_equal(off["points"], s["points"])


def test_dataset_folders_and_samples(data, tmp_path) -> None:
    train, val = ViewDataset(data, "train"), ViewDataset(data, "val")
    assert len(train) == 12 and len(val) == 4 and train.shard_sizes == (4, 4, 4)
    assert ViewDataset(data / "val").shards == val.shards  # a folder of shards directly
    assert train.locate(9) == (2, 1)
    with pytest.raises(IndexError):
        train[12]
    with pytest.raises(FileNotFoundError, match="root"):
        find_shards(tmp_path / "missing", "train")
    with pytest.raises(ValueError, match="no shard files"):
        find_shards(tmp_path, "train")
    samples = TrainingSamples(train, AugmentConfig(), seed=3)
    x, y, z = samples[(0, 5)], samples[(0, 5)], samples[(1, 5)]
    np.testing.assert_array_equal(x["points"], y["points"])
    assert not np.array_equal(x["points"], z["points"])  # another epoch, another augmentation
    plain = TrainingSamples(val, None)[(4, 2)]
    raw = val[2]
    np.testing.assert_allclose(plain["points"] + plain["mean"], raw["points"], atol=1e-6)
    np.testing.assert_allclose(plain["points"].mean(0), 0, atol=1e-6)


def _collect(sampler: ShardBatchSampler) -> list[list[int]]:
    return [[i for _, i in b] for b in sampler]


def test_batch_sampler_order_ranks_and_resume() -> None:
    sizes = [5, 7, 3, 6]
    n = sum(sizes)
    one = ShardBatchSampler(sizes, 4, epoch=2, seed=1)
    batches = _collect(one)
    assert len(batches) == len(one) == math.ceil(n / 4) and all(len(b) == 4 for b in batches)
    flat = [i for b in batches for i in b]
    assert set(flat) == set(range(n))
    assert _collect(ShardBatchSampler(sizes, 4, epoch=2, seed=1)) == batches  # deterministic
    assert _collect(ShardBatchSampler(sizes, 4, epoch=3, seed=1)) != batches
    # Resuming inside the epoch continues with exactly the remaining batches.
    assert _collect(ShardBatchSampler(sizes, 4, epoch=2, seed=1, start_batch=2)) == batches[2:]
    assert len(ShardBatchSampler(sizes, 4, epoch=2, seed=1, start_batch=2)) == len(batches) - 2
    # group=1: views of one shard are consecutive.
    order = ShardBatchSampler(sizes, 4, seed=0, group=1).global_order()
    starts = np.cumsum([0, *sizes])
    shard_of = np.searchsorted(starts, order, side="right") - 1
    assert (np.diff(shard_of) != 0).sum() == len(sizes) - 1
    # Two ranks: equal batch counts, disjoint apart from wrap-around padding, everything covered.
    r0 = _collect(ShardBatchSampler(sizes, 4, epoch=2, seed=1, rank=0, world_size=2))
    r1 = _collect(ShardBatchSampler(sizes, 4, epoch=2, seed=1, rank=1, world_size=2))
    assert len(r0) == len(r1) == math.ceil(n / 8)
    f0, f1 = [i for b in r0 for i in b], [i for b in r1 for i in b]
    assert set(f0) | set(f1) == set(range(n)) and len(f0) + len(f1) - n == len(r0) * 8 - n
    # Validation: file order, no padding, every view exactly once over the ranks.
    v = [ShardBatchSampler(sizes, 4, shuffle=False, pad=False, rank=r, world_size=2) for r in range(2)]
    got = sorted(i for s in v for b in _collect(s) for i in b)
    assert got == list(range(n))
    assert len(_collect(ShardBatchSampler(sizes, 4, shuffle=False, pad=False, max_batches=2))) == 2
    with pytest.raises(ValueError, match="rank"):
        ShardBatchSampler(sizes, 4, rank=2, world_size=2)
    with pytest.raises(ValueError, match="batch_size"):
        ShardBatchSampler(sizes, 0)


def test_validation_subset_spreads_over_every_shard() -> None:
    sizes = [48] * 10 + [30]  # eleven objects, one file each
    n = sum(sizes)
    starts = np.cumsum([0, *sizes])
    first = ShardBatchSampler(sizes, 8, shuffle=False, pad=False, max_batches=5)
    head = [i for b in _collect(first) for i in b]
    assert head == list(range(40))  # without spread: the first shard only
    for world in (1, 2):
        got = []
        for r in range(world):
            s = ShardBatchSampler(sizes, 8, shuffle=False, pad=False, max_batches=5, spread=True, rank=r,
                                  world_size=world)
            batches = _collect(s)
            assert len(batches) == len(s) == 5 and all(len(b) == 8 for b in batches)
            got += [i for b in batches for i in b]
        k = 40 * world
        assert sorted(got) == sorted(set(got)) and len(got) == k  # distinct views
        per_shard = np.bincount(np.searchsorted(starts, got, side="right") - 1, minlength=len(sizes))
        expected = np.array(sizes) * k / n
        assert np.all(np.abs(per_shard - expected) <= 1)  # every shard in proportion
    # a limit beyond the split: every view once, as without spread
    s = ShardBatchSampler(sizes, 8, shuffle=False, pad=False, max_batches=1000, spread=True)
    assert sorted(i for b in _collect(s) for i in b) == list(range(n))


def test_collate_and_worker_independence(data) -> None:
    train = ViewDataset(data, "train")
    samples = TrainingSamples(train, AugmentConfig(), seed=0)
    items = [samples[(0, i)] for i in (0, 1, 2)]
    items[1] = dict(
        items[1], contact_points=items[1]["contact_points"][:5], approach=items[1]["approach"][:5]
    )
    batch = collate_views(items)
    assert batch.points.shape == (3, TINY_POINTS, 3) and batch.contact_pairs.shape[1] == 32
    assert batch.valid.sum(1).tolist() == [32, 5, 32] and batch.index.tolist() == [0, 1, 2]
    assert batch.mean.dtype == torch.float64 and len(batch) == 3

    def run(workers: int) -> list[torch.Tensor]:
        sampler = ShardBatchSampler(train.shard_sizes, 4, epoch=1, seed=0)
        loader = torch.utils.data.DataLoader(
            samples, batch_sampler=sampler, num_workers=workers, collate_fn=collate_views
        )
        return [b.points for b in loader]

    for a, b in zip(run(0), run(2), strict=True):  # the augmentation does not depend on the worker
        assert torch.equal(a, b)


def test_synthetic_dataset_is_consistent(tmp_path) -> None:
    root = tiny_data(tmp_path / "data", train=2, val=1, views=2)
    assert (root / "manifest.json").is_file()
    ds = ViewDataset(root, "train")
    assert len(ds) == 4 and len(ds.shards) == 2
    s = ds[3]
    assert s["points"].shape == (TINY_POINTS, 3) and s["completion"].shape == (TINY_COMPLETION, 3)
    # Grasp contacts lie on the object surface: each is near a completion sample of the same view.
    cp = s["contact_points"].reshape(-1, 3)
    d = np.linalg.norm(cp[:, None] - s["completion"][None], axis=-1).min(axis=1)
    assert d.max() < 0.02
    np.testing.assert_allclose(
        np.linalg.norm(s["contact_points"][:, 1] - s["contact_points"][:, 0], axis=1), s["width"], atol=1e-5
    )
    assert np.abs((s["approach"] * s["baseline"]).sum(-1)).max() < 1e-5
