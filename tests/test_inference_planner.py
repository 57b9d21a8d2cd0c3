"""GraspPlanner: inputs, pre/post-processing, filters, weights loading, result files, the pipeline bench.

Every network here is a random compact one (``GraspPlanner.random_init``): the tests check the wiring,
frames and invariants, not grasp quality. Network runs are shared through module fixtures to keep the file
fast on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.demo import demo_scene, robot_pose_opposite_camera
from pcfgrasp.inference.filters import closing_region_counts, collision_filter, score_filter
from pcfgrasp.inference.planner import GraspPlanner, lazy_select
from pcfgrasp.inference.preprocess import PreprocessConfig, object_points_from_depth, prepare_points
from pcfgrasp.inference.readers import read_results
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.inference.select import select_grasps
from pcfgrasp.models import save_model
from pcfgrasp.models.pretrained import WeightsNotFoundError, pretrained_paths
from pcfgrasp.observation import Observation


def _object_points(scene) -> np.ndarray:
    """The demo scene's object points with the planner's default preprocessing."""
    obs = scene.observation
    return object_points_from_depth(obs.depth, obs.K, obs.mask)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    # fp32: several tests compare with a plain forward pass (the default precision is "auto")
    cfg = PlannerConfig(precision="fp32")
    return GraspPlanner.random_init("compact", "pcf", seed=0, device="cpu", config=cfg)


@pytest.fixture(scope="module")
def scene():
    return demo_scene("box", seed=1)


@pytest.fixture(scope="module")
def depth_result(planner, scene) -> PlanResult:
    return planner.plan(scene.observation)


def _rigid(poses: np.ndarray) -> None:
    R = poses[:, :3, :3]
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-5)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-5)
    assert np.allclose(poses[:, 3], [0, 0, 0, 1])


# ------------------------------------------------------------------------------------------------ config


def test_config_validation_names_the_field() -> None:
    for kwargs, field in [
        ({"max_grasps": 0}, "max_grasps"),
        ({"precision": "fp16"}, "precision"),
        ({"robot_base_xy": (0.0, float("nan"))}, "robot_base_xy"),
        ({"score_position": "tip"}, "score_position"),
        ({"collision": 1}, "collision"),
        ({"pregrasp_offset": -0.1}, "pregrasp_offset"),
        ({"min_distance": -1.0}, "min_distance"),
        ({"max_filter_checks": 0}, "max_filter_checks"),
        ({"preprocess": "x"}, "preprocess"),
        ({"opening": "half"}, "opening"),
    ]:
        with pytest.raises(ValueError, match=field):
            PlannerConfig(**kwargs)
    cfg = PlannerConfig(preprocess={"z_range": (0.1, 2.0)}, robot_base_xy=[1, 2])
    assert cfg.preprocess.z_range == (0.1, 2.0) and cfg.robot_base_xy == (1.0, 2.0)
    assert cfg.replace(max_grasps=3).max_grasps == 3
    # the robot's straight move from the pre-grasp must lie inside the path the collision filter checks
    with pytest.raises(ValueError, match=r"pregrasp_offset.*collision_approach"):
        PlannerConfig(pregrasp_offset=0.15)
    assert PlannerConfig(pregrasp_offset=0.15, collision_approach=0.15).pregrasp_offset == 0.15
    assert PlannerConfig(pregrasp_offset=0.15, collision=False).pregrasp_offset == 0.15


def test_precision_defaults_to_bf16_where_native(planner, scene, depth_result) -> None:
    from pcfgrasp.models import bf16_supported

    assert PlannerConfig().precision == "auto" and planner.bf16 is False
    auto = planner.with_config(precision="auto")
    r = auto.plan(scene.observation)
    assert r.info["precision"] == ("bf16" if bf16_supported("cpu") else "fp32")
    assert depth_result.info["precision"] == "fp32"
    # bf16 autocast keeps the grasps: same best contacts, scores within bf16 rounding
    assert np.abs(r.scores[:5] - depth_result.scores[:5]).max() < 0.02


def test_planner_rejects_mismatched_point_count(planner) -> None:
    with pytest.raises(ValueError, match="n_points"):
        planner.with_config(preprocess=PreprocessConfig(n_points=512, max_points=50_000))


# ------------------------------------------------------------------------------------------------- plans


def test_depth_plan_frames_scores_and_limits(planner, scene, depth_result) -> None:
    r = depth_result
    k = planner.config.max_grasps
    assert 0 < len(r) <= k
    m = len(r)
    assert r.poses.shape == (m, 4, 4) and r.poses_robot.shape == (m, 4, 4)
    for name in ("widths", "openings", "scores", "final_scores"):
        assert getattr(r, name).shape == (m,)
    assert r.contacts.shape == (m, 3) and r.points.shape == (1024, 3) and r.completion.shape == (1024, 3)
    _rigid(r.poses)
    # robot frame = T_robot_camera @ camera frame
    assert np.allclose(r.poses_robot, scene.observation.T_robot_camera @ r.poses)
    # the paper's score filter on the camera-frame poses
    assert np.allclose(r.final_scores, score_filter(r.poses, r.scores, scene.observation.T_robot_camera))
    assert np.all(np.diff(r.final_scores) <= 1e-12)  # best first
    # contacts are the network points the grasps were predicted at, all in the camera frame
    assert np.allclose(r.contacts, r.points[r.indices], atol=1e-6)
    assert np.allclose(r.points.mean(axis=0), r.mean, atol=1e-5)
    # the network points come from the masked depth (camera frame, within the object's depth range)
    obj = _object_points(scene)
    assert r.points[:, 2].min() >= obj[:, 2].min() - 1e-4 and r.points[:, 2].max() <= obj[:, 2].max() + 1e-4
    # the hand opens fully by default; the contact lies between the fingers at the pad line
    assert planner.config.opening == "full" and np.all(r.openings == 0.08)
    assert np.all((r.widths > 0) & (r.widths < 0.08))
    pad_centre = r.poses[:, :3, 3] + 0.1034 * r.poses[:, :3, 2]
    assert np.allclose(pad_centre - r.widths[:, None] / 2 * r.poses[:, :3, 0], r.contacts, atol=1e-5)
    assert set(r.timings) >= {"fps", "completion", "first_layer", "backbone", "heads", "decode", "filters",
                              "total"}
    assert r.info["trained"] is False and r.info["n_candidates"] == 1024
    assert np.array_equal(r.best, r.poses[0])


def test_segmap_input_selects_the_same_points(scene) -> None:
    obs = scene.observation
    segmap = np.where(obs.mask, 7, 0).astype(np.int32)
    segmap[:5, :5] = 3  # another label
    a = Observation(depth=obs.depth, K=obs.K, segmap=segmap, segment_id=7).object_points()
    b = Observation(depth=obs.depth, K=obs.K, mask=obs.mask).object_points()
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="segment_id"):
        Observation(depth=obs.depth, K=obs.K, segmap=segmap).object_points()  # two labels: which one?
    single = np.where(obs.mask, 7, 0)
    c = Observation(depth=obs.depth, K=obs.K, segmap=single).object_points()  # the only label
    assert np.array_equal(c, b)


def test_point_input_no_transform_and_max_grasps(planner, scene, monkeypatch) -> None:
    import pcfgrasp.inference.planner as planner_module

    def fail(*args, **kwargs):
        raise AssertionError("plan() must reuse the loaded network")

    monkeypatch.setattr(planner_module, "prepare_for_inference", fail)
    monkeypatch.setattr(planner_module, "load_model", fail)
    monkeypatch.setattr(planner_module, "build_model", fail)
    net = planner.network
    pts = _object_points(scene)
    r = planner.with_config(collision=False).plan(pts, max_grasps=7)  # random weights: most grasps collide
    assert planner.network is net
    assert len(r) == 7 and r.info["n_input_points"] == len(pts)
    assert r.poses_robot is None and r.T_robot_camera is None
    assert np.array_equal(r.final_scores, r.scores)
    assert np.all(np.diff(r.scores) <= 0)
    sampled, mean = prepare_points(pts, planner.config.preprocess, seed=planner.config.seed)
    assert np.allclose(r.points, sampled + mean, atol=1e-6)


def test_staged_network_run_equals_forward(planner, scene) -> None:
    pts = _object_points(scene)[:600]  # fewer points: cheaper
    x = torch.from_numpy(pts - pts.mean(axis=0))
    timings: dict[str, float] = {}
    out = planner.run_network(x, timings)
    with torch.inference_mode():
        ref = planner.network(x[None])
    assert set(timings) == {"completion", "first_layer", "backbone", "heads", "decode"}
    for key in ("poses", "score", "width", "opening", "baseline", "approach", "points", "completion"):
        assert torch.allclose(out[key], getattr(ref, key)[0], atol=1e-6), key
    with pytest.raises(ValueError, match="points"):
        planner.run_network(torch.zeros(2, 600, 3))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"points": np.zeros((10, 2))}, "points"),
        ({"points": np.full((100, 3), np.nan)}, "NaN"),
        ({"points": np.zeros((30, 3)) + np.array([0.0, 0.0, 0.8])}, "at least 64"),
        ({"depth": np.ones((4, 4))}, "K"),
        ({"depth": np.ones((4, 4)), "K": np.eye(2)}, "K"),
        ({"depth": np.ones((4, 4)), "K": np.eye(3), "mask": np.ones((3, 4), bool)}, "mask"),
        ({"depth": np.ones((4, 4)), "K": np.eye(3), "mask": np.zeros((4, 4), bool)}, "empty"),
        ({"depth": np.zeros((40, 40)), "K": np.eye(3)}, "depth"),
        ({"depth": np.full((5, 5), 0.5), "K": np.eye(3)}, "need 64"),
        ({"depth": np.ones((4, 4)), "K": np.eye(3), "segmap": np.ones((4, 4)), "segment_id": 5},
         "segment_id"),
        ({"points": np.zeros((100, 3)), "depth": np.ones((4, 4))}, "either"),
        ({}, "points"),
        ({"points": np.random.default_rng(0).random((100, 3)), "T_robot_camera": np.ones((4, 4))},
         "T_robot_camera"),
    ],
)
def test_bad_inputs_raise_value_errors(planner, kwargs, match) -> None:
    kwargs = dict(kwargs)
    points = kwargs.pop("points", None)
    with pytest.raises(ValueError, match=match):
        planner.plan(points, **kwargs)


def test_reachability_needs_a_transform(planner) -> None:
    p = planner.with_config(reachability=True)
    with pytest.raises(ValueError, match="T_robot_camera"):
        p.plan(np.random.default_rng(0).random((100, 3)))


# ------------------------------------------------------------------------------------------------ filters


def test_lazy_select_replaces_rejected_grasps() -> None:
    rng = np.random.default_rng(3)
    scores = rng.random(200)
    contacts = rng.random((200, 3)) * 0.1
    seen: list[int] = []

    def odd_only(idx: np.ndarray) -> np.ndarray:
        seen.extend(idx.tolist())
        return idx % 2 == 1

    idx, n = lazy_select(scores, contacts, 10, odd_only, max_checks=500)
    odd = np.flatnonzero(np.arange(200) % 2 == 1)
    assert np.array_equal(idx, odd[select_grasps(scores[odd], contacts[odd], 10)])
    assert n == len(seen) == len(set(seen))  # every grasp checked once
    # a small budget keeps only verified grasps
    idx2, n2 = lazy_select(scores, contacts, 10, odd_only, max_checks=12)
    assert n2 <= 12 and np.all(idx2 % 2 == 1) and len(idx2) <= 10
    assert np.array_equal(lazy_select(scores, contacts, 10)[0], select_grasps(scores, contacts, 10))
    # a grasp that passed early is kept when the budget runs out, even if it left the last selection
    # (found by a random search; the earlier code returned nothing here)
    few = np.array([143, 176, 187])
    checked: set[int] = set()

    def only_few(idx: np.ndarray) -> np.ndarray:
        checked.update(idx.tolist())
        return np.isin(idx, few)

    idx3, n3 = lazy_select(scores, contacts, 5, only_few, max_checks=38, threshold=0.0)
    assert n3 == 38 and 143 in checked
    assert set(idx3.tolist()) == {int(f) for f in few if f in checked}


def test_lazy_select_keeps_searching_while_nothing_passed() -> None:
    rng = np.random.default_rng(4)
    scores = rng.random(300)
    contacts = rng.random((300, 3)) * 0.1
    free = np.argsort(scores)[:3]  # only the three worst grasps pass
    calls: list[np.ndarray] = []

    def worst_only(idx: np.ndarray) -> np.ndarray:
        calls.append(idx.copy())
        return np.isin(idx, free)

    idx, n = lazy_select(scores, contacts, 10, worst_only, max_checks=40)  # the old budget alone
    assert len(idx) == 0 and n == 40
    for empty in (None, 300, 1000):
        calls.clear()
        idx, n = lazy_select(scores, contacts, 10, worst_only, max_checks=40, max_checks_empty=empty)
        assert len(idx) >= 1 and set(idx.tolist()) <= set(free.tolist())
        seen = np.concatenate(calls)
        assert n == len(seen) == len(set(seen.tolist())) <= 300
        # it stops in the first round in which a grasp passes
        first = next(i for i, c in enumerate(calls) if np.isin(c, free).any())
        assert first == len(calls) - 1
    # a budget of its own: 100 checks in all, then it gives up
    idx, n = lazy_select(scores, contacts, 10, worst_only, max_checks=40, max_checks_empty=100)
    assert len(idx) == 0 and n == 100
    # once something passed, the usual budget applies: every grasp passes, 40 checks fill the list
    idx, n = lazy_select(scores, contacts, 10, lambda i: np.ones(len(i), bool), max_checks=40,
                         max_checks_empty=None)
    assert n == 10 and len(idx) == 10


def test_predicted_opening_follows_the_width_head(planner, scene, depth_result) -> None:
    r = planner.with_config(opening="predicted").plan(scene.observation)
    # the same grasps; only the commanded opening changes: min(width + 5 mm, 8 cm)
    assert np.allclose(r.poses, depth_result.poses) and np.allclose(r.widths, depth_result.widths)
    assert np.allclose(r.openings, np.minimum(r.widths + 0.005, 0.08))
    assert r.openings.min() < 0.08


def test_collision_and_reachability_filters(planner, scene) -> None:
    # point-cloud input: the scene of the collision filter defaults to the object points themselves
    p = planner.with_config(collision=True, reachability=True, max_grasps=2, max_filter_checks=6,
                            max_filter_checks_empty=0)
    pts = _object_points(scene)
    r = p.plan(pts, T_robot_camera=scene.observation.T_robot_camera)
    info = r.info
    assert info["n_checked"] <= 6 and len(r) <= 2
    # by default the search goes on while nothing passed: either a grasp is found or every one was checked
    d = planner.with_config(collision=True, reachability=True, max_grasps=2, max_filter_checks=6)
    rd = d.plan(pts, T_robot_camera=scene.observation.T_robot_camera)
    assert len(rd) >= len(r) and rd.info["n_checked"] >= info["n_checked"]
    assert len(rd) > 0 or rd.info["n_checked"] == rd.info["n_candidates"]
    assert info["n_collisions"] + info["n_unreachable"] <= info["n_checked"]
    assert r.joints is not None and r.joints.shape == (len(r), 7)
    if len(r):
        assert collision_filter(r.poses, r.openings, pts).all()  # fully open (the default opening)
        assert collision_filter(r.poses, np.minimum(r.widths + 0.005, 0.08), pts).all()  # and as predicted
        assert np.allclose(r.poses_robot, scene.observation.T_robot_camera @ r.poses)


def test_auto_opening_opens_fully_only_where_that_is_free(planner, scene) -> None:
    pts = _object_points(scene)
    kw = dict(collision=True, max_grasps=20, max_filter_checks=128)
    auto = planner.with_config(opening="auto", **kw).plan(pts)
    full = planner.with_config(opening="full", **kw).plan(pts)
    assert len(auto) >= len(full)  # auto accepts every grasp that full accepts
    predicted = np.minimum(auto.widths + 0.005, 0.08)
    opened = np.isclose(auto.openings, 0.08)
    assert np.all(opened | np.isclose(auto.openings, predicted))
    assert collision_filter(auto.poses, predicted, pts).all()  # free at the predicted opening
    assert collision_filter(auto.poses[opened], auto.openings[opened], pts).all()
    narrow = ~opened & ~np.isclose(predicted, 0.08)
    assert not collision_filter(auto.poses[narrow], np.full(narrow.sum(), 0.08), pts).any()
    # without the collision filter there is nothing to fall back from
    assert np.allclose(planner.with_config(opening="auto").plan(pts).openings, 0.08)


def test_opening_fit_check_off_checks_only_the_fully_open_hand() -> None:
    # the shipped network on the demo mug: its width head predicts 4 mm for most rim points, so many
    # grasps are free fully open but not at the predicted opening
    trained = GraspPlanner.from_pretrained("default", device="cpu", config=PlannerConfig(precision="fp32"))
    mug = demo_scene("mug", seed=0)
    pts = _object_points(mug)
    kw = dict(collision=True, max_grasps=30, max_filter_checks=512)
    fit = trained.with_config(**kw).plan(pts)
    loose = trained.with_config(opening_fit_check=False, **kw).plan(pts)
    assert len(loose) > len(fit)
    assert np.allclose(loose.openings, 0.08) and collision_filter(loose.poses, loose.openings, pts).all()
    predicted = np.minimum(loose.widths + 0.005, 0.08)
    assert not collision_filter(loose.poses, predicted, pts).all()  # some do not fit as predicted
    assert collision_filter(fit.poses, np.minimum(fit.widths + 0.005, 0.08), pts).all()
    with pytest.raises(ValueError, match="opening_fit_check"):
        PlannerConfig(opening="predicted", opening_fit_check=False)


def test_closing_filter_keeps_grasps_that_close_on_the_object(planner, scene) -> None:
    pts = _object_points(scene)
    p = planner.with_config(closing_min_points=5, max_grasps=10, max_filter_checks=64)
    r = p.plan(pts)
    assert r.info["n_empty"] <= r.info["n_checked"] <= 64
    if len(r):
        assert (closing_region_counts(r.poses, r.openings, pts) >= 5).all()
    # nothing can hold more points than the object has: every grasp is rejected, and counted
    none = planner.with_config(closing_min_points=len(pts) + 1, max_filter_checks=8,
                               max_filter_checks_empty=0).plan(pts)
    assert len(none) == 0 and none.info["n_empty"] == none.info["n_checked"] == 8
    # ... and, searching on while nothing passed, every network grasp is checked before giving up
    every = planner.with_config(closing_min_points=len(pts) + 1, max_filter_checks=8).plan(pts)
    n = every.info["n_candidates"]
    assert len(every) == 0 and every.info["n_empty"] == every.info["n_checked"] == n
    assert every.why_empty() is not None and "would close on nothing" in every.why_empty()
    off = planner.plan(pts)
    assert off.info["n_empty"] == 0


def test_completion_collision_filter_rejects_grasps_into_the_unseen_side() -> None:
    from pcfgrasp.inference.planner import filter_and_select

    # two grasps in the gripper frame's own axes, 1 m apart; the better one has completion points inside
    # its +x finger (x 0.040-0.066 m fully open, z 0.059-0.112 m) and a second cluster between its fingers
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, :3, 3] = [1.0, 0.0, 0.0]
    scores = np.array([0.9, 0.8])
    contacts = poses[:, :3, 3].copy()
    predicted = np.array([0.03, 0.03])
    rng = np.random.default_rng(0)
    in_finger = np.array([0.053, 0.0, 0.09]) + rng.uniform(-0.004, 0.004, (4, 3))
    between = np.array([0.0, 0.0, 0.09]) + rng.uniform(-0.01, 0.01, (50, 3))
    cfg = PlannerConfig(collision=False, score_filter=False, max_grasps=2, score_threshold=0.1)

    def chosen(completion, **kw):
        sel = filter_and_select(cfg.replace(**kw), poses, scores, contacts, predicted, None, None, None, 2,
                                completion=completion)
        return sel.indices.tolist(), sel.stats

    assert chosen(np.vstack([in_finger, between]))[0] == [0, 1]  # off by default
    idx, stats = chosen(np.vstack([in_finger, between]), completion_collision_min_points=3)
    assert idx == [1] and stats["n_completion_collisions"] == 1
    # the object between the fingers is what is grasped: it never counts
    assert chosen(between, completion_collision_min_points=1)[0] == [0, 1]
    # fewer completion points in the finger than the threshold
    assert chosen(np.vstack([in_finger, between]), completion_collision_min_points=5)[0] == [0, 1]
    # the check is at the commanded opening: at the predicted 3.5 cm the +x finger is at x 0.0175-0.044
    assert chosen(in_finger, completion_collision_min_points=1, opening="predicted")[0] == [0, 1]
    assert chosen(None, completion_collision_min_points=1)[0] == [0, 1]  # a network without a completion
    with pytest.raises(ValueError, match="completion"):
        chosen(np.zeros((3, 2)), completion_collision_min_points=1)
    with pytest.raises(ValueError, match="completion_collision_min_points"):
        PlannerConfig(completion_collision_min_points=-1)


def test_planner_completion_collision_check_matches_its_completion(planner, scene) -> None:
    from pcfgrasp.inference.filters import collision_counts

    pts = _object_points(scene)
    kw = dict(collision=True, max_grasps=10, max_filter_checks=64)
    off = planner.with_config(**kw).plan(pts)
    on = planner.with_config(completion_collision_min_points=1, **kw).plan(pts)
    assert on.completion is not None and np.allclose(on.completion, off.completion)
    assert "n_completion_collisions" in on.info and "n_completion_collisions" not in off.info
    # an independent recount: no returned grasp's open hand or approach holds a completion point
    if len(on):
        assert (collision_counts(on.poses, on.openings, on.completion, 0.1, 0.0) == 0).all()
    hit = collision_counts(off.poses, off.openings, off.completion, 0.1, 0.0) > 0
    assert on.info["n_completion_collisions"] >= int(hit.sum()) > 0 or not hit.any()
    # a network without a completion ignores the setting
    pn = GraspPlanner.random_init("compact", "pointnet", seed=0, device="cpu",
                                  config=PlannerConfig(precision="fp32", **kw))
    a, b = pn.plan(pts), pn.with_config(completion_collision_min_points=1).plan(pts)
    assert np.array_equal(a.indices, b.indices) and "n_completion_collisions" not in b.info


def test_robot_pose_opposite_camera() -> None:
    T_wc = np.eye(4)
    T_wc[:3, 3] = [1.0, 0.0, 0.8]
    T = robot_pose_opposite_camera(np.array([0.0, 0.0, 0.05]), T_wc, distance=0.5)
    assert np.allclose(T[:3, 3], [-0.5, 0.0, 0.0])
    assert np.allclose(T[:3, 0], [1.0, 0.0, 0.0]) and np.allclose(T[:3, 2], [0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------------------ weights


def test_from_pretrained_missing_weights_explains(tmp_path) -> None:
    with pytest.raises(WeightsNotFoundError, match="pcfgrasp train") as info:
        GraspPlanner.from_pretrained("default", weights_dir=tmp_path)
    assert isinstance(info.value, FileNotFoundError) and "\n" not in str(info.value)
    with pytest.raises(ValueError, match="name"):
        pretrained_paths("../x")


def test_from_pretrained_and_checkpoint_load_once(tmp_path, planner, monkeypatch) -> None:
    from pcfgrasp.models import build_model

    model = build_model(planner.network_config)
    path = save_model(model, pretrained_paths("mine", tmp_path)["grasp"])
    assert path.name == "mine_grasp.safetensors" and path.with_suffix(".json").is_file()
    a = GraspPlanner.from_pretrained("mine", device="cpu", weights_dir=tmp_path)
    monkeypatch.setenv("PCFGRASP_WEIGHTS_DIR", str(tmp_path))
    b = GraspPlanner.from_pretrained("mine", device="cpu", config=PlannerConfig(max_grasps=3))
    assert a.network is b.network and a.trained and b.config.max_grasps == 3  # loaded once, cached
    c = GraspPlanner.from_checkpoint(path, device="cpu")
    assert c.trained and c.source.startswith("checkpoint:")
    sd_a, sd_c = a.network.state_dict(), c.network.state_dict()
    assert all(torch.equal(sd_a[k], sd_c[k]) for k in sd_a)
    with pytest.raises(FileNotFoundError, match="path"):
        GraspPlanner.from_checkpoint(tmp_path / "nothing.safetensors")


def test_random_init_is_seeded_and_keeps_the_global_rng() -> None:
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = GraspPlanner.random_init("compact", seed=5, device="cpu")
    assert torch.equal(before, torch.random.get_rng_state())
    b = GraspPlanner.random_init("compact", seed=5, device="cpu")
    sa, sb = a.network.state_dict(), b.network.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert "UNTRAINED" in repr(a)


# ------------------------------------------------------------------------------------------------ results


def test_result_save_round_trip(tmp_path, depth_result) -> None:
    r = depth_result
    files = r.save(tmp_path, metadata={"note": "test"})
    assert set(files) == {"json", "npz", "graspnet", "cloud"}
    back = read_results(files["json"])
    assert np.allclose(back["poses_camera"], r.poses) and np.allclose(back["poses_robot"], r.poses_robot)
    assert np.allclose(back["final_scores"], r.final_scores) and np.allclose(back["widths"], r.widths)
    doc = json.loads(files["json"].read_text())
    g = doc["grasps"][0]
    assert len(g["camera"]["quaternion_xyzw"]) == 4 and len(g["robot"]["position"]) == 3
    assert doc["metadata"]["note"] == "test" and doc["metadata"]["trained"] is False
    gn = np.load(files["graspnet"])
    assert gn.shape == (len(r), 17)
    cloud = np.load(files["cloud"])
    assert cloud["points"].shape == (1024, 3) and cloud["completion"].shape == (1024, 3)
    assert "rank" in r.table(3) and len(r.table(3).splitlines()) == 2 + min(3, len(r))


def test_empty_result_table() -> None:
    z = np.zeros
    r = PlanResult(z((0, 4, 4)), z(0), z(0), z(0), z(0), z((0, 3)), z((4, 3)), None, z(3),
                   z(0, dtype=np.int64))
    assert len(r) == 0 and r.best is None and "no grasp" in r.table()
    assert r.why_empty() == "the network proposed no grasp"
    r.info = {"n_candidates": 1024, "n_checked": 256, "n_collisions": 256, "n_unreachable": 0, "n_empty": 0}
    text = r.why_empty()
    assert text is not None and text in r.table()
    assert "256 best of 1024" in text and "256 collide" in text and "768 were not checked" in text
    assert "unreach" not in text and "parallel gripper cannot take" in text
    r.info = {"n_candidates": 300, "n_checked": 300, "n_collisions": 200, "n_unreachable": 100, "n_empty": 0}
    text = r.why_empty()
    assert text is not None and "200 collide" in text and "100 are out of the arm's reach" in text
    assert "not checked" not in text and "parallel gripper" not in text
    r.info = {"n_candidates": 50, "n_checked": 50, "n_collisions": 20, "n_completion_collisions": 30}
    assert "30 collide with the completed object's unseen side" in r.why_empty()
    full = PlanResult(z((1, 4, 4)), z(1), z(1), z(1), z(1), z((1, 3)), z((4, 3)), None, z(3),
                      z(1, dtype=np.int64))
    assert full.why_empty() is None


# -------------------------------------------------------------------------------------------------- bench


def test_pipeline_bench_runs(capsys, tmp_path) -> None:
    from pcfgrasp.bench import pipeline

    parser = argparse.ArgumentParser()
    pipeline.add_arguments(parser)
    out = tmp_path / "bench.json"
    args = parser.parse_args(["--sizes", "compact", "--dtypes", "fp32", "--repeats", "1", "--warmup", "0",
                              "--object", "box", "--cgn-points", "1500", "--cgn-npoint", "600",
                              "--json", str(out)])
    assert pipeline.run(args) == 0
    text = capsys.readouterr().out
    assert "pcf-grasp" in text and "cgn-style 1500/600" in text and "ratio" in text
    rows = json.loads(out.read_text())["pipeline"]
    assert [r["pipeline"] for r in rows] == ["pcf-grasp", "cgn-style 1500/600"]
    assert set(rows[0]["ms"]) == {*pipeline.COLUMNS, "min_total"}
    assert "completion" not in rows[1]["ms"] and rows[1]["ratio"] > 0
    with pytest.raises(ValueError, match="--sizes"):
        pipeline.run(parser.parse_args(["--sizes", "huge"]))


def test_commanded_openings_reach_every_output_format(planner, scene, tmp_path) -> None:
    from pcfgrasp.inference.graspnet import graspnet_to_poses

    for policy in ("full", "predicted"):
        r = planner.with_config(opening=policy).plan(scene.observation, max_grasps=8)
        files = r.save(tmp_path / policy)
        for fmt in ("json", "npz"):
            back = read_results(files[fmt])
            assert np.allclose(back["openings"], r.openings), (policy, fmt)
            assert np.allclose(back["poses_camera"], r.poses)
            assert np.allclose(back["poses_robot"], r.poses_robot)
        poses, openings, _ = graspnet_to_poses(np.load(files["graspnet"]))
        assert np.allclose(openings, r.openings) and np.allclose(poses, r.poses, atol=1e-9), policy
