"""Per-category evaluation of grasp networks (pcfgrasp.training.evaluate) and `pcfgrasp train evaluate`."""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from _helpers import tiny_data, tiny_grasp
from pcfgrasp.cli import main
from pcfgrasp.geometry import WIDTH_BIN_EDGES, WIDTH_BIN_VALUES
from pcfgrasp.models import build_model, save_model
from pcfgrasp.training.dataset import TrainingSamples, ViewDataset
from pcfgrasp.training.evaluate import EvalConfig, evaluate_grasp_network, format_table, view_categories
from pcfgrasp.training.metrics import label_grasp_poses


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tiny_data(tmp_path_factory.mktemp("eval_data"), train=1, val=2, views=3, seed=3)
    # the second val object becomes an "apple" (an unseen category): a shard's category is plain data
    shard = sorted((root / "val").glob("*.h5"))[1]
    with h5py.File(shard, "r+") as f:
        cats = f["objects/category"]
        cats[...] = np.array([b"apple"] * len(cats), dtype=cats.dtype)
    return root


@pytest.fixture(scope="module")
def net() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model(tiny_grasp("pointnet")).eval()


def _labels(data: Path) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """(category, centred points (N, 3), label poses (G, 4, 4)) of every val view."""
    ds = ViewDataset(data, "val")
    samples = TrainingSamples(ds)
    cats = view_categories(ds)
    out = []
    for i in range(len(ds)):
        s = samples[i]
        poses = label_grasp_poses(
            torch.as_tensor(s["contact_points"]).float(), torch.as_tensor(s["approach"]).float()
        )
        out.append((cats[i], torch.as_tensor(s["points"]).float(), poses))
    return out


def _brute_force(pred: np.ndarray, score: np.ndarray, label: np.ndarray, k: int, t: float) -> tuple:
    """Precision hits / count and coverage hits by explicit loops (scipy rotations)."""
    flip = Rotation.from_euler("z", np.pi)

    def match(a: np.ndarray, b: np.ndarray) -> bool:
        if np.linalg.norm(a[:3, 3] - b[:3, 3]) > 0.02:
            return False
        ra, rb = Rotation.from_matrix(a[:3, :3]), Rotation.from_matrix(b[:3, :3])
        angle = min((ra.inv() * rb).magnitude(), (ra.inv() * rb * flip).magnitude())
        return angle <= math.radians(30.0)

    top = np.argsort(-score, kind="stable")[:k]
    p_hits = sum(any(match(pred[i], lab) for lab in label) for i in top)
    keep = np.flatnonzero(score > t)
    c_hits = sum(any(match(pred[i], lab) for i in keep) for lab in label)
    return p_hits, len(top), c_hits


class _Oracle(torch.nn.Module):
    """Predicts a view's own label grasps (found by its points), optionally perturbed, with given scores.

    ``noise=0``: every point predicts a label grasp with score 0.9 (perfect precision and coverage).
    ``noise>0``: the poses are moved by up to ~``noise`` metres and turned by up to ~``2 * noise`` radians per
    centimetre, scores are random; the perturbation of a view depends only on its points, so a view gives the
    same predictions alone or in a batch.
    """

    def __init__(
        self,
        views: list[tuple[str, torch.Tensor, torch.Tensor]],
        noise: float = 0.0,
        width_bins: dict[bytes, np.ndarray] | None = None,
        baseline: tuple[float, float, float] | None = None,
    ) -> None:
        super().__init__()
        self.by_points = {pts[0].numpy().tobytes(): labels for _, pts, labels in views}
        self.noise = noise
        self.width_bins = width_bins  # per view: the (N,) bin whose width logit is 1 (else all logits 0)
        self.baseline = baseline  # one closing direction for every point (else no baseline output)

    def forward(self, points: torch.Tensor) -> SimpleNamespace:
        poses, scores, width_logits = [], [], []
        for pts in points:
            key = pts[0].numpy().tobytes()
            logits = torch.zeros(pts.shape[0], len(WIDTH_BIN_VALUES))
            if self.width_bins is not None:
                logits[torch.arange(pts.shape[0]), torch.as_tensor(self.width_bins[key])] = 1.0
            width_logits.append(logits)
            labels = self.by_points[key]
            idx = torch.arange(pts.shape[0]) % labels.shape[0]
            p = labels[idx].clone()
            score = torch.full((pts.shape[0],), 0.9)
            if self.noise:
                rng = np.random.default_rng(zlib.crc32(key))
                rot = Rotation.from_rotvec(rng.normal(size=(len(p), 3)) * self.noise * 100 * 0.35)
                p[:, :3, :3] = torch.as_tensor(rot.as_matrix(), dtype=p.dtype) @ p[:, :3, :3]
                p[:, :3, 3] += torch.as_tensor(rng.normal(size=(len(p), 3)) * self.noise, dtype=p.dtype)
                score = torch.as_tensor(rng.uniform(size=len(p)), dtype=torch.float32)
            poses.append(p)
            scores.append(score)
        out = SimpleNamespace(
            points=points,
            poses=torch.stack(poses),
            score=torch.stack(scores),
            width_logits=torch.stack(width_logits),
        )
        if self.baseline is not None:
            out.baseline = torch.tensor(self.baseline).expand(*points.shape[:2], 3)
        return out


