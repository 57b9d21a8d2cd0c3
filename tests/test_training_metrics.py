from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pcfgrasp.geometry import grasp_from_poses, make_transform, random_rotation
from pcfgrasp.training.metrics import (
    batch_grasp_metrics,
    chamfer_l1,
    grasp_coverage,
    grasp_precision,
    label_grasp_poses,
    match_matrix,
    pose_errors,
    width_bin_counts,
    width_label_consistency,
)

RZ_PI = np.diag([-1.0, -1.0, 1.0])


def _poses(n: int, rng: np.random.Generator) -> np.ndarray:
    return make_transform(random_rotation(n, rng), rng.normal(scale=0.05, size=(n, 3)))


def _perturbed(base: np.ndarray, rng: np.random.Generator, max_deg: float, max_t: float) -> np.ndarray:
    """Poses near ``base``: random small rotations and shifts, half of them also turned 180 deg about z."""
    out = base.copy()
    for i in range(len(base)):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rot = Rotation.from_rotvec(axis * math.radians(rng.uniform(0, max_deg))).as_matrix()
        r = base[i, :3, :3] @ rot
        if rng.random() < 0.5:
            r = r @ RZ_PI
        out[i, :3, :3] = r
        out[i, :3, 3] = base[i, :3, 3] + rng.normal(size=3) / math.sqrt(3) * rng.uniform(0, max_t)
    return out


