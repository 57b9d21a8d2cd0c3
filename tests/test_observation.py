"""The planners' input record: validation, target choice, one back-projection, the Planner protocol."""

from __future__ import annotations

import numpy as np
import pytest

from pcfgrasp.camera import REALSENSE_D435, depth_to_points
from pcfgrasp.inference.baseline import AntipodalPlanner
from pcfgrasp.inference.planner import GraspPlanner
from pcfgrasp.inference.result import Planner
from pcfgrasp.observation import Observation

K = REALSENSE_D435.K


def _depth() -> tuple[np.ndarray, np.ndarray]:
    """A 480 x 640 plane at 0.8 m with a 0.6 m square (label 5) and a 0.7 m square (label 9)."""
    depth = np.full((480, 640), 0.8, np.float32)
    seg = np.zeros((480, 640), np.int32)
    depth[100:200, 100:200], seg[100:200, 100:200] = 0.6, 5
    depth[300:350, 400:450], seg[300:350, 400:450] = 0.7, 9
    return depth, seg


def test_points_or_depth_and_their_errors_name_the_argument() -> None:
    depth, seg = _depth()
    pts = np.random.default_rng(0).random((100, 3))
    assert Observation(points=pts).kind == "points"
    assert Observation(depth=depth, K=K).kind == "depth"
    cases = [
        (dict(), "^points:"),
        (dict(points=pts, depth=depth), "^points:"),
        (dict(points=pts[:, :2]), "^points:"),
        (dict(points=np.array([["a", "b", "c"]])), "^points:"),
        (dict(depth=depth), "^K:"),
        (dict(depth=depth, K=np.eye(2)), "^K:"),
        (dict(depth=depth[None], K=K), "^depth:"),
        (dict(depth=depth, K=K, mask=np.ones((10, 10), bool)), "^mask:"),
        (dict(depth=depth, K=K, mask=np.ones_like(depth, bool), segmap=seg), "^mask:"),
        (dict(depth=depth, K=K, segmap=seg[:10]), "^segmap:"),
        (dict(depth=depth, K=K, segment_id=5), "^segment_id:"),
        (dict(depth=depth, K=K, segmap=seg, segment_id=1.5), "^segment_id:"),
        (dict(depth=depth, K=K, depth_scale=0), "^depth_scale:"),
        (dict(points=pts, T_robot_camera=np.ones((4, 4))), "^T_robot_camera:"),
        (dict(points=pts, scene_points=np.zeros((5, 2))), "^scene_points:"),
        (dict(points=pts, scene_points=np.full((5, 3), np.nan)), "^scene_points:"),
    ]
    for kwargs, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            Observation(**kwargs)


def test_target_selection_by_mask_or_segmap() -> None:
    depth, seg = _depth()
    by_mask = Observation(depth=depth, K=K, mask=seg == 5).object_points()
    by_seg = Observation(depth=depth, K=K, segmap=seg, segment_id=5).object_points()
    assert np.array_equal(by_mask, by_seg) and len(by_mask) == 100 * 100
    assert np.allclose(by_mask[:, 2], 0.6)
    assert np.array_equal(by_mask, depth_to_points(depth, K, seg == 5))  # the reference back-projection
    with pytest.raises(ValueError, match=r"^segment_id: the segmap has labels"):
        Observation(depth=depth, K=K, segmap=seg).object_points()  # two labels: which one?
    only = np.where(seg == 9, 9, 0)
    assert len(Observation(depth=depth, K=K, segmap=only).object_points()) == 50 * 50
    with pytest.raises(ValueError, match=r"^segment_id: label 7 does not occur"):
        Observation(depth=depth, K=K, segmap=seg, segment_id=7).object_points()
    whole = Observation(depth=depth, K=K)
    assert whole.target_mask() is None and len(whole.object_points()) == 480 * 640
    assert Observation(points=np.zeros((3, 3))).target_mask() is None


def test_units_ranges_and_the_cache() -> None:
    depth, seg = _depth()
    mm_depth = (depth * 1000).astype(np.uint16)
    mm = Observation(depth=mm_depth, K=K, segmap=seg, segment_id=9, depth_scale=0.001)
    assert np.allclose(mm.object_points()[:, 2], 0.7, atol=1e-6)
    with pytest.raises(ValueError, match=r"^depth:"):
        mm.object_points(z_range=(0.75, 2.0), min_points=1)  # the target lies at 0.7 m
    with pytest.raises(ValueError, match=r"^depth: only 2500 valid object points \(need 3000\)"):
        mm.object_points(min_points=3000)
    first = mm.object_points()
    assert mm.object_points() is first  # computed once per (z_range, min_points)
    scene = mm.scene_cloud()
    assert len(scene) == 480 * 640 and mm.scene_cloud() is scene
    assert mm.replace(segment_id=5).object_points() is not first  # a copy starts a new cache
    given = np.zeros((4, 3))
    assert Observation(points=np.ones((8, 3)), scene_points=given).scene_cloud().shape == (4, 3)
    assert Observation(points=np.ones((8, 3))).scene_cloud() is None


