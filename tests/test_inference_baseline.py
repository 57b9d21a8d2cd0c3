"""The geometric baseline (antipodal pairs, GPD closing regions) on observed clouds vs analytic geometry.

References are independent of the code under test: analytic plane / sphere normals, sphere chords (a chord
inside the friction cone has its midpoint within ``r sin(atan(mu))`` of the centre), box faces identified
from coordinates, the full (hidden faces included) surfaces of boxes and table planes that no hand may
enter, and depth images ray cast in closed form (a sphere and a box resting on a tilted table plane).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcfgrasp.camera import depth_to_points
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH
from pcfgrasp.inference.baseline import AntipodalPlanner
from pcfgrasp.inference.filters import collision_counts, score_filter
from pcfgrasp.inference.geometric import AntipodalBaselineConfig, antipodal_cloud_grasps, estimate_normals
from pcfgrasp.inference.result import PlanResult
from pcfgrasp.observation import Observation

FAST = AntipodalBaselineConfig(n_points=512, n_pairs=500, mode="antipodal")  # the pair generator alone
CONE = math.atan(FAST.friction_coef)


# ------------------------------------------------------------------------------------------------ scenes


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _sphere_view(centre, r: float, n: int = 8000, seed: int = 0) -> np.ndarray:
    """Points of a sphere's surface that a camera at the origin sees (outward normal facing it)."""
    s = _unit(np.random.default_rng(seed).normal(size=(n, 3)))
    p = np.asarray(centre) + r * s
    return p[np.sum(s * -p, axis=1) > 0]


def _box_cloud(centre, half: float, n_face: int = 1500, seed: int = 0, visible_only: bool = False):
    """Points on an axis-aligned cube's faces with outward normals and (axis, sign) face labels."""
    rng = np.random.default_rng(seed)
    pts, nrm, face = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            q = rng.uniform(-half, half, size=(n_face, 3))
            q[:, axis] = sign * half
            nn = np.zeros((n_face, 3))
            nn[:, axis] = sign
            pts.append(q + centre)
            nrm.append(nn)
            face.append(np.tile([axis, sign], (n_face, 1)))
    p, n, f = np.concatenate(pts), np.concatenate(nrm), np.concatenate(face)
    if visible_only:
        vis = np.sum(n * -p, axis=1) > 0
        p, n, f = p[vis], n[vis], f[vis]
    return p, n, f