def _brute_errors(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dist = np.zeros((len(a), len(b)))
    ang = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        for j in range(len(b)):
            dist[i, j] = np.linalg.norm(a[i, :3, 3] - b[j, :3, 3])
            rel = a[i, :3, :3].T @ b[j, :3, :3]
            ang[i, j] = min(
                Rotation.from_matrix(rel).magnitude(), Rotation.from_matrix(rel @ RZ_PI).magnitude()
            )
    return dist, ang


def _brute_match(a: np.ndarray, b: np.ndarray, max_d: float, max_a: float) -> np.ndarray:
    d, g = _brute_errors(a, b)
    return (d <= max_d) & (g <= max_a)


def test_pose_errors_match_brute_force_with_symmetry() -> None:
    rng = np.random.default_rng(0)
    a = _poses(7, rng)
    b = np.concatenate([_poses(5, rng), _perturbed(a[:4], rng, 40.0, 0.03)])
    dist, ang = pose_errors(torch.from_numpy(a), torch.from_numpy(b))
    bd, ba = _brute_errors(a, b)
    np.testing.assert_allclose(dist.numpy(), bd, atol=1e-9)
    np.testing.assert_allclose(ang.numpy(), ba, atol=1e-6)
    # The flipped gripper is the same grasp; without the symmetry it is 180 degrees away.
    flipped = a.copy()
    flipped[:, :3, :3] = a[:, :3, :3] @ RZ_PI
    d, g = pose_errors(torch.from_numpy(a), torch.from_numpy(flipped))
    assert torch.allclose(d.diagonal(), torch.zeros(7, dtype=d.dtype)) and g.diagonal().max() < 1e-6
    _, g_plain = pose_errors(torch.from_numpy(a), torch.from_numpy(flipped), symmetric=False)
    np.testing.assert_allclose(g_plain.diagonal().numpy(), math.pi, atol=1e-6)


def test_precision_and_coverage_match_brute_force() -> None:
    rng = np.random.default_rng(1)
    max_d, max_a = 0.02, math.radians(30.0)
    for trial in range(6):
        labels = _poses(int(rng.integers(1, 12)), rng)
        near = _perturbed(labels[rng.integers(0, len(labels), size=15)], rng, 50.0, 0.035)
        pred = np.concatenate([near, _poses(10, rng)])
        scores = rng.uniform(size=len(pred))
        top_k = int(rng.integers(1, 30))
        thr = float(rng.uniform(0.2, 0.8))
        m = _brute_match(pred, labels, max_d, max_a)
        order = np.argsort(-scores, kind="stable")[:top_k]
        want_p = (int(m[order].any(axis=1).sum()), min(top_k, len(pred)))
        keep = scores > thr
        want_c = (int(m[keep].any(axis=0).sum()) if keep.any() else 0, len(labels))
        tp, ts, tl = torch.from_numpy(pred), torch.from_numpy(scores), torch.from_numpy(labels)
        assert grasp_precision(tp, ts, tl, top_k, max_d, max_a) == want_p, trial
        assert grasp_coverage(tp, ts, tl, thr, max_d, max_a) == want_c, trial
        assert torch.equal(match_matrix(tp, tl, max_d, max_a), torch.from_numpy(m))
    assert want_p[0] > 0 and want_c[0] > 0  # the near poses do produce hits


def test_edge_cases_and_errors() -> None:
    rng = np.random.default_rng(2)
    p = torch.from_numpy(_poses(4, rng))
    s = torch.tensor([0.9, 0.1, 0.8, 0.2], dtype=torch.float64)
    empty = torch.zeros(0, 4, 4, dtype=torch.float64)
    assert grasp_precision(p, s, empty) == (0, 4)  # no label grasps: every selection is a miss
    assert grasp_coverage(p, s, empty) == (0, 0)
    assert grasp_coverage(p, torch.zeros(4, dtype=torch.float64), p) == (0, 4)  # nothing above threshold
    assert grasp_precision(p, s, p, top_k=2) == (2, 2)
    with pytest.raises(ValueError, match="scores"):
        grasp_precision(p, s[:3], p)
    with pytest.raises(ValueError, match="top_k"):
        grasp_precision(p, s, p, top_k=0)
    with pytest.raises(ValueError, match="pred"):
        pose_errors(torch.zeros(3, 3), p)
    with pytest.raises(ValueError, match="max_angle"):
        match_matrix(p, p, max_angle=4.0)


def test_label_poses_and_batch_metrics() -> None:
    rng = np.random.default_rng(3)
    g = 6
    c0 = rng.normal(scale=0.05, size=(2, g, 3))
    base = rng.normal(size=(2, g, 3))
    base /= np.linalg.norm(base, axis=-1, keepdims=True)
    width = rng.uniform(0.01, 0.07, size=(2, g))
    appr = rng.normal(size=(2, g, 3))
    appr -= (appr * base).sum(-1, keepdims=True) * base
    appr /= np.linalg.norm(appr, axis=-1, keepdims=True)
    pairs = torch.from_numpy(np.stack([c0, c0 + width[..., None] * base], axis=2))
    poses = label_grasp_poses(pairs, torch.from_numpy(appr))
    c, a, b = grasp_from_poses(poses, torch.from_numpy(width))
    np.testing.assert_allclose(c.numpy(), c0, atol=1e-9)
    np.testing.assert_allclose(a.numpy(), appr, atol=1e-9)
    np.testing.assert_allclose(b.numpy(), base, atol=1e-9)

    valid = torch.ones(2, g, dtype=torch.bool)
    valid[1, 4:] = False  # padding
    pred = torch.cat([poses, torch.from_numpy(_poses(10, rng)).expand(2, -1, -1, -1)], dim=1)
    scores = torch.from_numpy(rng.uniform(size=(2, pred.shape[1])))
    got = batch_grasp_metrics(
        pred, scores, pairs, torch.from_numpy(appr), valid, top_k=5, score_threshold=0.3
    )
    want = {"precision_hits": 0, "precision_count": 0, "coverage_hits": 0, "coverage_count": 0}
    for i in range(2):
        lab = poses[i][valid[i]]
        h, n = grasp_precision(pred[i], scores[i], lab, 5)
        want["precision_hits"] += h
        want["precision_count"] += n
        h, n = grasp_coverage(pred[i], scores[i], lab, 0.3)
        want["coverage_hits"] += h
        want["coverage_count"] += n
    assert got == want and want["coverage_count"] == g + 4


def test_chamfer_l1_brute_force() -> None:
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(2, 30, 3)), rng.normal(size=(2, 45, 3))
    got = chamfer_l1(torch.from_numpy(a), torch.from_numpy(b))
    d = np.linalg.norm(a[:, :, None] - b[:, None], axis=-1)
    want = (d.min(axis=2).mean(axis=1) + d.min(axis=1).mean(axis=1)) / 2
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-5)


