"""Grasp filters after the network: the paper's score filter, plus reachability and collision checks.

- :func:`score_filter` is PCF-Grasp's ScF (METHOD.md section 4), with the frame math done right (the
  authors' code applies R_rc transposed to mean-centred positions, METHOD.md section 5).
- :func:`reachability_filter` (beyond the paper) checks that a Franka Panda arm can reach the pre-grasp and
  grasp poses, by the inverse kinematics of :class:`pcfgrasp.arm.PandaIK` verified by forward kinematics.
- :func:`collision_filter` (beyond the paper) rejects grasps whose open hand, or its straight approach
  path, contains points of the observed scene cloud.
- :func:`closing_filter` (beyond the paper) rejects grasps with (almost) no object points between the
  open fingers: the hand would close on nothing.
- :func:`support_plane` and :func:`support_clearance` (beyond the paper): the plane the object stands on,
  fitted to the observed scene, and how far each grasp's open hand and approach path stay above it. The
  table continues behind the object where the camera does not see it, and the collision filter, which
  only knows observed points, cannot keep fingers out of that part.

Frames: ``camera`` is the OpenCV camera frame of the depth image (not the network's mean-centred frame:
move network poses back with :func:`pcfgrasp.inference.preprocess.uncenter_poses` first); ``robot`` is
the robot base frame (``panda_link0``; z up). ``T_robot_camera`` maps camera to robot coordinates
(``p_r = R_rc p_c + t_rc``). Gripper frame: ACRONYM / Contact-GraspNet (origin at the hand base, +z
approach, +x closing). Units are metres and radians.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from pcfgrasp.arm import PandaIK, pregrasp_poses
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH
from pcfgrasp.gripper import PANDA, PandaGripper
from pcfgrasp.validation import as_array, check_poses, check_rigid, check_vector


def _unit_xy(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """(M, 2) unit xy parts of (M, 3) vectors; a zero xy part gives (0, 0)."""
    xy = v[:, :2]
    n = np.linalg.norm(xy, axis=1, keepdims=True)
    return np.where(n > eps, xy / np.maximum(n, eps), 0.0)


# ----------------------------------------------------------------------------------------- score filter


def direction_scores(
    poses: object,
    T_robot_camera: object,
    robot_base_xy: tuple[float, float] = (0.0, 0.0),
    position: str = "base",
    gripper_depth: float = GRIPPER_DEPTH,
) -> np.ndarray:
    """The ScF direction score ``s_d = sigmoid(A . a_hat)`` of each grasp (METHOD.md section 4).

    With ``T_robot_camera = [R_rc, t_rc]``: ``p_r = R_rc p + t_rc``, ``A = normalize(xy(p_r) -
    robot_base_xy)``, ``a_r = R_rc a``, ``a_hat = normalize(xy(a_r))``. A vector with a zero xy part
    (a grasp straight above the base origin, or a vertical approach) normalises to zero, so
    ``s_d = sigmoid(0) = 0.5``: no preference.

    Which grasp position: by default (``position="base"``) ``p`` is the pose translation, the gripper
    base: the paper defines ``A_gr`` as the vector from the robot origin to "the predicted grasp pose
    coordinate origin G_o", and the authors' code uses the pose translation. ``position="contact"``
    uses the centre between the finger pads instead, ``p + gripper_depth * a``. Both lie on the
    approach line, so they differ only for grasps close to the robot's z axis.

    Args:
        poses: (M, 4, 4) gripper poses in the (un-centred) camera frame.
        T_robot_camera: (4, 4) camera pose in the robot base frame.
        robot_base_xy: (2,) xy of the robot base origin in the robot frame (metres), for a
            ``T_robot_camera`` given in a frame whose origin is not the arm's base.
        position: ``"base"`` or ``"contact"``, see above.
        gripper_depth: hand base to finger-pad line (metres), for ``position="contact"``.

    Returns:
        (M,) float64 direction scores in (0, 1): > 0.5 when the approach points away from the robot.
    """
    poses = check_poses(poses)
    T = check_rigid(T_robot_camera, "T_robot_camera")
    base = as_array(robot_base_xy, "robot_base_xy")
    if base.shape != (2,) or not np.isfinite(base).all():
        raise ValueError(f"robot_base_xy: expected a finite (2,) vector, got shape {base.shape}")
    if position not in ("base", "contact"):
        raise ValueError(f"position: expected 'base' or 'contact', got {position!r}")
    R, t = T[:3, :3], T[:3, 3]
    a = poses[:, :3, 2]
    p = poses[:, :3, 3]
    if position == "contact":
        p = p + gripper_depth * a
    p_r = p @ R.T + t
    A = _unit_xy(np.concatenate([p_r[:, :2] - base, np.zeros((len(p_r), 1))], axis=1))
    a_hat = _unit_xy(a @ R.T)
    cos = np.sum(A * a_hat, axis=1)
    return 1.0 / (1.0 + np.exp(-cos))


def score_filter(
    poses: object,
    scores: object,
    T_robot_camera: object,
    robot_base_xy: tuple[float, float] = (0.0, 0.0),
    position: str = "base",
) -> np.ndarray:
    """PCF-Grasp's score filter (ScF): final scores ``S = sigmoid(A . a_hat) * s``.

    See :func:`direction_scores` for ``A``, ``a_hat`` and the choice of grasp position (the gripper base,
    i.e. the pose translation, by default).

    Args:
        poses: (M, 4, 4) gripper poses in the (un-centred) camera frame.
        scores: (M,) network grasp scores (probabilities in [0, 1]).
        T_robot_camera: (4, 4) camera pose in the robot base frame.
        robot_base_xy: (2,) robot base origin's xy in the robot frame.
        position: ``"base"`` (pose translation) or ``"contact"`` (finger-pad centre).

    Returns:
        (M,) float64 final scores.
    """
    poses = check_poses(poses)
    s = check_vector(scores, "scores", len(poses))
    return direction_scores(poses, T_robot_camera, robot_base_xy, position) * s


# ------------------------------------------------------------------------------------------ reachability


def reachability_filter(
    poses_robot: object,
    pregrasp_offset: float = 0.1,
    ik: PandaIK | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Which grasps the Panda arm can reach, pre-grasp and grasp (beyond the paper).

    For each grasp, the pre-grasp pose (``pregrasp_offset`` back along -approach) is solved first, then
    the grasp pose seeded with the pre-grasp joints (a short straight approach). A grasp is reachable
    when both solve (see :class:`PandaIK`).

    Args:
        poses_robot: (M, 4, 4) gripper poses in the robot base frame.
        pregrasp_offset: pre-grasp distance in metres (>= 0; 0 checks the grasp pose only).
        ik: a solver to use (kept open); ``None`` creates one for this call.

    Returns:
        ``(reachable, info)``: (M,) bool, and a dict with ``joints_pregrasp`` / ``joints_grasp`` (M, 7)
        radians, ``position_error`` / ``orientation_error`` (M, 2) [pre-grasp, grasp] in metres / radians,
        ``ok`` (M, 2) bool, and ``seconds_per_pose`` (float array of one value).
    """
    poses = check_poses(poses_robot, "poses_robot")
    off = float(pregrasp_offset)
    if not math.isfinite(off) or off < 0:
        raise ValueError(f"pregrasp_offset: expected a non-negative distance (metres), got {pregrasp_offset}")
    own = ik is None
    solver = ik or PandaIK()
    m = len(poses)
    jp = np.zeros((m, 7))
    jg = np.zeros((m, 7))
    pe = np.zeros((m, 2))
    oe = np.zeros((m, 2))
    ok = np.zeros((m, 2), dtype=bool)
    pre = pregrasp_poses(poses, off) if m else poses
    t0 = time.perf_counter()
    try:
        for i in range(m):
            if off > 0:
                r0 = solver.solve(pre[i])
            else:
                r0 = None
            r1 = solver.solve(poses[i], seed=r0.joints if r0 is not None else None)
            r0 = r0 or r1
            jp[i], jg[i] = r0.joints, r1.joints
            pe[i] = (r0.position_error, r1.position_error)
            oe[i] = (r0.orientation_error, r1.orientation_error)
            ok[i] = (r0.ok, r1.ok)
    finally:
        if own:
            solver.close()
    dt = (time.perf_counter() - t0) / max(m, 1)
    info = {
        "joints_pregrasp": jp,
        "joints_grasp": jg,
        "position_error": pe,
        "orientation_error": oe,
        "ok": ok,
        "seconds_per_pose": np.array([dt]),
    }
    return ok.all(axis=1), info