def _check_rotations(poses: np.ndarray) -> None:
    R = poses[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert np.allclose(poses[:, 3], [0, 0, 0, 1])


def _pads(poses: np.ndarray, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad centre and the two contacts of each pose, from the gripper frame alone."""
    centre = poses[:, :3, 3] + GRIPPER_DEPTH * poses[:, :3, 2]
    half = (widths / 2)[:, None] * poses[:, :3, 0]
    return centre, centre - half, centre + half


# ------------------------------------------------------------------------------------------------ normals


def test_normals_of_a_plane() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.1, 0.1, size=(2000, 2))
    z = 0.5 + 0.1 * xy[:, 0] - 0.2 * xy[:, 1]
    pts = np.column_stack([xy, z])
    expected = _unit(np.array([0.1, -0.2, -1.0]))  # gradient of z - f(x, y), turned toward the origin
    n = estimate_normals(pts, k=15)
    assert n.shape == pts.shape
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert (n @ expected).min() > 0.99999
    n2 = estimate_normals(pts, k=15, view_dir=[0.0, 0.0, 2.0])  # a fixed view direction, same side
    assert (n2 @ expected).min() > 0.99999


def test_normals_of_a_sphere() -> None:
    c, r = np.array([0.03, -0.02, 0.5]), 0.03
    pts = _sphere_view(c, r, n=20000, seed=2)
    n = estimate_normals(pts, k=20)
    true = (pts - c) / r
    clear = np.sum(true * _unit(-pts), axis=1) > 0.05  # not exactly at the silhouette
    dots = np.sum(n * true, axis=1)
    assert dots[clear].min() > 0.99
    assert np.all(np.sum(n * -pts, axis=1) >= 0)  # every normal faces the camera


# ------------------------------------------------------------------------------------------------ grasps


def test_sphere_view_grasps_are_antipodal() -> None:
    c, r = np.array([0.02, 0.01, 0.6]), 0.025
    pts = _sphere_view(c, r)
    poses, widths, scores, contacts = antipodal_cloud_grasps(pts, FAST)
    m = len(poses)
    assert 0 < m <= FAST.max_grasps
    assert poses.shape == (m, 4, 4) and contacts.shape == (m, 3)
    assert widths.shape == (m,) and scores.shape == (m,)
    _check_rotations(poses)
    assert np.all(widths <= 0.08) and np.all(widths >= FAST.min_width)
    assert np.all(np.diff(scores) <= 0) and np.all((scores > 0) & (scores <= 1))
    centre, q1, q2 = _pads(poses, widths)
    assert np.allclose(q1, contacts, atol=1e-12)  # the returned contact is the -x finger's
    # both contacts on the sphere, on opposite sides; the pad centre within r sin(cone) of the centre
    assert np.allclose(np.linalg.norm(q1 - c, axis=1), r, atol=1e-9)
    assert np.allclose(np.linalg.norm(q2 - c, axis=1), r, atol=1e-9)
    assert np.all(np.sum((q1 - c) * (q2 - c), axis=1) < 0)
    assert np.all(np.linalg.norm(centre - c, axis=1) <= r * math.sin(CONE) + 1e-9)
    # closing axis inside both friction cones of the analytic normals (PCA error tolerance: 3 degrees)
    b = poses[:, :3, 0]
    tol = math.cos(CONE + math.radians(3))
    assert np.all(np.sum(b * -(q1 - c) / r, axis=1) >= tol)
    assert np.all(np.sum(b * (q2 - c) / r, axis=1) >= tol)
    # approaches from the camera side; the best one along the view
    view = np.sum(poses[:, :3, 2] * _unit(centre), axis=1)
    assert view.min() >= -1e-9 and view[0] > 0.95
    # the open hand holds no observed point
    openings = np.minimum(widths + 0.005, 0.08)
    assert np.all(collision_counts(poses, openings, pts, 0.1, 0.002) < FAST.collision_min_points)


def test_single_view_of_a_box_has_no_antipodal_pair() -> None:
    # three faces are visible, never two opposite ones: an observed-only antipodal baseline finds nothing
    pts, _, face = _box_cloud([0.08, -0.05, 0.6], 0.025, visible_only=True)
    assert len(np.unique(face, axis=0)) == 3
    poses, widths, scores, contacts = antipodal_cloud_grasps(pts, FAST)
    assert poses.shape == (0, 4, 4) and widths.shape == (0,) and scores.shape == (0,)
    assert contacts.shape == (0, 3)


def test_full_box_with_given_normals_grasps_opposite_faces() -> None:
    c, half = np.array([0.0, 0.02, 0.6]), 0.025
    pts, nrm, _ = _box_cloud(c, half)
    poses, widths, _, _ = antipodal_cloud_grasps(pts, FAST, normals=nrm)
    assert len(poses) > 0
    _check_rotations(poses)
    assert np.all(widths <= 0.08)
    assert np.all((widths >= 2 * half - 1e-9) & (widths <= 2 * half / math.cos(CONE) + 1e-9))
    centre, q1, q2 = _pads(poses, widths)
    for a, b_, mid, axis in zip(q1 - c, q2 - c, centre - c, poses[:, :3, 0], strict=True):
        fa = np.flatnonzero(np.isclose(np.abs(a), half, atol=1e-9))
        fb = np.flatnonzero(np.isclose(np.abs(b_), half, atol=1e-9))
        assert len(fa) == 1 and len(fb) == 1 and fa[0] == fb[0]  # the same axis,
        k = fa[0]
        assert np.sign(a[k]) == -np.sign(b_[k])  # opposite faces
        assert np.all(np.abs(mid) < half)  # the pad line crosses the box
        assert abs(axis[k]) >= math.cos(CONE) - 1e-9  # closing along the face normal, inside the cone


def test_too_wide_objects_yield_no_grasps() -> None:
    pts, nrm, _ = _box_cloud([0.0, 0.0, 0.7], 0.1, n_face=800)
    assert len(antipodal_cloud_grasps(pts, FAST, normals=nrm)[0]) == 0
    assert len(antipodal_cloud_grasps(_sphere_view([0.0, 0.0, 0.7], 0.1), FAST)[0]) == 0


def test_deterministic_per_seed() -> None:
    pts = _sphere_view([0.0, 0.0, 0.55], 0.03, seed=3)
    cfg = FAST.replace(n_pairs=30, max_grasps=10)
    first = antipodal_cloud_grasps(pts, cfg)
    again = antipodal_cloud_grasps(pts, cfg)
    for x, y in zip(first, again, strict=True):
        assert np.array_equal(x, y)
    other = antipodal_cloud_grasps(pts, cfg.replace(seed=1))
    assert not np.array_equal(first[3], other[3])


def test_scene_obstacle_blocks_camera_side_approaches() -> None:
    c, r = np.array([0.0, 0.0, 0.6]), 0.025
    pts = _sphere_view(c, r)
    g = np.linspace(-0.15, 0.15, 61)
    wall = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    wall = np.column_stack([wall, np.full(len(wall), c[2] - 0.06)])  # between the camera and the sphere
    scene = np.concatenate([pts, wall])
    cfg = FAST.replace(n_pairs=100, max_grasps=10)
    poses, widths, _, _ = antipodal_cloud_grasps(pts, cfg, scene_points=scene)
    assert len(poses) > 0
    view = np.sum(poses[:, :3, 2] * _unit(_pads(poses, widths)[0]), axis=1)
    assert view.max() < 0.3  # only side approaches pass the wall
    assert np.all(collision_counts(poses, np.minimum(widths + 0.005, 0.08), scene) < cfg.collision_min_points)
    free = antipodal_cloud_grasps(pts, cfg.replace(collision=False), scene_points=scene)
    assert np.sum(free[0][0, :3, 2] * _unit(c)) > 0.95  # without the check the best comes from the camera


# ------------------------------------------------------------------------------------------------ regions

REGION = AntipodalBaselineConfig(mode="region")


def _slab(origin: np.ndarray, direction: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Entry and exit parameters of the lines ``origin + t direction`` through the box ``[lo, hi]``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / direction, (hi - origin) / direction
    t_in = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_out = np.nanmin(np.maximum(t1, t2), axis=-1)
    return t_in, t_out


def _cuboid_surface(centre, half, spacing: float) -> np.ndarray:
    """A grid of points on every face of an axis-aligned cuboid, the hidden ones included."""
    centre, half = np.asarray(centre, float), np.broadcast_to(np.asarray(half, float), (3,))
    out = []
    for axis in range(3):
        u, v = (k for k in range(3) if k != axis)
        gu = np.arange(-half[u], half[u] + 1e-12, spacing)
        gv = np.arange(-half[v], half[v] + 1e-12, spacing)
        uu, vv = (g.reshape(-1) for g in np.meshgrid(gu, gv))
        for sign in (-1.0, 1.0):
            q = np.zeros((len(uu), 3))
            q[:, u], q[:, v], q[:, axis] = uu, vv, sign * half[axis]
            out.append(q + centre)
    return np.concatenate(out)


def _cuboid_view(centre, half, n_per_m2: float = 1.2e6, seed: int = 0) -> np.ndarray:
    """Uniform random points on the faces of an axis-aligned cuboid that a camera at the origin sees."""
    rng = np.random.default_rng(seed)
    centre, half = np.asarray(centre, float), np.asarray(half, float)
    out = []
    for axis in range(3):
        u, v = (k for k in range(3) if k != axis)
        for sign in (-1.0, 1.0):
            face = centre.copy()
            face[axis] += sign * half[axis]
            if sign * face[axis] >= 0:  # outward normal sign * e_axis does not face the origin
                continue
            q = rng.uniform(-1.0, 1.0, size=(int(4 * half[u] * half[v] * n_per_m2), 3)) * half + centre
            q[:, axis] = face[axis]
            out.append(q)
    return np.concatenate(out)


def test_single_view_of_a_box_has_region_grasps() -> None:
    # the view of test_single_view_of_a_box_has_no_antipodal_pair: the closing region needs no second face
    c, half = np.array([0.08, -0.05, 0.6]), 0.025
    pts, _, face = _box_cloud(c, half, visible_only=True)
    assert len(np.unique(face, axis=0)) == 3
    assert len(antipodal_cloud_grasps(pts, AntipodalBaselineConfig(mode="antipodal"))[0]) == 0
    poses, widths, scores, contacts, kinds = antipodal_cloud_grasps(pts, REGION, return_kinds=True)
    both = antipodal_cloud_grasps(pts, AntipodalBaselineConfig(), return_kinds=True)
    m = len(poses)
    assert 0 < m <= REGION.max_grasps and len(both[0]) > 0
    assert set(kinds.tolist()) == {"region"} and set(both[4].tolist()) == {"region"}
    _check_rotations(poses)
    assert np.all(np.diff(scores) <= 0) and np.all((scores > 0) & (scores <= REGION.region_weight))
    # the box is 5 cm wide: every closing region spans it, never more than the hand's opening
    assert np.all((widths >= 0.045) & (widths <= 0.08))
    centre, q1, _ = _pads(poses, widths)
    assert np.allclose(contacts, q1, atol=1e-9)
    # the pad centre projects into the box along the closing axis (the line between the pads crosses it),
    # mostly through its middle
    b = poses[:, :3, 0]
    t_in, t_out = _slab(centre, b, c - half, c + half)
    assert np.all(t_out - t_in > 0.005) and np.median(t_out - t_in) > 0.045
    # the best close across two opposite faces, within the friction cone (and a tolerance for the PCA
    # normals); a few low-ranked ones pinch an edge
    axis_cos = np.abs(b).max(axis=1)
    assert np.all(axis_cos[:20] >= math.cos(CONE + math.radians(3)))
    assert np.mean(axis_cos >= math.cos(CONE + math.radians(3))) > 0.9
    # the open hands hold no observed point, and do not reach into the hidden part of the box either
    openings = np.minimum(widths + 0.005, 0.08)
    assert np.all(collision_counts(poses, openings, pts, 0.1, 0.002) < REGION.collision_min_points)
    hidden = _cuboid_surface(c, half - 0.001, 0.001)
    assert np.all(collision_counts(poses, openings, hidden, 0.0, 0.0) == 0)
    # the optional occlusion test keeps some; a fixed view direction (no camera origin) works too
    for cfg, view_dir in ((REGION.replace(region_shadow_tol=0.002), None), (REGION, c)):
        p2, w2, _, _ = antipodal_cloud_grasps(pts, cfg, view_dir=view_dir)
        assert len(p2) > 0
        assert np.all(collision_counts(p2, np.minimum(w2 + 0.005, 0.08), hidden, 0.0, 0.0) == 0)


def test_region_grasps_of_a_large_box_view() -> None:
    # a 20 cm box: wider than the hand's opening in every direction, from every visible face
    c = np.array([0.15, -0.15, 0.7])
    pts, _, face = _box_cloud(c, 0.1, visible_only=True)
    assert len(np.unique(face, axis=0)) == 3
    for mode in ("antipodal", "region", "both"):
        assert len(antipodal_cloud_grasps(pts, AntipodalBaselineConfig(mode=mode))[0]) == 0, mode


def test_region_grasps_respect_the_table() -> None:
    # a 3 cm thick box lying on a table plane that faces the camera
    c, half = np.array([0.06, -0.04, 0.585]), np.array([0.025, 0.025, 0.015])
    table_z = c[2] + half[2]
    obj = _cuboid_view(c, half)
    g = np.arange(-0.15, 0.15 + 1e-9, 0.002)
    plane = np.column_stack([np.stack(np.meshgrid(g + c[0], g + c[1]), -1).reshape(-1, 2),
                             np.full(len(g) ** 2, table_z)])
    t_in, t_out = _slab(np.zeros(3), plane, c - half, c + half)
    table = plane[~((t_out >= t_in) & (t_in < 1.0))]  # the table points the box does not hide
    below = plane + np.array([0.0, 0.0, 0.001])  # 1 mm into the table, under the box as well
    cfg = REGION.replace(max_grasps=100)
    free, free_widths, _, _ = antipodal_cloud_grasps(obj, cfg)
    poses, widths, _, _ = antipodal_cloud_grasps(obj, cfg, scene_points=np.concatenate([obj, table]))
    # without the table deeper hands pass the fingers through it; with it in the scene, none does
    assert np.any(collision_counts(free, np.minimum(free_widths + 0.005, 0.08), below, 0.0, 0.0) > 0)
    assert len(poses) > 0
    assert np.all(collision_counts(poses, np.minimum(widths + 0.005, 0.08), below, 0.0, 0.0) == 0)
    tips = poses[:, :3, 3] + 0.1122 * poses[:, :3, 2]
    assert np.all(tips[:, 2] < table_z)


def test_region_deterministic_per_seed() -> None:
    c = np.array([0.08, -0.05, 0.6])
    pts, _, _ = _box_cloud(c, 0.025, n_face=600, visible_only=True)
    cfg = AntipodalBaselineConfig(max_grasps=20)
    first = antipodal_cloud_grasps(pts, cfg, return_kinds=True)
    again = antipodal_cloud_grasps(pts, cfg, return_kinds=True)
    for x, y in zip(first, again, strict=True):
        assert np.array_equal(x, y)
    other = antipodal_cloud_grasps(pts, cfg.replace(seed=1))
    assert len(first[0]) > 0 and not np.array_equal(first[3], other[3])


def test_antipodal_pairs_outrank_region_hypotheses() -> None:
    pts = _sphere_view([0.0, 0.01, 0.6], 0.025)
    cfg = AntipodalBaselineConfig(n_points=512, n_pairs=20, max_grasps=60)
    _, widths, scores, _, kinds = antipodal_cloud_grasps(pts, cfg, return_kinds=True)
    pairs = kinds == "antipodal"
    assert 0 < pairs.sum() <= 20 and (~pairs).sum() > 0
    assert np.all(np.diff(scores) <= 0)
    assert np.all(pairs[: pairs.sum()])  # every antipodal pair ranks before every region hypothesis
    assert scores[~pairs].max() < scores[pairs].min()
    assert np.all((widths > 0) & (widths <= 0.08))


# ------------------------------------------------------------------------------------------------ planner

SPHERE_C, SPHERE_R = np.array([0.02, 0.01, 0.6]), 0.03
UP = _unit(np.array([0.0, -0.6, -0.8]))  # table normal in the camera frame (y down, z forward)


@pytest.fixture(scope="module")
def rendered() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth (480, 640) metres, K, sphere mask): a sphere resting on a table plane, ray cast exactly."""
    fx = fy = 615.0
    cx, cy = 320.0, 240.0
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(640), np.arange(480))
    d = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(u.shape)], -1)  # rays with unit z: t = depth
    z_plane = (UP @ SPHERE_C - SPHERE_R) / (d @ UP)  # up . (z d - C) = -r
    dd, dc = np.sum(d * d, -1), d @ SPHERE_C
    disc = dc**2 - dd * (SPHERE_C @ SPHERE_C - SPHERE_R**2)
    hit = disc >= 0
    z_sphere = np.where(hit, (dc - np.sqrt(np.maximum(disc, 0))) / dd, np.inf)
    mask = hit & (z_sphere < z_plane)
    depth = np.where(mask, z_sphere, z_plane)
    assert np.all(depth > 0) and mask.sum() > 2000
    return depth, K, mask


