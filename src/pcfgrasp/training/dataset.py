"""Training data: view shards as a dataset, a shard-aware (distributed) batch order, batching.

- :class:`ViewDataset` ``(root, split)``: every view of ``root/split/*.h5`` (sorted; or of ``root/*.h5``
  when ``root`` holds shard files directly), read with :class:`pcfgrasp.data.shards.ShardReader`
  (camera frame, not centred). Each process keeps a few recently used shards in memory.
- :class:`TrainingSamples`: wraps a dataset for a data loader; keys are ``(epoch, index)`` so that the
  augmentation of a view depends only on ``(seed, epoch, index)``: the same whatever the worker, rank
  or resume point. It augments (training) and centres (:mod:`pcfgrasp.training.augment`).
- :class:`ShardBatchSampler`: the batch order. Training: shards are shuffled per epoch, then views
  are shuffled within groups of ``group`` consecutive shards (so that a worker process touches few
  shards at a time); the order is padded by wrapping around to full batches on every rank and dealt
  to the ranks like :class:`torch.utils.data.DistributedSampler` (rank ``r`` takes every
  ``world_size``-th view). ``start_batch`` skips the batches already trained on (exact resume).
  Validation: file order, no padding, every view exactly once over all ranks.
- :func:`collate_views` -> :class:`ViewBatch`: stacks centred samples and pads the label grasps.
- :func:`make_synthetic_dataset`: a small data set of boxes with exact antipodal grasps in the shard
  format, for tests, smoke runs and speed measurements (not a substitute for the generated data).
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import h5py
import numpy as np
import torch

from pcfgrasp.data.shards import ObjectContacts, ShardReader, write_shard
from pcfgrasp.data.table import table_free_grasps
from pcfgrasp.geometry import make_transform, random_rotation
from pcfgrasp.training.augment import augment_sample, center_sample
from pcfgrasp.training.config import AugmentConfig

__all__ = [
    "ShardBatchSampler",
    "TrainingSamples",
    "ViewBatch",
    "ViewDataset",
    "collate_views",
    "find_shards",
    "make_synthetic_dataset",
]

_SAMPLE_KEYS = ("points", "completion", "contact_points", "approach", "baseline", "width")


def find_shards(root: str | Path, split: str | None = None) -> list[Path]:
    """The shard files of a split: ``root/split/*.h5`` if that folder exists, else ``root/*.h5``; sorted.

    Raises:
        FileNotFoundError: ``root`` is not a directory.
        ValueError: no shard files there.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"root: no data directory at {root}")
    folder = root / split if split is not None and (root / split).is_dir() else root
    shards = sorted(p for p in folder.glob("*.h5") if p.is_file())
    if not shards:
        where = f"{root / split} or {root}" if split is not None else str(root)
        raise ValueError(f"root: no shard files (*.h5) in {where}")
    return shards


class ViewDataset(torch.utils.data.Dataset):
    """All views of a split's shards (see the module docstring).

    Args:
        root: the data directory (with ``train/``, ``val/``, ``test/``) or a folder of shards.
        split: ``"train"``, ``"val"``, ``"test"`` (a sub-folder of ``root``) or None.
        cache_shards: shards kept in memory per process.
        table_free: keep only the label grasps whose open hand and 10 cm approach stay above the
            scene's table (:func:`pcfgrasp.data.table.table_free_grasps`); the stored labels are verified
            on the free-floating object and include grasps through the table.

    ``dataset[i]`` is a dict of the view's camera-frame arrays (``points`` (N, 3), ``completion`` (Q, 3),
    ``contact_points`` (K, 2, 3), ``approach`` (K, 3), ``baseline`` (K, 3), ``width`` (K,), float32,
    metres) and ``index`` (int).
    """

    def __init__(
        self, root: str | Path, split: str | None = None, cache_shards: int = 8, table_free: bool = False
    ) -> None:
        if isinstance(cache_shards, bool) or not isinstance(cache_shards, int) or cache_shards < 1:
            raise ValueError(f"cache_shards: expected a positive integer, got {cache_shards!r}")
        if not isinstance(table_free, bool):
            raise ValueError(f"table_free: expected True or False, got {table_free!r}")
        self.table_free = table_free
        self._masks: dict[tuple[int, int, bytes], np.ndarray] = {}
        self.root = Path(root)
        self.split = split
        self.shards = find_shards(root, split)
        sizes = []
        for path in self.shards:
            try:
                with h5py.File(path, "r") as f:
                    sizes.append(int(f["views/points"].shape[0]))
            except (OSError, KeyError) as exc:
                raise ValueError(f"root: {path} is not a readable view shard ({exc})") from exc
        self.shard_sizes: tuple[int, ...] = tuple(sizes)
        self._starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        if self._starts[-1] == 0:
            raise ValueError(f"root: the shards in {self.shards[0].parent} hold no views")
        self._cache_size = cache_shards
        self._cache: OrderedDict[int, ShardReader] = OrderedDict()

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """``(shard number, view row in that shard)`` of view ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"index: {index} out of range for {len(self)} views")
        s = int(np.searchsorted(self._starts, index, side="right") - 1)
        return s, int(index - self._starts[s])

    def _reader(self, s: int) -> ShardReader:
        reader = self._cache.get(s)
        if reader is None:
            reader = ShardReader(self.shards[s])
            self._cache[s] = reader
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(s)
        return reader

    def __getitem__(self, index: int) -> dict:
        index = int(index)
        s, row = self.locate(index)
        reader = self._reader(s)
        view = reader.view(row)
        out = {k: view[k] for k in _SAMPLE_KEYS}
        if self.table_free:
            keep = self._table_mask(s, reader, row)
            for k in ("contact_points", "approach", "baseline", "width"):
                out[k] = out[k][keep]
        out["index"] = index
        return out

    def _table_mask(self, s: int, reader: ShardReader, row: int) -> np.ndarray:
        """(K,) table-free mask of the grasps of view ``row`` of shard ``s``, computed once per scene.

        The mask depends only on the object's contacts and its pose on the table, which every view of a
        scene shares, so it is computed in the object frame and cached by (shard, object, pose).
        """
        o = int(reader.views["object"][row])
        T_wo = np.asarray(reader.views["T_world_object"][row], dtype=np.float64)
        key = (s, o, T_wo.tobytes())
        mask = self._masks.get(key)
        if mask is None:
            c = reader.object_contacts(o)
            mask = self._masks[key] = table_free_grasps(c.points, c.approach, c.baseline, c.width, T_wo)
        return mask

    def __getstate__(self) -> dict:  # worker processes start with empty caches
        state = dict(self.__dict__)
        state["_cache"] = OrderedDict()
        state["_masks"] = {}
        return state


class TrainingSamples(torch.utils.data.Dataset):
    """Keys ``(epoch, index)`` -> augmented (optional), centred samples of a :class:`ViewDataset`.

    Args:
        dataset: the views.
        augment: the augmentation, or None (validation).
        seed: the run's seed; view ``index`` of epoch ``epoch`` is augmented with
            ``numpy.random.default_rng([seed, epoch, index])``.
    """

    def __init__(self, dataset: ViewDataset, augment: AugmentConfig | None = None, seed: int = 0) -> None:
        self.dataset = dataset
        self.augment = augment if augment is not None and augment.enabled else None
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int] | int) -> dict:
        epoch, index = key if isinstance(key, tuple) else (0, key)
        sample = self.dataset[int(index)]
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, int(epoch), int(index)])
            sample = augment_sample(sample, self.augment, rng)
        return center_sample(sample)


class ShardBatchSampler(torch.utils.data.Sampler):
    """Batches of ``(epoch, index)`` keys for one rank and one epoch (see the module docstring).

    Args:
        shard_sizes: views per shard, in shard order (:attr:`ViewDataset.shard_sizes`).
        batch_size: views per batch.
        epoch: the epoch (seeds the order and the augmentation keys).
        seed: the run's seed.
        shuffle: training order (True) or file order (False).
        group: shards whose views are shuffled together (training).
        rank: this process's rank.
        world_size: number of processes.
        pad: wrap around to full, equal batches on every rank (training); False gives each view once
            over all ranks and a possibly smaller last batch.
        start_batch: skip this many batches (resuming inside an epoch).
        max_batches: yield at most this many batches (counted from the first, before ``start_batch``).
        spread: with ``shuffle=False`` and ``max_batches``, take the ``max_batches * batch_size *
            world_size`` views evenly spread over the whole file order (every shard, so every object and
            category, in proportion), instead of the first ones (the first shards only: one file per
            object, in name order, so the first 320 views of data v2's val split were four categories).
    """

    def __init__(
        self,
        shard_sizes: Sequence[int],
        batch_size: int,
        *,
        epoch: int = 0,
        seed: int = 0,
        shuffle: bool = True,
        group: int = 4,
        rank: int = 0,
        world_size: int = 1,
        pad: bool = True,
        start_batch: int = 0,
        max_batches: int | None = None,
        spread: bool = False,
    ) -> None:
        sizes = [int(s) for s in shard_sizes]
        if not sizes or any(s < 0 for s in sizes) or sum(sizes) == 0:
            raise ValueError(
                f"shard_sizes: expected non-negative view counts with a positive sum, got {sizes}"
            )
        for name, v in (("batch_size", batch_size), ("group", group), ("world_size", world_size)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if isinstance(rank, bool) or not isinstance(rank, int) or not 0 <= rank < world_size:
            raise ValueError(f"rank: expected 0 <= rank < world_size ({world_size}), got {rank!r}")
        if isinstance(start_batch, bool) or not isinstance(start_batch, int) or start_batch < 0:
            raise ValueError(f"start_batch: expected a non-negative integer, got {start_batch!r}")
        if max_batches is not None and (
            isinstance(max_batches, bool) or not isinstance(max_batches, int) or max_batches < 1
        ):
            raise ValueError(f"max_batches: expected a positive integer or None, got {max_batches!r}")
        self.shard_sizes = sizes
        self.batch_size = batch_size
        self.epoch = int(epoch)
        self.seed = int(seed)
        self.shuffle = bool(shuffle)
        self.group = group
        self.rank = rank
        self.world_size = world_size
        self.pad = bool(pad)
        self.start_batch = start_batch
        self.max_batches = max_batches
        self.spread = bool(spread)

    def global_order(self) -> np.ndarray:
        """The epoch's order of all view indices (before padding and dealing to ranks)."""
        starts = np.concatenate([[0], np.cumsum(self.shard_sizes)]).astype(np.int64)
        if not self.shuffle:
            n = int(starts[-1])
            k = None if self.max_batches is None else self.max_batches * self.batch_size * self.world_size
            if self.spread and k is not None and k < n:
                # k distinct views at even steps over the file order (the floor of i * n / k is strictly
                # increasing for k < n)
                return (np.arange(k, dtype=np.int64) * n) // k
            return np.arange(n, dtype=np.int64)
        rng = np.random.default_rng([self.seed, self.epoch, 0x5EED])
        perm = rng.permutation(len(self.shard_sizes))
        parts = []
        for g in range(0, len(perm), self.group):
            idx = np.concatenate([np.arange(starts[s], starts[s + 1]) for s in perm[g : g + self.group]])
            parts.append(idx[rng.permutation(len(idx))])
        return np.concatenate(parts).astype(np.int64)

    def _full_batches(self) -> int:
        n = int(sum(self.shard_sizes))
        if self.pad:
            return math.ceil(n / (self.batch_size * self.world_size))
        return math.ceil(len(range(self.rank, n, self.world_size)) / self.batch_size)

    def total_batches(self) -> int:
        """Batches of this rank in the whole epoch (ignoring ``start_batch``)."""
        full = self._full_batches()
        return full if self.max_batches is None else min(full, self.max_batches)

    def rank_indices(self) -> np.ndarray:
        """This rank's view indices of the epoch, in order (padded by wrapping around when ``pad``)."""
        order = self.global_order()
        if self.pad:
            order = np.resize(order, self._full_batches() * self.batch_size * self.world_size)
        return order[self.rank :: self.world_size]

    def __len__(self) -> int:
        return max(0, self.total_batches() - self.start_batch)

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        idx = self.rank_indices()
        for b in range(self.start_batch, self.total_batches()):
            chunk = idx[b * self.batch_size : (b + 1) * self.batch_size]
            yield [(self.epoch, int(i)) for i in chunk]


@dataclass
class ViewBatch:
    """A batch of centred views (the network's frame: camera axes, origin at the input points' mean).

    Attributes:
        points: (B, N, 3) float32 network input, metres.
        completion: (B, Q, 3) float32 completion target.
        contact_pairs: (B, G, 2, 3) float32 label grasps as contact pairs (padded to the batch's most).
        approach: (B, G, 3) float32 their approach directions.
        valid: (B, G) bool, False for padding.
        mean: (B, 3) float64 the subtracted means (camera frame).
        index: (B,) int64 view indices in the dataset.
    """

    points: torch.Tensor
    completion: torch.Tensor
    contact_pairs: torch.Tensor
    approach: torch.Tensor
    valid: torch.Tensor
    mean: torch.Tensor
    index: torch.Tensor

    def to(self, device: torch.device | str, non_blocking: bool = False) -> ViewBatch:
        """A copy on ``device``."""
        return ViewBatch(
            **{f.name: getattr(self, f.name).to(device, non_blocking=non_blocking) for f in fields(self)}
        )

    def pin_memory(self) -> ViewBatch:
        """A copy in pinned memory (used by the data loader with ``pin_memory=True``)."""
        return ViewBatch(**{f.name: getattr(self, f.name).pin_memory() for f in fields(self)})

    def __len__(self) -> int:
        return int(self.points.shape[0])


def collate_views(samples: Sequence[dict]) -> ViewBatch:
    """Stack centred samples (:meth:`TrainingSamples.__getitem__`) into a :class:`ViewBatch`."""
    if not samples:
        raise ValueError("samples: expected at least one sample")
    for key in ("points", "completion"):
        shapes = {np.asarray(s[key]).shape for s in samples}
        if len(shapes) != 1:
            raise ValueError(f"samples: {key} arrays of different shapes {sorted(shapes)} in one batch")
    b = len(samples)
    g = max(len(s["contact_points"]) for s in samples)
    pairs = np.zeros((b, g, 2, 3), np.float32)
    approach = np.zeros((b, g, 3), np.float32)
    approach[..., 2] = 1.0  # padding: a harmless unit vector
    valid = np.zeros((b, g), bool)
    for i, s in enumerate(samples):
        k = len(s["contact_points"])
        pairs[i, :k] = s["contact_points"]
        approach[i, :k] = s["approach"]
        valid[i, :k] = True
    return ViewBatch(
        points=torch.from_numpy(np.stack([np.asarray(s["points"], np.float32) for s in samples])),
        completion=torch.from_numpy(np.stack([np.asarray(s["completion"], np.float32) for s in samples])),
        contact_pairs=torch.from_numpy(pairs),
        approach=torch.from_numpy(approach),
        valid=torch.from_numpy(valid),
        mean=torch.from_numpy(np.stack([np.asarray(s["mean"], np.float64) for s in samples])),
        index=torch.tensor([int(s["index"]) for s in samples], dtype=torch.int64),
    )


# -------------------------------------------------------------------------------- synthetic data set


def _box_surface(half: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform samples on a box surface (object frame) and their outward normals."""
    areas = np.array(
        [
            half[1] * half[2],
            half[1] * half[2],
            half[0] * half[2],
            half[0] * half[2],
            half[0] * half[1],
            half[0] * half[1],
        ]
    )
    face = rng.choice(6, size=n, p=areas / areas.sum())
    p = rng.uniform(-1.0, 1.0, size=(n, 3)) * half
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p[np.arange(n), axis] = sign * half[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return p, normals


def _box_grasps(half: np.ndarray, k: int, rng: np.random.Generator) -> ObjectContacts | None:
    """``k`` antipodal grasps across the box's narrow horizontal axes (object frame)."""
    pairs, approach = [], []
    axes = [a for a in (0, 1) if 2 * half[a] < 0.075]
    if not axes:
        return None
    for _ in range(k):
        a = int(rng.choice(axes))
        others = [i for i in range(3) if i != a]
        c = rng.uniform(-0.8, 0.8, size=3) * half
        c0, c1 = c.copy(), c.copy()
        c0[a], c1[a] = -half[a], half[a]
        phi = rng.uniform(0.0, 2.0 * np.pi)
        d = np.zeros(3)
        d[others[0]], d[others[1]] = np.cos(phi), np.sin(phi)
        pairs.append(np.stack([c0, c1]))
        approach.append(d)
    pts = np.asarray(pairs)
    base = pts[:, 1] - pts[:, 0]
    width = np.linalg.norm(base, axis=1)
    return pts, np.asarray(approach), base / width[:, None], width  # type: ignore[return-value]


def make_synthetic_dataset(
    root: str | Path,
    objects: dict[str, int] | None = None,
    views_per_object: int = 4,
    num_points: int = 1024,
    num_completion: int = 2048,
    grasps_per_object: int = 64,
    seed: int = 0,
) -> Path:
    """Write a small synthetic data set of boxes (one shard per object, like the generated data).

    Every object is a box (half extents 1.5-3.5 cm across, 2-6 cm tall) with ``grasps_per_object`` exact
    antipodal grasps across its narrow sides; every view places it at a random orientation about 0.6 m
    in front of the camera. ``points`` are the camera-facing surface samples (N), ``completion`` samples
    of the whole surface (Q).

    Args:
        root: output directory (``manifest.json``, ``<split>/shard-*.h5``).
        objects: objects per split (default ``{"train": 4, "val": 2}``).
        views_per_object: views per object (one shard per object).
        num_points: input points per view.
        num_completion: completion-target points per view.
        grasps_per_object: label grasps per object.
        seed: everything derives from it.

    Returns:
        ``root``.
    """
    objects = {"train": 4, "val": 2} if objects is None else dict(objects)
    for name, v in (
        ("views_per_object", views_per_object),
        ("num_points", num_points),
        ("num_completion", num_completion),
        ("grasps_per_object", grasps_per_object),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: expected a positive integer, got {v!r}")
    root = Path(root)
    count = 0
    for split, n_obj in objects.items():
        for o in range(int(n_obj)):
            rng = np.random.default_rng([seed, count, 0xB0C5])
            count += 1
            half = np.array([rng.uniform(0.015, 0.035), rng.uniform(0.015, 0.035), rng.uniform(0.02, 0.06)])
            grasps = _box_grasps(half, grasps_per_object, rng)
            assert grasps is not None  # every half extent above is narrow enough
            name = f"box_{split}_{o:04d}"
            contacts = ObjectContacts(name, "box", *grasps)
            pts, comp, poses = [], [], []
            for _ in range(views_per_object):
                rot = random_rotation(None, rng)
                t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.55, 0.65)])
                T_co = make_transform(rot, t)
                surf, normals = _box_surface(half, 8 * num_points, rng)
                cam_pts = surf @ rot.T + t
                facing = ((normals @ rot.T) * -cam_pts).sum(-1) > 0
                visible = cam_pts[facing]
                pick = rng.choice(len(visible), size=num_points, replace=len(visible) < num_points)
                pts.append(visible[pick])
                whole, _ = _box_surface(half, num_completion, rng)
                comp.append(whole @ rot.T + t)
                poses.append(T_co)
            n = views_per_object
            views = {
                "points": np.asarray(pts, np.float32),
                "completion": np.asarray(comp, np.float32),
                "T_world_camera": np.repeat(np.eye(4)[None], n, axis=0),
                "T_world_object": np.asarray(poses),
                "object": np.zeros(n, np.int32),
                "n_visible": np.full(n, num_points, np.int32),
            }
            write_shard(root / split / f"shard-{name}.h5", views, [contacts], attrs={"synthetic": 1})
    manifest = {"synthetic": True, "seed": seed, "objects": objects, "views_per_object": views_per_object}
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return root
