"""The real-robot guide's example script (``examples/realsense_panda.py``) on a recorded frame."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from pcfgrasp.geometry import quaternion_to_matrix

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "realsense_panda.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=600)


def test_the_guide_loop_runs_on_a_recorded_frame(tmp_path) -> None:
    rec = tmp_path / "frame"
    assert _run("--record", str(rec)).returncode == 0
    meta = json.loads((rec / "intrinsics.json").read_text())
    assert {"ppx", "ppy", "fx", "fy", "width", "height", "depth_scale"} <= set(meta)
    done = _run("--frames", str(rec), "--top", "2")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["n_grasps"] > 0 and len(out["grasps"]) == 2
    from pcfgrasp.gripper import PANDA
    from pcfgrasp.inference.demo import demo_scene

    obs = demo_scene("mug", 0).observation  # the recorded frame's own scene
    T = obs.T_robot_camera
    obj = obs.object_points() @ T[:3, :3].T + T[:3, 3]  # object points in the robot base frame
    for g in out["grasps"]:
        steps = g["steps"]
        assert steps[0] == {"open": g["opening_m"]} and steps[3] == {"close": True}
        (pre, grasp, lift) = (steps[i]["move_tcp"] for i in (1, 2, 4))
        R = quaternion_to_matrix(np.asarray(grasp["quaternion_xyzw"]))
        p = np.asarray(grasp["position"])
        # the TCP (between the finger pads) lies at the object: within the hand's reach of its points
        assert np.min(np.linalg.norm(obj - p, axis=1)) < PANDA.max_opening / 2 + 0.01
        # pre-grasp 10 cm back along the approach (TCP z), lift 10 cm straight up
        assert np.allclose(np.asarray(pre["position"]), p - 0.1 * R[:, 2], atol=2e-5)
        assert np.allclose(np.asarray(lift["position"]), p + np.array([0.0, 0.0, 0.1]), atol=2e-5)
        assert 0.0 < g["opening_m"] <= PANDA.max_opening


def test_the_stand_in_segmentation_finds_the_object() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("realsense_panda", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from pcfgrasp.inference.demo import demo_scene

    obs = demo_scene("mug", 0).observation
    mask = mod.segment_above_table(obs.depth, obs.K, np.random.default_rng(0))
    iou = (mask & obs.mask).sum() / (mask | obs.mask).sum()
    assert iou > 0.7, iou