def _robot_camera() -> np.ndarray:
    """A camera across the table looking back at the robot: robot z = table up, robot x = -forward."""
    z_r = UP
    f = np.array([0.0, 0.0, 1.0])
    x_r = -_unit(f - (f @ UP) * UP)
    y_r = np.cross(z_r, x_r)
    T = np.eye(4)
    T[:3, :3] = np.stack([x_r, y_r, z_r])
    T[:3, 3] = [0.9, 0.0, 0.5]
    return T


def test_planner_on_a_rendered_depth_image(rendered) -> None:
    depth, K, mask = rendered
    T = _robot_camera()
    planner = AntipodalPlanner(AntipodalBaselineConfig(mode="antipodal"))
    res = planner.plan(Observation(depth=depth, K=K, mask=mask, T_robot_camera=T), max_grasps=20)
    assert isinstance(res, PlanResult)
    m = len(res)
    assert 0 < m <= 20
    assert res.info["method"] == "antipodal_baseline" and res.info["trained"] is False
    assert res.completion is None and res.joints is None
    _check_rotations(res.poses)
    assert np.all(np.diff(res.final_scores) <= 0)
    assert np.array_equal(res.final_scores, res.scores)
    assert np.allclose(res.openings, np.minimum(res.widths + 0.005, 0.08))
    # camera frame: the contacts lie on the rendered sphere, the pad centre near its centre
    centre, q1, q2 = _pads(res.poses, res.widths)
    assert np.allclose(res.contacts, q1, atol=1e-9)
    assert np.allclose(np.linalg.norm(q1 - SPHERE_C, axis=1), SPHERE_R, atol=1e-5)
    assert np.allclose(np.linalg.norm(q2 - SPHERE_C, axis=1), SPHERE_R, atol=1e-5)
    assert np.all(np.linalg.norm(centre - SPHERE_C, axis=1) <= SPHERE_R * math.sin(CONE) + 1e-5)
    assert np.allclose(res.points[res.indices], res.contacts)
    assert np.allclose(res.mean, res.points.mean(axis=0))
    assert np.allclose(res.poses_robot, T @ res.poses)
    # the whole depth image is the collision scene: some grasps were rejected (the lower finger in the
    # table), and the returned hands hold no scene point (checked on every pixel, without the margin)
    assert res.info["n_collisions"] > 0
    scene = depth_to_points(depth, K)
    assert np.all(collision_counts(res.poses, res.openings, scene, 0.1, 0.0) == 0)

    # the score filter re-ranks by the robot-side preference
    filt = AntipodalPlanner(planner.config, score_filter=True).plan(
        Observation(depth=depth, K=K, mask=mask, T_robot_camera=T), max_grasps=20)
    assert np.allclose(filt.final_scores, score_filter(filt.poses, filt.scores, T))
    assert np.all(np.diff(filt.final_scores) <= 0)


