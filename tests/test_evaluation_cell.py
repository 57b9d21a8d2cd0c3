"""The simulated robot cell: scripted known-good and known-bad grasps, camera geometry, validation."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pcfgrasp.camera import depth_to_points
from pcfgrasp.data.objects import ObjectSpec
from pcfgrasp.evaluation.cell import CellConfig, RobotCell, camera_pose
from pcfgrasp.geometry import transform_points


def _box(size: float = 0.05, density: float = 400.0) -> ObjectSpec:
    mesh = trimesh.creation.box(extents=[size] * 3)
    return ObjectSpec(name="box", category="box", source="procedural", mesh=mesh, density=density)


def _top_down(xy: tuple[float, float], pad_z: float) -> np.ndarray:
    """Gripper pose approaching straight down with the pad centre at (x, y, pad_z), closing along y."""
    b = np.array([0.0, 1.0, 0.0])
    a = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([b, np.cross(a, b), a], axis=1)
    T[:3, 3] = np.array([xy[0], xy[1], pad_z]) - 0.1034 * a
    return T


@pytest.fixture()
def cell():
    with RobotCell(CellConfig(noise="none"), seed=0) as c:
        oid = c.add_object(_box(), xy=(0.5, 0.0), yaw=0.0)
        c.settle()
        yield c, oid


def test_box_rests_on_table(cell):
    c, oid = cell
    p = c.object_position(oid)
    assert abs(p[2] - 0.025) < 0.003 and abs(p[0] - 0.5) < 0.003 and c.on_table(oid)


def test_known_good_grasp_succeeds(cell):
    c, oid = cell
    r = c.execute(_top_down((0.5, 0.0), 0.03), 0.08, oid)
    assert r.outcome == "success", r
    assert r.lift > 0.1
    assert 0.045 < r.final_opening < 0.06  # the 5 cm box is between the pads
    assert max(r.ik_error) < 0.001


def test_grasp_in_air_is_empty(cell):
    c, oid = cell
    r = c.execute(_top_down((0.5, 0.2), 0.03), 0.08, oid)
    assert r.outcome == "empty"
    assert c.object_position(oid)[2] < 0.03  # the box never moved


def test_grasp_through_table_collides(cell):
    c, oid = cell
    assert c.execute(_top_down((0.5, 0.15), -0.02), 0.08, oid).outcome == "collision"


def test_out_of_reach_is_unreachable(cell):
    c, oid = cell
    assert c.execute(_top_down((1.6, 0.0), 0.03), 0.08, oid).outcome == "unreachable"


def test_observation_matches_the_world(cell):
    """Back-projected object pixels, moved to the robot frame, lie on the box's simulated surface."""
    c, oid = cell
    obs = c.observe()
    assert obs.meta["visible"][oid] > 300
    mask = obs.replace(segment_id=oid).target_mask() & (obs.depth > 0)
    pts_cam = depth_to_points(np.where(mask, obs.depth, 0), obs.K)
    pts = transform_points(obs.T_robot_camera, pts_cam)
    box = c.objects[oid].world_mesh(c.client)
    _, dist, _ = trimesh.proximity.closest_point(box, pts)
    assert np.percentile(dist, 95) < 0.002
    table = obs.segmap == 0
    assert table.sum() > 1000  # the table is visible around the object


def test_camera_placements():
    centre = CellConfig().workspace_centre
    pos = {cam: camera_pose(CellConfig(camera=cam))[:3, 3] for cam in ("opposite", "right", "robot")}
    assert pos["opposite"][0] > centre[0] + 0.5
    assert pos["right"][1] < -0.5
    assert pos["robot"][0] < centre[0] - 0.5
    for cam, p in pos.items():
        T = camera_pose(CellConfig(camera=cam))
        view = T[:3, 2]
        to_target = centre + np.array([0.0, 0.0, 0.05]) - p
        assert np.dot(view, to_target / np.linalg.norm(to_target)) > 0.999, cam
        assert abs(np.linalg.norm(to_target) - 1.0) < 1e-6


@pytest.mark.parametrize(
    ("field", "value"),
    [("camera", "top"), ("noise", "loud"), ("lift_height", 0.1), ("camera_elevation_deg", 95.0),
     ("workspace_x", (0.6, 0.4)), ("time_step", 0.0), ("approach_waypoints", 0)],
)
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=field):
        CellConfig(**{field: value})


def test_execute_rejects_bad_input(cell):
    c, oid = cell
    with pytest.raises(ValueError, match="target"):
        c.execute(_top_down((0.5, 0.0), 0.03), 0.08, oid + 5)
    with pytest.raises(ValueError, match="T_robot_gripper"):
        c.execute(np.zeros((4, 4)), 0.08, oid)


def test_open_fully_ignores_a_too_small_planned_opening():
    """A 1 cm planned opening on a 5 cm box fails; with ``open_fully`` the same grasp succeeds."""
    outcomes = {}
    for open_fully in (False, True):
        with RobotCell(CellConfig(noise="none", open_fully=open_fully), seed=0) as c:
            oid = c.add_object(_box(), xy=(0.5, 0.0), yaw=0.0)
            c.settle()
            outcomes[open_fully] = c.execute(_top_down((0.5, 0.0), 0.03), 0.01, oid).outcome
    assert outcomes[True] == "success" and outcomes[False] != "success"
    with pytest.raises(ValueError, match="open_fully"):
        CellConfig(open_fully=1)
