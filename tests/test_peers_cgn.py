"""The ``cgn`` planner (cgn-pytorch's Contact-GraspNet): availability, the sim method, and its grasps' frame.

The planning tests need the peer package (``scripts/install_peers.sh``) and skip cleanly without it; the
availability and error tests run everywhere. Every test that loads the network is marked slow.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pcfgrasp.cli import main
from pcfgrasp.evaluation import experiments
from pcfgrasp.evaluation.experiments import (
    EXPERIMENTS,
    METHODS,
    ExperimentConfig,
    default_methods,
    method_available,
    run_experiment,
)
from pcfgrasp.geometry import MAX_OPENING, grasp_from_poses
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH
from pcfgrasp.inference.filters import closing_region_counts
from pcfgrasp.peers import cgn

AVAILABLE, WHY = cgn.cgn_available()
needs_cgn = pytest.mark.skipif(not AVAILABLE, reason=f"cgn unavailable: {WHY}")


def _missing(monkeypatch: pytest.MonkeyPatch) -> str:
    why = "cgn-pytorch is not installed; run scripts/install_peers.sh"
    monkeypatch.setattr(cgn, "cgn_available", lambda: (False, why))
    return why


# ------------------------------------------------------------------------- without the package too


def test_availability_is_one_line_with_what_to_run() -> None:
    ok, why = cgn.cgn_available()
    assert isinstance(ok, bool)
    if not ok:
        assert "install_peers.sh" in why and "\n" not in why


def test_unavailable_cgn_is_not_a_default_and_fails_when_asked_for(monkeypatch, tmp_path, capsys) -> None:
    why = _missing(monkeypatch)
    assert method_available("cgn") == (False, why)
    for experiment in EXPERIMENTS:
        assert "cgn" not in default_methods(experiment)
        assert "cgn" not in ExperimentConfig(experiment).methods
    with pytest.raises(ValueError, match=r"^methods: cgn is unavailable here: cgn-pytorch is not installed"):
        run_experiment(ExperimentConfig(methods=("cgn",), categories=("mug",), trials=1, workers=1),
                       tmp_path, progress=False, log=lambda m: None)
    assert not (tmp_path / "trials.jsonl").exists()
    assert main(["sim", "table1", "--methods", "cgn,pcf", "--trials", "1", "--categories", "mug",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cgn is unavailable here" in err and "install_peers.sh" in err
    assert main(["sim", "methods"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("cgn "))
    assert line.endswith(f"[unavailable: {why}]")


def test_available_cgn_joins_the_defaults_of_table1_cameras_clutter(monkeypatch) -> None:
    monkeypatch.setattr(cgn, "cgn_available", lambda: (True, ""))
    assert default_methods("table1") == (*EXPERIMENTS["table1"], "cgn")
    assert ExperimentConfig("clutter").methods[-1] == "cgn" and "cgn" in ExperimentConfig("cameras").methods
    assert "cgn" not in default_methods("table3")
    assert METHODS["cgn"].kind == "cgn" and not METHODS["cgn"].score_filter


def test_planner_refuses_without_the_package(monkeypatch) -> None:
    _missing(monkeypatch)
    monkeypatch.setattr(cgn, "_NETWORKS", {})
    with pytest.raises(cgn.PeerUnavailableError, match=r"install_peers.sh"):
        cgn.CGNPlanner()


# --------------------------------------------------------------------------------- with the package


@pytest.fixture(scope="module")
def scene():
    from pcfgrasp.inference.demo import demo_scene

    return demo_scene("mug", seed=0)


@pytest.fixture(scope="module")
def planner():
    if not AVAILABLE:
        pytest.skip(f"cgn unavailable: {WHY}")
    return cgn.CGNPlanner()


@needs_cgn
@pytest.mark.slow  # loads the network (about 3-5 s)
def test_meshcat_stand_in_does_not_linger(planner) -> None:
    import importlib.util

    if importlib.util.find_spec("meshcat") is None:
        assert "meshcat" not in sys.modules
    mod = sys.modules.get("torch_cluster")
    assert mod is not None  # the real package or the stand-in, registered before torch_geometric


@needs_cgn
@pytest.mark.slow  # loads the network (about 3-5 s)
def test_input_errors_name_the_argument(planner, scene) -> None:
    with pytest.raises(ValueError, match=r"^T_robot_camera: cgn runs its network in the robot base frame"):
        planner.plan(scene.observation.replace(T_robot_camera=None))
    pts = scene.observation.object_points((0.2, 1.8))
    from pcfgrasp.observation import Observation

    with pytest.raises(ValueError, match=r"^observation: cgn plans on the whole observed scene"):
        planner.plan(Observation(points=pts, T_robot_camera=scene.observation.T_robot_camera))


@needs_cgn
@pytest.mark.slow
def test_grasps_are_in_pcfgrasps_gripper_frame_on_the_object(planner, scene) -> None:
    obs = scene.observation
    res = planner.plan(obs, max_grasps=20)
    assert 0 < len(res) <= 20
    assert res.info["method"] == "cgn" and res.info["n_on_target"] >= len(res)
    obj = np.asarray(obs.object_points((0.2, 1.8)), dtype=np.float64)
    tree = cKDTree(obj)
    R = res.poses[:, :3, :3]
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-5)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-5)
    # approach (+z) points from the hand base towards the object
    origin, approach, closing = res.poses[:, :3, 3], res.poses[:, :3, 2], res.poses[:, :3, 0]
    centre = obj.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", approach, centre - origin) > 0)
    # the reported contacts are observed object points, at the -x finger: c = t + d a - (w / 2) x
    assert np.all(tree.query(res.contacts)[0] < 0.002)
    assert np.allclose(grasp_from_poses(res.poses, res.widths)[0], res.contacts, atol=1e-6)
    # the grasp centre (hand base + 0.1034 m along the approach) lies within w/2 + 1 cm of the object
    pad_centre = origin + GRIPPER_DEPTH * approach
    assert np.all(tree.query(pad_centre)[0] <= res.widths / 2 + 0.01)
    # +x is the closing axis: object points lie between the fingers at the predicted opening
    inside = closing_region_counts(res.poses, np.minimum(res.widths + 0.005, MAX_OPENING), obj)
    assert np.median(inside) > 0 and np.mean(inside > 0) >= 0.8
    assert np.allclose(np.linalg.norm(closing, axis=1), 1.0, atol=1e-6)
    assert np.all((res.widths >= 0) & (res.widths <= MAX_OPENING)) and np.allclose(res.openings, MAX_OPENING)
    assert np.allclose(res.poses_robot, obs.T_robot_camera @ res.poses)
    assert np.all(np.diff(res.final_scores) <= 0)
    # a second call on the same scene reuses the network pass and gives the same grasps
    again = planner.plan(obs, max_grasps=20)
    assert again.info["cached"] and np.array_equal(again.poses, res.poses)


@needs_cgn
@pytest.mark.slow
def test_network_pass_is_deterministic_and_widths_are_fixed(planner, scene) -> None:
    obs = scene.observation
    first = planner.run_network(obs)
    planner._last = None  # force a second pass
    second = planner.run_network(obs)
    assert first is not second
    for key in ("poses", "scores", "widths", "pixels"):
        assert np.array_equal(first[key], second[key]), key
    # the width fix: |signed width| where the forward pass reports relu(width) = 0 (the clamp is
    # [-0.16, 0.08]); every pose follows the contact convention after the turn about the approach axis
    signed = first["signed_widths"]
    assert (signed < 0).any()
    assert signed.min() >= -cgn.TRAIN_GRIPPER_WIDTH - 1e-6 and signed.max() <= 0.08 + 1e-6
    assert np.allclose(first["widths"], np.abs(signed))
    assert np.allclose(grasp_from_poses(first["poses"], first["widths"])[0], first["contacts"], atol=1e-6)


@needs_cgn
@pytest.mark.slow
def test_local_region_puts_more_grasp_points_on_the_target(planner, scene) -> None:
    local = cgn.CGNPlanner(region="local")
    a = planner.plan(scene.observation, max_grasps=10)
    b = local.plan(scene.observation, max_grasps=10)
    assert b.info["region"] == "local" and b.info["n_region_points"] < a.info["n_region_points"]
    assert b.info["n_on_target"] > a.info["n_on_target"]


@needs_cgn
@pytest.mark.slow  # loads the network (about 3-5 s)
def test_sim_method_builds_the_planner_with_the_experiment_settings() -> None:
    p = experiments.make_planner(METHODS["cgn"], None, True, "predicted", 5, "hull")
    assert isinstance(p, cgn.CGNPlanner) and p.region == "scene"
    cfg = p.config
    assert (cfg.opening, cfg.closing_min_points, cfg.collision_hand) == ("predicted", 5, "hull")
    assert not p.config.score_filter and p.config.collision
    fa, fb = experiments.method_fingerprint("cgn"), experiments.method_fingerprint("cgn_local")
    assert len(fa) == 12 and fa != fb
