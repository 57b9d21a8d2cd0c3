"""Camera -> planner -> Panda commands: the loop of ``docs/real_robot.md``, runnable without hardware.

Three camera sources and one robot back end:

- ``--record DIR`` renders a tabletop frame with pcfgrasp's own renderer and saves it the way a RealSense
  recording would be saved (``depth.png``: z16 depth in device units, ``intrinsics.json``: pyrealsense2's
  ``rs.intrinsics`` fields plus the sensor's ``depth_scale``, ``mask.png``: the target on the depth grid,
  ``T_robot_camera.json``: the hand-eye calibration result), then exits;
- ``--frames DIR`` plans on such a recording (what CI runs);
- ``--realsense`` reads live aligned frames with ``pyrealsense2`` (``pip install pyrealsense2``; not run
  here);
- ``--execute --robot-ip IP`` sends the commands to a Panda with ``franky`` (``pip install franky-panda``;
  not run here: this machine has no robot). Without ``--execute`` the commands are only printed (JSON).

The mask: a recording may carry ``mask.png``; otherwise (and for the live camera) the target is the largest
group of pixels standing more than 1 cm above the table plane (a RANSAC plane fit), a stand-in for your
segmentation (``--segment`` is the place to plug in your own).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pcfgrasp import GraspPlanner, Observation, PlannerConfig
from pcfgrasp.arm import pregrasp_poses
from pcfgrasp.geometry import matrix_to_quaternion
from pcfgrasp.gripper import tcp_poses
from pcfgrasp.inference.readers import read_image, read_intrinsics

LIFT = 0.10  # metres straight up (robot base z) after closing
PREGRASP = 0.10  # metres back along the approach before the final straight move


# ---------------------------------------------------------------------------------------------- cameras


def record(out: Path, category: str = "mug", seed: int = 0) -> None:
    """Render one frame and save it in a RealSense recording's formats (depth unit 1 mm)."""
    from PIL import Image

    from pcfgrasp.inference.demo import demo_scene
    from pcfgrasp.inference.writers import write_depth_png

    obs = demo_scene(category, seed).observation
    out.mkdir(parents=True, exist_ok=True)
    write_depth_png(out / "depth.png", obs.depth)  # z16, millimetres: a D400's default depth unit
    h, w = obs.depth.shape
    K = obs.K
    (out / "intrinsics.json").write_text(json.dumps({
        "width": w, "height": h, "fx": K[0, 0], "fy": K[1, 1], "ppx": K[0, 2], "ppy": K[1, 2],
        "model": "brown_conrady", "coeffs": [0.0] * 5, "depth_scale": 0.001,
    }, indent=1))
    Image.fromarray(obs.mask.astype(np.uint8) * 255).save(out / "mask.png")
    (out / "T_robot_camera.json").write_text(json.dumps({"T_robot_camera": obs.T_robot_camera.tolist()}))
    print(f"recorded {out}: depth.png, intrinsics.json, mask.png, T_robot_camera.json")


def recorded_frame(folder: Path) -> dict:
    """One recorded frame: raw z16 depth, K, depth scale, mask (if any) and T_robot_camera."""
    meta = json.loads((folder / "intrinsics.json").read_text())
    K, _ = read_intrinsics(meta)
    frame = {"depth": read_image(folder / "depth.png"), "K": K, "depth_scale": float(meta["depth_scale"]),
             "mask": None}
    if (folder / "mask.png").is_file():
        frame["mask"] = read_image(folder / "mask.png") > 0
    frame["T_robot_camera"] = np.asarray(
        json.loads((folder / "T_robot_camera.json").read_text())["T_robot_camera"], dtype=np.float64)
    return frame


def realsense_frame(T_robot_camera: np.ndarray) -> dict:  # pragma: no cover - needs a camera
    """One live frame from a RealSense: depth aligned to colour, intrinsics of the aligned stream."""
    import pyrealsense2 as rs

    pipe = rs.pipeline()
    cfg = rs.config()
    cfg.enable_stream(rs.stream.depth, 640, 480, rs.format.z16, 30)
    cfg.enable_stream(rs.stream.color, 640, 480, rs.format.rgb8, 30)
    profile = pipe.start(cfg)
    try:
        scale = profile.get_device().first_depth_sensor().get_depth_scale()  # metres per z16 unit
        align = rs.align(rs.stream.color)  # depth on the colour grid, where a segmentation would run
        for _ in range(30):  # let auto-exposure settle
            frames = align.process(pipe.wait_for_frames())
        depth = frames.get_depth_frame()
        i = depth.profile.as_video_stream_profile().intrinsics
        K = np.array([[i.fx, 0.0, i.ppx], [0.0, i.fy, i.ppy], [0.0, 0.0, 1.0]])
        return {"depth": np.asanyarray(depth.get_data()).copy(), "K": K, "depth_scale": float(scale),
                "mask": None, "T_robot_camera": T_robot_camera}
    finally:
        pipe.stop()


# ----------------------------------------------------------------------------------------- segmentation