# --------------------------------------------------------------------------------------------- collision


def _hand_bounds(gripper: PandaGripper) -> tuple[np.ndarray, np.ndarray]:
    """(2, 3) bounds of the hand body and of the +x finger at opening 0, gripper frame (mesh bounds)."""
    key = id(gripper)
    if key not in _BOUNDS_CACHE or _BOUNDS_CACHE[key][0] is not gripper:
        hand, _, right = gripper.parts(0.0, kind="collision")
        _BOUNDS_CACHE[key] = (gripper, np.asarray(hand.bounds, float), np.asarray(right.bounds, float))
    _, hb, fb = _BOUNDS_CACHE[key]
    return hb, fb


_BOUNDS_CACHE: dict[int, tuple[PandaGripper, np.ndarray, np.ndarray]] = {}


def hand_reach(approach_distance: float, margin: float = 0.0, gripper: PandaGripper = PANDA) -> float:
    """How far (metres) from its grasp contact the open hand and its approach path can reach.

    A grasp's contact lies on the object and the pad centres within half the opening of it; every point
    of the fully open hand's collision mesh lies within ``max |v - pad centre|`` of a pad centre, and the
    approach path adds ``approach_distance``. Scene points farther than this from every object point
    cannot collide with any grasp on the object (the planners crop the collision scene with it).
    """
    v = np.asarray(gripper.mesh(gripper.max_opening, "collision").vertices, dtype=np.float64)
    centre = np.array([0.0, 0.0, gripper.gripper_depth])
    return float(np.linalg.norm(v - centre, axis=1).max() + gripper.max_opening / 2
                 + float(approach_distance) + float(margin))


