"""Per-point labels (against brute force, and back to the original grasps) and the grasp losses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pcfgrasp.geometry import (
    GRIPPER_DEPTH,
    WIDTH_BIN_VALUES,
    WIDTH_BIN_WEIGHTS,
    grasp_poses,
    make_transform,
    random_rotation,
    width_to_bin,
)
from pcfgrasp.gripper import PANDA
from pcfgrasp.models import GraspNetConfig, build_model
from pcfgrasp.training import (
    LossConfig,
    expand_contact_pairs,
    grasp_losses,
    label_poses,
    point_labels,
)
from pcfgrasp.training.losses import (
    _nearest_distance,
    adds_loss,
    approach_loss,
    baseline_loss,
    control_points,
    score_loss,
    width_loss,
)

RZ_PI = torch.tensor([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]], dtype=torch.float64)


def _grasps(b: int, g: int, seed: int, widths: np.ndarray | None = None):
    """Random grasp poses (B, G, 4, 4), widths and their contact pairs (B, G, 2, 3), float64."""
    rng = np.random.default_rng(seed)
    rot = random_rotation(b * g, rng).reshape(b, g, 3, 3)
    t = rng.uniform(-0.15, 0.15, size=(b, g, 3))
    poses = make_transform(rot, t)
    w = rng.uniform(0.005, 0.079, size=(b, g)) if widths is None else widths
    base, appr = poses[..., :3, 0], poses[..., :3, 2]
    c0 = t - (w[..., None] / 2) * base + GRIPPER_DEPTH * appr
    c1 = c0 + w[..., None] * base
    pairs = np.stack([c0, c1], axis=2)
    return torch.from_numpy(poses), torch.from_numpy(w), torch.from_numpy(pairs)


def test_expand_contact_pairs() -> None:
    _, w, pairs = _grasps(2, 5, 0)
    approach = torch.randn(2, 5, 3, dtype=torch.float64) * 3
    cs = expand_contact_pairs(pairs, approach)
    assert cs.points.shape == (2, 10, 3) and cs.valid.all()
    torch.testing.assert_close(cs.points[:, :5], pairs[:, :, 0])
    torch.testing.assert_close(cs.points[:, 5:], pairs[:, :, 1])
    torch.testing.assert_close(cs.baseline[:, :5], -cs.baseline[:, 5:])
    torch.testing.assert_close(cs.width, torch.cat([w, w], 1))
    # the baseline of each contact points at the other contact
    other = cs.points[:, :5] + cs.width[:, :5, None] * cs.baseline[:, :5]
    torch.testing.assert_close(other, cs.points[:, 5:])
    torch.testing.assert_close(cs.approach.norm(dim=-1), torch.ones(2, 10, dtype=torch.float64))
    with pytest.raises(ValueError, match="contact_pairs"):
        expand_contact_pairs(pairs[..., 0, :], approach)
    with pytest.raises(ValueError, match="approach"):
        expand_contact_pairs(pairs, approach[:, :3])


@pytest.mark.parametrize("radius", [0.002, 0.005])
def test_positive_mask_and_labels_match_brute_force(radius: float) -> None:
    b, g, n = 3, 40, 600
    _, _, pairs = _grasps(b, g, 1)
    approach = torch.randn(b, g, 3, dtype=torch.float64)
    valid = torch.ones(b, g, dtype=torch.bool)
    valid[1, 25:] = False  # padding in sample 1
    cs = expand_contact_pairs(pairs, approach, valid)
    gen = torch.Generator().manual_seed(2)
    pts = (torch.rand(b, n, 3, generator=gen, dtype=torch.float64) - 0.5) * 0.3
    # put many points near contacts (some just inside, some just outside the radius)
    near = cs.points[:, torch.randint(0, 2 * g, (n // 2,), generator=gen)]
    offs = F.normalize(torch.randn(near.shape, generator=gen, dtype=torch.float64), dim=-1)
    offs = offs * torch.rand((*near.shape[:-1], 1), generator=gen, dtype=torch.float64) * 2 * radius
    pts[:, : n // 2] = near + offs
    lab = point_labels(pts, cs, radius=radius)

    P, C, V = pts.numpy(), cs.points.numpy(), cs.valid.numpy()
    n_pos = 0
    for i in range(b):
        d2 = ((P[i][:, None, :] - C[i][None, :, :]) ** 2).sum(-1)
        d2[:, ~V[i]] = np.inf
        j = d2.argmin(axis=1)
        dmin = d2[np.arange(n), j]
        pos = dmin < radius * radius
        n_pos += pos.sum()
        np.testing.assert_array_equal(lab.positive[i].numpy(), pos)
        np.testing.assert_array_equal(lab.nearest[i].numpy(), j)
        np.testing.assert_allclose(lab.distance[i].numpy(), np.sqrt(dmin), rtol=1e-12)
        np.testing.assert_allclose(lab.baseline[i].numpy()[pos], cs.baseline[i].numpy()[j[pos]])
        np.testing.assert_allclose(lab.approach[i].numpy()[pos], cs.approach[i].numpy()[j[pos]])
        np.testing.assert_allclose(lab.width[i].numpy()[pos], cs.width[i].numpy()[j[pos]])
        bins = width_to_bin(cs.width[i].numpy()[j[pos]])
        np.testing.assert_array_equal(lab.width_bin[i].numpy()[pos], bins)
        np.testing.assert_array_equal(lab.width_one_hot[i].numpy()[pos], np.eye(10)[bins])
        # negatives carry no labels
        assert not lab.baseline[i][~torch.from_numpy(pos)].any()
        assert not lab.width_one_hot[i][~torch.from_numpy(pos)].any()
    assert 0 < n_pos < b * n  # both kinds occur
    padding = torch.nonzero(~cs.valid[1]).squeeze(1)
    assert not torch.isin(lab.nearest[1], padding).any()  # padding is never picked


def test_no_contacts_gives_all_negative() -> None:
    _, _, pairs = _grasps(2, 4, 3)
    cs = expand_contact_pairs(pairs, torch.ones(2, 4, 3, dtype=torch.float64),
                              valid=torch.tensor([[True] * 4, [False] * 4]))
    lab = point_labels(cs.points.clone(), cs, radius=0.002)
    assert lab.positive[0].all() and not lab.positive[1].any()
    assert (lab.nearest[1] == -1).all() and torch.isinf(lab.distance[1]).all()
    with pytest.raises(ValueError, match="radius"):
        point_labels(cs.points, cs, radius=0.0)
    with pytest.raises(ValueError, match="points"):
        point_labels(cs.points[0], cs)


def test_decoding_labels_reproduces_the_original_grasps() -> None:
    b, g = 2, 30
    poses, w, pairs = _grasps(b, g, 4)
    cs = expand_contact_pairs(pairs, poses[..., :3, 2])
    # network points: every contact exactly, plus random clutter far from the grasps
    pts = torch.cat([cs.points, torch.full((b, 50, 3), 5.0, dtype=torch.float64)], dim=1)
    lab = point_labels(pts, cs, radius=0.002)
    assert lab.positive[:, : 2 * g].all() and not lab.positive[:, 2 * g:].any()
    decoded = grasp_poses(pts, lab.approach, lab.baseline, lab.width)
    # at the first contact: the original grasp; at the second: the same grasp turned 180 deg about z
    torch.testing.assert_close(decoded[:, :g], poses, atol=1e-9, rtol=0)
    torch.testing.assert_close(decoded[:, g: 2 * g], poses @ RZ_PI, atol=1e-9, rtol=0)
    # both grippers put their pads on the two contacts
    for i in range(b):
        for k in (0, g):
            pads = PANDA.finger_pad_centers(float(w[i, 0]))
            p = pads @ decoded[i, k, :3, :3].numpy().T + decoded[i, k, :3, 3].numpy()
            want = {tuple(np.round(c, 9)) for c in pairs[i, 0].numpy()}
            assert {tuple(np.round(c, 9)) for c in p} == want


def test_label_poses_use_bin_widths() -> None:
    b, g = 1, 20
    bins = np.arange(g) % 10
    poses, _, pairs = _grasps(b, g, 5, widths=WIDTH_BIN_VALUES[bins][None])
    cs = expand_contact_pairs(pairs, poses[..., :3, 2])
    lab = point_labels(cs.points.clone(), cs)
    np.testing.assert_array_equal(lab.width_bin[0, :g].numpy(), bins)
    torch.testing.assert_close(label_poses(cs.points, lab)[:, :g], poses, atol=1e-9, rtol=0)


# ------------------------------------------------------------------------------------------------ losses


def _labelled_example(seed: int = 6):
    """Points, labels and the label poses of one random batch with positives and negatives (float32)."""
    b, g, n = 2, 24, 200
    poses, _, pairs = _grasps(b, g, seed)
    cs = expand_contact_pairs(pairs.float(), poses[..., :3, 2].float())
    gen = torch.Generator().manual_seed(seed)
    pts = (torch.rand(b, n, 3, generator=gen) - 0.5) * 0.3
    pts[:, : 2 * g] = cs.points
    lab = point_labels(pts, cs, radius=0.002)
    return pts, lab, label_poses(pts, lab)


def test_adds_zero_at_the_labels_and_invariant_to_gripper_symmetry() -> None:
    _pts, lab, gt = _labelled_example()
    # predictions at negative points (degenerate label poses there) are weighted by a zero score
    score = torch.rand(lab.positive.shape) * lab.positive
    assert adds_loss(gt, score, gt, lab.positive) == 0
    # predictions equal to the symmetric label grasps (turned 180 deg about the approach)
    flipped = gt @ RZ_PI.float()
    assert adds_loss(flipped, score, gt, lab.positive) < 1e-6
    # ... which is far in the non-symmetric control-point distance, so symmetry really is handled
    pos = lab.positive
    assert (control_points(flipped[pos]) - control_points(gt[pos])).norm(dim=-1).min() > 0.1
    # the min runs over all positive label grasps of a sample: a permutation of them is still zero
    perm = gt.clone()
    for i in range(gt.shape[0]):
        idx = torch.nonzero(pos[i]).squeeze(1)
        perm[i, idx] = gt[i, idx.flip(0)]
        perm[i, ~pos[i]] = gt[i, idx[0]]  # negatives predict some positive label grasp
    assert adds_loss(perm, torch.rand(pos.shape), gt, pos) < 1e-6


@pytest.mark.parametrize("share", [0.6, 0.15, 0.95])  # sparse labels: the search runs on the valid rows
def test_nearest_distance_matches_brute_force(share: float) -> None:
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(3, 40, 15, generator=gen, dtype=torch.float64).float().requires_grad_(True)
    y = torch.randn(3, 30, 15, generator=gen)
    y_sym = torch.randn(3, 30, 15, generator=gen)
    valid = torch.rand(3, 30, generator=gen) < share
    y_sym[0, 5] = y[0, 5]  # an exact tie between a label and its symmetric twin: the label wins
    x.data[0, 0] = y[0, 5] + 1e-3
    valid[0, 5] = True
    valid[2] = False  # a sample without labels: any index, finite distances (its loss is masked)
    dist, idx = _nearest_distance(x, y, y_sym, valid)
    assert torch.isfinite(dist).all() and ((idx >= 0) & (idx < 30)).all()
    for b in range(2):
        for i in range(40):
            best = (math.inf, -1)
            for j in torch.nonzero(valid[b]).squeeze(1).tolist():
                for cand in (y[b, j], y_sym[b, j]):
                    d = float((x[b, i].detach().double() - cand.double()).norm())
                    if d < best[0] - 1e-9:
                        best = (d, j)
            assert int(idx[b, i]) == best[1]
            assert abs(float(dist[b, i]) - best[0]) < 1e-5
    assert int(idx[0, 0]) == 5
    dist.sum().backward()  # differentiable in x (the chosen pair recomputed exactly)
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_adds_value_gradient_and_score_weighting() -> None:
    _pts, lab, gt = _labelled_example()
    shift = torch.zeros(4, 4)
    shift[:3, 3] = torch.tensor([0.01, 0.0, 0.0])
    pred = (gt + shift).requires_grad_(True)  # every prediction 1 cm off along x
    score = (0.5 * lab.positive.float()).requires_grad_(True)  # zero at the (degenerate) negatives
    loss = adds_loss(pred, score, gt, lab.positive)
    # each prediction's nearest label is its own (1 cm off in all five points: sqrt(5) cm) or closer
    bound = 0.5 * math.sqrt(5) * 0.01 * float(lab.positive.float().mean())
    assert 0 < float(loss.detach()) <= bound + 1e-7
    loss.backward()
    assert pred.grad.abs().sum() > 0 and score.grad.abs().sum() > 0
    torch.testing.assert_close(adds_loss(pred, score * 2, gt, lab.positive), 2 * loss)
    # no positives: no loss
    assert adds_loss(pred, score, gt, torch.zeros_like(lab.positive)) == 0


def test_score_and_width_losses_match_their_formulas() -> None:
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 50, generator=gen)
    pos = torch.rand(3, 50, generator=gen) > 0.7
    bce = -(pos * F.logsigmoid(logits) + (~pos) * F.logsigmoid(-logits))
    top7 = bce.sort(1, descending=True).values[:, :7].mean()
    torch.testing.assert_close(score_loss(logits, pos, topk=7), top7)
    torch.testing.assert_close(score_loss(logits, pos, topk=512), bce.mean())  # k clipped to N

    _, lab, _ = _labelled_example()
    wl = torch.randn(lab.width_one_hot.shape, generator=gen)
    y = lab.width_one_hot
    per_bin = -(y * F.logsigmoid(wl) + (1 - y) * F.logsigmoid(-wl)) * torch.tensor(WIDTH_BIN_WEIGHTS).float()
    per_point = per_bin.mean(-1) * lab.positive
    want = (per_point.sum(1) / lab.positive.sum(1).clamp_min(1)).mean()
    torch.testing.assert_close(width_loss(wl, lab), want)
    # the softmax cross-entropy option: -log softmax at the label bin, over the positives
    ce = -F.log_softmax(wl, dim=-1).gather(-1, lab.width_bin.unsqueeze(-1)).squeeze(-1) * lab.positive
    want_ce = (ce.sum(1) / lab.positive.sum(1).clamp_min(1)).mean()
    torch.testing.assert_close(width_loss(wl, lab, LossConfig(width_loss="ce")), want_ce)
    perfect = lab.width_one_hot * 40 - 20
    assert float(width_loss(perfect, lab, LossConfig(width_loss="ce"))) < 1e-6
    with pytest.raises(ValueError, match="width_loss"):
        LossConfig(width_loss="mse")
    assert LossConfig.from_dict(LossConfig(width_loss="ce").to_dict()).width_loss == "ce"


def test_cosine_losses() -> None:
    _, lab, _ = _labelled_example()
    assert baseline_loss(lab.baseline, lab) < 1e-6
    torch.testing.assert_close(baseline_loss(-lab.baseline, lab), torch.tensor(2.0))
    assert approach_loss(lab.approach, lab.baseline, lab) < 1e-6
    torch.testing.assert_close(approach_loss(-lab.approach, lab.baseline, lab), torch.tensor(2.0))


def test_grasp_losses_perfect_prediction_and_total() -> None:
    pts, lab, _gt = _labelled_example()
    values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=torch.float32)
    perfect = {
        "points": pts,
        "baseline": lab.baseline,
        "approach": lab.approach,
        "score_logits": torch.where(lab.positive, 20.0, -20.0),
        "width_logits": lab.width_one_hot * 40 - 20,
        "poses": grasp_poses(pts, lab.approach, lab.baseline, values[lab.width_bin]),
    }
    terms = grasp_losses(perfect, lab)
    assert set(terms) == {"score", "width", "adds", "adds_gt2pred", "baseline", "approach", "total"}
    for k in ("score", "width", "adds", "baseline", "approach", "total"):
        assert float(terms[k]) < 1e-5, k
    noisy = dict(perfect, score_logits=torch.zeros_like(perfect["score_logits"]),
                 baseline=F.normalize(lab.baseline + 0.3, dim=-1))
    cfg = LossConfig(adds_gt2pred_weight=1.0)
    t = grasp_losses(noisy, lab, cfg)
    want = (t["score"] + t["width"] + 10 * t["adds"] + t["adds_gt2pred"] + t["baseline"] + t["approach"])
    torch.testing.assert_close(t["total"], want)
    assert t["score"] > 0.5 and t["baseline"] > 0 and t["adds"] > 0
    with pytest.raises(ValueError, match="labels"):
        grasp_losses(dict(perfect, points=pts[:, :10]), lab)


def test_loss_config() -> None:
    cfg = LossConfig()
    assert cfg.adds_weight == 10 and cfg.topk == 512 and cfg.adds_gt2pred_weight == 0
    assert LossConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="topk"):
        LossConfig(topk=0)
    with pytest.raises(ValueError, match="adds_weight"):
        LossConfig(adds_weight=-1)
    with pytest.raises(ValueError, match="width_bin_weights"):
        LossConfig(width_bin_weights=(1.0, 2.0))
    with pytest.raises(ValueError, match="typo"):
        LossConfig.from_dict({"typo": 1})


@pytest.mark.slow
def test_compact_network_overfits_one_example() -> None:
    """The total loss on one fixed example halves within a bounded number of Adam steps."""
    torch.manual_seed(0)
    net = build_model(GraspNetConfig.compact("pcf"))
    gen = torch.Generator().manual_seed(0)
    size = torch.tensor([0.12, 0.08, 0.06])
    face = torch.randint(0, 3, (1024,), generator=gen)
    x = torch.rand(1024, 3, generator=gen) * size - size / 2
    x[torch.arange(1024), face] = -size[face] / 2
    x = (x - x.mean(0))[None]
    # 48 grasps whose first contact is an object point
    idx = torch.randperm(1024, generator=gen)[:48]
    c0 = x[:, idx]
    base = F.normalize(torch.randn(1, 48, 3, generator=gen), dim=-1)
    width = torch.rand(1, 48, generator=gen) * 0.07 + 0.005
    pairs = torch.stack([c0, c0 + width[..., None] * base], dim=2)
    lab = point_labels(x, expand_contact_pairs(pairs, torch.randn(1, 48, 3, generator=gen)))
    assert lab.positive.sum() >= 48
    opt = torch.optim.Adam(net.trainable_parameters(), lr=1e-3)
    net.train()
    first = None
    for _step in range(60):
        loss = grasp_losses(net(x), lab)["total"]
        value = float(loss.detach())
        if first is None:
            first = value
        if value <= first / 2:
            break
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert value <= first / 2, (first, value, _step)