def test_planner_inputs_agree(rendered) -> None:
    depth, K, mask = rendered
    planner = AntipodalPlanner(AntipodalBaselineConfig(n_points=256, n_pairs=200, max_grasps=5))
    by_mask = planner.plan(Observation(depth=depth, K=K, mask=mask))
    by_seg = planner.plan(Observation(depth=depth, K=K, segmap=np.where(mask, 7, 0)))
    assert np.array_equal(by_mask.poses, by_seg.poses)
    assert by_mask.info["mode"] == "both" and len(by_mask.info["grasp_kinds"]) == len(by_mask)
    assert by_mask.poses_robot is None and by_mask.T_robot_camera is None
    cloud = planner.plan(by_mask.points)  # a given cloud (the object only: no table in its scene)
    assert len(cloud) > 0 and cloud.poses_robot is None


def _render_box_on_table(half: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(depth, K, mask, T_camera_box): a box resting on the table plane of :func:`rendered`, ray cast."""
    fx = fy = 615.0
    cx, cy = 320.0, 240.0
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    u, v = np.meshgrid(np.arange(640), np.arange(480))
    d = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(u.shape)], -1)
    x_b = _unit(np.array([1.0, 0.0, 0.0]) - UP[0] * UP)
    R = np.stack([x_b, np.cross(UP, x_b), UP], axis=1)  # box axes in the camera frame, z = table up
    centre = SPHERE_C + (half[2] - SPHERE_R) * UP  # standing on the plane up . p = up . C - r
    o, db = R.T @ -centre, d @ R  # the camera and the rays in the box frame
    t_in, t_out = _slab(o, db, -half, half)
    hit = (t_out >= t_in) & (t_in > 0)
    z_plane = (UP @ SPHERE_C - SPHERE_R) / (d @ UP)
    z_box = np.where(hit, t_in, np.inf)
    mask = hit & (z_box < z_plane)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, centre
    return np.where(mask, z_box, z_plane), K, mask, T


def test_planner_grasps_a_rendered_box_on_a_table() -> None:
    # the simulation's failure case: one depth view of a box, only its top and two side faces visible
    half = np.array([0.025, 0.03, 0.025])
    depth, K, mask, T_box = _render_box_on_table(half)
    assert mask.sum() > 1500
    T = _robot_camera()
    assert len(AntipodalPlanner(AntipodalBaselineConfig(mode="antipodal")).plan(
        Observation(depth=depth, K=K, mask=mask), max_grasps=10)) == 0
    res = AntipodalPlanner(score_filter=True).plan(Observation(depth=depth, K=K, mask=mask, T_robot_camera=T),
                                                   max_grasps=10)
    assert len(res) > 0 and set(res.info["grasp_kinds"]) == {"region"}
    assert res.info["n_region_grasps"] == len(res) and res.info["n_antipodal_grasps"] == 0
    _check_rotations(res.poses)
    assert np.allclose(res.poses_robot, T @ res.poses) and np.all(np.diff(res.final_scores) <= 0)
    assert np.all((res.widths >= 2 * half[:2].min() - 0.004) & (res.widths <= 0.075 + 1e-9))
    # no depth pixel in any open hand; neither the hidden part of the box nor the table under it either
    assert np.all(collision_counts(res.poses, res.openings, depth_to_points(depth, K), 0.1, 0.0) == 0)
    box = _cuboid_surface(np.zeros(3), half - 0.001, 0.001) @ T_box[:3, :3].T + T_box[:3, 3]
    g = np.arange(-0.12, 0.12, 0.002)
    plane = np.column_stack([np.stack(np.meshgrid(g, g), -1).reshape(-1, 2), np.full(len(g) ** 2, -0.001)])
    plane = (plane - [0.0, 0.0, half[2]]) @ T_box[:3, :3].T + T_box[:3, 3]  # 1 mm under the table top
    assert np.all(collision_counts(res.poses, res.openings, np.concatenate([box, plane]), 0.0, 0.0) == 0)


# ------------------------------------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"n_points": 0}, "n_points"),
        ({"normal_k": 2}, "normal_k"),
        ({"n_pairs": 1.5}, "n_pairs"),
        ({"friction_coef": 0.0}, "friction_coef"),
        ({"max_width": 0.1}, "max_width"),
        ({"min_width": 0.08}, "min_width"),
        ({"n_approach": 0}, "n_approach"),
        ({"max_view_angle": 0.0}, "max_view_angle"),
        ({"view_weight": 2.0}, "view_weight"),
        ({"collision": 1}, "collision"),
        ({"collision_margin": -0.1}, "collision_margin"),
        ({"max_grasps": True}, "max_grasps"),
        ({"seed": -1}, "seed"),
        ({"mode": "gpd"}, "mode"),
        ({"mode": None}, "mode"),
        ({"region_samples": 0}, "region_samples"),
        ({"region_depths": ()}, "region_depths"),
        ({"region_depths": (0.0, 0.01)}, "region_depths"),
        ({"region_depths": (0.05,)}, "region_depths"),
        ({"region_depths": (0.01, 0.01)}, "region_depths"),
        ({"region_depths": 0.01}, "region_depths"),
        ({"region_tilts": (90.0,)}, "region_tilts"),
        ({"region_tilts": ("a",)}, "region_tilts"),
        ({"region_rotations": 0}, "region_rotations"),
        ({"min_region_points": 0}, "min_region_points"),
        ({"region_margin": -0.001}, "region_margin"),
        ({"region_margin": 0.08}, "region_margin"),
        ({"region_contact_tol": 0.0}, "region_contact_tol"),
        ({"region_weight": 0.0}, "region_weight"),
        ({"region_weight": 1.5}, "region_weight"),
        ({"region_shadow_tol": -0.001}, "region_shadow_tol"),
        ({"region_voxel": 0.0}, "region_voxel"),
        ({"region_max_points": 8}, "region_max_points"),
    ],
)
def test_config_validation(changes: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name}:"):
        AntipodalBaselineConfig(**changes)


def test_config_region_fields_are_normalised() -> None:
    cfg = AntipodalBaselineConfig(mode="region", region_depths=[0.01, np.float32(0.025)],
                                  region_tilts=[0, 15], region_shadow_tol=0.002)
    assert cfg.region_depths == (0.01, pytest.approx(0.025)) and isinstance(cfg.region_depths, tuple)
    assert cfg.region_tilts == (0.0, 15.0) and all(isinstance(t, float) for t in cfg.region_tilts)
    assert cfg.region_shadow_tol == 0.002 and cfg.replace(region_shadow_tol=None).region_shadow_tol is None
    assert cfg.replace(mode="both").mode == "both"
    assert AntipodalBaselineConfig().mode == "both"


def test_bad_inputs_name_the_argument(rendered) -> None:
    depth, K, mask = rendered
    pts = _sphere_view([0.0, 0.0, 0.6], 0.03, n=2000)
    with pytest.raises(ValueError, match=r"^points:"):
        estimate_normals(pts[:, :2])
    with pytest.raises(ValueError, match=r"^k:"):
        estimate_normals(pts, k=2)
    with pytest.raises(ValueError, match=r"^view_dir:"):
        estimate_normals(pts, view_dir=[0.0, 0.0, 0.0])
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"^points:"):
        antipodal_cloud_grasps(bad)
    with pytest.raises(ValueError, match=r"^normals:"):
        antipodal_cloud_grasps(pts, normals=pts[:10])
    with pytest.raises(ValueError, match=r"^scene_points:"):
        antipodal_cloud_grasps(pts, scene_points=np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"^config:"):
        antipodal_cloud_grasps(pts, config={"n_points": 10})
    with pytest.raises(ValueError, match=r"^return_kinds:"):
        antipodal_cloud_grasps(pts, return_kinds=1)
    with pytest.raises(ValueError, match=r"^config:"):
        AntipodalPlanner(config="fast")
    with pytest.raises(ValueError, match=r"^preprocess:"):
        AntipodalPlanner(preprocess={})
    with pytest.raises(ValueError, match=r"^score_filter:"):
        AntipodalPlanner(score_filter="yes")
    planner = AntipodalPlanner()
    with pytest.raises(ValueError, match=r"^points:"):
        planner.plan(Observation())
    with pytest.raises(ValueError, match=r"^K:"):
        planner.plan(Observation(depth=depth, mask=mask))
    with pytest.raises(ValueError, match=r"^mask:"):
        planner.plan(Observation(depth=depth, K=K, mask=mask[:10]))
    with pytest.raises(ValueError, match=r"^T_robot_camera:"):
        planner.plan(Observation(points=pts, T_robot_camera=np.ones((4, 4))))
    with pytest.raises(ValueError, match=r"^max_grasps:"):
        planner.plan(pts, max_grasps=0)
    with pytest.raises(ValueError, match=r"^points:"):
        planner.plan(pts[:10])
