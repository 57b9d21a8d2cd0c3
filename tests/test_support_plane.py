"""The support plane: RANSAC fit against analytic planes, the hand's clearance against brute force, and the
planner filter that keeps the hand above the table behind the object."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.demo import demo_scene
from pcfgrasp.inference.filters import gripper_boxes, support_clearance, support_plane
from pcfgrasp.inference.planner import GraspPlanner, filter_and_select
from pcfgrasp.inference.preprocess import object_points_from_depth


def rotation_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(axis, dtype=np.float64) * angle).as_matrix()


def _tabletop(normal: np.ndarray, offset: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A noisy table plane ``n . x + offset = 0`` (0.6 m square) with a 6 x 4 x 10 cm box standing on it."""
    rng = np.random.default_rng(seed)
    n = normal / np.linalg.norm(normal)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    origin = -offset * n
    ab = rng.uniform(-0.3, 0.3, (6000, 2))
    table = origin + ab[:, :1] * u + ab[:, 1:] * v + rng.normal(0, 0.001, (6000, 1)) * n
    box = rng.uniform([-0.03, -0.02, 0.002], [0.03, 0.02, 0.1], (1500, 3))
    obj = origin + box[:, :1] * u + box[:, 1:2] * v + box[:, 2:] * n
    return np.concatenate([table, obj]), obj


@pytest.mark.parametrize("normal, offset", [((0.0, 0.0, 1.0), 0.0), ((0.2, -0.5, -0.8), 0.7)])
def test_support_plane_recovers_an_analytic_table(normal, offset) -> None:
    scene, obj = _tabletop(np.array(normal), offset)
    plane = support_plane(scene, obj)
    assert plane is not None
    n = np.array(normal) / np.linalg.norm(normal)
    sign = np.sign(plane[:3] @ n)
    assert np.degrees(np.arccos(min(1.0, abs(plane[:3] @ n)))) < 0.5
    assert abs(sign * plane[3] - offset) < 0.001
    assert np.median(obj @ plane[:3] + plane[3]) > 0.04  # oriented toward the object


def test_support_plane_refuses_planes_that_are_not_under_the_object() -> None:
    scene, obj = _tabletop(np.array([0.0, 0.0, 1.0]), 0.0)
    # an object half below the table is not standing on it
    sunk = obj - [0.0, 0.0, 0.05]
    assert support_plane(scene, sunk) is None
    # a scene that is only a large flat face of the object itself: the plane runs through the object
    rng = np.random.default_rng(1)
    face = np.c_[rng.uniform(-0.2, 0.2, (3000, 2)), np.zeros(3000)]
    assert support_plane(face, face[:500]) is None
    # a scene that is only the object (point input): its own largest face is not a support
    box = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.03], (4000, 3))
    box[:2500, 2] = 0.0
    assert support_plane(box, box) is None
    assert support_plane(np.zeros((2, 3)), obj) is None
    with pytest.raises(ValueError, match="scene_points"):
        support_plane(np.zeros((5, 2)), obj)
    with pytest.raises(ValueError, match="inlier_distance"):
        support_plane(scene, obj, inlier_distance=0.0)