def _width_labels(data: Path, radius: float) -> list[tuple[bytes, np.ndarray, np.ndarray, np.ndarray]]:
    """(view key, positive (N,) bool, label width (N,) metres, label closing axis (N, 3)) of every val view,
    by explicit distances."""
    ds = ViewDataset(data, "val")
    samples = TrainingSamples(ds)
    out = []
    for i in range(len(ds)):
        s = samples[i]
        pts = np.asarray(s["points"], dtype=np.float64)
        pairs = np.asarray(s["contact_points"], dtype=np.float64)  # (G, 2, 3)
        contacts = np.concatenate([pairs[:, 0], pairs[:, 1]])
        widths = np.tile(np.linalg.norm(pairs[:, 0] - pairs[:, 1], axis=1), 2)
        axis = pairs[:, 1] - pairs[:, 0]
        axis = np.tile(axis / np.linalg.norm(axis, axis=1, keepdims=True), (2, 1))
        d = np.linalg.norm(pts[:, None] - contacts[None], axis=2)
        nearest = d.argmin(axis=1)
        key = pts[0].astype(np.float32).tobytes()
        out.append((key, d.min(axis=1) < radius, widths[nearest], axis[nearest]))
    return out


def test_metrics_equal_a_brute_force_reference(data) -> None:
    config = EvalConfig(
        split="val", top_k=(1, 5), score_thresholds=(0.45, 0.55), table_free=False, batch_size=2
    )
    views = _labels(data)
    net = _Oracle(views, noise=0.012)
    res = evaluate_grasp_network(net, data, config)
    ref: dict[str, dict[str, float]] = {}
    for cat, pts, labels in views:
        with torch.no_grad():
            out = net(pts[None])
        pred, score = out.poses[0].double().numpy(), out.score[0].double().numpy()
        lab = labels.double().numpy()
        r = ref.setdefault(cat, {"views": 0, "labels": 0})
        r["views"] += 1
        r["labels"] += len(lab)
        for k, t in ((1, 0.45), (5, 0.55)):
            ph, pc, ch = _brute_force(pred, score, lab, k, t)
            r[f"ph{k}"] = r.get(f"ph{k}", 0) + ph
            r[f"pc{k}"] = r.get(f"pc{k}", 0) + pc
            r[f"ch{t}"] = r.get(f"ch{t}", 0) + ch
    assert sorted(res["categories"]) == ["apple", "box"]
    for cat, r in ref.items():
        got = res["categories"][cat]
        assert got["views"] == r["views"] == 3
        assert got["label_grasps"] == r["labels"]
        for k in (1, 5):
            assert got[f"precision@{k}"] == pytest.approx(r[f"ph{k}"] / r[f"pc{k}"])
        for t in (0.45, 0.55):
            assert got[f"coverage@{t:g}"] == pytest.approx(r[f"ch{t}"] / r["labels"])
        assert 0 < r["ph5"] < r["pc5"] and 0 < r["ch0.45"] < r["labels"]  # neither all hits nor none
    # groups: the mean over their categories (one category each here)
    g = res["groups"]
    assert g["unseen"]["precision@5"] == res["categories"]["apple"]["precision@5"]
    assert g["seen"]["precision@5"] == res["categories"]["box"]["precision@5"]
    mean = (res["categories"]["apple"]["coverage@0.45"] + res["categories"]["box"]["coverage@0.45"]) / 2
    assert g["all"]["coverage@0.45"] == pytest.approx(mean)
    assert g["all"]["views"] == 6 and g["all"]["categories"] == 2


