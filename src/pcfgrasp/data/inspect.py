"""``pcfgrasp data inspect``: counts, label statistics and a picture of a generated data set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.data.shards import ShardReader
from pcfgrasp.data.splits import SPLIT_NAMES


def shard_files(root: str | Path, split: str | None = None) -> list[Path]:
    """Sorted shard files of a data set (one split, or all)."""
    root = Path(root)
    splits = [split] if split else list(SPLIT_NAMES)
    return sorted(p for s in splits for p in (root / s).glob("shard-*.h5"))


def summarize(root: str | Path, label_radius: float = 0.005, views_per_shard: int = 8) -> dict[str, Any]:
    """Counts and label statistics of a data set folder.

    Args:
        root: a folder written by ``pcfgrasp data generate``.
        label_radius: radius (metres) within which a partial point counts as a positive contact point.
        views_per_shard: the positive points per view are counted on at most this many views per shard
            (evenly spaced).

    Returns:
        dict with per-split shard/view/object counts, per-category object counts, contacts per object
        (min/median/max), widths (quantiles, metres), visible points per view, the positive share of the
        first view's points, ``positive_points_per_view`` (mean, quantiles, share of views with fewer
        than 50, per category) and, for data v2 (grasps labelled per resting pose),
        ``positives_per_pose`` (mean, min, per category).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"DIR: no data folder at {root}")
    files = shard_files(root)
    if not files:
        raise ValueError(f"DIR: {root} holds no shards (expected {root}/train/shard-*.h5 etc.)")
    from scipy.spatial import cKDTree

    out: dict[str, Any] = {"root": str(root), "splits": {}, "categories": {}}
    widths, contacts, visible, positive = [], [], [], []
    per_view: list[int] = []
    per_view_cat: dict[str, list[int]] = {}
    for split in SPLIT_NAMES:
        fs = shard_files(root, split)
        n_views = 0
        for f in fs:
            r = ShardReader(f)
            n_views += len(r)
            for i in range(len(r.names)):
                c = r.object_contacts(i)
                contacts.append(len(c.width))
                widths.append(c.width)
                out["categories"][c.category] = out["categories"].get(c.category, 0) + 1
            visible.extend(r.views["n_visible"].tolist())
            v = r.view(0)
            if len(v["width"]):
                d, _ = cKDTree(v["contact_points"].reshape(-1, 3)).query(v["points"])
                positive.append(float((d < label_radius).mean()))
            picks = np.unique(np.linspace(0, len(r) - 1, min(len(r), max(1, views_per_shard))).astype(int))
            for i in picks if len(r) else []:
                vi = r.view(int(i))
                n_pos = 0
                if len(vi["width"]):
                    d, _ = cKDTree(vi["contact_points"].reshape(-1, 3)).query(vi["points"])
                    n_pos = int((d < label_radius).sum())
                per_view.append(n_pos)
                per_view_cat.setdefault(str(vi["category"]), []).append(n_pos)
        out["splits"][split] = {"shards": len(fs), "views": n_views}
    w = np.concatenate(widths) if widths else np.zeros(0)
    out["contacts_per_object"] = {
        "min": int(np.min(contacts)),
        "median": float(np.median(contacts)),
        "max": int(np.max(contacts)),
    }
    out["width_quantiles_m"] = {q: float(np.quantile(w, q / 100)) for q in (5, 50, 95)} if len(w) else {}
    out["visible_points_per_view"] = {"min": int(np.min(visible)), "median": float(np.median(visible))}
    out["positive_share_first_view"] = {"radius_m": label_radius, "mean": float(np.mean(positive or [0.0]))}
    pv = np.asarray(per_view, dtype=np.float64)
    out["positive_points_per_view"] = {
        "radius_m": label_radius,
        "views": len(pv),
        "mean": float(pv.mean()) if len(pv) else 0.0,
        "quantiles": {q: float(np.quantile(pv, q / 100)) for q in (5, 50, 95)} if len(pv) else {},
        "share_below_50": float((pv < 50).mean()) if len(pv) else 0.0,
        "per_category": {k: float(np.mean(v)) for k, v in sorted(per_view_cat.items())},
    }
    pp = positives_per_pose(root)
    if pp:
        allp = [n for v in pp.values() for n in v]
        out["positives_per_pose"] = {
            "poses": len(allp),
            "mean": float(np.mean(allp)),
            "min": int(np.min(allp)),
            "per_category": {k: float(np.mean(v)) for k, v in sorted(pp.items())},
        }
    manifest = root / "manifest.json"
    if manifest.exists():
        m = json.loads(manifest.read_text())
        out["manifest_counts"] = m.get("counts", {})
        out["throughput"] = m.get("throughput", {})
        out["skipped"] = m.get("skipped", [])
    return out


def positives_per_pose(root: str | Path) -> dict[str, list[int]]:
    """Successful grasps per resting pose of every data v2 grasp file in ``root/grasps``, by category
    (empty for data v1, whose grasps were not labelled per pose)."""
    from pcfgrasp.data.acronym import read_acronym

    out: dict[str, list[int]] = {}
    for h5 in sorted((Path(root) / "grasps").glob("*.h5")):
        try:
            g = read_acronym(h5, load_mesh=False)
        except (OSError, ValueError, KeyError):
            continue
        idx = g.qualities.get("pcfgrasp/pose_index")
        if idx is None or "object/resting_poses" not in g.extra:
            continue
        n_poses = len(np.asarray(g.extra["object/resting_poses"]).reshape(-1, 4, 4))
        category = h5.stem.rsplit("_", 1)[0]
        out.setdefault(category, []).extend(int((g.success & (idx == p)).sum()) for p in range(n_poses))
    return out