def gripper_boxes(
    opening: float,
    approach_distance: float = 0.0,
    margin: float = 0.0,
    gripper: PandaGripper = PANDA,
) -> np.ndarray:
    """Axis-aligned boxes (gripper frame) approximating the open hand and its straight approach path.

    Three boxes: the hand body (the bounds of PyBullet's hand collision mesh, x +-0.10, y +-0.032,
    z -0.026..0.066) and the two fingers (inner faces at x = +-opening / 2, 0.0264 thick along x,
    0.021 wide along y, z 0.0585..0.1122). Each box's lower z face is moved back by
    ``approach_distance`` (the volume the box sweeps while the hand moves in along +z), and every face
    is pushed out by ``margin`` except the fingers' inner faces (so that the object between the fingers
    never counts).

    Args:
        opening: finger opening in metres, in [0, 0.08].
        approach_distance: length of the straight approach in metres (>= 0).
        margin: clearance in metres (>= 0).
        gripper: the hand model.

    Returns:
        (3, 2, 3) float64 boxes ``[hand, finger +x, finger -x]``, each ``[lo, hi]``.
    """
    o = gripper.check_opening(opening)
    (hlo, hhi), (flo, fhi) = _hand_bounds(gripper)
    thick = fhi[0] - max(flo[0], 0.0)
    right = np.array([[o / 2, flo[1], flo[2]], [o / 2 + thick, fhi[1], fhi[2]]])
    left = np.array([[-o / 2 - thick, flo[1], flo[2]], [-o / 2, fhi[1], fhi[2]]])
    boxes = np.stack([np.stack([hlo, hhi]), right, left])
    boxes[:, 0, 2] -= approach_distance
    boxes[:, 0] -= margin
    boxes[:, 1] += margin
    boxes[1, 0, 0] += margin  # the +x finger's inner face stays at +opening/2
    boxes[2, 1, 0] -= margin  # the -x finger's inner face stays at -opening/2
    return boxes


HAND_MODELS = ("hull", "box")


def _hand_halfspaces(approach_distance: float, gripper: PandaGripper) -> np.ndarray:
    """(F, 4) unit outward facet planes ``[n, d]`` (inside: ``n . x + d <= 0``) of the hand body's convex
    hull swept back along -z by ``approach_distance`` (the hull of the hull and its shifted copy)."""
    key = (id(gripper), round(float(approach_distance), 9))
    cached = _HULL_CACHE.get(key)
    if cached is None or cached[0] is not gripper:
        from scipy.spatial import ConvexHull

        hand = gripper.parts(0.0, kind="collision")[0]
        v = np.asarray(hand.convex_hull.vertices, dtype=np.float64)
        if approach_distance > 0:
            v = np.concatenate([v, v - [0.0, 0.0, approach_distance]])
        cached = _HULL_CACHE[key] = (gripper, ConvexHull(v).equations)
    return cached[1]


