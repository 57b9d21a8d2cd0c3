"""Single-object scenes on a table and the per-view training records of PCF-Grasp (METHOD.md section 3).

A :class:`Scene` is one object resting in a random stable pose (drawn by trimesh's stable-pose
probabilities, random yaw) on a thin table whose top is the world plane z = 0, plus ``n_views`` camera
poses around it. :func:`render_views` renders each view (object + table, so the table occludes), adds depth
noise, back-projects the object's pixels, drops views with too few object points, farthest-point samples
1024 points and returns :class:`View` records.

Frames (all metres):

- world: z up, the table top at z = 0, the object's centre of mass above the origin;
- object: the frame of ``ObjectSpec.mesh`` (grasp labels live here); ``T_world_object`` places it;
- camera: OpenCV (x right, y down, z forward); ``T_world_camera`` places it.

The partial points and the completion target of a :class:`View` are both in the camera frame, not
centred (the training code centres both on the partial cloud's mean).

Determinism: everything derives from the integer ``seed`` given to :func:`make_scene` and
:func:`render_views`; a view's noise depends only on (seed, view index), so dropping a view never changes
the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from pcfgrasp.camera import REALSENSE_D435, Intrinsics, depth_to_points, look_at
from pcfgrasp.data.noise import GaussianNoise, NoiseModel, SensorNoise, add_depth_noise
from pcfgrasp.data.objects import ObjectSpec
from pcfgrasp.data.render import Renderer
from pcfgrasp.geometry import invert, transform_points, transform_vectors

__all__ = ["Scene", "View", "ViewConfig", "make_scene", "render_view", "render_views", "sample_camera_poses"]

#: Segmentation ids used by scenes.
TABLE_ID, OBJECT_ID = 0, 1


def _range(value: object, name: str, lo: float = -np.inf, hi: float = np.inf) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a (low, high) pair of numbers, got {value!r}") from exc
    if not (np.isfinite(a) and np.isfinite(b)) or a > b or a < lo or b > hi:
        raise ValueError(f"{name}: expected low <= high within [{lo}, {hi}], got {value!r}")
    return a, b


@dataclass(frozen=True)
class ViewConfig:
    """How scenes are set up and viewed.

    Attributes:
        n_views: camera poses per scene (paper: 48).
        distance: (min, max) camera distance in metres from the look-at target, uniform (0.9-1.3 as in
            Contact-GraspNet).
        elevation_deg: (min, max) camera elevation in degrees above the table plane, uniform. The default
            20-70 keeps the camera well above the table; it must stay within (0, 90). (The authors' code
            meant 30-150 degrees of polar angle but computed 10-48; METHOD.md section 5.)
        azimuth_deg: (min, max) azimuth in degrees around the world z axis, uniform.
        target_jitter: the look-at target is the object's bounding-box centre plus a uniform offset in
            ``[-target_jitter, target_jitter]`` metres per axis.
        roll_deg: camera roll about its optical axis, uniform in ``[-roll_deg, roll_deg]`` degrees.
        intrinsics: the depth camera (default: RealSense D435, 640x480).
        noise: depth noise model (default :class:`GaussianNoise`: N(0, 1 mm) clipped to 5 mm); ``None``
            for clean depth.
        z_range: (min, max) depth in metres kept when back-projecting (METHOD.md: 0.2-1.8).
        min_points: views whose object has fewer valid back-projected points are dropped.
        n_points: points per partial cloud after farthest point sampling (cyclic repeats if fewer).
        n_complete: points sampled uniformly on the object surface for the completion target.
        table_size: (x, y, thickness) of the table box in metres; its top is z = 0.
        keep_images: store the noisy depth and the object mask in each :class:`View` (for inspection).
    """

    n_views: int = 48
    distance: tuple[float, float] = (0.9, 1.3)
    elevation_deg: tuple[float, float] = (20.0, 70.0)
    azimuth_deg: tuple[float, float] = (0.0, 360.0)
    target_jitter: float = 0.03
    roll_deg: float = 5.0
    intrinsics: Intrinsics = REALSENSE_D435
    noise: NoiseModel = field(default_factory=GaussianNoise)
    z_range: tuple[float, float] = (0.2, 1.8)
    min_points: int = 256
    n_points: int = 1024
    n_complete: int = 2048
    table_size: tuple[float, float, float] = (1.2, 1.2, 0.03)
    keep_images: bool = False

    def __post_init__(self) -> None:
        for key in ("n_views", "n_points", "n_complete"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{key}: expected a positive integer, got {v!r}")
        if (
            isinstance(self.min_points, bool)
            or not isinstance(self.min_points, (int, np.integer))
            or self.min_points < 1
        ):
            raise ValueError(f"min_points: expected a positive integer, got {self.min_points!r}")
        object.__setattr__(self, "distance", _range(self.distance, "distance", 1e-3))
        object.__setattr__(self, "elevation_deg", _range(self.elevation_deg, "elevation_deg", 0.0, 89.0))
        if self.elevation_deg[0] <= 0:
            raise ValueError(
                f"elevation_deg: the lowest elevation must be above the table (> 0), got {self.elevation_deg}"
            )
        object.__setattr__(self, "azimuth_deg", _range(self.azimuth_deg, "azimuth_deg"))
        object.__setattr__(self, "z_range", _range(self.z_range, "z_range", 0.0))
        for key in ("target_jitter", "roll_deg"):
            v = getattr(self, key)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{key}: expected a non-negative number, got {v}")
        if not isinstance(self.intrinsics, Intrinsics):
            raise ValueError(
                f"intrinsics: expected a pcfgrasp.camera.Intrinsics, got {type(self.intrinsics).__name__}"
            )
        if self.noise is not None and not isinstance(self.noise, (GaussianNoise, SensorNoise)):
            raise ValueError(
                f"noise: expected GaussianNoise, SensorNoise or None, got {type(self.noise).__name__}"
            )
        try:
            ts = tuple(float(v) for v in self.table_size)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"table_size: expected (x, y, thickness) in metres, got {self.table_size!r}"
            ) from exc
        if len(ts) != 3 or not all(np.isfinite(v) and v > 0 for v in ts):
            raise ValueError(f"table_size: expected three positive lengths, got {self.table_size!r}")
        object.__setattr__(self, "table_size", ts)


@dataclass(eq=False)
class Scene:
    """One object on the table and the cameras that view it.

    Attributes:
        obj: the object.
        T_world_object: (4, 4) pose of the object frame in the world.
        object_mesh: the object mesh in the world frame.
        table: the table box in the world frame (top face at z = 0).
        camera_poses: (V, 4, 4) ``T_world_camera`` per view.
        config: the :class:`ViewConfig` used.
        seed: the scene seed.
        stable_pose_index: which of the mesh's stable poses was drawn.
        stable_pose_probability: its probability (trimesh's quasi-static estimate).
        complete_object: (n_complete, 3) float64 surface samples in the object frame (the completion target
            before moving to a camera frame).
        renderer: the :class:`Renderer` over (table id 0, object id 1).
    """

    obj: ObjectSpec
    T_world_object: np.ndarray
    object_mesh: trimesh.Trimesh
    table: trimesh.Trimesh
    camera_poses: np.ndarray
    config: ViewConfig
    seed: int
    stable_pose_index: int
    stable_pose_probability: float
    complete_object: np.ndarray
    renderer: Renderer

    @property
    def intrinsics(self) -> Intrinsics:
        """The camera of every view."""
        return self.config.intrinsics


@dataclass(eq=False)
class View:
    """One rendered view: the network input and the completion target.

    Attributes:
        points: (n_points, 3) float32 partial object points, camera frame, metres (FPS order; cyclic repeats
            when the view had fewer valid points).
        completion: (n_complete, 3) float32 uniform surface samples of the whole object, same camera frame.
        T_world_camera: (4, 4) float64 camera pose.
        T_world_object: (4, 4) float64 object pose.
        view_index: index into ``Scene.camera_poses``.
        n_visible: number of valid object points before sampling.
        object_name: ``ObjectSpec.name``.
        depth: (H, W) float32 noisy depth in metres, or ``None`` unless ``ViewConfig.keep_images``.
        mask: (H, W) bool object mask (valid object pixels), or ``None``.
    """

    points: np.ndarray
    completion: np.ndarray
    T_world_camera: np.ndarray
    T_world_object: np.ndarray
    view_index: int
    n_visible: int
    object_name: str
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None

    @property
    def T_camera_object(self) -> np.ndarray:
        """(4, 4) object pose in the camera frame."""
        return invert(self.T_world_camera) @ self.T_world_object

    def points_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Object-frame points (..., N, 3) (e.g. grasp contacts) -> camera frame, float64."""
        return transform_points(self.T_camera_object, np.asarray(points, dtype=np.float64))

    def vectors_to_camera(self, vectors: np.ndarray) -> np.ndarray:
        """Object-frame directions (..., N, 3) (approach, baseline, normals) -> camera frame, float64."""
        return transform_vectors(self.T_camera_object, np.asarray(vectors, dtype=np.float64))

    def poses_to_camera(self, poses: np.ndarray) -> np.ndarray:
        """Object-frame poses (..., 4, 4) (e.g. ``T_object_gripper``) -> ``T_camera_gripper``, float64."""
        return self.T_camera_object @ np.asarray(poses, dtype=np.float64)


def _as_seed(seed: object, name: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name}: expected a non-negative integer, got {seed!r}")
    return int(seed)


def sample_camera_poses(target: np.ndarray, config: ViewConfig, rng: np.random.Generator) -> np.ndarray:
    """Camera poses around a target point, as :class:`ViewConfig` describes.

    Args:
        target: (3,) world point the cameras look at (before jitter), metres.
        config: the view settings.
        rng: NumPy Generator.

    Returns:
        (n_views, 4, 4) float64 ``T_world_camera`` (OpenCV cameras, image up = world up before roll).
    """
    target = np.asarray(target, dtype=np.float64).reshape(3)
    n = int(config.n_views)
    dist = rng.uniform(*config.distance, size=n)
    elev = np.radians(rng.uniform(*config.elevation_deg, size=n))
    azim = np.radians(rng.uniform(*config.azimuth_deg, size=n))
    jitter = rng.uniform(-config.target_jitter, config.target_jitter, size=(n, 3))
    roll = np.radians(rng.uniform(-config.roll_deg, config.roll_deg, size=n))
    poses = np.empty((n, 4, 4))
    for i in range(n):
        look = target + jitter[i]
        eye = look + dist[i] * np.array(
            [np.cos(elev[i]) * np.cos(azim[i]), np.cos(elev[i]) * np.sin(azim[i]), np.sin(elev[i])]
        )
        T = look_at(eye, look, up=(0.0, 0.0, 1.0))
        c, s = np.cos(roll[i]), np.sin(roll[i])
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        poses[i] = T
    return poses


def _support_hull(mesh: trimesh.Trimesh, max_faces: int = 600) -> trimesh.Trimesh:
    """The convex hull, coarsened for smooth meshes whose hulls have thousands of tiny faces.

    Stable-pose analysis costs time per hull face; a hull through one vertex per cell of a grid 1/16 of the
    object size changes rest poses by well under a millimetre and the pose probabilities hardly at all.
    """
    hull = mesh.convex_hull
    if len(hull.faces) <= max_faces:
        return hull
    v = np.asarray(hull.vertices)
    cell = float(np.max(hull.extents)) / 16.0
    _, first = np.unique(np.floor((v - v.min(axis=0)) / cell).astype(np.int64), axis=0, return_index=True)
    return trimesh.convex.convex_hull(v[np.sort(first)])


def _inside(hull: trimesh.Trimesh, point: np.ndarray) -> bool:
    """Whether ``point`` lies strictly inside the convex ``hull`` (trimesh's stable-pose test)."""
    d = np.einsum("ij,ij->i", np.asarray(point) - hull.triangles_center, hull.face_normals)
    return bool(np.all(d < 0))


def _stable_poses(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's stable poses of ``mesh`` and their probabilities (normalised; empty when none found)."""
    com = mesh.center_mass if mesh.is_watertight else mesh.centroid
    hull = _support_hull(mesh)
    if not _inside(hull, com):
        # trimesh's sampler loops forever when the centre of mass is not strictly inside the hull (the
        # coarsened hull of a bowl can cut it off): use the exact hull, else the hull's own centroid
        hull = mesh.convex_hull
        if not _inside(hull, com):
            com = hull.centroid
    transforms, probs = trimesh.poses.compute_stable_poses(hull, center_mass=com)
    probs = np.asarray(probs, dtype=np.float64)
    if len(transforms) == 0 or not np.all(np.isfinite(probs)) or probs.sum() <= 0:
        return np.zeros((0, 4, 4)), np.zeros(0)
    return np.asarray(transforms, dtype=np.float64), probs / probs.sum()


def stable_pose(mesh: trimesh.Trimesh, rng: np.random.Generator) -> tuple[np.ndarray, int, float]:
    """A random stable resting pose of ``mesh`` on a horizontal plane, drawn with trimesh's probabilities.

    Returns:
        ``(T, index, probability)``: (4, 4) transform of the mesh frame (z up after it, resting on some
        plane z = const), the pose's index in trimesh's list (-1 when none was found: identity) and its
        probability.
    """
    transforms, probs = _stable_poses(mesh)
    if len(transforms) == 0:
        return np.eye(4), -1, 1.0
    k = int(rng.choice(len(probs), p=probs))
    return transforms[k], k, float(probs[k])


def place_on_table(mesh: trimesh.Trimesh, T: np.ndarray) -> np.ndarray:
    """``T`` (a rotation of the mesh frame, (4, 4)) moved so that the mesh's lowest point lies on z = 0 and
    its centre of mass (centroid if not watertight) above the origin; returns the new (4, 4) transform."""
    T = np.array(T, dtype=np.float64)
    verts = np.einsum("ij,nj->ni", T[:3, :3], mesh.vertices) + T[:3, 3]
    com = T[:3, :3] @ np.asarray(mesh.center_mass if mesh.is_watertight else mesh.centroid) + T[:3, 3]
    T[:3, 3] -= np.array([com[0], com[1], verts[:, 2].min()])
    return T


def _yaw_matrix(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _PoseShape:
    """An object in one resting pose as surface points centred on the vertical through its centre of mass,
    for telling whether two resting poses are the same up to a turn about the vertical (yaw)."""

    def __init__(self, pts: np.ndarray, dense: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        self.pts, self.dense = pts, dense
        self.tree = cKDTree(dense)
        # the horizontal principal direction (area-uniform samples): equal shapes have it turned by their yaw
        xy = dense[:, :2] - dense[:, :2].mean(axis=0)
        w, v = np.linalg.eigh(xy.T @ xy / len(xy))
        self.isotropic = bool(w[1] <= 1.15 * w[0])
        self.angle = float(np.arctan2(v[1, 1], v[0, 1]))
        q = np.linspace(0.05, 0.95, 19)
        self.zq = np.quantile(dense[:, 2], q)
        self.rq = np.quantile(np.linalg.norm(xy, axis=1), q)

    def same(self, other: _PoseShape, tolerance: float) -> bool:
        """Whether ``other`` turned by some yaw lies within ``tolerance`` (metres, 95th-percentile surface
        distance both ways) of ``self``."""
        # yaw-invariant height and radius profiles first: most different poses end here
        if max(np.max(np.abs(self.zq - other.zq)), np.max(np.abs(self.rq - other.rq))) > 2 * tolerance:
            return False
        if self.isotropic or other.isotropic:
            yaws = np.radians(np.arange(0.0, 360.0, 10.0))
            step = np.radians(10.0)
        else:
            d = self.angle - other.angle
            yaws, step = np.array([d, d + np.pi]), np.radians(4.0)

        def score(a: float) -> float:
            R = _yaw_matrix(a)
            cap = 4 * tolerance  # misses come back as inf: capped so that the quantiles stay finite
            fwd = np.minimum(self.tree.query(other.pts @ R.T, k=1, distance_upper_bound=cap)[0], cap)
            if np.quantile(fwd, 0.95) > tolerance:
                return np.inf
            back = np.minimum(other.tree.query(self.pts @ R, k=1, distance_upper_bound=cap)[0], cap)
            return float(max(np.quantile(fwd, 0.95), np.quantile(back, 0.95)))

        coarse = self.tree.query(np.stack([other.pts @ _yaw_matrix(a).T for a in yaws]).reshape(-1, 3),
                                 k=1, distance_upper_bound=8 * tolerance)[0].reshape(len(yaws), -1)
        for i in np.argsort(np.quantile(np.minimum(coarse, 8 * tolerance), 0.95, axis=1))[:3]:
            for a in yaws[i] + np.linspace(-step / 2, step / 2, 5):
                if score(float(a)) <= tolerance:
                    return True
        return False


def resting_poses(
    mesh: trimesh.Trimesh,
    coverage: float = 0.95,
    max_poses: int = 8,
    merge_tolerance: float | None = 0.004,
) -> tuple[np.ndarray, np.ndarray]:
    """The resting poses of ``mesh`` on a table, most likely first, that together hold ``coverage`` of the
    probability of where a dropped object ends up (trimesh's quasi-static stable-pose analysis).

    A cylinder's convex hull has one stable pose per side facet (a can has 64 of probability ~0.013 each),
    although every one of them shows the table the same object: poses whose posed shapes agree within
    ``merge_tolerance`` after a turn about the vertical are one pose here, carrying the sum of their
    probabilities (the grasps of one are the grasps of the others, turned). Agreement is the larger of the
    two directed 95th-percentile surface distances between 256 points and a 16,000-point cloud of the other
    pose, minimised over the yaw.

    Args:
        mesh: the object, metres (watertight for a meaningful centre of mass).
        coverage: the poses' probabilities add up to at least this (in (0, 1]) ...
        max_poses: ... unless more than this many would be needed.
        merge_tolerance: metres; ``None`` keeps trimesh's poses as they are.

    Returns:
        ``(transforms, probabilities)``: (P, 4, 4) poses of the mesh frame in the table frame (z up, the
        lowest point on z = 0, centre of mass above the origin; :func:`place_on_table`) and their (P,)
        probabilities among all stable poses, merged ones summed (descending; identity with probability 1
        when trimesh finds none).
    """
    if not 0 < coverage <= 1:
        raise ValueError(f"coverage: expected a fraction in (0, 1], got {coverage!r}")
    if isinstance(max_poses, bool) or not isinstance(max_poses, int) or max_poses < 1:
        raise ValueError(f"max_poses: expected a positive integer, got {max_poses!r}")
    if merge_tolerance is not None and not (np.isfinite(merge_tolerance) and merge_tolerance > 0):
        raise ValueError(
            f"merge_tolerance: expected a positive distance in metres or None, got {merge_tolerance!r}"
        )
    transforms, probs = _stable_poses(mesh)
    if len(transforms) == 0:
        return place_on_table(mesh, np.eye(4))[None], np.ones(1)
    order = np.argsort(-probs, kind="stable")
    if merge_tolerance is None:
        n = int(np.searchsorted(np.cumsum(probs[order]), coverage - 1e-12) + 1)
        keep = order[: min(n, max_poses, len(order))]
        return np.stack([place_on_table(mesh, transforms[k]) for k in keep]), probs[keep]
    # deterministic area-uniform samples of the surface, in the mesh frame
    gen = np.random.default_rng(0)
    tri = np.asarray(mesh.triangles)
    area = np.asarray(mesh.area_faces, dtype=np.float64)

    def sample(n: int) -> np.ndarray:
        f = gen.choice(len(tri), size=n, p=area / area.sum())
        u, v = gen.random((2, n))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = tri[f]
        return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])

    pts, dense = sample(256), sample(16000)

    def shape(T: np.ndarray) -> _PoseShape:
        def posed(x: np.ndarray) -> np.ndarray:
            return x @ T[:3, :3].T + T[:3, 3]
        return _PoseShape(posed(pts), posed(dense))

    reps: list[int] = []
    shapes: list[_PoseShape] = []
    mass: list[float] = []
    placed = {}
    for k in order:
        if sum(mass) >= coverage - 1e-12 and len(reps) > 0:
            # the rest can only add to existing groups or become poses beyond the coverage: stop
            break
        placed[k] = place_on_table(mesh, transforms[k])
        sk = shape(placed[k])
        match = next((i for i, s in enumerate(shapes) if s.same(sk, merge_tolerance)), None)
        if match is not None:
            mass[match] += float(probs[k])
        elif len(reps) < max_poses:
            reps.append(int(k))
            shapes.append(sk)
            mass.append(float(probs[k]))
    m = np.asarray(mass)
    idx = np.argsort(-m, kind="stable")
    return np.stack([placed[reps[i]] for i in idx]), m[idx]


def make_scene(
    obj: ObjectSpec,
    config: ViewConfig | None = None,
    seed: int = 0,
    rest: tuple[np.ndarray, np.ndarray] | None = None,
) -> Scene:
    """Place ``obj`` in a random stable pose on the table and sample the cameras.

    The stable pose is drawn with trimesh's probabilities (``trimesh.poses.compute_stable_poses``), then a
    uniform yaw about the world z axis; the object is moved so that its lowest point touches z = 0 and its
    centre of mass is above the origin.

    Args:
        obj: the object (its mesh should be watertight for meaningful stable poses).
        config: view settings (default :class:`ViewConfig`).
        seed: non-negative integer; the same (object, config, seed) gives the same scene.
        rest: the resting poses to choose from, ``((P, 4, 4) poses of the mesh frame, (P,) probabilities)``
            (e.g. :func:`resting_poses`, those the object's grasps were labelled in); the scene's
            ``stable_pose_index`` is then the index into them. Default: all of trimesh's stable poses.

    Returns:
        A :class:`Scene`.
    """
    if not isinstance(obj, ObjectSpec):
        raise ValueError(f"obj: expected an ObjectSpec, got {type(obj).__name__}")
    config = ViewConfig() if config is None else config
    if not isinstance(config, ViewConfig):
        raise ValueError(f"config: expected a ViewConfig, got {type(config).__name__}")
    seed = _as_seed(seed)
    rng = np.random.default_rng([seed, 0x5CE4E])
    if rest is None:
        T_rest, k, prob = stable_pose(obj.mesh, rng)
    else:
        poses, probs = np.asarray(rest[0], dtype=np.float64), np.asarray(rest[1], dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or probs.shape != (len(poses),) or not len(poses):
            raise ValueError(f"rest: expected (P, 4, 4) poses and (P,) probabilities, got {poses.shape}")
        k = int(rng.choice(len(probs), p=probs / probs.sum()))
        T_rest, prob = poses[k], float(probs[k])
    yaw = rng.uniform(0.0, 2 * np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    T_yaw = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
    T = place_on_table(obj.mesh, T_yaw @ T_rest)
    verts = np.einsum("ij,nj->ni", T[:3, :3], obj.mesh.vertices) + T[:3, 3]
    world = trimesh.Trimesh(verts, obj.mesh.faces, process=False)
    sx, sy, sz = config.table_size
    table = trimesh.creation.box(extents=(sx, sy, sz))
    table.apply_translation((0.0, 0.0, -sz / 2))
    target = world.bounds.mean(axis=0)
    cameras = sample_camera_poses(target, config, rng)
    complete, _ = trimesh.sample.sample_surface(
        obj.mesh, int(config.n_complete), seed=np.random.default_rng([seed, 0xC0C0])
    )
    return Scene(
        obj=obj,
        T_world_object=T,
        object_mesh=world,
        table=table,
        camera_poses=cameras,
        config=config,
        seed=seed,
        stable_pose_index=k,
        stable_pose_probability=prob,
        complete_object=np.asarray(complete, dtype=np.float64),
        renderer=Renderer([table, world], ids=[TABLE_ID, OBJECT_ID]),
    )


def _fps(points: np.ndarray, n: int) -> np.ndarray:
    import torch

    from pcfgrasp.ops import farthest_point_sample

    idx = farthest_point_sample(torch.from_numpy(np.ascontiguousarray(points))[None], n, mode="fast")
    return idx[0].numpy()


def render_view(scene: Scene, index: int, seed: int | None = None) -> View | None:
    """Render view ``index`` of a scene (see :func:`render_views`); ``None`` if it has too few points.

    Args:
        scene: the scene.
        index: camera index in ``scene.camera_poses``.
        seed: noise seed (default: the scene's seed); the view's noise uses (seed, index).
    """
    if (
        isinstance(index, bool)
        or not isinstance(index, (int, np.integer))
        or not 0 <= index < len(scene.camera_poses)
    ):
        raise ValueError(f"index: expected 0 <= index < {len(scene.camera_poses)}, got {index!r}")
    seed = scene.seed if seed is None else _as_seed(seed)
    cfg = scene.config
    T_wc = scene.camera_poses[int(index)]
    depth, seg = scene.renderer.render(T_wc, cfg.intrinsics)
    noisy = add_depth_noise(depth, np.random.default_rng([seed, int(index), 0x401]), cfg.noise)
    mask = (seg == OBJECT_ID) & (noisy > 0)
    lo, hi = cfg.z_range
    mask &= (noisy >= lo) & (noisy <= hi)
    n_visible = int(mask.sum())
    if n_visible < cfg.min_points:
        return None
    pts = depth_to_points(noisy, cfg.intrinsics, mask=mask)
    idx = _fps(pts, int(cfg.n_points))
    T_cw = invert(T_wc)
    T_co = T_cw @ scene.T_world_object
    complete = np.einsum("ij,nj->ni", T_co[:3, :3], scene.complete_object) + T_co[:3, 3]
    return View(
        points=np.ascontiguousarray(pts[idx], dtype=np.float32),
        completion=complete.astype(np.float32),
        T_world_camera=T_wc.copy(),
        T_world_object=scene.T_world_object.copy(),
        view_index=int(index),
        n_visible=n_visible,
        object_name=scene.obj.name,
        depth=noisy if cfg.keep_images else None,
        mask=mask if cfg.keep_images else None,
    )


def render_views(scene: Scene, seed: int | None = None) -> list[View]:
    """Render every view of a scene and keep those with at least ``config.min_points`` object points.

    Per view: ray-cast depth and segmentation of table + object, add the configured depth noise,
    back-project the valid object pixels inside ``z_range`` (OpenCV pinhole), farthest-point sample
    ``n_points`` (``pcfgrasp.ops.farthest_point_sample``, mode "fast", starting at the first pixel in
    row-major order), and move the scene's completion samples into the camera frame.

    Args:
        scene: from :func:`make_scene`.
        seed: noise seed (default: the scene's seed).

    Returns:
        The kept :class:`View` records in camera order; a dropped view's index is simply missing.
    """
    return [v for i in range(len(scene.camera_poses)) if (v := render_view(scene, i, seed)) is not None]
