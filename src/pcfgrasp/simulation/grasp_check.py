"""The shake test: does a Panda grasp hold a mesh in physics? (PyBullet, headless, ``p.DIRECT``).

For each grasp (a gripper pose in the mesh frame M) :meth:`GraspSimulator.run`

1. puts the object at rest in its mesh pose with gravity off (ACRONYM also closes without gravity) and
   the hand at the grasp pose, its fingers ``preclose_gap`` outside the object (coupled, symmetric);
2. closes the fingers: a gentle velocity motor until both touch, then force control (``close_force``
   newtons per finger, ramped). A hand that closes on nothing, or with fewer than two fingers on the
   object, fails here ("stage 0");
3. turns gravity on (along ``-up``, M's -z by default: ACRONYM's meshes are stored upright) and holds;
4. lifts the hand by ``lift_height`` and shakes it, in the spirit of ACRONYM's shake test:
   ``shake_cycles`` vertical oscillations (``shake_amplitude`` at ``shake_frequency``), then as many
   rotational ones of ``shake_angle`` about the hand's y axis through the pad centre (the object's
   weight swings about the contact line);
5. succeeds if the object still touches both fingers. It also reports how far the object's centre of
   mass moved in the hand frame from the end of closing to the end of the test.

The hand is :class:`pcfgrasp.simulation.hand.PandaHand`, kinematically driven by a fixed constraint. The
object is one rigid body of mass ``density * volume`` with the mesh's principal inertia; its collision
shape is by default a compound of thin convex plates that follow the surface to 1 mm
(:func:`surface_patches`; PyBullet only allows concave triangle meshes on static bodies, and V-HACD at a
usable resolution thickens thin walls). One world per object; bodies are reset, never reloaded, between
grasps, and a grasp stops as soon as the object is lost.

All parameters, with the reason for each value, are in :class:`ShakeTestConfig`; the agreement with the
real ACRONYM labels is in ``docs/labeller_agreement.md`` and is reproduced by
:func:`measure_acronym_agreement` (``python -m pcfgrasp.simulation.grasp_check H5 ...``).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

import numpy as np
import trimesh

from pcfgrasp.geometry import MAX_OPENING, matrix_to_quaternion
from pcfgrasp.gripper import PANDA, PandaGripper
from pcfgrasp.simulation.bodies import compound_shape
from pcfgrasp.simulation.hand import PandaHand, new_client

__all__ = [
    "GraspSimulator",
    "ShakeResult",
    "ShakeTestConfig",
    "check_grasps",
    "convex_decomposition",
    "measure_acronym_agreement",
]


@dataclass(frozen=True)
class ShakeTestConfig:
    """Parameters of the shake test (SI units), with the reason for each value.

    The defaults are the ones measured against the real ACRONYM labels (``docs/labeller_agreement.md``);
    the alternatives noted below were measured on fixed random subsets of 80 grasps per file
    (table / mug accuracy; about +-0.05 of noise at that size).

    Attributes:
        time_step: physics step, s. PyBullet's default 1/240; 1/120 halves the cost but changed the
            outcome of ~20 % of the mug grasps (agreement 0.60 instead of 0.72).
        solver_iterations: PyBullet's default 50; fewer did not make steps cheaper (collision detection
            against the object's many convex plates dominates).
        constraint_erp: PyBullet's global error reduction, 0.8 instead of 0.2, so that the hand's fixed
            constraint tracks its moving target within 0.4 mm (at 0.2 it lags ~6 mm during the shake).
        close_force: squeezing force per finger, N: the Franka hand's continuous force (70 N).
            20 N and 8 N lost heavy-object grasps that ACRONYM keeps (table agreement 0.73 / 0.56).
        approach_force: force limit of the velocity motor that brings the fingers onto the object, N.
            Kept small: PyBullet velocity motors with large forces push fingers *through* light objects
            (a 10 g box was penetrated by 1.4 cm at 70 N); the squeeze therefore uses torque control.
        close_speed: finger speed during the approach, m/s (the Franka hand's 0.1 m/s).
        close_time: time limit of the approach, s.
        squeeze_time: duration of the squeeze (force ramp over its first half), s.
        preclose_gap: the fingers start this far (m) outside the object's extent in the finger strip
            instead of at 0.08 m: it saves up to 0.4 s of simulated closing per grasp. ``None``: start
            fully open (agreement unchanged within noise, 40 % slower).
        settle_time: hold with gravity on before lifting, s.
        lift_height: lift distance, m; lift_time: its duration, s (cosine profile, peak 0.3 m/s).
        shake_amplitude: vertical shake amplitude, m; with shake_frequency 3 Hz the peak acceleration is
            1.1 g. shake_angle: rotational shake amplitude about the hand's y axis through the pad
            centre, rad (peak 180 rad/s^2). Stronger shaking (0.05 m, 1.0 rad) failed many grasps that
            ACRONYM keeps (agreement 0.49 / 0.54).
        shake_cycles: oscillations of each shake; 1 gave the same agreement as 2 at 35 % less time.
        hand_friction: finger friction; PyBullet multiplies it with the object's (ACRONYM: 1.0), so
            the effective coefficient is 0.5. Measured: 1.0 -> 0.78 / 0.69 (table / mug agreement),
            0.5 -> 0.81 / 0.73, 0.3 -> 0.81 / 0.61, 0.2 -> 0.80 / 0.59.
        spinning_friction: torsional friction (contact-normal axis) of fingers and object, m; PyBullet's
            Panda URDF value 0.1 (0 made no difference on the tested grasps).
        object_friction: ``None`` uses the object's own coefficient (the grasp file's).
        collision_shape: object collision geometry:
            ``"patches"`` (default): the surface as thin convex plates (:func:`surface_patches`),
            within ~1 mm of the surface, keeps 3.5 mm mug walls thin, but costs ~0.9 ms per step;
            ``"vhacd"``: PyBullet's V-HACD decomposition, cached on disk (2x faster, 16 parts for the
            mug, but at the usable resolution 1e5 it thickens the mug wall from 3.5 to ~11 mm, so rim
            grasps close on the wrong geometry: agreement 0.58 on 200 mug grasps against 0.685 for
            "patches"; resolution 1e6 takes 26 s per object);
            ``"hull"``: one convex hull (fills cavities; for convex objects only).
        patch_flatness, patch_max_angle, patch_thickness: see :func:`surface_patches`.
        vhacd_resolution: V-HACD voxel count.
        check_interval: how often contact is checked after closing, s.
        lost_time: the test stops early once the object has touched fewer than two fingers for this
            long, s (it does not come back).
        gravity: m/s^2, along ``-up``.
        up: the "up" direction in the mesh frame; ACRONYM's meshes are stored z-up (gravity along the
            other axes was tried on the mug's body grasps: no change).
        min_opening: a final opening below this means the fingers closed on nothing, m.
        sample_area: mesh area per surface sample used to place the fingers, m^2.
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    constraint_erp: float = 0.8
    close_force: float = 70.0
    approach_force: float = 5.0
    close_speed: float = 0.1
    close_time: float = 0.3
    squeeze_time: float = 0.1
    preclose_gap: float | None = 0.003
    settle_time: float = 0.1
    lift_height: float = 0.05
    lift_time: float = 0.25
    shake_amplitude: float = 0.03
    shake_frequency: float = 3.0
    shake_cycles: int = 1
    shake_angle: float = 0.5
    hand_friction: float = 0.5
    spinning_friction: float = 0.1
    object_friction: float | None = None
    collision_shape: str = "patches"
    patch_flatness: float = 0.0005
    patch_max_angle: float = 0.6
    patch_thickness: float = 0.0015
    vhacd_resolution: int = 100_000
    check_interval: float = 0.05
    lost_time: float = 0.15
    gravity: float = 9.81
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    min_opening: float = 0.0005
    sample_area: float = 1e-6

    def __post_init__(self) -> None:
        for name in (
            "time_step",
            "close_force",
            "approach_force",
            "close_speed",
            "close_time",
            "squeeze_time",
            "shake_frequency",
            "gravity",
            "check_interval",
            "sample_area",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive value, got {getattr(self, name)}")
        for name in (
            "settle_time",
            "lift_height",
            "lift_time",
            "shake_amplitude",
            "shake_angle",
            "hand_friction",
            "spinning_friction",
            "lost_time",
            "min_opening",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a non-negative value, got {getattr(self, name)}")
        if self.preclose_gap is not None and not self.preclose_gap >= 0:
            raise ValueError(f"preclose_gap: expected >= 0 or None, got {self.preclose_gap}")
        if self.collision_shape not in ("patches", "vhacd", "hull"):
            raise ValueError(
                f"collision_shape: expected 'patches', 'vhacd' or 'hull', got {self.collision_shape!r}"
            )
        if int(self.shake_cycles) < 0 or int(self.solver_iterations) < 1:
            raise ValueError("shake_cycles / solver_iterations: expected >= 0 / >= 1")
        if not np.linalg.norm(self.up) > 0:
            raise ValueError(f"up: expected a non-zero vector, got {self.up}")

    @property
    def sim_time(self) -> float:
        """Simulated seconds per grasp after closing when it is not cut short."""
        return self.settle_time + self.lift_time + 2 * self.shake_cycles / self.shake_frequency


@dataclass
class ShakeResult:
    """Outcome of the shake test for N grasps.

    Attributes:
        success: (N,) bool, the object was still between (touching) both fingers at the end.
        displacement: (N,) metres the object's centre of mass moved in the hand frame from the end of
            closing to the end of the test (NaN where closing already failed).
        closing_displacement: (N,) metres the object's centre of mass moved (world) during closing.
        final_opening: (N,) pad-to-pad opening at the end of closing, metres.
        stage: (N,) int, the stage reached: 0 closing failed, 1 dropped during lift/shake, 2 held.
        seconds: wall-clock time of the run, s.
        cpu_seconds: CPU time of the run (this process), s; a fairer speed measure on a busy machine.
        config: the :class:`ShakeTestConfig` used, as a dict.
    """

    success: np.ndarray
    displacement: np.ndarray
    closing_displacement: np.ndarray
    final_opening: np.ndarray
    stage: np.ndarray
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    config: dict = field(default_factory=dict)

    @property
    def grasps_per_second(self) -> float:
        """Wall-clock throughput of the run."""
        return len(self.success) / self.seconds if self.seconds > 0 else float("nan")

    @property
    def grasps_per_cpu_second(self) -> float:
        """Throughput per CPU second (one core)."""
        return len(self.success) / self.cpu_seconds if self.cpu_seconds > 0 else float("nan")


def _mesh_key(mesh: trimesh.Trimesh, extra: str = "") -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(extra.encode())
    return h.hexdigest()[:20]


def default_cache_dir() -> str:
    """Folder for cached convex decompositions (``$PCFGRASP_CACHE/vhacd`` or the system temp dir)."""
    root = os.environ.get("PCFGRASP_CACHE") or os.path.join(tempfile.gettempdir(), "pcfgrasp_cache")
    return os.path.join(root, "vhacd")


def _read_obj_objects(path: str) -> list[np.ndarray]:
    """Vertices of each ``o`` object of an OBJ file (V-HACD writes one object per convex part)."""
    objects: list[list[list[float]]] = []
    current: list[list[float]] | None = None
    with open(path) as f:
        for line in f:
            if line.startswith("o ") or (current is None and line.startswith("v ")):
                current = []
                objects.append(current)
            if line.startswith("v "):
                current.append([float(x) for x in line.split()[1:4]])  # type: ignore[union-attr]
    return [np.asarray(o, dtype=np.float64).reshape(-1, 3) for o in objects if o]


@contextlib.contextmanager
def _quiet_stdio() -> Iterator[None]:
    """Silence C-level stdout/stderr (V-HACD prints its progress there)."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def surface_patches(
    mesh: trimesh.Trimesh,
    flatness: float = 0.0005,
    max_angle: float = 0.6,
    thickness: float = 0.0015,
    max_size: float = 0.05,
    max_area_excess: float = 0.1,
) -> list[trimesh.Trimesh]:
    """The mesh surface as thin convex plates that follow it to within about ``2 * flatness``.

    Faces are grown into patches from the largest unassigned face over shared edges. A face joins when
    (a) its normal is within ``max_angle`` of the seed's, (b) its vertices lie within ``flatness`` of the
    seed face's plane and within ``max_size`` of the seed, and (c) the patch stays convex in that plane:
    the 2-D convex hull of its projected vertices exceeds the projected face area by at most
    ``max_area_excess`` (relative) -- without (c) a flat ring (a cup's rim) would become a disc over
    the opening. Each patch becomes the convex hull of its vertices and the same vertices moved inward by
    ``thickness`` along the face normals. As patch and surface both lie in the slab ``|distance to the
    seed plane| <= flatness`` and the patch is convex in it, a plate sticks out of the true surface by at
    most about ``2 * flatness``, also on concave regions, and thin walls (a mug's 3.5 mm) stay thin,
    which voxel-based decompositions (V-HACD) do not manage at a usable resolution.

    Args:
        mesh: triangle mesh, metres, outward face normals, shared vertices (faces grow over edges).
        flatness: slab half-width, metres.
        max_angle: largest angle between a face's normal and the seed's, radians.
        thickness: inward extrusion, metres.
        max_size: largest distance of a patch vertex from the seed face's centroid, metres.
        max_area_excess: allowed relative excess of a patch's in-plane hull area over its face area.

    Returns:
        List of convex :class:`trimesh.Trimesh` plates.
    """
    from scipy.spatial import ConvexHull, QhullError

    for name, v in (("flatness", flatness), ("thickness", thickness), ("max_size", max_size)):
        if not v > 0:
            raise ValueError(f"{name}: expected a positive length, got {v}")
    if not max_area_excess >= 0:
        raise ValueError(f"max_area_excess: expected >= 0, got {max_area_excess}")
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    tri = verts[faces]
    centroids = tri.mean(1)
    n_faces = len(faces)
    adj = np.asarray(mesh.face_adjacency)
    nbr_ptr = np.zeros(n_faces + 1, dtype=np.int64)
    if len(adj):
        both = np.concatenate([adj, adj[:, ::-1]])
        both = both[np.argsort(both[:, 0], kind="stable")]
        np.add.at(nbr_ptr, both[:, 0] + 1, 1)
        nbr_ptr = np.cumsum(nbr_ptr)
        nbrs = both[:, 1]
    else:
        nbrs = np.zeros(0, dtype=np.int64)
    label = np.full(n_faces, -1, dtype=np.int64)
    cos_max = math.cos(max_angle)
    groups: list[list[int]] = []

    def hull_area(pts2: np.ndarray) -> float:
        try:
            return float(ConvexHull(pts2).volume)  # the "volume" of a 2-D hull is its area
        except (QhullError, ValueError):
            return 0.0

    for seed in np.argsort(-np.asarray(mesh.area_faces)):
        if label[seed] >= 0:
            continue
        gid = len(groups)
        label[seed] = gid
        members = [int(seed)]
        n0 = normals[seed]
        p0 = centroids[seed]
        e1 = np.cross(n0, [1.0, 0.0, 0.0] if abs(n0[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n0, e1)
        basis = np.stack([e1, e2], axis=1)  # (3, 2) in-plane axes
        outline = (tri[seed] - p0) @ basis  # in-plane hull points of the patch so far
        area = hull_area(outline) if len(outline) >= 3 else 0.0
        stack = [int(seed)]
        while stack:
            f = stack.pop()
            for g in nbrs[nbr_ptr[f] : nbr_ptr[f + 1]]:
                if label[g] >= 0 or normals[g] @ n0 < cos_max:
                    continue
                d = tri[g] - p0
                if np.abs(d @ n0).max() > flatness or np.linalg.norm(d, axis=1).max() > max_size:
                    continue
                cand = np.concatenate([outline, d @ basis])
                e = np.diff(d @ basis, axis=0)
                face_area = 0.5 * abs(float(e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0]))
                new_area = hull_area(cand)
                if new_area > (1 + max_area_excess) * (area + face_area) + flatness * flatness:
                    continue
                area += face_area
                try:
                    outline = cand[ConvexHull(cand).vertices]
                except (QhullError, ValueError):
                    outline = cand
                label[g] = gid
                members.append(int(g))
                stack.append(int(g))
        groups.append(members)
    parts = []
    for members in groups:
        idx = np.asarray(members)
        outer = tri[idx].reshape(-1, 3)
        inner = (tri[idx] - thickness * normals[idx][:, None, :]).reshape(-1, 3)
        pts = np.unique(np.round(np.concatenate([outer, inner]), 9), axis=0)
        hull = _convex_plate(pts)
        if hull is not None:
            parts.append(hull)
    return parts or [mesh.convex_hull]


def _convex_plate(points: np.ndarray) -> trimesh.Trimesh | None:
    """The convex hull of (P, 3) points as a mesh with outward faces, or None when it has no volume.

    scipy's Qhull directly (hull vertices only, each facet turned to face along its outward plane
    normal): the same hull as ``trimesh.convex.convex_hull``, without its repair passes, which took two
    thirds of building an object's collision plates (3.0 of 4.5 s for a 32k-face bear).
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):  # flat or degenerate
        return None
    if not hull.volume > 0:
        return None
    used = np.unique(hull.simplices)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices]
    v = points[used]
    tri = v[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(vertices=v, faces=faces, process=False)


def convex_decomposition(
    mesh: trimesh.Trimesh,
    resolution: int = 100_000,
    max_hulls: int = 64,
    cache_dir: str | None = None,
    client: object | None = None,
) -> list[trimesh.Trimesh]:
    """Convex parts of a mesh by PyBullet's built-in V-HACD, cached on disk by mesh content.

    Args:
        mesh: the mesh, in the frame the parts should be in (metres).
        resolution: V-HACD voxel resolution.
        max_hulls: keep at most this many parts (the largest by volume).
        cache_dir: cache folder (default :func:`default_cache_dir`).
        client: a PyBullet client to run V-HACD in (a temporary one when ``None``).

    Returns:
        List of convex :class:`trimesh.Trimesh` parts (at least one: the convex hull if V-HACD fails).
    """
    cache_dir = cache_dir or default_cache_dir()
    os.makedirs(cache_dir, exist_ok=True)
    key = _mesh_key(mesh, f"vhacd{int(resolution)}")
    out_path = os.path.join(cache_dir, f"{key}.obj")
    if not os.path.isfile(out_path):
        own = client is None
        c = new_client() if own else client
        try:
            fd, in_path = tempfile.mkstemp(suffix=".obj", dir=cache_dir)
            os.close(fd)
            tmp_out = f"{out_path}.{os.getpid()}.tmp.obj"
            log = os.path.join(cache_dir, f"{key}.{os.getpid()}.log")
            try:
                mesh.export(in_path)
                with _quiet_stdio():
                    c.vhacd(in_path, tmp_out, log, resolution=int(resolution), maxNumVerticesPerCH=64)
                if os.path.isfile(tmp_out) and os.path.getsize(tmp_out) > 0:
                    os.replace(tmp_out, out_path)
            finally:
                for p in (in_path, tmp_out, log):
                    if os.path.exists(p):
                        os.unlink(p)
        finally:
            if own:
                c.disconnect()
    parts: list[trimesh.Trimesh] = []
    if os.path.isfile(out_path):
        for verts in _read_obj_objects(out_path):
            if len(verts) >= 4:
                try:
                    hull = trimesh.convex.convex_hull(verts)
                except Exception:  # degenerate (flat) part
                    continue
                if hull.volume > 1e-12:
                    parts.append(hull)
    if not parts:
        return [mesh.convex_hull]
    parts.sort(key=lambda m: -m.volume)
    return parts[: int(max_hulls)]


class GraspSimulator:
    """One PyBullet world with the Panda hand and one object, reused for many grasps.

    Args:
        mesh: the object (metres, frame M = the grasps' frame; gravity along ``-config.up`` in M).
        config: shake-test parameters.
        density: kg/m^3 (mass = density * volume).
        friction: the object's Coulomb friction (used unless ``config.object_friction`` is set).
        gripper: gripper model.
        cache_dir: V-HACD cache folder.

    The simulation frame W is M translated so that the object's centre of mass is at the origin (keeps
    PyBullet's numbers small for meshes stored far from their origin); poses are converted internally.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        config: ShakeTestConfig | None = None,
        density: float = 150.0,
        friction: float = 1.0,
        gripper: PandaGripper = PANDA,
        cache_dir: str | None = None,
    ) -> None:
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
        if not density > 0:
            raise ValueError(f"density: expected a positive density, got {density}")
        self.config = config or ShakeTestConfig()
        cfg = self.config
        self.gripper = gripper
        self.client = new_client()
        c = self.client
        c.setPhysicsEngineParameter(
            fixedTimeStep=cfg.time_step,
            numSolverIterations=int(cfg.solver_iterations),
            numSubSteps=0,
            erp=cfg.constraint_erp,
        )
        c.setGravity(0, 0, 0)
        self.hand = PandaHand(
            c, gripper, lateral_friction=cfg.hand_friction, spinning_friction=cfg.spinning_friction
        )
        # Mass properties: a watertight mesh gives volume/COM/inertia; otherwise use its convex hull.
        solid = mesh if mesh.is_volume else mesh.convex_hull
        com = np.asarray(solid.center_mass, dtype=np.float64)
        self.mass = float(density * solid.volume)
        inertia = np.asarray(solid.moment_inertia, dtype=np.float64) * density  # unit density -> kg m^2
        moments, axes = np.linalg.eigh(inertia)
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        # W = M shifted by -com; the body frame B sits at the COM with principal axes.
        self.T_world_mesh = np.eye(4)
        self.T_world_mesh[:3, 3] = -com
        self._rest_quat = np.asarray(matrix_to_quaternion(axes)).tolist()
        local = trimesh.Trimesh(
            vertices=(np.asarray(mesh.vertices) - com) @ axes, faces=mesh.faces, process=False
        )
        local.merge_vertices()  # face adjacency (for the plates) needs shared vertices
        if cfg.collision_shape == "vhacd":
            parts = convex_decomposition(local, cfg.vhacd_resolution, cache_dir=cache_dir, client=c)
        elif cfg.collision_shape == "patches":
            parts = surface_patches(local, cfg.patch_flatness, cfg.patch_max_angle, cfg.patch_thickness)
        else:
            parts = [local.convex_hull]
        self._moments = np.maximum(moments, 1e-12)
        self.friction = cfg.object_friction if cfg.object_friction is not None else float(friction)
        self.n_parts = len(parts)
        self.body = self._make_body(compound_shape(c, parts))
        # Dense surface points (frame W, object at rest) to place the fingers just outside the object.
        n_samples = int(np.clip(mesh.area / cfg.sample_area, 2000, 100_000))
        samples, _ = trimesh.sample.sample_surface(mesh, n_samples, seed=0)
        self._surface_points = np.concatenate([np.asarray(mesh.vertices), samples]) - com

    def _make_body(self, shape: int) -> int:
        c = self.client
        body = c.createMultiBody(
            baseMass=self.mass,
            baseCollisionShapeIndex=shape,
            basePosition=[0, 0, 0],
            baseOrientation=self._rest_quat,
        )
        c.changeDynamics(
            body,
            -1,
            lateralFriction=self.friction,
            spinningFriction=self.config.spinning_friction,
            rollingFriction=0.0,
            linearDamping=0.0,
            angularDamping=0.0,
            localInertiaDiagonal=self._moments.tolist(),
        )
        return body

    def preclose(self, pose: np.ndarray) -> tuple[float, float] | None:
        """Finger joint positions ``preclose_gap`` short of the object along the closing direction.

        Args:
            pose: (4, 4) gripper pose in W.

        Returns:
            ``(q_minus_x, q_plus_x)`` joint positions, or ``None`` when no object point lies between the
            fingers (the hand would close on air).
        """
        g = self.gripper
        half = g.max_opening / 2
        inv = np.linalg.inv(pose)
        p = self._surface_points @ inv[:3, :3].T + inv[:3, 3]
        strip = (
            (np.abs(p[:, 1]) <= g.finger_width / 2 + 0.001)
            & (p[:, 2] >= g.finger_joint_z)
            & (p[:, 2] <= g.finger_tip_z + 0.001)
            & (np.abs(p[:, 0]) < half)
        )
        if not strip.any():
            return None
        x = p[strip, 0]
        q = min(half, max(0.0, -x.min(), x.max()) + self.config.preclose_gap)
        return q, q

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        if self.client is not None:
            self.client.disconnect()
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> GraspSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _reset_object(self) -> None:
        c = self.client
        c.resetBasePositionAndOrientation(self.body, [0, 0, 0], self._rest_quat)
        c.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])

    def _object_pose(self) -> np.ndarray:
        from pcfgrasp.simulation.hand import _pybullet_to_pose

        pos, quat = self.client.getBasePositionAndOrientation(self.body)
        return _pybullet_to_pose(pos, quat)

    def _trajectory(self, start: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """Hand targets in W after closing: lift, vertical shake, rotational shake (one per step)."""
        cfg = self.config
        dt = cfg.time_step
        out: list[tuple[str, np.ndarray]] = []
        up = np.asarray(cfg.up, dtype=np.float64) / np.linalg.norm(cfg.up)
        n_settle = max(0, round(cfg.settle_time / dt))
        out += [("settle", start)] * n_settle
        n_lift = max(1, round(cfg.lift_time / dt))
        for i in range(1, n_lift + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * i / n_lift)
            target = start.copy()
            target[:3, 3] += s * cfg.lift_height * up
            out.append(("lift", target))
        top = start.copy()
        top[:3, 3] += cfg.lift_height * up
        n_shake = max(1, round(cfg.shake_cycles / cfg.shake_frequency / dt))
        w = 2 * math.pi * cfg.shake_frequency
        if cfg.shake_amplitude > 0:
            for i in range(1, n_shake + 1):
                target = top.copy()
                target[:3, 3] += cfg.shake_amplitude * math.sin(w * i * dt) * up
                out.append(("shake_z", target))
        if cfg.shake_angle > 0:
            centre = top[:3, :3] @ np.array([0.0, 0.0, self.gripper.gripper_depth]) + top[:3, 3]
            axis = top[:3, 1]
            for i in range(1, n_shake + 1):
                rot = _axis_angle(axis, cfg.shake_angle * math.sin(w * i * dt))
                target = np.eye(4)
                target[:3, :3] = rot @ top[:3, :3]
                target[:3, 3] = rot @ (top[:3, 3] - centre) + centre
                out.append(("shake_rot", target))
        return out

    def run(
        self, transform: np.ndarray, opening: float = MAX_OPENING, trace: list | None = None
    ) -> tuple[bool, float, float, float, int]:
        """Shake-test one grasp.

        Args:
            transform: (4, 4) gripper pose in the mesh frame M.
            opening: initial finger opening, metres.
            trace: optional list; per check interval ``(phase, step, opening, touching_a, touching_b,
                displacement)`` tuples are appended (for debugging and tuning).

        Returns:
            ``(success, displacement, closing_displacement, final_opening, stage)``, see
            :class:`ShakeResult`.
        """
        cfg = self.config
        c = self.client
        dt = cfg.time_step
        hand = self.hand
        pose = self.T_world_mesh @ np.asarray(transform, dtype=np.float64)
        g = -cfg.gravity * np.asarray(cfg.up, dtype=np.float64) / np.linalg.norm(cfg.up)
        c.setGravity(0.0, 0.0, 0.0)  # the object floats while the hand closes (as in ACRONYM)
        # Forget the previous grasp's contacts (persistent manifolds, warm-start impulses) so that each
        # grasp's outcome does not depend on which grasps ran before it in this world.
        far = np.eye(4)
        far[:3, 3] = [0.0, 0.0, 100.0]
        hand.reset(far)
        self._reset_object()
        c.performCollisionDetection()
        fingers = None
        if cfg.preclose_gap is not None:
            fingers = self.preclose(pose)
            if fingers is None:  # nothing between the fingers: the grasp closes on air
                return False, float("nan"), 0.0, 0.0, 0
            fingers = (min(fingers[0], opening / 2), min(fingers[1], opening / 2))  # (q, q): coupled
        hand.reset(pose, opening, fingers)
        # Approach: a gentle velocity motor until both fingers touch; then squeeze with a force ramp.
        hand.close(cfg.approach_force, cfg.close_speed)
        n_close = max(1, round(cfg.close_time / dt))
        i = 0
        for i in range(n_close):
            c.stepSimulation()
            if i % 2 == 1 and (all(hand.finger_contact(self.body)) or hand.opening() < cfg.min_opening):
                break
        n_ramp = max(1, round(cfg.squeeze_time / dt))
        for k in range(n_ramp):
            hand.grip(cfg.close_force * min(1.0, (k + 1) / (0.5 * n_ramp)))
            hand.apply_grip()
            c.stepSimulation()
        i += n_ramp
        final_opening = hand.opening()
        obj0 = self._object_pose()
        closing_disp = float(np.linalg.norm(obj0[:3, 3]))
        touching = hand.finger_contact(self.body)
        if trace is not None:
            trace.append(("close", i, final_opening, *touching, closing_disp))
        if final_opening < cfg.min_opening or not all(touching):
            return False, float("nan"), closing_disp, final_opening, 0
        inv_pose = np.linalg.inv(pose)
        rel0 = inv_pose @ obj0
        c.setGravity(*g.tolist())
        lost = 0
        check = max(1, round(cfg.check_interval / dt))
        for k, (phase, target) in enumerate(self._trajectory(pose)):
            hand.move_to(target)
            hand.apply_grip()
            c.stepSimulation()
            if k % check == check - 1:
                touching = hand.finger_contact(self.body)
                if trace is not None:
                    rel = np.linalg.inv(hand.pose()) @ self._object_pose()
                    trace.append(
                        (phase, k, hand.opening(), *touching, float(np.linalg.norm(rel[:3, 3] - rel0[:3, 3])))
                    )
                lost = 0 if all(touching) else lost + 1
                if lost * check * dt >= cfg.lost_time:  # out of the hand for good: stop early
                    break
        touching = hand.finger_contact(self.body)
        rel1 = np.linalg.inv(hand.pose()) @ self._object_pose()
        disp = float(np.linalg.norm(rel1[:3, 3] - rel0[:3, 3]))
        ok = bool(all(touching)) and hand.opening() >= cfg.min_opening
        return ok, disp, closing_disp, final_opening, 2 if ok else 1

    def run_many(
        self, transforms: np.ndarray, opening: float | np.ndarray = MAX_OPENING, progress: bool = False
    ) -> ShakeResult:
        """Shake-test N grasps (see :meth:`run`); ``opening`` may be a scalar or (N,) array."""
        transforms = np.asarray(transforms, dtype=np.float64)
        if transforms.ndim != 3 or transforms.shape[1:] != (4, 4):
            raise ValueError(f"transforms: expected shape (N, 4, 4), got {transforms.shape}")
        n = len(transforms)
        openings = np.broadcast_to(np.asarray(opening, dtype=np.float64), (n,))
        out = [np.zeros(n, dtype=bool), np.full(n, np.nan), np.full(n, np.nan), np.zeros(n), np.zeros(n, int)]
        t0 = time.perf_counter()
        c0 = time.process_time()
        it = range(n)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="shake test", unit="grasp")
        for i in it:
            for arr, v in zip(out, self.run(transforms[i], float(openings[i])), strict=True):
                arr[i] = v
        return ShakeResult(
            *out,
            seconds=time.perf_counter() - t0,
            cpu_seconds=time.process_time() - c0,
            config=asdict(self.config),
        )


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def check_grasps(
    mesh: trimesh.Trimesh,
    transforms: np.ndarray,
    opening: float | np.ndarray = MAX_OPENING,
    config: ShakeTestConfig | None = None,
    density: float = 150.0,
    friction: float = 1.0,
    progress: bool = False,
) -> ShakeResult:
    """Shake-test grasps on a mesh in a fresh headless PyBullet world (closed afterwards).

    Args:
        mesh: the object, metres, frame M (gravity along M's -z).
        transforms: (N, 4, 4) gripper poses in M.
        opening: initial opening, metres (scalar or (N,)).
        config: shake-test parameters (default :class:`ShakeTestConfig`).
        density: kg/m^3.
        friction: the object's friction coefficient.
        progress: show a tqdm bar.

    Returns:
        :class:`ShakeResult` with ``success`` (N,) bool and ``displacement`` (N,) metres.

    The test is deterministic (PyBullet is, for identical inputs), so there is no seed.
    """
    with GraspSimulator(mesh, config, density, friction) as sim:
        return sim.run_many(transforms, opening, progress)


# --------------------------------------------------------------------------------------------------
# Agreement with real ACRONYM labels


_WORKER_SIM: dict[tuple, GraspSimulator] = {}


def _agreement_worker(args: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Pool task: shake-test grasps ``idx`` of an ACRONYM file (one simulator per process and file)."""
    h5_path, mesh_root, idx, config = args
    from pcfgrasp.data.acronym import read_acronym

    key = (h5_path, mesh_root, repr(config))
    if key not in _WORKER_SIM:
        for old in _WORKER_SIM.values():
            old.close()
        _WORKER_SIM.clear()
        obj = read_acronym(h5_path, mesh_root)
        _WORKER_SIM[key] = GraspSimulator(obj.mesh, config, obj.density, obj.friction)
        _WORKER_SIM[key].transforms = obj.transforms  # type: ignore[attr-defined]
    sim = _WORKER_SIM[key]
    res = sim.run_many(sim.transforms[idx])  # type: ignore[attr-defined]
    return idx, res.success, res.displacement, res.stage, res.cpu_seconds


def agreement_metrics(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Accuracy, precision, recall (and counts) of predicted vs true success labels."""
    p = np.asarray(predicted, dtype=bool)
    t = np.asarray(truth, dtype=bool)
    tp = int((p & t).sum())
    fp = int((p & ~t).sum())
    fn = int((~p & t).sum())
    tn = int((~p & ~t).sum())
    n = max(len(p), 1)
    return {
        "n": len(p),
        "accuracy": (tp + tn) / n,
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / (tp + fn) if tp + fn else float("nan"),
        "true_positive_rate_truth": float(t.mean()) if len(t) else float("nan"),
        "sim_success_rate": float(p.mean()) if len(p) else float("nan"),
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
    }


def measure_acronym_agreement(
    h5_path: str | os.PathLike,
    mesh_root: str | os.PathLike | None = None,
    n: int | None = None,
    workers: int = 1,
    config: ShakeTestConfig | None = None,
    seed: int = 0,
    checkpoint: str | os.PathLike | None = None,
    chunk: int = 100,
    verbose: bool = True,
) -> dict:
    """Run the shake test on a real ACRONYM file's grasps and compare with its ``object_in_gripper``.

    Args:
        h5_path: ACRONYM grasp file.
        mesh_root: folder that its ``object/file`` is relative to (see
            :func:`pcfgrasp.data.acronym.read_acronym`).
        n: test a random subset of this many grasps (``None``: all).
        workers: processes (each with its own PyBullet client).
        config: shake-test parameters.
        seed: seed of the subset choice.
        checkpoint: optional ``.npz`` path; finished chunks are saved there and skipped on a re-run with
            the same file, subset and config.
        chunk: grasps per work item.
        verbose: print the numbers (and a tqdm progress bar).

    Returns:
        dict with ``accuracy``, ``precision``, ``recall``, ``n``, counts, ``grasps_per_second``
        (wall clock over all workers), ``seconds``, ``config``, plus the per-grasp arrays ``indices``,
        ``predicted``, ``truth``, ``displacement``, ``stage``.
    """
    from pcfgrasp.data.acronym import read_acronym

    if workers < 1:
        raise ValueError(f"workers: expected >= 1, got {workers}")
    if chunk < 1:
        raise ValueError(f"chunk: expected >= 1, got {chunk}")
    config = config or ShakeTestConfig()
    obj = read_acronym(h5_path, mesh_root)
    total = len(obj)
    if n is None or n >= total:
        idx = np.arange(total)
    else:
        if n < 1:
            raise ValueError(f"n: expected a positive count, got {n}")
        idx = np.sort(np.random.default_rng(seed).choice(total, size=int(n), replace=False))
    if config.collision_shape == "vhacd":  # decompose once here so that the workers hit the cache
        with GraspSimulator(obj.mesh, config, obj.density, obj.friction):
            pass
    pred = np.zeros(total, dtype=bool)
    disp = np.full(total, np.nan)
    stage = np.full(total, -1, dtype=np.int64)
    done = np.zeros(total, dtype=bool)
    key = hashlib.sha1(repr((str(h5_path), idx.tolist(), asdict(config))).encode()).hexdigest()
    if checkpoint is not None and os.path.isfile(checkpoint):
        ck = np.load(checkpoint, allow_pickle=False)
        if str(ck["key"]) == key:
            pred, disp, stage, done = ck["pred"], ck["disp"], ck["stage"], ck["done"]
    todo = idx[~done[idx]]
    chunks = [todo[i : i + chunk] for i in range(0, len(todo), chunk)]
    jobs = [(str(h5_path), None if mesh_root is None else str(mesh_root), c, config) for c in chunks]
    t0 = time.perf_counter()
    cpu = 0.0

    def save() -> None:
        if checkpoint is None:
            return
        tmp = f"{checkpoint}.tmp.npz"
        np.savez(tmp, key=key, pred=pred, disp=disp, stage=stage, done=done)
        os.replace(tmp, checkpoint)

    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc=os.path.basename(str(h5_path))[:40], unit="grasp", disable=not verbose)
    if workers == 1:
        results = map(_agreement_worker, jobs)
        pool = None
    else:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_agreement_worker, jobs)
    try:
        for ci, s, d, st, cs in results:
            pred[ci], disp[ci], stage[ci], done[ci] = s, d, st, True
            cpu += cs
            bar.update(len(ci))
            save()
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    seconds = time.perf_counter() - t0
    metrics = agreement_metrics(pred[idx], obj.success[idx])
    metrics.update(
        grasps_per_second=len(todo) / seconds if seconds > 0 and len(todo) else float("nan"),
        grasps_per_cpu_second=len(todo) / cpu if cpu > 0 else float("nan"),
        seconds=seconds,
        workers=workers,
        config=asdict(config),
        file=os.path.basename(str(h5_path)),
        indices=idx,
        predicted=pred[idx],
        truth=obj.success[idx],
        displacement=disp[idx],
        stage=stage[idx],
    )
    if verbose:
        print(
            f"{metrics['file']}: n={metrics['n']} accuracy={metrics['accuracy']:.3f} "
            f"precision={metrics['precision']:.3f} recall={metrics['recall']:.3f} "
            f"(sim success {metrics['sim_success_rate']:.3f}, "
            f"ACRONYM {metrics['true_positive_rate_truth']:.3f}; "
            f"tp {metrics['tp']} fp {metrics['fp']} fn {metrics['fn']} tn {metrics['tn']}) "
            f"{metrics['grasps_per_second']:.1f} grasps/s wall with {workers} worker(s), "
            f"{metrics['grasps_per_cpu_second']:.1f} grasps per CPU-second"
        )
    return metrics


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m pcfgrasp.simulation.grasp_check H5 [H5 ...] [options]``.

    Prints accuracy / precision / recall per file and over all files; ``--json`` also writes them.
    """
    import argparse
    import json
    from dataclasses import replace

    ap = argparse.ArgumentParser(description="Agreement of the PyBullet shake test with ACRONYM labels.")
    ap.add_argument("h5", nargs="+", help="ACRONYM grasp files")
    ap.add_argument("--mesh-root", default=None, help="folder holding meshes/ (default: next to grasps/)")
    ap.add_argument("--n", type=int, default=None, help="random subset size per file (default: all)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--checkpoint-dir", default=None, help="save finished chunks here (resumable)")
    ap.add_argument("--collision-shape", default=None, choices=["patches", "vhacd", "hull"])
    ap.add_argument("--json", default=None, help="write the metrics (no per-grasp arrays) to this file")
    args = ap.parse_args(argv)
    cfg = ShakeTestConfig()
    if args.collision_shape:
        cfg = replace(cfg, collision_shape=args.collision_shape)
    summary: dict[str, dict] = {}
    pred_all, truth_all = [], []
    for h5 in args.h5:
        ck = None
        if args.checkpoint_dir:
            os.makedirs(args.checkpoint_dir, exist_ok=True)
            ck = os.path.join(args.checkpoint_dir, os.path.basename(h5) + ".npz")
        m = measure_acronym_agreement(h5, args.mesh_root, args.n, args.workers, cfg, checkpoint=ck)
        pred_all.append(m["predicted"])
        truth_all.append(m["truth"])
        summary[m["file"]] = {k: v for k, v in m.items() if not isinstance(v, np.ndarray)}
    if len(args.h5) > 1:
        total = agreement_metrics(np.concatenate(pred_all), np.concatenate(truth_all))
        summary["all"] = total
        print(
            f"all files: n={total['n']} accuracy={total['accuracy']:.3f} precision={total['precision']:.3f} "
            f"recall={total['recall']:.3f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2, default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