def plot_pose_labels(root: str | Path, out_png: str | Path, name: str | None = None) -> Path | None:
    """Save a PNG of one data v2 object's labels in each of its resting poses (side views, table at z = 0):
    the mesh's surface in grey, each grasp's pad-centre midpoint coloured by its quality (successes
    large). ``name``: the object (default: the first v2 grasp file). Returns ``None`` for data v1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh

    from pcfgrasp.data.acronym import read_acronym
    from pcfgrasp.geometry.grasp import GRIPPER_DEPTH

    root = Path(root)
    files = sorted((root / "grasps").glob("*.h5"))
    if name is not None:
        files = [f for f in files if f.stem == name]
    for h5 in files:
        g = read_acronym(h5, load_mesh=False)
        if "pcfgrasp/pose_index" in g.qualities and "object/resting_poses" in g.extra:
            break
    else:
        return None
    mesh = trimesh.load(root / "meshes" / f"{h5.stem}.obj", force="mesh", process=False)
    poses = np.asarray(g.extra["object/resting_poses"]).reshape(-1, 4, 4)
    probs = np.asarray(g.extra["object/resting_probabilities"]).reshape(-1)
    idx, q = g.qualities["pcfgrasp/pose_index"], g.qualities["pcfgrasp/quality"]
    surf, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    fig, axes = plt.subplots(1, len(poses), figsize=(3.2 * len(poses), 3.6), squeeze=False)
    for p, ax in enumerate(axes[0]):
        T = poses[p]
        s = surf @ T[:3, :3].T + T[:3, 3]
        sel = idx == p
        world = T[None] @ g.transforms[sel]
        mid = world[:, :3, 3] + GRIPPER_DEPTH * world[:, :3, 2]
        ax.scatter(s[:, 0], s[:, 2], s=1, c="lightgrey")
        ok = g.success[sel]
        sc = ax.scatter(mid[:, 0], mid[:, 2], s=np.where(ok, 6, 1), c=q[sel], cmap="RdYlGn", vmin=-0.2,
                        vmax=1)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(f"pose {p} (p={probs[p]:.2f})\n{int(ok.sum())} of {int(sel.sum())} good", fontsize=9)
        ax.set_xticks([])
    fig.colorbar(sc, ax=axes[0].tolist(), shrink=0.8, label="pad-ray quality")
    fig.suptitle(f"{h5.stem}: labels per resting pose (side view, table at z = 0)", fontsize=10)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def plot_samples(
    root: str | Path, out_png: str | Path, n: int = 3, seed: int = 0, label_radius: float = 0.005
) -> Path:
    """Save a PNG with ``n`` random views: depth (re-rendered), partial cloud, completion, positive contacts.

    The depth is re-rendered from the stored mesh (``DIR/meshes``), object pose and camera pose, with the
    object in colour and the table in grey; clouds are drawn in the camera frame seen from the camera.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from scipy.spatial import cKDTree

    from pcfgrasp.camera import REALSENSE_D435
    from pcfgrasp.data.generate import safe_name
    from pcfgrasp.data.render import Renderer

    root = Path(root)
    files = shard_files(root)
    if not files:
        raise ValueError(f"DIR: {root} holds no shards")
    rng = np.random.default_rng(seed)
    picks = [files[i] for i in rng.choice(len(files), size=min(n, len(files)), replace=False)]
    fig, axes = plt.subplots(len(picks), 4, figsize=(16, 4 * len(picks)), squeeze=False)
    for row, f in zip(axes, picks, strict=True):
        r = ShardReader(f)
        i = int(rng.integers(len(r)))
        v = r.view(i)
        mesh_path = root / "meshes" / f"{safe_name(v['name'])}.obj"
        ax = row[0]
        if mesh_path.exists():
            mesh = trimesh.load(mesh_path, force="mesh", process=False)
            mesh.apply_transform(r.views["T_world_object"][i])
            table = trimesh.creation.box(extents=(1.2, 1.2, 0.03))
            table.apply_translation((0, 0, -0.015))
            depth, seg = Renderer([table, mesh], ids=[0, 1]).render(v["T_world_camera"], REALSENSE_D435)
            img = np.where(depth > 0, depth, np.nan)
            ax.imshow(img, cmap="viridis")
            ax.contour(seg == 1, levels=[0.5], colors="r", linewidths=0.8)
            ax.set_title(f"{v['name']} view {i}: depth (m), object outline")
        else:
            ax.text(0.5, 0.5, "mesh not stored", ha="center")
        pts, comp = v["points"], v["completion"]
        row[1].scatter(pts[:, 0], pts[:, 1], s=1, c=pts[:, 2], cmap="viridis")
        row[1].set_title(f"partial cloud ({len(pts)} pts)")
        row[2].scatter(comp[:, 0], comp[:, 1], s=1, c="tab:orange")
        row[2].scatter(pts[:, 0], pts[:, 1], s=1, c="k", alpha=0.3)
        row[2].set_title("completion target (orange) + partial")
        cp = v["contact_points"].reshape(-1, 3)
        pos = np.zeros(len(pts), bool)
        if len(cp):
            d, _ = cKDTree(cp).query(pts)
            pos = d < label_radius
        row[3].scatter(pts[~pos, 0], pts[~pos, 1], s=1, c="lightgrey")
        row[3].scatter(pts[pos, 0], pts[pos, 1], s=3, c="tab:green")
        row[3].set_title(f"positive points within {label_radius * 1000:.0f} mm: {pos.sum()}")
        for ax in row[1:]:
            ax.set_aspect("equal")
            ax.invert_yaxis()  # image y points down
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png