def test_support_clearance_top_down_and_against_brute_force() -> None:
    plane = np.array([0.0, 0.0, 1.0, 0.0])  # z = 0, up
    # straight down: the approach +z of the gripper is world -z; the finger tips (z 0.1122 in the gripper
    # frame) are the lowest points, the approach path only goes up
    down = np.eye(4)
    down[:3, :3] = rotation_matrix(np.array([1.0, 0.0, 0.0]), np.pi)
    down[:3, 3] = [0.1, 0.2, 0.15]
    tip = gripper_boxes(0.08)[1, 1, 2]
    assert support_clearance(down[None], [0.08], plane)[0] == pytest.approx(0.15 - tip, abs=1e-12)
    # random tilted poses: the corners are the exact minimum over the swept boxes; dense samples of the
    # boxes never go lower, and come within a millimetre
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (5, 1, 1))
    for p in poses:
        axis = rng.normal(size=3)
        p[:3, :3] = rotation_matrix(axis / np.linalg.norm(axis), rng.uniform(0, np.pi))
        p[:3, 3] = rng.uniform(-0.1, 0.1, 3)
    openings = rng.uniform(0.0, 0.08, 5)
    exact = support_clearance(poses, openings, plane, approach_distance=0.1)
    for m in range(5):
        boxes = gripper_boxes(float(openings[m]), 0.1)
        samples = np.concatenate([rng.uniform(b[0], b[1], (20000, 3)) for b in boxes])
        samples = np.concatenate([samples, *[b[[0, 1]][np.array([[i, j, k] for i in (0, 1) for j in (0, 1)
                                                                  for k in (0, 1)]), [0, 1, 2]]
                                             for b in boxes]])
        heights = (samples @ poses[m, :3, :3].T + poses[m, :3, 3])[:, 2]
        assert heights.min() == pytest.approx(exact[m], abs=1e-9)  # the corners are among the samples
        interior = heights[:-24].min()
        assert exact[m] <= interior < exact[m] + 0.005
    with pytest.raises(ValueError, match="plane"):
        support_clearance(down[None], [0.08], [0.0, 0.0, 2.0, 0.0])


def test_filter_rejects_grasps_below_the_plane_where_no_table_point_is_seen() -> None:
    # the object is a small cluster on the table at z = 0; the table is observed only in front of the
    # object (y < 0), as from a camera on that side
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.3, 0.3, 4000), rng.uniform(-0.3, -0.03, 4000), np.zeros(4000)]
    obj = rng.uniform([-0.02, -0.02, 0.0], [0.02, 0.02, 0.04], (400, 3))
    scene = np.concatenate([table, obj])
    down = rotation_matrix(np.array([1.0, 0.0, 0.0]), np.pi)
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[:, :3, :3] = down
    tip = gripper_boxes(0.08)[1, 1, 2]
    poses[0, :3, 3] = [0.0, 0.1, tip - 0.01]  # behind the object, fingers 1 cm into the unseen table
    poses[1, :3, 3] = [0.0, 0.1, tip + 0.01]  # the same, 1 cm above it
    scores, contacts, predicted = np.array([0.9, 0.8]), poses[:, :3, 3].copy(), np.full(2, 0.03)
    cfg = PlannerConfig(score_filter=False, max_grasps=2, score_threshold=0.1)

    def chosen(**kw):
        sel = filter_and_select(cfg.replace(**kw), poses, scores, contacts, predicted, None, scene, obj, 2)
        return sel.indices.tolist(), sel.stats

    assert chosen(support_plane=False)[0] == [0, 1]  # the collision filter sees no table point there
    idx, stats = chosen()  # on by default
    assert idx == [1] and stats["n_below_support"] == 1 and stats["support_plane_found"] is True
    assert chosen(support_plane=True, support_margin=0.02)[0] == []
    with pytest.raises(ValueError, match="support_margin"):
        PlannerConfig(support_margin=-0.01)


def test_planner_support_plane_on_a_demo_scene() -> None:
    scene = demo_scene("box", seed=1)
    obs = scene.observation
    planner = GraspPlanner.random_init("compact", "pcf", seed=0, device="cpu",
                                       config=PlannerConfig(precision="fp32", max_filter_checks=64))
    on = planner.with_config(support_plane=True).plan(obs)
    assert on.info["support_plane_found"] is True
    pts = object_points_from_depth(obs.depth, obs.K, obs.mask)
    plane = support_plane(obs.scene_cloud((0.1, 3.0), around=pts, radius=0.4), pts)
    assert plane is not None
    # the demo's table is the plane z = 0 of the robot frame
    n_robot = obs.T_robot_camera[:3, :3] @ plane[:3]
    assert n_robot[2] > 0.999
    if len(on):
        assert (support_clearance(on.poses, on.openings, plane) > -0.003).all()