def test_the_label_grasps_themselves_score_full_precision_and_coverage(data) -> None:
    views = _labels(data)
    assert all(len(v[2]) > 0 for v in views)
    config = EvalConfig(split="val", top_k=(1, 10), score_thresholds=(0.5, 0.95), table_free=False)
    res = evaluate_grasp_network(_Oracle(views), data, config)
    for rates in [*res["categories"].values(), *res["groups"].values()]:
        assert rates["precision@1"] == 1.0 and rates["precision@10"] == 1.0
        assert rates["coverage@0.5"] == 1.0
        assert rates["coverage@0.95"] == 0.0  # nothing scores above 0.95


def test_width_accuracy_and_error_equal_a_brute_force_reference(data) -> None:
    radius = 0.004
    views = _labels(data)
    width = _width_labels(data, radius)
    positives = np.concatenate([w[1] for w in width])
    label_w = np.concatenate([w[2] for w in width])[positives]
    assert 0 < positives.sum() < len(positives)
    label_bin = np.clip(np.searchsorted(WIDTH_BIN_EDGES, label_w, side="right") - 1, 0, 9)
    config = EvalConfig(split="val", table_free=False, label_radius=radius, batch_size=4)
    # all width logits equal: the argmax is bin 0 everywhere
    res = evaluate_grasp_network(_Oracle(views), data, config)
    g = res["groups"]["all"]
    assert g["width_points"] == positives.sum()
    categories = res["categories"].values()
    hits = sum(r["width_accuracy"] * r["width_points"] for r in categories)
    assert hits == pytest.approx(float((label_bin == 0).sum()))
    err = sum(r["width_mae_mm"] * r["width_points"] for r in categories) / 1000
    assert err == pytest.approx(float(np.abs(WIDTH_BIN_VALUES[0] - label_w).sum()), rel=1e-5)
    # the label bin of every point predicted (at negatives too): accuracy 1, error within half a bin
    bins = {k: np.clip(np.searchsorted(WIDTH_BIN_EDGES, w, side="right") - 1, 0, 9) for k, _, w, _ in width}
    res = evaluate_grasp_network(_Oracle(views, width_bins=bins), data, config)
    for rates in [*res["categories"].values(), *res["groups"].values()]:
        assert rates["width_accuracy"] == 1.0
        assert 0 <= rates["width_mae_mm"] <= 1000 * float(np.diff(WIDTH_BIN_EDGES).max()) / 2 + 1e-6
    assert "all width_accuracy" in format_table({"oracle": res})
    # every point predicted to close along +x: the aligned points are those whose label axis is within
    # 30 degrees of x (either sign); the label bin is predicted everywhere, so all of them are hits
    assert math.isnan(res["groups"]["all"]["width_accuracy_aligned"])  # no baseline predicted
    res = evaluate_grasp_network(_Oracle(views, width_bins=bins, baseline=(1.0, 0.0, 0.0)), data, config)
    axes = np.concatenate([w[3] for w in width])[positives]
    aligned = np.abs(axes[:, 0]) >= math.cos(math.radians(30.0))
    assert 0 < aligned.sum() < len(aligned)
    got = sum(r["width_aligned_share"] * r["width_points"] for r in res["categories"].values())
    assert got == pytest.approx(float(aligned.sum()))
    assert all(r["width_accuracy_aligned"] == 1.0 for r in res["categories"].values()
               if r["width_aligned_share"] > 0)
    with pytest.raises(ValueError, match="label_radius"):
        EvalConfig(label_radius=0)


def test_view_stride_takes_every_nth_view_of_each_shard(data, net) -> None:
    res = evaluate_grasp_network(net, data, EvalConfig(split="val", view_stride=2, table_free=False))
    assert res["groups"]["all"]["views"] == 4  # views 0 and 2 of two 3-view shards
    assert "precision@10" in format_table({"tiny": res})


def test_bad_config_and_inputs_name_the_argument(data, net) -> None:
    with pytest.raises(ValueError, match="top_k"):
        EvalConfig(top_k=(0,))
    with pytest.raises(ValueError, match="score_thresholds"):
        EvalConfig(score_thresholds=(1.5,))
    with pytest.raises(ValueError, match="view_stride"):
        EvalConfig(view_stride=0)
    with pytest.raises(ValueError, match="split"):
        evaluate_grasp_network(net, data, EvalConfig(split="test"))
    with pytest.raises(ValueError, match="model"):
        evaluate_grasp_network("net", data)  # type: ignore[arg-type]