def test_label_grasps_moved_to_the_points_score_perfectly(tmp_path) -> None:
    """Labels (training) and metrics (validation) agree on frames and gripper conventions."""
    from _helpers import tiny_data
    from pcfgrasp.training.dataset import TrainingSamples, ViewDataset, collate_views
    from pcfgrasp.training.labels import expand_contact_pairs, point_labels
    from pcfgrasp.training.losses import label_poses

    data = tiny_data(tmp_path / "data", train=1, val=1, views=3)
    samples = TrainingSamples(ViewDataset(data, "val"), None)
    batch = collate_views([samples[(0, i)] for i in range(3)])
    contacts = expand_contact_pairs(batch.contact_pairs, batch.approach, batch.valid)
    labels = point_labels(batch.points, contacts, radius=0.005)
    assert bool((labels.num_positive >= 10).all())
    poses = label_poses(batch.points, labels)
    eye = torch.eye(4).expand_as(poses)
    poses = torch.where(labels.positive[..., None, None], poses, eye + 1.0)  # negatives: far away, invalid
    scores = labels.positive.float()
    m = batch_grasp_metrics(poses, scores, batch.contact_pairs, batch.approach, batch.valid, top_k=10)
    assert m["precision_hits"] == m["precision_count"] == 30
    # Coverage: exactly the label grasps with a contact within the label radius of some point.
    near = torch.cdist(batch.contact_pairs.flatten(1, 2), batch.points).amin(-1) < 0.005  # (B, 2G)
    want = int(near.view(3, -1, 2).any(-1)[batch.valid].sum())
    assert m["coverage_hits"] == want and m["coverage_count"] == int(batch.valid.sum())


