"""Agreement of the physics labeller (the shake test) with real ACRONYM labels.

:func:`measure_acronym_agreement` shake-tests the grasps of an ACRONYM file and compares the outcome
with the file's FleX labels (:func:`agreement_metrics`); ``python -m pcfgrasp.evaluation.labeller_agreement
H5 ...`` runs it from the command line. The measured numbers are in ``docs/labeller_agreement.md``.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import asdict

import numpy as np
from scipy.stats import rankdata

from pcfgrasp.data.quality import PadRayConfig, pad_ray_quality
from pcfgrasp.physics.shake import GraspSimulator, ShakeTestConfig

__all__ = [
    "agreement_metrics",
    "average_precision",
    "compare_labellers",
    "generated_agreement",
    "measure_acronym_agreement",
    "roc_auc",
]


_WORKER_SIM: dict[tuple, GraspSimulator] = {}


def _agreement_worker(args: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Pool task: shake-test grasps ``idx`` of an ACRONYM file (one simulator per process and file)."""
    h5_path, mesh_root, idx, config = args
    from pcfgrasp.data.acronym import read_acronym

    key = (h5_path, mesh_root, repr(config))
    if key not in _WORKER_SIM:
        for old in _WORKER_SIM.values():
            old.close()
        _WORKER_SIM.clear()
        obj = read_acronym(h5_path, mesh_root)
        _WORKER_SIM[key] = GraspSimulator(obj.mesh, config, obj.density, obj.friction)
        _WORKER_SIM[key].transforms = obj.transforms  # type: ignore[attr-defined]
    sim = _WORKER_SIM[key]
    res = sim.run_many(sim.transforms[idx])  # type: ignore[attr-defined]
    return idx, res.success, res.displacement, res.stage, res.cpu_seconds