def test_cli_evaluates_checkpoints_and_writes_json_and_charts(data, net, tmp_path, capsys) -> None:
    ckpt = save_model(net, tmp_path / "ckpt")
    out = tmp_path / "eval"
    rc = main(["train", "evaluate", f"tiny={ckpt}", str(ckpt), "--data", str(data), "--split", "val",
               "--all-labels", "--out", str(out), "--no-progress", "--top-k", "3"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| tiny |" in text and "| ckpt |" in text
    saved = json.loads((out / "evaluation.json").read_text())
    assert set(saved["networks"]) == {"tiny", "ckpt"}
    a, b = (saved["networks"][n]["groups"]["all"] for n in ("tiny", "ckpt"))
    assert a == b  # the same network twice
    assert saved["config"]["top_k"] == [3]
    for name in ("evaluation_precision3.png", "evaluation_coverage0.5.png", "evaluation_coverage0.2.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert main(["train", "evaluate", str(ckpt), "--data", str(data), "--split", "nosuch"]) == 2
    assert "nosuch" in capsys.readouterr().err


def test_a_shipped_weights_name_wins_over_a_folder_of_that_name(net, tmp_path, monkeypatch) -> None:
    from pcfgrasp.models.pretrained import pretrained_paths
    from pcfgrasp.training.cli import _load_grasp_network

    if not pretrained_paths("default")["grasp"].is_file():
        pytest.skip("no shipped weights installed")
    save_model(net, tmp_path / "default")
    monkeypatch.chdir(tmp_path)
    shipped = _load_grasp_network("default", "cpu", None)
    folder = _load_grasp_network("./default", "cpu", None)
    assert shipped.config.num_points == 1024
    assert folder.config.num_points == net.config.num_points != 1024


class _Shifted(torch.nn.Module):
    """A stand-in completion network: its input moved by a fixed offset (an analytic reference)."""

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return points + torch.tensor([0.003, -0.001, 0.002])


def test_completion_chamfer_per_category_matches_brute_force(data) -> None:
    from scipy.spatial import cKDTree

    from pcfgrasp.data.objects import UNSEEN_CATEGORIES
    from pcfgrasp.training.evaluate import evaluate_completion_network

    res = evaluate_completion_network(_Shifted(), data, EvalConfig(split="val", batch_size=2))
    ds = ViewDataset(data, "val")
    samples = TrainingSamples(ds)
    per_cat: dict[str, list[float]] = {}
    for i, cat in enumerate(view_categories(ds)):
        s = samples[i]
        pred = np.asarray(s["points"], np.float64) + np.array([0.003, -0.001, 0.002])
        target = np.asarray(s["completion"], np.float64)
        d1 = cKDTree(target).query(pred)[0].mean()
        d2 = cKDTree(pred).query(target)[0].mean()
        per_cat.setdefault(cat, []).append(1000.0 * (d1 + d2) / 2)
    assert set(res["categories"]) == set(per_cat) and "apple" in per_cat
    for cat, values in per_cat.items():
        got = res["categories"][cat]
        assert got["views"] == len(values)
        assert got["chamfer_l1_mm"] == pytest.approx(np.mean(values), rel=1e-4)
    unseen = [np.mean(v) for c, v in per_cat.items() if c in UNSEEN_CATEGORIES]
    assert res["groups"]["unseen"]["chamfer_l1_mm"] == pytest.approx(np.mean(unseen), rel=1e-4)
    assert res["groups"]["all"]["chamfer_l1_mm"] == pytest.approx(
        np.mean([np.mean(v) for v in per_cat.values()]), rel=1e-4
    )
    with pytest.raises(ValueError, match=r"config\.split"):
        evaluate_completion_network(_Shifted(), data, EvalConfig(split="nope"))


def test_cli_evaluates_a_completion_network(data, tmp_path, capsys) -> None:
    from _helpers import tiny_completion

    torch.manual_seed(0)
    comp = save_model(build_model(tiny_completion()), tmp_path / "comp.safetensors")
    grasp = save_model(build_model(tiny_grasp("pointnet")), tmp_path / "pn")
    out = tmp_path / "eval"
    assert main(["train", "evaluate", f"pcn={comp}", "--data", str(data), "--split", "val",
                 "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "chamfer_l1_mm" in text and "| pcn |" in text
    saved = json.loads((out / "evaluation.json").read_text())
    assert saved["networks"]["pcn"]["groups"]["all"]["chamfer_l1_mm"] > 0
    assert (out / "evaluation_chamfer_l1_mm.png").stat().st_size > 0
    assert main(["train", "evaluate", f"pcn={comp}", f"pn={grasp}", "--data", str(data), "--split", "val",
                 "--no-progress"]) == 2
    assert "separate calls" in capsys.readouterr().err