def test_width_bin_counts_analytic_case() -> None:
    from pcfgrasp.geometry import WIDTH_BIN_VALUES

    logits = torch.zeros(1, 4, 10)
    logits[0, 0, 2] = 3.0  # predicts bin 2
    logits[0, 1, 5] = 1.0  # predicts bin 5
    logits[0, 2, 9] = 1.0  # predicts bin 9, but the point is negative
    label_bin = torch.tensor([[2, 4, 9, 0]])
    label_width = torch.tensor([[0.02, 0.04, 0.07, 0.0]])
    positive = torch.tensor([[True, True, False, True]])
    got = width_bin_counts(logits, label_bin, label_width, positive)
    assert got["width_count"] == 3 and got["width_hits"] == 2  # points 0 and 3 (bin 0 = argmax of zeros)
    expected = abs(WIDTH_BIN_VALUES[2] - 0.02) + abs(WIDTH_BIN_VALUES[5] - 0.04) + WIDTH_BIN_VALUES[0]
    assert got["width_abs_error"] == pytest.approx(expected, rel=1e-6)
    empty = width_bin_counts(logits, label_bin, label_width, torch.zeros(1, 4, dtype=torch.bool))
    assert empty == {"width_hits": 0.0, "width_count": 0.0, "width_abs_error": 0.0}
    with pytest.raises(ValueError, match="width_logits"):
        width_bin_counts(logits[..., :9], label_bin, label_width, positive)
    with pytest.raises(ValueError, match="positive"):
        width_bin_counts(logits, label_bin, label_width, positive[:, :3])
    # closing axes: point 0 predicted 20 degrees off its label (aligned), point 1 at 90 degrees, point 3
    # antiparallel (the same axis: aligned); only aligned positives count, hits among them: points 0, 3
    a = math.radians(20.0)
    label_dir = torch.tensor([[[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]])
    pred_dir = torch.tensor([[[math.cos(a), math.sin(a), 0], [0, 1.0, 0], [1.0, 0, 0], [0, -1.0, 0]]])
    both = width_bin_counts(logits, label_bin, label_width, positive, pred_dir, label_dir)
    assert both["width_aligned_count"] == 2 and both["width_aligned_hits"] == 2
    tight = width_bin_counts(logits, label_bin, label_width, positive, pred_dir, label_dir, math.radians(10))
    assert tight["width_aligned_count"] == 1 and tight["width_aligned_hits"] == 1
    with pytest.raises(ValueError, match="baseline"):
        width_bin_counts(logits, label_bin, label_width, positive, pred_dir, None)
    with pytest.raises(ValueError, match="label_baseline"):
        width_bin_counts(logits, label_bin, label_width, positive, pred_dir, label_dir[:, :3])


def _consistency_brute(points, cpts, cwidth, cvalid, label_bin, positive, radius):
    """Per positive point, a Python loop over the contacts: their bins within the radius, then whether the
    label bin is among the most common."""
    from pcfgrasp.geometry import WIDTH_BIN_EDGES, WIDTH_BIN_VALUES

    edges = [float(e) for e in WIDTH_BIN_EDGES[1:-1]]
    hits = count = 0
    for i in range(points.shape[0]):
        for j in range(points.shape[1]):
            if not positive[i, j]:
                continue
            count += 1
            hist = [0] * len(WIDTH_BIN_VALUES)
            for k in range(cpts.shape[1]):
                if cvalid[i, k] and float(np.linalg.norm(points[i, j] - cpts[i, k])) < radius:
                    hist[sum(float(cwidth[i, k]) >= e for e in edges)] += 1
            hits += max(hist) > 0 and hist[int(label_bin[i, j])] == max(hist)
    return hits, count


def test_width_label_consistency_matches_brute_force() -> None:
    from pcfgrasp.training.labels import ContactSet, point_labels

    rng = np.random.default_rng(5)
    b, n, c, radius = 2, 60, 600, 0.012
    points = rng.uniform(-0.03, 0.03, size=(b, n, 3))
    cpts = rng.uniform(-0.03, 0.03, size=(b, c, 3))
    cwidth = rng.choice([0.004, 0.02, 0.06], size=(b, c))  # three bins, so ties and majorities both occur
    cvalid = rng.random((b, c)) < 0.8
    t = {k: torch.from_numpy(v) for k, v in dict(p=points, cp=cpts, w=cwidth, v=cvalid).items()}
    zeros = torch.zeros(b, c, 3, dtype=torch.float64)
    lab = point_labels(t["p"], ContactSet(t["cp"], zeros, zeros, t["w"], t["v"]), radius)
    got = width_label_consistency(t["p"], t["cp"], t["w"], t["v"], lab.width_bin, lab.positive, radius)
    hits, count = _consistency_brute(points, cpts, cwidth, cvalid, lab.width_bin.numpy(),
                                     lab.positive.numpy(), radius)
    assert count > 20 and 0 < hits < count  # a test that can fail: neither all nor none consistent
    assert got == {"width_consistent": float(hits), "width_count": float(count)}


def test_width_label_consistency_analytic_case() -> None:
    # one point, three contacts within 1 cm: two of width 2 cm, one (the nearest) of 6 cm
    p = torch.zeros(1, 1, 3)
    cp = torch.tensor([[[0.001, 0.0, 0.0], [0.004, 0.0, 0.0], [0.0, 0.005, 0.0]]])
    w = torch.tensor([[0.06, 0.02, 0.02]])
    v = torch.ones(1, 3, dtype=torch.bool)
    pos = torch.ones(1, 1, dtype=torch.bool)
    from pcfgrasp.geometry import width_to_bin

    nearest_bin = width_to_bin(torch.tensor([[0.06]]))
    assert width_label_consistency(p, cp, w, v, nearest_bin, pos, 0.01)["width_consistent"] == 0.0
    assert width_label_consistency(p, cp, w, v, width_to_bin(torch.tensor([[0.02]])), pos, 0.01) == {
        "width_consistent": 1.0, "width_count": 1.0}
    # the two 2 cm contacts invalid: the nearest's bin is the only one left
    v2 = torch.tensor([[True, False, False]])
    assert width_label_consistency(p, cp, w, v2, nearest_bin, pos, 0.01)["width_consistent"] == 1.0
    with pytest.raises(ValueError, match="contact_width"):
        width_label_consistency(p, cp, w[:, :2], v, nearest_bin, pos, 0.01)
    with pytest.raises(ValueError, match="radius"):
        width_label_consistency(p, cp, w, v, nearest_bin, pos, 0.0)