def roc_auc(score: np.ndarray, truth: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` (higher = more likely a success) against bool ``truth``.

    The Mann-Whitney statistic with tied scores counted half (so a binary labeller's AUC equals its
    balanced accuracy); NaN when ``truth`` holds one class only.
    """
    s = np.asarray(score, dtype=np.float64)
    t = np.asarray(truth, dtype=bool)
    n1, n0 = int(t.sum()), int((~t).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    ranks = rankdata(s)
    return float((ranks[t].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def average_precision(score: np.ndarray, truth: np.ndarray) -> float:
    """Average precision of ``score`` against bool ``truth``: the mean precision at each true positive's
    rank, best score first, tied scores forming one step (NaN without positives)."""
    s = np.asarray(score, dtype=np.float64)
    t = np.asarray(truth, dtype=bool)
    if not t.any():
        return float("nan")
    order = np.argsort(-s, kind="stable")
    s, t = s[order], t[order]
    last = np.r_[s[1:] != s[:-1], True]  # the end of each run of tied scores
    tp = np.cumsum(t)[last]
    seen = np.flatnonzero(last) + 1
    new_tp = np.diff(np.r_[0, tp])
    return float(np.sum(new_tp * tp / seen) / t.sum())


def agreement_metrics(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Accuracy, balanced accuracy, precision, recall (and counts) of predicted vs true success labels."""
    p = np.asarray(predicted, dtype=bool)
    t = np.asarray(truth, dtype=bool)
    tp = int((p & t).sum())
    fp = int((p & ~t).sum())
    fn = int((~p & t).sum())
    tn = int((~p & ~t).sum())
    n = max(len(p), 1)
    tpr = tp / (tp + fn) if tp + fn else float("nan")
    tnr = tn / (tn + fp) if tn + fp else float("nan")
    return {
        "n": len(p),
        "accuracy": (tp + tn) / n,
        "balanced_accuracy": 0.5 * (tpr + tnr),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / (tp + fn) if tp + fn else float("nan"),
        "true_positive_rate_truth": float(t.mean()) if len(t) else float("nan"),
        "sim_success_rate": float(p.mean()) if len(p) else float("nan"),
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
    }


def measure_acronym_agreement(
    h5_path: str | os.PathLike,
    mesh_root: str | os.PathLike | None = None,
    n: int | None = None,
    workers: int = 1,
    config: ShakeTestConfig | None = None,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    chunk: int = 100,
    verbose: bool = True,
) -> dict:
    """Run the shake test on a real ACRONYM file's grasps and compare with its ``object_in_gripper``.

    Args:
        h5_path: ACRONYM grasp file.
        mesh_root: folder that its ``object/file`` is relative to (see
            :func:`pcfgrasp.data.acronym.read_acronym`).
        n: test a random subset of this many grasps (``None``: all).
        workers: processes (each with its own PyBullet client).
        config: shake-test parameters.
        seed: seed of the subset choice.
        checkpoint: optional ``.npz`` path; finished chunks are saved there and skipped on a re-run with
            the same file, subset and config.
        chunk: grasps per work item.
        verbose: print the numbers (and a tqdm progress bar).

    Returns:
        dict with ``accuracy``, ``precision``, ``recall``, ``n``, counts, ``grasps_per_second``
        (wall clock over all workers), ``seconds``, ``config``, plus the per-grasp arrays ``indices``,
        ``predicted``, ``truth``, ``displacement``, ``stage``.
    """
    from pcfgrasp.data.acronym import read_acronym

    if workers < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if chunk < 1:
        raise ValueError(f"chunk: expected >= 1, got {chunk}")
    config = config or ShakeTestConfig()
    obj = read_acronym(h5_path, mesh_root)
    total = len(obj)
    if n is None or n >= total:
        idx = np.arange(total)
    else:
        if n < 1:
            raise ValueError(f"n: expected a positive count, got {n}")
        idx = np.sort(np.random.default_rng(seed).choice(total, size=int(n), replace=False))
    if config.collision_shape == "vhacd":  # decompose once here so that the workers hit the cache
        with GraspSimulator(obj.mesh, config, obj.density, obj.friction):
            pass
    pred = np.zeros(total, dtype=bool)
    disp = np.full(total, np.nan)
    stage = np.full(total, -1, dtype=np.int64)
    done = np.zeros(total, dtype=bool)
    key = hashlib.sha1(repr((str(h5_path), idx.tolist(), asdict(config))).encode()).hexdigest()
    cpu_before = 0.0  # CPU seconds of the chunks a checkpoint holds
    if checkpoint is not None and os.path.isfile(checkpoint):
        ck = np.load(checkpoint, allow_pickle=False)
        if str(ck["key"]) == key:
            pred, disp, stage, done = ck["pred"], ck["disp"], ck["stage"], ck["done"]
            cpu_before = float(ck["cpu"]) if "cpu" in ck.files else float("nan")
    todo = idx[~done[idx]]
    chunks = [todo[i : i + chunk] for i in range(0, len(todo), chunk)]
    jobs = [(str(h5_path), None if mesh_root is None else str(mesh_root), c, config) for c in chunks]
    t0 = time.perf_counter()
    cpu = 0.0

    def save() -> None:
        if checkpoint is None:
            return
        tmp = f"{checkpoint}.tmp.npz"
        np.savez(tmp, key=key, pred=pred, disp=disp, stage=stage, done=done, cpu=cpu_before + cpu)
        os.replace(tmp, checkpoint)

    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc=os.path.basename(str(h5_path))[:40], unit="grasp", disable=not verbose)
    if workers == 1:
        results = map(_agreement_worker, jobs)
        pool = None
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_agreement_worker, jobs)
    try:
        for ci, s, d, st, cs in results:
            pred[ci], disp[ci], stage[ci], done[ci] = s, d, st, True
            cpu += cs
            bar.update(len(ci))
            save()
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    seconds = time.perf_counter() - t0
    metrics = agreement_metrics(pred[idx], obj.success[idx])
    metrics.update(
        grasps_per_second=len(todo) / seconds if seconds > 0 and len(todo) else float("nan"),
        grasps_per_cpu_second=len(idx) / (cpu_before + cpu) if cpu_before + cpu > 0 else float("nan"),
        seconds=seconds,
        workers=workers,
        config=asdict(config),
        file=os.path.basename(str(h5_path)),
        indices=idx,
        predicted=pred[idx],
        truth=obj.success[idx],
        displacement=disp[idx],
        stage=stage[idx],
    )
    if verbose:
        print(
            f"{metrics['file']}: n={metrics['n']} accuracy={metrics['accuracy']:.3f} "
            f"precision={metrics['precision']:.3f} recall={metrics['recall']:.3f} "
            f"(sim success {metrics['sim_success_rate']:.3f}, "
            f"ACRONYM {metrics['true_positive_rate_truth']:.3f}; "
            f"tp {metrics['tp']} fp {metrics['fp']} fn {metrics['fn']} tn {metrics['tn']}) "
            f"{metrics['grasps_per_second']:.1f} grasps/s wall with {workers} worker(s), "
            f"{metrics['grasps_per_cpu_second']:.1f} grasps per CPU-second"
        )
    return metrics


LABELLERS: tuple[str, ...] = ("all", "physics", "pad_rays")


def compare_labellers(
    h5_paths: list[str | os.PathLike],
    mesh_root: str | os.PathLike | None = None,
    labellers: tuple[str, ...] = LABELLERS,
    workers: int = 1,
    checkpoint_dir: str | os.PathLike | None = None,
    shake: ShakeTestConfig | None = None,
    pad_rays: PadRayConfig | None = None,
    n: int | None = None,
    verbose: bool = True,
) -> list[dict]:
    """Every labeller against the FleX labels (``object_in_gripper``) of real ACRONYM files.

    Labellers: ``"all"`` (every grasp a success: the base rate), ``"physics"`` (the PyBullet shake test,
    :func:`measure_acronym_agreement`, resumable with ``checkpoint_dir``) and ``"pad_rays"``
    (:func:`pcfgrasp.data.quality.pad_ray_quality`, its quality as the score).

    Returns:
        One dict per (file, labeller): ``file``, ``labeller``, the :func:`agreement_metrics` of its success
        bit, ``roc_auc`` and ``average_precision`` of its score (a binary labeller's score is its bit), and
        ``grasps_per_cpu_second`` (one core).
    """
    from pcfgrasp.data.acronym import read_acronym

    unknown = set(labellers) - set(LABELLERS)
    if unknown:
        raise ValueError(f"labellers: unknown {sorted(unknown)} (expected some of {', '.join(LABELLERS)})")
    rows = []
    for h5 in h5_paths:
        obj = read_acronym(h5, mesh_root)
        idx = np.arange(len(obj))
        if n is not None and n < len(obj):
            idx = np.sort(np.random.default_rng(0).choice(len(obj), size=int(n), replace=False))
        truth = obj.success[idx]
        name = os.path.basename(str(h5))
        for lab in labellers:
            if lab == "all":
                pred, score, speed = np.ones(len(idx), bool), np.ones(len(idx)), float("inf")
            elif lab == "physics":
                ck = None
                if checkpoint_dir is not None:
                    os.makedirs(checkpoint_dir, exist_ok=True)
                    ck = os.path.join(checkpoint_dir, name + ".npz")
                m = measure_acronym_agreement(h5, mesh_root, n, workers, shake, checkpoint=ck,
                                              verbose=verbose)
                pred = m["predicted"]
                score, speed = pred.astype(np.float64), m["grasps_per_cpu_second"]
            else:
                c0 = time.process_time()
                q = pad_ray_quality(obj.mesh, obj.transforms[idx], pad_rays)
                cpu = time.process_time() - c0
                pred, score = q.success, q.quality
                speed = len(idx) / cpu if cpu > 0 else float("inf")
            row = {"file": name, "labeller": lab, **agreement_metrics(pred, truth),
                   "roc_auc": roc_auc(score, truth), "average_precision": average_precision(score, truth),
                   "grasps_per_cpu_second": speed}
            rows.append(row)
            if verbose:
                print(f"{name[:40]} {lab:9s} acc {row['accuracy']:.3f} BA {row['balanced_accuracy']:.3f} "
                      f"AUC {row['roc_auc']:.3f} AP {row['average_precision']:.3f} "
                      f"{speed:.1f} grasps/CPU-s")
    return rows


def generated_agreement(
    categories: tuple[str, ...],
    n: int = 300,
    seed: int = 0,
    shake: ShakeTestConfig | None = None,
    pad_rays: PadRayConfig | None = None,
    density: float = 150.0,
    verbose: bool = True,
    checkpoint_dir: str | os.PathLike | None = None,
) -> list[dict]:
    """The pad-ray labeller against the physics labeller on procedural objects (no FleX labels there).

    For each category one instance (``make_object(category, seed)``) gets ``n`` random collision-free
    antipodal candidates (:func:`pcfgrasp.data.antipodal.sample_antipodal_grasps`, free-floating, as the
    physics labeller of v1 tested them), which both labellers label; the physics outcome is the reference.

    With ``checkpoint_dir`` each object's physics outcome is saved there and reused by a later run with
    the same object, candidates and shake-test settings (the pad rays are always recomputed).

    Returns:
        One dict per object: ``object``, ``category``, :func:`agreement_metrics` of the pad-ray bit against
        the physics bit, ``roc_auc`` of the pad-ray quality, the physics and pad-ray success rates and
        both labellers' ``*_grasps_per_cpu_second``.
    """
    from pcfgrasp.data.antipodal import sample_antipodal_grasps
    from pcfgrasp.data.objects import make_object

    rows = []
    for category in categories:
        obj = make_object(category, int(seed))
        cands = sample_antipodal_grasps(obj.mesh, int(n), rng=np.random.default_rng([int(seed), 17]))
        T = cands.transforms
        c0 = time.process_time()
        q = pad_ray_quality(obj.mesh, T, pad_rays)
        pad_cpu = time.process_time() - c0
        key = hashlib.sha1(repr((obj.name, T.round(9).tobytes(), asdict(shake or ShakeTestConfig()),
                                 density)).encode()).hexdigest()
        ck = None if checkpoint_dir is None else os.path.join(str(checkpoint_dir), f"{obj.name}.npz")
        if ck is not None and os.path.isfile(ck) and str(np.load(ck)["key"]) == key:
            saved = np.load(ck)
            success, cpu = saved["success"].astype(bool), float(saved["cpu_seconds"])
        else:
            with GraspSimulator(obj.mesh, shake, density, 1.0) as sim:
                res = sim.run_many(T)
            success, cpu = res.success, res.cpu_seconds
            if ck is not None:
                os.makedirs(str(checkpoint_dir), exist_ok=True)
                np.savez(ck, key=key, success=success, cpu_seconds=cpu)
        row = {"object": obj.name, "category": category, **agreement_metrics(q.success, success),
               "roc_auc": roc_auc(q.quality, success), "physics_success": float(success.mean()),
               "pad_rays_success": float(q.success.mean()),
               "physics_grasps_per_cpu_second": len(T) / cpu if cpu else float("nan"),
               "pad_rays_grasps_per_cpu_second": len(T) / pad_cpu if pad_cpu > 0 else float("inf")}
        rows.append(row)
        if verbose:
            print(f"{obj.name:24s} n {len(T)} physics {row['physics_success']:.2f} "
                  f"pad {row['pad_rays_success']:.2f} acc {row['accuracy']:.3f} "
                  f"BA {row['balanced_accuracy']:.3f} AUC {row['roc_auc']:.3f}",
                  flush=True)
    return rows


def agreement_table(rows: list[dict]) -> str:
    """The rows of :func:`compare_labellers` as a markdown table."""
    head = ("| file | labeller | n | base rate | accuracy | balanced accuracy | precision | recall | ROC AUC "
            "| average precision | grasps per CPU-second |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        speed = r["grasps_per_cpu_second"]
        lines.append(
            f"| {r['file'].split('_')[0]} | {r['labeller']} | {r['n']} | {r['true_positive_rate_truth']:.3f} "
            f"| {r['accuracy']:.3f} | {r['balanced_accuracy']:.3f} | {r['precision']:.3f} "
            f"| {r['recall']:.3f} "
            f"| {r['roc_auc']:.3f} | {r['average_precision']:.3f} | "
            f"{'-' if not np.isfinite(speed) else f'{speed:,.1f}'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m pcfgrasp.evaluation.labeller_agreement H5 [H5 ...] [options]``.

    Prints every labeller's agreement with each file's FleX labels; ``--table`` writes the markdown table
    (``docs/labeller_agreement.md`` holds it), ``--json`` the numbers.
    """
    import argparse
    import json
    from dataclasses import replace

    ap = argparse.ArgumentParser(description="Agreement of pcfgrasp's labellers with ACRONYM FleX labels.")
    ap.add_argument("h5", nargs="*", help="ACRONYM grasp files")
    ap.add_argument("--mesh-root", default=None, help="folder holding meshes/ (default: next to grasps/)")
    ap.add_argument("--labellers", default=",".join(LABELLERS), help=f"comma-separated, of {LABELLERS}")
    ap.add_argument("--n", type=int, default=None, help="random subset size per file (default: all)")
    ap.add_argument("--workers", type=int, default=1, help="processes for the physics labeller")
    ap.add_argument("--checkpoint-dir", default=None, help="save finished physics chunks here (resumable)")
    ap.add_argument("--collision-shape", default=None, choices=["patches", "vhacd", "hull"])
    ap.add_argument("--json", default=None, help="write the metrics to this file")
    ap.add_argument("--table", default=None, help="write the markdown table to this file")
    ap.add_argument("--generated", default=None, metavar="CATEGORIES",
                    help="instead: pad rays vs physics on one procedural object of each comma-separated "
                    "category (or 'test' / 'all'), --n candidates each (default 300)")
    args = ap.parse_args(argv)
    if args.generated:
        from pcfgrasp.data.objects import CATEGORIES, TEST_CATEGORIES

        cats = {"all": CATEGORIES, "test": TEST_CATEGORIES}.get(args.generated) or tuple(
            s.strip() for s in args.generated.split(",") if s.strip())
        rows = generated_agreement(tuple(cats), args.n or 300, checkpoint_dir=args.checkpoint_dir)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=2, default=str)
        return 0
    if not args.h5:
        ap.error("give ACRONYM grasp files (or --generated CATEGORIES)")
    cfg = ShakeTestConfig()
    if args.collision_shape:
        cfg = replace(cfg, collision_shape=args.collision_shape)
    labellers = tuple(s.strip() for s in args.labellers.split(",") if s.strip())
    rows = compare_labellers(args.h5, args.mesh_root, labellers, args.workers, args.checkpoint_dir, cfg,
                             n=args.n)
    table = agreement_table(rows)
    print(table)
    if args.table:
        with open(args.table, "w") as f:
            f.write(table)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2, default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