def test_every_planner_implements_the_protocol() -> None:
    assert isinstance(GraspPlanner.random_init(), Planner)
    assert isinstance(AntipodalPlanner(), Planner)


def test_wrong_units_transposed_K_and_whole_scenes_are_named() -> None:
    depth, seg = _depth()
    mm_depth = (depth * 1000).astype(np.uint16)
    # integer depth has no unit of its own: it must be stated
    with pytest.raises(ValueError, match=r"^depth_scale: integer depth \(uint16\) needs its unit"):
        Observation(depth=mm_depth, K=K, segmap=seg, segment_id=9)
    assert Observation(depth=depth, K=K).depth_scale == 1.0  # float depth is metres
    # millimetres read as metres: the object would be 700 m away
    wrong = Observation(depth=mm_depth.astype(np.float32), K=K, segmap=seg, segment_id=9)
    with pytest.raises(ValueError, match=r"^depth_scale: the object's median depth is 700 m with "
                                         r"depth_scale=1 \(expected 0.1-5 m"):
        wrong.object_points()
    # ... and a point cloud in millimetres
    pts = np.random.default_rng(0).random((200, 3)) * 0.05 + [0.0, 0.0, 0.8]
    assert Observation(points=pts).object_points() is not None
    with pytest.raises(ValueError, match=r"^points: the object's median depth .* is 8\d\d.\d* m, .* \(in "
                                         r"millimetres\? divide by 1000\)"):
        Observation(points=pts * 1000).object_points()
    # a transposed camera matrix, and one for another image size
    with pytest.raises(ValueError, match=r"^K: the last row of a camera matrix is \(0, 0, 1\), got .* "
                                         r"\(a transposed K\?"):
        Observation(depth=depth, K=K.T, mask=seg == 5)
    big = K.copy()
    big[:2, 2] = (960.0, 540.0)  # a 1920 x 1080 camera's K with a 640 x 480 image
    with pytest.raises(ValueError, match=r"^K: the principal point \(960, 540\) lies outside the 640 x 480"):
        Observation(depth=depth, K=big, mask=seg == 5)
    # a whole tabletop with no mask: more than 0.5 m every way
    v = np.arange(480, dtype=np.float64)[:, None]
    plane = np.broadcast_to(1.7 - 1.1 * v / 479, (480, 640)).copy()
    with pytest.raises(ValueError, match=r"^mask: without a mask every valid depth pixel is the object, and "
                                         r"these span .* pass the target's mask"):
        Observation(depth=plane, K=K).object_points(z_range=(0.2, 1.8))
    with pytest.raises(ValueError, match=r"^points: the cloud spans .* a whole scene\?"):
        Observation(points=Observation(depth=plane, K=K).scene_cloud()).object_points()


def test_the_collision_scene_is_cropped_to_what_a_hand_can_touch() -> None:
    # a 1280 x 720 frame: a tilted table plane and a box-shaped object 5 cm in front of it
    H, W = 720, 1280
    K_hd = np.array([[910.0, 0.0, 640.0], [0.0, 910.0, 360.0], [0.0, 0.0, 1.0]])
    v = np.arange(H, dtype=np.float32)[:, None]
    depth = np.broadcast_to(1.2 - 0.5 * v / (H - 1), (H, W)).astype(np.float32).copy()
    mask = np.zeros((H, W), dtype=bool)
    mask[300:420, 560:700] = True
    depth[mask] -= 0.05
    obs = Observation(depth=depth, K=K_hd, mask=mask)
    obj = obs.object_points((0.2, 1.8))
    assert np.array_equal(obj, depth_to_points(depth, K_hd, mask, (0.2, 1.8)))  # the bounding-box crop
    full = obs.scene_cloud((0.2, 1.8))
    assert len(full) == H * W
    for r in (0.05, 0.3):
        crop = obs.scene_cloud((0.2, 1.8), around=obj, radius=r)
        lo, hi = obj.min(axis=0).astype(np.float64) - r, obj.max(axis=0).astype(np.float64) + r
        ref = full[np.all((full >= lo) & (full <= hi), axis=1)]  # brute force over the whole frame
        key = np.lexsort(ref.T)
        assert len(crop) == len(ref) and np.array_equal(crop[np.lexsort(crop.T)], ref[key])
    grid = obs.scene_cloud((0.2, 1.8), around=obj, radius=0.3, max_points=20_000)
    assert 20_000 <= len(grid) < len(crop)
    # the grid's points are scene points (a subset of the full back-projection)
    on = {tuple(p) for p in ref[:, :].round(6).tolist()}
    assert all(tuple(p) in on for p in grid.round(6).tolist()[:500])
    given = Observation(points=obj, scene_points=full)
    assert len(given.scene_cloud(around=obj, radius=0.05)) == len(
        obs.scene_cloud((0.2, 1.8), around=obj, radius=0.05))
    with pytest.raises(ValueError, match=r"^radius:"):
        obs.scene_cloud(around=obj)