def segment_above_table(depth_m: np.ndarray, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A stand-in segmentation: the largest 4-connected group of pixels more than 1 cm above the dominant
    plane (RANSAC over the valid pixels), as an (H, W) bool mask."""
    from scipy import ndimage

    from pcfgrasp.camera import depth_to_points

    pts, pix = depth_to_points(depth_m, K, z_range=(0.2, 2.0), return_pixels=True)
    best, best_n = None, -1
    for _ in range(200):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n /= np.linalg.norm(n)
        count = int((np.abs((pts - a) @ n) < 0.005).sum())
        if count > best_n:
            best, best_n = (n, a), count
    n, a = best
    if n[2] > 0:  # the normal toward the camera (the camera looks along +z)
        n = -n
    above = (pts - a) @ n > 0.01
    mask = np.zeros(depth_m.shape, dtype=bool)
    mask[pix[above, 1], pix[above, 0]] = True
    labels, count = ndimage.label(mask)
    if count == 0:
        raise SystemExit("segmentation: nothing stands above the table")
    sizes = ndimage.sum(mask, labels, index=np.arange(1, count + 1))
    return labels == 1 + int(np.argmax(sizes))


# ---------------------------------------------------------------------------------------------- commands


def commands(result, top: int) -> list[dict]:
    """Robot-base-frame commands for the best grasps: TCP poses (Franka's 0.1034 m TCP), openings."""
    if result.poses_robot is None or len(result) == 0:
        return []
    k = min(top, len(result))
    grasp = tcp_poses(result.poses_robot[:k])
    pre = tcp_poses(pregrasp_poses(result.poses_robot[:k], PREGRASP))
    lift = grasp.copy()
    lift[:, 2, 3] += LIFT

    def pose(T: np.ndarray) -> dict:
        return {"position": T[:3, 3].round(5).tolist(),
                "quaternion_xyzw": np.asarray(matrix_to_quaternion(T[:3, :3])).round(6).tolist()}

    out = []
    for i in range(k):
        out.append({"rank": i, "score": round(float(result.final_scores[i]), 4),
                    "opening_m": round(float(result.openings[i]), 4),
                    "steps": [{"open": round(float(result.openings[i]), 4)}, {"move_tcp": pose(pre[i])},
                              {"move_tcp": pose(grasp[i])}, {"close": True}, {"move_tcp": pose(lift[i])}]})
    return out


def execute(plan: dict, robot_ip: str) -> None:  # pragma: no cover - needs a robot
    """Run one grasp's steps on a Panda with franky (Cartesian targets of Desk's end-effector frame,
    which with the Franka Hand configured is the 0.1034 m TCP that :func:`tcp_poses` returns)."""
    from franky import Affine, CartesianMotion, Gripper, Robot

    robot, gripper = Robot(robot_ip), Gripper(robot_ip)
    robot.relative_dynamics_factor = 0.05  # slow: this is a first test
    for step in plan["steps"]:
        if "open" in step:
            gripper.move(step["open"], 0.05)
        elif "close" in step:
            gripper.grasp(0.0, 0.05, 20.0, epsilon_outer=0.08)
        else:
            p = step["move_tcp"]
            robot.move(CartesianMotion(Affine(p["position"], p["quaternion_xyzw"])))


# ------------------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--record", type=Path, metavar="DIR", help="render and save a frame, then exit")
    src.add_argument("--frames", type=Path, metavar="DIR", help="plan on a recorded frame")
    src.add_argument("--realsense", action="store_true", help="plan on a live RealSense frame")
    ap.add_argument("--camera-to-robot", type=Path, default=None,
                    help="hand-eye result for --realsense (JSON with T_robot_camera)")
    ap.add_argument("--segment", choices=("mask", "above-table"), default="mask",
                    help="target mask: the recording's mask.png (default) or the plane-removal stand-in")
    ap.add_argument("--top", type=int, default=3, help="grasps to print commands for")
    ap.add_argument("--threads", type=int, default=0,
                    help="torch threads while planning (0: chosen per plan from the free cores)")
    ap.add_argument("--execute", action="store_true", help="send the best grasp to the robot (franky)")
    ap.add_argument("--robot-ip", default=None)
    args = ap.parse_args(argv)
    if args.record is not None:
        record(args.record)
        return 0
    if args.execute and not args.robot_ip:
        ap.error("--execute needs --robot-ip")
    if args.frames is not None:
        frame = recorded_frame(args.frames)
    else:  # pragma: no cover - needs a camera
        if args.camera_to_robot is None:
            ap.error("--realsense needs --camera-to-robot")
        T = json.loads(args.camera_to_robot.read_text())["T_robot_camera"]
        frame = realsense_frame(np.asarray(T, dtype=np.float64))
    if args.segment == "above-table" or frame["mask"] is None:
        depth_m = frame["depth"].astype(np.float32) * frame["depth_scale"]
        frame["mask"] = segment_above_table(depth_m, frame["K"], np.random.default_rng(0))

    # collision filter on, full opening, threads from the free cores: the defaults
    planner = GraspPlanner.from_pretrained("default", config=PlannerConfig(threads=args.threads))
    obs = Observation(depth=frame["depth"], K=frame["K"], mask=frame["mask"],
                      depth_scale=frame["depth_scale"], T_robot_camera=frame["T_robot_camera"])
    result = planner.plan(obs)
    plans = commands(result, args.top)
    print(json.dumps({"n_grasps": len(result), "plan_ms": round(result.timings["total"], 1),
                      "grasps": plans}, indent=1))
    if not plans:
        print("no collision-free grasp on this frame", file=sys.stderr)
        return 1
    if args.execute:  # pragma: no cover - needs a robot
        execute(plans[0], args.robot_ip)
    return 0


if __name__ == "__main__":
    sys.exit(main())