_HULL_CACHE: dict[tuple[int, float], tuple[PandaGripper, np.ndarray]] = {}


def _grasp_inputs(
    poses: object, openings: object, points: object, name: str, gripper: PandaGripper
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated ``(poses (M, 4, 4), openings (M,) clipped into [0, max_opening], points (P, 3))``."""
    poses = check_poses(poses)
    op = check_vector(openings, "openings", len(poses))
    if (op < -1e-9).any():
        raise ValueError("openings: expected non-negative openings in metres")
    pts = as_array(points, name)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (P, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return poses, np.clip(op, 0.0, gripper.max_opening), pts


def collision_counts(
    poses: object,
    openings: object,
    scene_points: object,
    approach_distance: float = 0.1,
    margin: float = 0.002,
    gripper: PandaGripper = PANDA,
    hand_model: str = "box",
) -> np.ndarray:
    """(M,) number of scene points inside each grasp's open gripper or its straight approach path.

    The fingers are boxes (:func:`gripper_boxes`). The hand body is, with ``hand_model="box"``, the box of
    :func:`gripper_boxes` (the bounds of PyBullet's hand collision mesh) or, with ``"hull"``, that mesh's
    convex hull (about 60 % of the box's volume: the hand narrows from y +-0.031 at its base to +-0.016 at
    the finger mounts), in both cases swept back along the approach and grown by ``margin``.

    Args:
        poses: (M, 4, 4) gripper poses in a frame F (e.g. the camera frame).
        openings: (M,) finger openings in metres (clipped into [0, 0.08]).
        scene_points: (P, 3) observed scene points in F, metres.
        approach_distance: straight approach length in metres.
        margin: clearance in metres.
        gripper: the hand model.
        hand_model: ``"box"`` or ``"hull"`` (see above).
    """
    poses, op, pts = _grasp_inputs(poses, openings, scene_points, "scene_points", gripper)
    m = len(poses)
    for name, v in (("approach_distance", approach_distance), ("margin", margin)):
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"{name}: expected a non-negative distance in metres, got {v}")
    if hand_model not in HAND_MODELS:
        raise ValueError(f"hand_model: expected one of {', '.join(HAND_MODELS)}, got {hand_model!r}")
    counts = np.zeros(m, dtype=np.int64)
    if m == 0 or len(pts) == 0:
        return counts
    planes = _hand_halfspaces(approach_distance, gripper) if hand_model == "hull" else None
    tree = cKDTree(pts)
    for i in range(m):
        boxes = gripper_boxes(op[i], approach_distance, margin, gripper)
        lo, hi = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
        centre_local = (lo + hi) / 2
        radius = float(np.linalg.norm(hi - lo) / 2)
        R, t = poses[i, :3, :3], poses[i, :3, 3]
        cand = tree.query_ball_point(R @ centre_local + t, r=radius)
        if not cand:
            continue
        local = (pts[cand] - t) @ R
        if planes is None:
            inside = np.zeros(len(cand), dtype=bool)
            parts = boxes
        else:
            inside = np.all(local @ planes[:, :3].T + planes[:, 3] <= margin, axis=1)
            parts = boxes[1:]
        for b in parts:
            inside |= np.all((local >= b[0]) & (local <= b[1]), axis=1)
        counts[i] = int(inside.sum())
    return counts


def collision_filter(
    poses: object,
    openings: object,
    scene_points: object,
    approach_distance: float = 0.1,
    margin: float = 0.002,
    min_points: int = 3,
    gripper: PandaGripper = PANDA,
    hand_model: str = "box",
) -> np.ndarray:
    """Which grasps are free of the observed scene (beyond the paper).

    A grasp collides when at least ``min_points`` scene points lie inside the open gripper or its
    straight approach path (:func:`collision_counts`; ``min_points`` > 1 tolerates isolated depth noise).
    Points between the fingers (the object being grasped) never count.

    Args:
        poses: (M, 4, 4) gripper poses in a frame F.
        openings: (M,) finger openings in metres (e.g. ``opening_from_width(width)``).
        scene_points: (P, 3) observed scene cloud in F (the whole depth image, not just the object).
        approach_distance: straight approach length in metres (the pre-grasp offset).
        margin: clearance in metres.
        min_points: points that make a collision (>= 1).
        gripper: the hand model.
        hand_model: the hand body as ``"box"`` or its convex ``"hull"`` (:func:`collision_counts`).

    Returns:
        (M,) bool, True where collision-free.
    """
    if isinstance(min_points, bool) or not isinstance(min_points, (int, np.integer)) or min_points < 1:
        raise ValueError(f"min_points: expected a positive integer, got {min_points!r}")
    counts = collision_counts(poses, openings, scene_points, approach_distance, margin, gripper, hand_model)
    return counts < min_points


def closing_region(opening: float, gripper: PandaGripper = PANDA) -> np.ndarray:
    """(2, 3) the box the finger pads sweep when the hand closes from ``opening``, gripper frame.

    ``x`` between the fingers' inner faces (+-opening / 2), ``y`` and ``z`` the fingers' extent (the
    collision mesh's finger bounds: y +-0.0105, z 0.0585..0.1122). Metres.
    """
    o = gripper.check_opening(opening)
    _, (flo, fhi) = _hand_bounds(gripper)
    return np.array([[-o / 2, flo[1], flo[2]], [o / 2, fhi[1], fhi[2]]])


def closing_region_counts(
    poses: object, openings: object, points: object, gripper: PandaGripper = PANDA
) -> np.ndarray:
    """(M,) number of points inside each grasp's closing region (:func:`closing_region`).

    Args:
        poses: (M, 4, 4) gripper poses in a frame F.
        openings: (M,) finger openings in metres (clipped into [0, 0.08]).
        points: (P, 3) points in F (the observed object), metres.
        gripper: the hand model.
    """
    poses, op, pts = _grasp_inputs(poses, openings, points, "points", gripper)
    m = len(poses)
    counts = np.zeros(m, dtype=np.int64)
    if m == 0 or len(pts) == 0:
        return counts
    pts = pts.astype(np.float64)
    for i in range(m):
        lo, hi = closing_region(float(op[i]), gripper)
        local = (pts - poses[i, :3, 3]) @ poses[i, :3, :3]
        counts[i] = int(np.all((local >= lo) & (local <= hi), axis=1).sum())
    return counts


def closing_filter(
    poses: object, openings: object, points: object, min_points: int = 1, gripper: PandaGripper = PANDA
) -> np.ndarray:
    """Which grasps would close on the object (beyond the paper): at least ``min_points`` of the observed
    object ``points`` lie between the open fingers (:func:`closing_region_counts`).

    A grasp network's pose can put the hand beside the object (a wrong closing direction or depth); such a
    grasp closes on nothing. Only the observed (camera-facing) side of the object is seen, so the test is
    one-sided: a grasp that holds observed points may still miss.

    Args:
        poses: (M, 4, 4) gripper poses in a frame F.
        openings: (M,) finger openings in metres (the opening the hand closes from).
        points: (P, 3) the observed object points in F, metres.
        min_points: points that the closing region must hold (>= 1).
        gripper: the hand model.

    Returns:
        (M,) bool, True where the closing region holds at least ``min_points`` points.
    """
    if isinstance(min_points, bool) or not isinstance(min_points, (int, np.integer)) or min_points < 1:
        raise ValueError(f"min_points: expected a positive integer, got {min_points!r}")
    return closing_region_counts(poses, openings, points, gripper) >= min_points


def support_plane(
    scene_points: object,
    object_points: object,
    inlier_distance: float = 0.005,
    iterations: int = 128,
    max_points: int = 4096,
    min_share: float = 0.2,
    seed: int = 0,
) -> np.ndarray | None:
    """The plane the object stands on (a table), fitted to the observed scene by RANSAC.

    Planes through three random scene points are scored by their inliers (points within
    ``inlier_distance``); the best one is refined by a least-squares fit to its inliers
    (:func:`trimesh.points.plane_fit`) and oriented so that the object lies on its positive side. It is
    accepted only if it holds at least ``min_share`` of the scene points, the object's median point is at
    least ``inlier_distance`` above it, no more than 5 % of the object points lie more than
    ``inlier_distance`` below it and no more than 20 % within ``inlier_distance`` of it (a plane through
    the object, or one of its own faces when the scene is only the object, is not a support).

    Args:
        scene_points: (P, 3) observed scene points in a frame F (e.g. the camera frame), metres; the
            table around the object and the object itself.
        object_points: (Q, 3) the target's observed points in F, metres.
        inlier_distance: inlier band half-width, metres (depth noise plus the table's flatness).
        iterations: RANSAC hypotheses.
        max_points: the scene is subsampled to at most this many points first.
        min_share: the smallest share of scene points the plane must hold.
        seed: random seed (subsampling and hypotheses).

    Returns:
        (4,) ``[n, d]`` with unit ``n``: the signed height of a point ``x`` above the plane is ``n . x + d``
        (metres, positive on the object's side), or ``None`` when no such plane is found.
    """
    import trimesh

    pts = as_array(scene_points, "scene_points")
    obj = as_array(object_points, "object_points")
    for name, v in (("scene_points", pts), ("object_points", obj)):
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"{name}: expected shape (N, 3), got {v.shape}")
    if not (math.isfinite(inlier_distance) and inlier_distance > 0):
        raise ValueError(f"inlier_distance: expected a positive distance in metres, got {inlier_distance}")
    pts = pts[np.all(np.isfinite(pts), axis=1)].astype(np.float64)
    obj = obj[np.all(np.isfinite(obj), axis=1)].astype(np.float64)
    if len(pts) < 3 or len(obj) == 0:
        return None
    rng = np.random.default_rng([seed, 0x5AB1E])
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), size=max_points, replace=False)]
    tri = pts[rng.integers(0, len(pts), size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    normals = normals[ok] / norm[ok, None]
    offsets = -(normals * tri[ok, 0]).sum(axis=1)
    inliers = np.abs(pts @ normals.T + offsets) <= inlier_distance  # (P, H)
    best = int(inliers.sum(axis=0).argmax())
    members = pts[inliers[:, best]]
    if len(members) < max(3, min_share * len(pts)):
        return None
    centre, normal = trimesh.points.plane_fit(members)
    normal = np.asarray(normal, dtype=np.float64)
    normal /= np.linalg.norm(normal)
    d = -float(normal @ np.asarray(centre, dtype=np.float64))
    height = obj @ normal + d
    if np.median(height) < 0:
        normal, d, height = -normal, -d, -height
    if np.median(height) < inlier_distance or np.mean(height < -inlier_distance) > 0.05:
        return None
    if np.mean(np.abs(height) <= inlier_distance) > 0.2:  # a face of the object itself
        return None
    return np.concatenate([normal, [d]])


def support_clearance(
    poses: object,
    openings: object,
    plane: object,
    approach_distance: float = 0.1,
    gripper: PandaGripper = PANDA,
) -> np.ndarray:
    """(M,) lowest height (metres) of each grasp's open hand and straight approach path above a plane.

    The hand and fingers are the boxes of :func:`gripper_boxes` swept back along the approach by
    ``approach_distance``; a box's lowest point above a plane is one of its corners, so the result is
    exact for those boxes. Negative where the hand would go through the plane.

    Args:
        poses: (M, 4, 4) gripper poses in a frame F.
        openings: (M,) finger openings in metres (clipped into [0, 0.08]).
        plane: (4,) ``[n, d]`` in F with unit ``n`` (:func:`support_plane`).
        approach_distance: straight approach length in metres.
        gripper: the hand model.
    """
    poses, op, _ = _grasp_inputs(poses, openings, np.zeros((0, 3)), "points", gripper)
    pl = np.asarray(plane, dtype=np.float64).reshape(-1)
    if pl.shape != (4,) or not np.isfinite(pl).all() or abs(np.linalg.norm(pl[:3]) - 1.0) > 1e-6:
        raise ValueError(f"plane: expected (4,) [n, d] with a unit normal n, got {plane!r}")
    if not math.isfinite(approach_distance) or approach_distance < 0:
        raise ValueError(
            f"approach_distance: expected a non-negative distance in metres, got {approach_distance}")
    # the boxes' corners at opening 0; a finger's corners move by +-opening / 2 along x
    corner = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    boxes = gripper_boxes(0.0, approach_distance, 0.0, gripper)
    pts = np.concatenate([b[corner, [0, 1, 2]] for b in boxes])  # (24, 3) gripper frame
    side = np.repeat([0.0, 1.0, -1.0], len(corner))  # hand, finger +x, finger -x
    rot = poses[:, :3, :3]
    normal = np.einsum("mij,i->mj", rot, pl[:3])  # (M, 3) the plane's normal in each gripper frame
    height = pts @ normal.T + side[:, None] * (op / 2 * normal[:, 0])  # (24, M)
    return (height + (poses[:, :3, 3] @ pl[:3] + pl[3])).min(axis=0)
