"""The data pipeline: objects -> physics-verified grasp labels -> rendered views, sharded and resumable.

``pcfgrasp data generate DIR`` runs three stages per object, each skipped when its output exists:

Running ``--stages objects,views`` on its own writes views without grasp contacts, which is all the
completion network needs.

1. ``objects``: the split's procedural instances (and any extra mesh sources) are built and their meshes
   written to ``DIR/meshes/<name>.obj``;
2. ``labels``: antipodal candidates, exact gripper-collision rejection and the PyBullet shake test
   (:mod:`pcfgrasp.data.labels`), written as an ACRONYM-layout grasp file ``DIR/grasps/<name>.h5`` with the
   finger-pad contacts of the successful grasps (ACRONYM objects keep their own labels);
3. ``views``: the object at a random stable pose on a table, ``n_views`` rendered depth views, written as
   one shard per object, ``DIR/<split>/shard-<name>.h5`` (:mod:`pcfgrasp.data.shards`).

Every output is written to a temporary file and renamed, so an interrupted run never leaves a corrupt
file and rerunning the same command resumes. Seeds derive from ``(config.seed, object name, stage)``, so
the same configuration gives byte-identical files whatever the number of workers. Objects that cannot be
used (unreadable, not watertight, degenerate, nothing graspable, no usable view) are skipped and listed with
their reason in ``DIR/manifest.json``; they never stop the run.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp._version import __version__
from pcfgrasp.data.shards import ObjectContacts, shard_is_valid, write_shard
from pcfgrasp.data.splits import SPLIT_NAMES, SplitConfig, split_from_config

STAGES: tuple[str, ...] = ("objects", "labels", "views")
_NO_CONTACTS = (np.zeros((0, 2, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
NOISE_MODELS: tuple[str, ...] = ("gaussian", "sensor", "none")
BACKENDS: tuple[str, ...] = ("process", "ray")
LABELLERS: tuple[str, ...] = ("pad_rays", "physics")


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a generated data set (saved in its ``manifest.json``).

    Attributes:
        seed: master seed; per-object seeds derive from it and the object's name.
        n_train_per_category: procedural instances per training category in ``train``.
        n_val_per_category: instances per training category in ``val``.
        n_test_per_category: instances per test category in ``test`` (unseen categories only here).
        n_views: rendered views per object (paper: 48).
        elevation_deg: camera elevation range above the table, degrees.
        distance: camera distance range, metres (0.9-1.3 as Contact-GraspNet).
        noise: depth noise model: ``"gaussian"`` (METHOD.md: N(0, 1 mm) clipped at 5 mm), ``"sensor"``
            (multiplicative + correlated + edge dropout), or ``"none"``.
        n_candidates: antipodal grasp candidates per object before collision rejection (ACRONYM: 2000).
        n_verify: how many collision-free candidates are shake-tested in physics per object (why 128:
            ``docs/measurements.md``, section "Data generation").
        min_success: objects with fewer successful grasps are skipped ("nothing graspable"), after the
            labeller's top-up: while fewer succeeded, another ``n_verify`` candidates are tested, up to
            ``max_verify`` in all.
        max_verify: the top-up's limit of verified candidates per object.
        label_density: the density (kg/m^3) of every object in the physics labeller, ACRONYM's convention
            (both real ACRONYM files here store 150 kg/m^3, friction 1.0); ``None`` uses each object's own
            density (realistic masses: a laptop of 900-1400 kg/m^3 weighs 1.5-2 kg; what it changes:
            ``docs/measurements.md``, section "Data generation"). The shipped ``grasp_v1`` data set was made
            with ``None`` (all 12 laptops skipped). The simulated robot experiments use realistic masses.
        labeller: ``"pad_rays"`` (data v2, default: every candidate of every resting pose, free of the
            object and the table, scored by the pad-ray quality; :mod:`pcfgrasp.data.context`) or
            ``"physics"`` (data v1: ``n_verify`` free-floating candidates shake-tested in PyBullet;
            :mod:`pcfgrasp.data.labels`). Manifests written before this field existed are v1.
        pose_coverage: v2: the resting poses labelled hold at least this much of the stable-pose
            probability ...
        max_poses: ... with at most this many poses per object; each view shows the object in one of
            them (views shared out in proportion to the poses' probabilities) with that pose's labels.
        extra_sources: additional objects, each ``"folder:PATH[:SCALE]"``, ``"pybullet_data"`` or
            ``"acronym:GRASP_DIR[:MESH_ROOT]"``; they go to the ``train`` split.
        max_extra: at most this many objects are taken from each extra source.
    """

    seed: int = 0
    n_train_per_category: int = 24
    n_val_per_category: int = 2
    n_test_per_category: int = 2
    n_views: int = 48
    elevation_deg: tuple[float, float] = (20.0, 70.0)
    distance: tuple[float, float] = (0.9, 1.3)
    noise: str = "gaussian"
    n_candidates: int = 2000
    n_verify: int = 128
    min_success: int = 10
    max_verify: int = 512
    label_density: float | None = 150.0
    labeller: str = "pad_rays"
    pose_coverage: float = 0.95
    max_poses: int = 16
    extra_sources: tuple[str, ...] = ()
    max_extra: int = 1000

    def __post_init__(self) -> None:
        for key in ("seed", "n_train_per_category", "n_val_per_category", "n_test_per_category"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{key}: expected a non-negative integer, got {v!r}")
        for key in ("n_views", "n_candidates", "n_verify", "min_success", "max_verify", "max_extra"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{key}: expected a positive integer, got {v!r}")
        if self.label_density is not None:
            d = self.label_density
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not (np.isfinite(d) and d > 0):
                raise ValueError(f"label_density: expected a positive density in kg/m^3 or None, got {d!r}")
            object.__setattr__(self, "label_density", float(d))
        if self.labeller not in LABELLERS:
            raise ValueError(f"labeller: expected one of {LABELLERS}, got {self.labeller!r}")
        if not (isinstance(self.pose_coverage, (int, float)) and 0 < self.pose_coverage <= 1):
            raise ValueError(f"pose_coverage: expected a fraction in (0, 1], got {self.pose_coverage!r}")
        if isinstance(self.max_poses, bool) or not isinstance(self.max_poses, int) or self.max_poses < 1:
            raise ValueError(f"max_poses: expected a positive integer, got {self.max_poses!r}")
        if self.noise not in NOISE_MODELS:
            raise ValueError(f"noise: expected one of {NOISE_MODELS}, got {self.noise!r}")
        for key in ("elevation_deg", "distance"):
            lo, hi = (float(x) for x in getattr(self, key))
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi or lo <= 0:
                raise ValueError(f"{key}: expected (min, max) with 0 < min <= max, got {getattr(self, key)}")
            object.__setattr__(self, key, (lo, hi))
        object.__setattr__(self, "extra_sources", tuple(str(s) for s in self.extra_sources))
        for s in self.extra_sources:
            kind = s.split(":", 1)[0]
            if kind not in ("folder", "pybullet_data", "acronym"):
                raise ValueError(
                    f"extra_sources: unknown source {s!r} (folder:PATH, pybullet_data, acronym:DIR)"
                )

    def split_config(self) -> SplitConfig:
        """The procedural split of this config."""
        return SplitConfig(
            n_train_per_category=self.n_train_per_category,
            n_val_per_category=self.n_val_per_category,
            n_test_per_category=self.n_test_per_category,
            seed=self.seed,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable fields."""
        d = dataclasses.asdict(self)
        d["elevation_deg"] = list(self.elevation_deg)
        d["distance"] = list(self.distance)
        d["extra_sources"] = list(self.extra_sources)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GenerateConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"config: unknown keys {unknown}")
        d = dict(data)
        # manifests written before label_density existed labelled with each object's own density
        d.setdefault("label_density", None)
        # ... and shake-tested free-floating candidates (data v1)
        d.setdefault("labeller", "physics")
        for key in ("elevation_deg", "distance", "extra_sources"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


@dataclass(frozen=True)
class Task:
    """One object to process: where it comes from and which split it belongs to."""

    name: str
    category: str
    split: str
    source: str
    seed: int | None = None
    path: str | None = None
    scale: float = 1.0
    mesh_root: str | None = None


@dataclass
class TaskResult:
    """What happened to one object (one row of the manifest)."""

    name: str
    category: str
    split: str
    status: str = "ok"  # "ok" or "skipped"
    reason: str = ""
    stage: str = ""
    n_candidates: int = 0
    n_verified: int = 0
    n_success: int = 0
    n_contacts: int = 0
    n_views: int = 0
    seconds: dict[str, float] = field(default_factory=dict)


def safe_name(name: str) -> str:
    """A file-system-safe version of an object name."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def object_seed(master: int, name: str, stage: str) -> int:
    """Deterministic per-object, per-stage seed (independent of worker count and order)."""
    return int(
        np.random.default_rng([master, zlib.crc32(name.encode()), zlib.crc32(stage.encode())]).integers(
            0, 2**31 - 1
        )
    )


def plan_tasks(config: GenerateConfig) -> list[Task]:
    """The objects of a data set, in a fixed order."""
    tasks: list[Task] = []
    split = split_from_config(config.split_config())
    for split_name in SPLIT_NAMES:
        for category, seed in split[split_name]:
            tasks.append(Task(f"{category}_{seed:010d}", category, split_name, "procedural", seed=seed))
    from pcfgrasp.data import sources

    for spec in config.extra_sources:
        kind, _, rest = spec.partition(":")
        if kind == "folder":
            path, _, scale = rest.partition(":")
            items = sources.list_folder(path, scale=float(scale) if scale else 1.0)
        elif kind == "pybullet_data":
            items = sources.list_pybullet_data()
        else:
            path, _, root = rest.partition(":")
            items = sources.list_acronym(path, mesh_root=root or None)
        for it in items[: config.max_extra]:
            tasks.append(
                Task(it.name, it.category, "train", it.source, it.seed, it.path, it.scale, it.mesh_root)
            )
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        dup = [n for n, c in Counter(names).items() if c > 1]
        raise ValueError(f"extra_sources: duplicate object names {dup[:5]}")
    return tasks


def _load_task_object(task: Task):
    """The task's ObjectSpec (raises BadObjectError for unusable meshes)."""
    from pcfgrasp.data import sources
    from pcfgrasp.data.objects import make_object

    if task.source == "procedural":
        return make_object(task.category, int(task.seed))
    item = sources.SourceItem(
        task.source, task.name, task.category, task.path, task.scale, task.seed, task.mesh_root
    )
    return sources.load_object(item)


def _atomic_export(mesh, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    mesh.export(tmp, file_type="obj")
    os.replace(tmp, path)


def run_task(task: Task, root: str, config_dict: dict[str, Any], stages: tuple[str, ...]) -> TaskResult:
    """Run the requested stages for one object; never raises for a bad object (returns "skipped")."""
    from pcfgrasp.data.sources import BadObjectError

    config = GenerateConfig.from_dict(config_dict)
    base = Path(root)
    res = TaskResult(task.name, task.category, task.split)
    fname = safe_name(task.name)
    mesh_path = base / "meshes" / f"{fname}.obj"
    grasp_path = base / "grasps" / f"{fname}.h5"
    shard_path = base / task.split / f"shard-{fname}.h5"
    loaded: list = []

    def obj():
        """The task's object, built or read only when a stage needs it (a resumed run may need none)."""
        if not loaded:
            loaded.append(_load_task_object(task))
        return loaded[0]

    try:
        res.stage = "objects"
        t0 = time.perf_counter()
        if "objects" in stages and not mesh_path.exists():
            mesh_path.parent.mkdir(parents=True, exist_ok=True)
            _atomic_export(obj().mesh, mesh_path)
        res.seconds["objects"] = time.perf_counter() - t0

        res.stage = "labels"
        t0 = time.perf_counter()
        if task.source != "acronym" and "labels" in stages and not _grasps_valid(grasp_path, config):
            seed = object_seed(config.seed, task.name, "labels")
            label = _label_in_context if config.labeller == "pad_rays" else _label
            stats = label(obj(), config, seed, grasp_path, mesh_path)
            res.n_candidates, res.n_verified = stats.get("n_candidates", 0), stats.get("n_verified", 0)
        res.seconds["labels"] = time.perf_counter() - t0

        res.stage = "views"
        t0 = time.perf_counter()
        has_labels = task.source == "acronym" or grasp_path.exists()
        contacts = None
        rest = None
        if has_labels:
            contacts, res.n_success, n_in_file, rest = _object_contacts(task, grasp_path, obj)
            res.n_verified = res.n_verified or n_in_file  # also count files labelled by an earlier run
            res.n_contacts = sum(len(c.width) for c in contacts)
            if res.n_contacts < config.min_success:
                raise BadObjectError("nothing_graspable", f"{res.n_contacts} successful grasps with contacts")
        elif "views" in stages:
            if "labels" in stages:
                raise ValueError(f"labels: no grasp file was written at {grasp_path}")
            # Views without grasp labels: enough for training the completion network.
            contacts = [ObjectContacts(task.name, task.category, *_NO_CONTACTS)]
        if "views" in stages:
            if not shard_is_valid(shard_path):
                res.n_views = _render_shard(
                    obj(), contacts, config, object_seed(config.seed, task.name, "views"), shard_path, rest
                )
            else:
                from pcfgrasp.data.shards import ShardReader

                res.n_views = len(ShardReader(shard_path))
            if res.n_views == 0:
                raise BadObjectError("no_views", "no view showed enough object points")
        res.seconds["views"] = time.perf_counter() - t0
    except BadObjectError as exc:
        res.status, res.reason = "skipped", f"{exc.reason}: {exc.detail}" if exc.detail else exc.reason
    except (ValueError, RuntimeError, OSError) as exc:
        res.status, res.reason = "skipped", f"{type(exc).__name__}: {exc}"
    return res


def _grasps_valid(path: Path, config: GenerateConfig | None = None) -> bool:
    """Whether a grasp file is readable and complete.

    With ``config``, a file with fewer than ``min_success`` successes is incomplete (it is relabelled with
    the top-up) unless the top-up could not add more: ``max_verify`` candidates were verified, or the
    count is not a whole number of ``n_verify`` batches (the candidate pool ran out).
    """
    if not path.exists():
        return False
    try:
        from pcfgrasp.data.acronym import read_acronym

        g = read_acronym(path, load_mesh=False)
    except (OSError, ValueError, KeyError):
        return False
    if config is None:
        return True
    n = len(g.success)
    if int(np.sum(g.success)) >= config.min_success or n >= max(config.max_verify, config.n_verify):
        return True
    return n % config.n_verify != 0


def _label_density(obj, config: GenerateConfig) -> float:
    """The labeller's density for ``obj``: ``config.label_density``, else the object's own (else 150)."""
    if config.label_density is not None:
        return float(config.label_density)
    return float(obj.density) if obj.density else 150.0


def _label(obj, config: GenerateConfig, seed: int, out_path: Path, mesh_path: Path) -> dict[str, int]:
    """Label one object with the physics-verified antipodal labeller; returns counts."""
    from pcfgrasp.data.labels import LabelConfig, label_object

    cfg = LabelConfig(
        n_candidates=config.n_candidates,
        n_verify=min(config.n_verify, config.n_candidates),
        min_success=config.min_success,
        max_verify=max(config.max_verify, config.n_verify),
        density=_label_density(obj, config),
        friction=float(obj.friction),
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(mesh_path, out_path.parent.parent)
    result = label_object(obj.mesh, cfg, seed=seed, out_path=out_path, mesh_file=rel, scale=1.0)
    return {"n_candidates": int(result.n_candidates), "n_verified": len(result.success)}


def _label_in_context(
    obj, config: GenerateConfig, seed: int, out_path: Path, mesh_path: Path
) -> dict[str, int]:
    """Label one object in each of its resting poses with the pad-ray labeller (data v2); returns counts."""
    from pcfgrasp.data.acronym import write_acronym
    from pcfgrasp.data.context import ContextLabelConfig, label_in_context

    cfg = ContextLabelConfig(coverage=config.pose_coverage, max_poses=config.max_poses,
                             n_candidates=config.n_candidates)
    labels = label_in_context(obj.mesh, cfg, rng=seed)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(mesh_path, out_path.parent.parent)
    contacts = labels.contacts.copy()
    valid = labels.success & labels.contact_valid
    contacts[~valid] = np.nan
    write_acronym(
        out_path, labels.transforms, labels.success, mesh_file=rel, scale=1.0,
        density=_label_density(obj, config), friction=float(obj.friction), mesh=obj.mesh,
        contacts=contacts, contact_valid=valid,
        labels={"quality": labels.quality, "pose_index": labels.pose_index,
                "closing_width": labels.width, "required_friction": labels.friction},
        object_extra={"resting_poses": labels.poses, "resting_probabilities": labels.pose_probabilities},
    )
    return {"n_candidates": len(labels), "n_verified": len(labels)}


def _object_contacts(
    task: Task, grasp_path: Path, obj: Callable
) -> tuple[list[ObjectContacts], int, int, tuple[np.ndarray, np.ndarray] | None]:
    """The contacts of an object's successful grasps (object frame), the number of successes and of
    labelled grasps in the file, and the resting poses the grasps were labelled in.

    Data v2 files (with ``pcfgrasp/pose_index`` labels and ``object/resting_poses``) give one contact set
    per resting pose and ``(poses (P, 4, 4), probabilities (P,))``; other files one set and ``None``.
    ``obj`` returns the task's object; it is only called when the grasp file holds no contacts.
    """
    from pcfgrasp.data.acronym import read_acronym
    from pcfgrasp.data.contacts import finger_contacts

    path = Path(task.path) if task.source == "acronym" else grasp_path
    if not path.exists():
        raise ValueError(f"labels: no grasp file {path}; run the labels stage first")
    acr = read_acronym(path, load_mesh=False)
    ok = acr.success
    pose_index = acr.qualities.get("pcfgrasp/pose_index")
    if pose_index is not None and "object/resting_poses" in acr.extra and acr.contacts is not None:
        poses = np.asarray(acr.extra["object/resting_poses"], dtype=np.float64).reshape(-1, 4, 4)
        probs = np.asarray(acr.extra["object/resting_probabilities"], dtype=np.float64).reshape(-1)
        sets = []
        for p in range(len(poses)):
            sel = ok & (pose_index == p) & (acr.contact_valid if acr.contact_valid is not None else True)
            sets.append(_contact_set(task, acr.contacts[sel], acr.transforms[sel]))
        return sets, int(ok.sum()), len(ok), (poses, probs)
    if acr.contacts is not None and acr.contact_valid is not None:
        valid = acr.contact_valid[ok]
        sets = [_contact_set(task, acr.contacts[ok][valid], acr.transforms[ok][valid])]
    else:
        gc = finger_contacts(obj().mesh, acr.transforms[ok])
        v = gc.valid & (gc.width > 1e-6)
        sets = [ObjectContacts(task.name, task.category, gc.points[v], gc.approach[v], gc.baseline[v],
                               gc.width[v])]
    return sets, int(ok.sum()), len(ok), None


def _contact_set(task: Task, pts: np.ndarray, T: np.ndarray) -> ObjectContacts:
    """An :class:`ObjectContacts` from (K, 2, 3) pad contacts and the (K, 4, 4) grasp poses."""
    diff = pts[:, 1] - pts[:, 0]
    width = np.linalg.norm(diff, axis=1)
    keep = width > 1e-6
    pts, T, diff, width = pts[keep], T[keep], diff[keep], width[keep]
    return ObjectContacts(task.name, task.category, pts, T[:, :3, 2], diff / width[:, None], width)


def _view_config(config: GenerateConfig):
    from pcfgrasp.data.noise import GaussianNoise, SensorNoise
    from pcfgrasp.data.scenes import ViewConfig

    noise = {"gaussian": GaussianNoise(), "sensor": SensorNoise(), "none": None}[config.noise]
    return ViewConfig(
        n_views=config.n_views, elevation_deg=config.elevation_deg, distance=config.distance, noise=noise
    )


def _render_shard(
    obj,
    contacts: list[ObjectContacts],
    config: GenerateConfig,
    seed: int,
    path: Path,
    rest: tuple[np.ndarray, np.ndarray] | None = None,
) -> int:
    """Render an object's views into one shard; returns the number of views.

    Without ``rest``: one scene in a random stable pose, every view using contact set 0. With ``rest``
    (data v2): the ``n_views`` views are shared out over the resting poses in proportion to their
    probabilities (largest remainders; every pose with a share gets its own scene), and a view's
    ``object`` index is its pose, i.e. it uses that pose's contact set.
    """
    import dataclasses as _dc

    from pcfgrasp.data.scenes import make_scene, render_views

    vc = _view_config(config)
    if rest is None:
        views = render_views(make_scene(obj, vc, seed=seed))
        index = np.zeros(len(views), dtype=np.int32)
    else:
        poses, probs = rest
        share = probs / probs.sum() * config.n_views
        counts = np.floor(share).astype(int)
        for k in np.argsort(-(share - counts), kind="stable")[: config.n_views - counts.sum()]:
            counts[k] += 1
        views, idx = [], []
        for p in np.flatnonzero(counts):
            scene = make_scene(obj, _dc.replace(vc, n_views=int(counts[p])), seed=seed + 7919 * int(p),
                               rest=(poses[p : p + 1], np.ones(1)))
            vs = render_views(scene)
            views += vs
            idx += [int(p)] * len(vs)
        index = np.asarray(idx, dtype=np.int32)
    if not views:
        return 0
    arrays = {
        "points": np.stack([v.points for v in views]),
        "completion": np.stack([v.completion for v in views]),
        "T_world_camera": np.stack([v.T_world_camera for v in views]),
        "T_world_object": np.stack([v.T_world_object for v in views]),
        "object": index,
        "n_visible": np.array([v.n_visible for v in views], dtype=np.int32),
    }
    write_shard(
        path,
        arrays,
        contacts,
        attrs={
            "generator": f"pcfgrasp {__version__}",
            "seed": seed,
            "object": obj.name,
            "category": obj.category,
        },
    )
    return len(views)


def _execute(
    tasks: list[Task],
    root: Path,
    config: GenerateConfig,
    stages: tuple[str, ...],
    workers: int,
    backend: str,
    progress: Callable[[TaskResult], None],
) -> list[TaskResult]:
    cfg = config.to_dict()
    results: list[TaskResult] = []
    if backend == "ray":
        try:
            import ray
        except ImportError as exc:
            raise ValueError("backend: 'ray' needs the optional extra: pip install 'pcfgrasp[ray]'") from exc
        started = not ray.is_initialized()
        if started:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        remote = ray.remote(run_task)
        pending = [remote.remote(t, str(root), cfg, stages) for t in tasks]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                r = ray.get(done[0])
                results.append(r)
                progress(r)
        finally:
            if started:
                ray.shutdown()
    elif workers <= 1:
        for t in tasks:
            r = run_task(t, str(root), cfg, stages)
            results.append(r)
            progress(r)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = [pool.submit(run_task, t, str(root), cfg, stages) for t in tasks]
            for fut in as_completed(futs):
                r = fut.result()
                results.append(r)
                progress(r)
    order = {t.name: i for i, t in enumerate(tasks)}
    return sorted(results, key=lambda r: order[r.name])


def generate(
    root: str | os.PathLike,
    config: GenerateConfig | None = None,
    stages: Iterable[str] = STAGES,
    workers: int = 1,
    backend: str = "process",
    limit: int | None = None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Generate (or resume) a data set in ``root``; returns the manifest (also written to disk).

    Args:
        root: output folder.
        config: what to generate; when ``root/manifest.json`` exists its config must match.
        stages: any of ``"objects"``, ``"labels"``, ``"views"``.
        workers: parallel processes (``backend="process"``) or Ray CPUs (``backend="ray"``).
        backend: ``"process"`` (a local process pool) or ``"ray"`` (needs ``pcfgrasp[ray]``).
        limit: process only the first ``limit`` objects (for quick checks).
        show_progress: print a tqdm progress bar.
    """
    from tqdm import tqdm

    root = Path(root)
    config = config or GenerateConfig()
    stages = tuple(stages)
    bad = [s for s in stages if s not in STAGES]
    if bad or not stages:
        raise ValueError(f"stages: expected some of {STAGES}, got {stages}")
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        try:
            old_config = GenerateConfig.from_dict(old.get("config", {})).to_dict()
        except (TypeError, ValueError):
            old_config = old.get("config")
        if old_config != config.to_dict():
            new_d = config.to_dict()
            same = isinstance(old_config, dict)
            diff = sorted(k for k in new_d if not same or old_config.get(k) != new_d[k])
            raise ValueError(
                f"root: {root} holds data generated with another config (differs in {', '.join(diff)}); "
                "use a new folder or the same config"
            )
    tasks = plan_tasks(config)
    if limit is not None:
        tasks = tasks[: int(limit)]
    root.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    counts = Counter()
    bar = tqdm(total=len(tasks), desc="objects", unit="obj", disable=not show_progress, dynamic_ncols=True)

    def progress(r: TaskResult) -> None:
        counts[r.status] += 1
        counts["views"] += r.n_views
        counts["verified"] += r.n_verified
        el = max(time.perf_counter() - t_start, 1e-9)
        bar.set_postfix(
            ok=counts["ok"],
            skipped=counts["skipped"],
            views_s=f"{counts['views'] / el:.1f}",
            grasps_s=f"{counts['verified'] / el:.1f}",
        )
        bar.update(1)

    results = _execute(tasks, root, config, stages, workers, backend, progress)
    bar.close()
    wall = time.perf_counter() - t_start
    manifest = _manifest(root, config, tasks, results, stages, wall, workers, backend)
    tmp = manifest_path.with_name(".manifest.json.tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, manifest_path)
    return manifest


def _manifest(
    root: Path,
    config: GenerateConfig,
    tasks: list[Task],
    results: list[TaskResult],
    stages: tuple[str, ...],
    wall: float,
    workers: int,
    backend: str,
) -> dict[str, Any]:
    by_split = {s: [r.name for r in results if r.split == s and r.status == "ok"] for s in SPLIT_NAMES}
    skipped = [{"name": r.name, "stage": r.stage, "reason": r.reason} for r in results if r.status != "ok"]
    reasons = Counter(s["reason"].split(":")[0] for s in skipped)
    verified = sum(r.n_verified for r in results)
    views = sum(r.n_views for r in results)
    t_labels = sum(r.seconds.get("labels", 0.0) for r in results)
    t_views = sum(r.seconds.get("views", 0.0) for r in results)
    return {
        "generator": f"pcfgrasp {__version__}",
        "format": "pcfgrasp-dataset",
        "format_version": 1,
        "config": config.to_dict(),
        "stages_run": list(stages),
        "objects": [
            {
                "name": t.name,
                "category": t.category,
                "split": t.split,
                "source": t.source,
                "seed": t.seed,
                "labels_seed": object_seed(config.seed, t.name, "labels"),
                "views_seed": object_seed(config.seed, t.name, "views"),
            }
            for t in tasks
        ],
        "results": [dataclasses.asdict(r) for r in results],
        "counts": {
            "objects": len(tasks),
            "ok": sum(r.status == "ok" for r in results),
            "skipped": len(skipped),
            "skipped_by_reason": dict(reasons),
            "per_split": {s: len(v) for s, v in by_split.items()},
            "views": views,
            "views_per_split": {s: sum(r.n_views for r in results if r.split == s) for s in SPLIT_NAMES},
            "verified_grasps": verified,
            "successful_grasps": sum(r.n_success for r in results),
            "contacts": sum(r.n_contacts for r in results),
        },
        "skipped": skipped,
        "throughput": {
            "wall_seconds": wall,
            "workers": workers,
            "backend": backend,
            "labelled_grasps_per_second": verified / t_labels if t_labels > 0 else None,
            "views_per_second": views / t_views if t_views > 0 else None,
            "labelled_grasps_per_wall_second": verified / wall if wall > 0 else None,
            "views_per_wall_second": views / wall if wall > 0 else None,
        },
    }
