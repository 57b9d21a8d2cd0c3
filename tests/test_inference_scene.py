"""Scene mode: several objects of one rendered frame, each planned against the whole scene, and the
results grouped by object id in the API and in every output format."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from pcfgrasp import GraspPlanner, Observation
from pcfgrasp.camera import REALSENSE_D435, look_at
from pcfgrasp.data.objects import make_object
from pcfgrasp.data.render import Renderer
from pcfgrasp.data.scenes import place_on_table, resting_poses
from pcfgrasp.geometry import invert
from pcfgrasp.inference.filters import collision_counts
from pcfgrasp.inference.readers import load_input, read_results
from pcfgrasp.inference.scene import plan_scene


@pytest.fixture(scope="module")
def scene() -> Observation:
    """A can, a box and a mug 12 cm apart on a table, one D435 view; segmap 0 table, 1-3 the objects."""
    table = trimesh.creation.box((1.2, 1.2, 0.04))
    table.apply_translation((0.0, 0.0, -0.02))
    meshes = [table]
    for k, (cat, x) in enumerate((("can", -0.12), ("box", 0.0), ("mug", 0.12))):
        m = make_object(cat, 3).mesh.copy()
        T = place_on_table(m, resting_poses(m)[0][0])
        T[:2, 3] += (x, 0.02 * k)
        m.apply_transform(T)
        meshes.append(m)
    T_wc = look_at(np.array([0.0, -0.55, 0.55]), np.array([0.0, 0.0, 0.05]))
    depth, seg = Renderer(meshes, ids=[0, 1, 2, 3]).render(T_wc, REALSENSE_D435)
    T_robot_world = np.eye(4)
    T_robot_world[:3, 3] = (0.6, 0.0, 0.0)  # the robot base 60 cm behind the table centre
    return Observation(depth=depth.astype(np.float32), K=REALSENSE_D435.K, segmap=seg.astype(np.int32),
                       T_robot_camera=invert(T_robot_world) @ T_wc)


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner.from_pretrained("default").with_config(max_grasps=20)


def test_every_object_is_planned_against_the_whole_scene(scene, planner) -> None:
    assert scene.object_ids() == [1, 2, 3]
    plan = planner.plan_scene(scene)
    assert plan.object_ids == [1, 2, 3] and not plan.skipped and len(plan) > 0
    everything = scene.scene_cloud((0.2, 1.8))
    worst_own = 0
    for oid in plan.object_ids:
        r = plan[oid]
        # the same as planning that object alone: the single-object planner also sees the whole frame
        alone = planner.plan(scene.replace(segment_id=oid))
        assert np.allclose(r.poses, alone.poses) and np.allclose(r.openings, alone.openings)
        if not len(r):
            continue
        # the grasps are on this object ...
        obj = scene.replace(segment_id=oid).object_points((0.2, 1.8))
        d = np.linalg.norm(r.contacts[:, None] - obj[None], axis=-1).min(axis=1)
        assert d.max() < 0.005
        # ... and clear of the other objects and the table: counted in the full-resolution frame (the planner
        # checks a 20 000-point grid of the hand's reach, so a few dozen full-resolution points, about a
        # square centimetre of surface, can slip through), against hundreds when only the object is checked
        cfg = planner.config
        n = collision_counts(r.poses, r.openings, everything, cfg.collision_approach, cfg.collision_margin)
        assert np.median(n) <= 5 and n.max() < 60, n
        own = planner.plan(scene.replace(segment_id=oid, scene_points=obj))
        n_own = collision_counts(own.poses, own.openings, everything, cfg.collision_approach,
                                 cfg.collision_margin)
        worst_own = max(worst_own, int(n_own.max()) if len(n_own) else 0)
    assert worst_own > 100  # checked against the object alone, grasps go through the table or neighbours
    best = plan.best()
    assert best is not None and plan[best[0]].final_scores[0] == max(
        plan[o].final_scores[0] for o in plan.object_ids if len(plan[o]))
    only = plan_scene(planner, scene, object_ids=[3])
    assert only.object_ids == [3] and np.allclose(only[3].poses, plan[3].poses)


def test_scene_results_round_trip_grouped_by_object(scene, planner, tmp_path) -> None:
    plan = planner.plan_scene(scene)
    a = plan.arrays()
    files = plan.save(tmp_path, name="scene")
    doc = json.loads(files["json"].read_text())
    assert {int(k): v["count"] for k, v in doc["objects"].items()} == {
        o: len(plan[o]) for o in plan.object_ids if len(plan[o])}
    for key in ("json", "npz", "graspnet"):
        back = read_results(files[key])
        ids = back["object_ids"]
        assert np.array_equal(ids, a["object_ids"]), key
        assert np.all(np.diff(ids) >= 0), key  # grouped by object, ascending
        assert np.allclose(back["openings"], a["openings"]), key
        if key != "graspnet":
            assert np.allclose(back["poses_camera"], a["poses"]), key
            assert np.allclose(back["poses_robot"], a["poses_robot"]), key
    cloud = np.load(files["cloud"])
    assert {f"points_{o}" for o in plan.object_ids} <= set(cloud.files)


def test_scene_mode_from_files_and_bad_requests(scene, planner, tmp_path) -> None:
    np.savez(tmp_path / "scene.npz", depth=scene.depth, K=scene.K, segmap=scene.segmap)
    obs = load_input(tmp_path / "scene.npz", scene=True)
    assert obs.object_ids() == [1, 2, 3] and obs.mask is None
    with pytest.raises(ValueError, match=r"^object_ids: \[7\] not among the scene's objects \[1, 2, 3\]"):
        plan_scene(planner, scene, object_ids=[7])
    with pytest.raises(ValueError, match=r"^observation: scene mode needs a segmap"):
        plan_scene(planner, scene.replace(segmap=None, mask=scene.segmap == 1))
    # labelled points: the whole cloud is the collision scene, the label picks the object
    pts = scene.scene_cloud((0.2, 1.8))
    labels = np.zeros(len(pts), dtype=np.int64)
    from pcfgrasp.camera import depth_to_points

    _, pix = depth_to_points(scene.depth, scene.K, z_range=(0.2, 1.8), return_pixels=True)
    labels = scene.segmap[pix[:, 1], pix[:, 0]].astype(np.int64)
    cloud = Observation(points=pts, point_labels=labels)
    assert cloud.object_ids() == [1, 2, 3]
    assert len(cloud.replace(segment_id=2).object_points()) == int((labels == 2).sum())
    assert len(cloud.scene_cloud()) == len(pts)
    with pytest.raises(ValueError, match=r"^point_labels: expected"):
        Observation(points=pts, point_labels=labels[:-1])
