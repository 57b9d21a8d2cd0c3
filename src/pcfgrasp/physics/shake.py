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

The hand is :class:`pcfgrasp.physics.hand.PandaHand`, kinematically driven by a fixed constraint. The
object is one rigid body of mass ``density * volume`` with the mesh's principal inertia; its collision
shape is by default a compound of thin convex plates that follow the surface to 1 mm
(:func:`~pcfgrasp.physics.shapes.surface_patches`; PyBullet only allows concave triangle meshes on
static bodies, and V-HACD at a usable resolution thickens thin walls). One world per object; bodies are
reset, never reloaded, between grasps, and a grasp stops as soon as the object is lost.

All parameters are in :class:`ShakeTestConfig` (why each has its value: ``docs/measurements.md``, section
"Shake test"); the agreement with the real ACRONYM labels is in ``docs/labeller_agreement.md`` and is
reproduced by :func:`~pcfgrasp.evaluation.labeller_agreement.measure_acronym_agreement`
(``python -m pcfgrasp.evaluation.labeller_agreement H5 ...``).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import trimesh

from pcfgrasp.geometry import MAX_OPENING, matrix_to_quaternion
from pcfgrasp.gripper import PANDA, PandaGripper
from pcfgrasp.physics.bodies import compound_shape
from pcfgrasp.physics.hand import PandaHand, new_client, pybullet_to_pose
from pcfgrasp.physics.shapes import convex_decomposition, surface_patches
from pcfgrasp.validation import check_choice, check_int, check_number

__all__ = ["GraspSimulator", "ShakeResult", "ShakeTestConfig", "check_grasps"]

#: ``ShakeTestConfig.collision_shape`` choices.
_COLLISION_SHAPES: tuple[str, ...] = ("patches", "vhacd", "hull")


@dataclass(frozen=True)
class ShakeTestConfig:
    """Parameters of the shake test (SI units).

    The defaults are the ones chosen against the real ACRONYM labels (``docs/labeller_agreement.md``); the
    alternatives tried for each value and their agreement: ``docs/measurements.md``, section "Shake test".

    Physics engine:
        time_step: physics step, s (PyBullet's default 1/240).
        solver_iterations: PyBullet solver iterations (its default 50).
        constraint_erp: PyBullet's global error reduction, 0.8 instead of its default 0.2, so that the
            hand's fixed constraint tracks its moving target during the shake.

    Closing (step 2 of the module docstring):
        close_force: squeezing force per finger, N: the Franka hand's continuous force (70 N).
        approach_force: force limit of the velocity motor that brings the fingers onto the object, N.
            Kept small: PyBullet velocity motors with large forces push fingers *through* light objects;
            the squeeze therefore uses torque control.
        close_speed: finger speed during the approach, m/s (the Franka hand's 0.1 m/s).
        close_time: time limit of the approach, s.
        squeeze_time: duration of the squeeze (force ramp over its first half), s.
        preclose_gap: the fingers start this far (m) outside the object's extent in the finger strip
            instead of at 0.08 m: it saves up to 0.4 s of simulated closing per grasp. ``None``: start
            fully open.

    Lift and shake (steps 3-4):
        settle_time: hold with gravity on before lifting, s.
        lift_height: lift distance, m; lift_time: its duration, s (cosine profile, peak 0.3 m/s).
        shake_amplitude: vertical shake amplitude, m; with shake_frequency 3 Hz the peak acceleration is
            1.1 g. shake_angle: rotational shake amplitude about the hand's y axis through the pad
            centre, rad (peak 180 rad/s^2).
        shake_cycles: oscillations of each shake.

    Friction:
        hand_friction: finger friction; PyBullet multiplies it with the object's (ACRONYM: 1.0), so
            the effective coefficient is 0.5.
        spinning_friction: torsional friction (contact-normal axis) of fingers and object, m; PyBullet's
            Panda URDF value 0.1.
        object_friction: ``None`` uses the object's own coefficient (the grasp file's).

    Object collision shape:
        collision_shape: object collision geometry:
            ``"patches"`` (default): the surface as thin convex plates
            (:func:`~pcfgrasp.physics.shapes.surface_patches`), within ~1 mm of the surface, keeps thin
            walls (the mug's 3.5 mm) thin;
            ``"vhacd"``: PyBullet's V-HACD decomposition, cached on disk; at the usable resolution it
            thickens thin walls, so rim grasps close on the wrong geometry;
            ``"hull"``: one convex hull (fills cavities; for convex objects only).
        patch_flatness, patch_max_angle, patch_thickness: see
            :func:`~pcfgrasp.physics.shapes.surface_patches`.
        vhacd_resolution: V-HACD voxel count.

    Contact checks:
        check_interval: how often contact is checked after closing, s.
        lost_time: the test stops early once the object has touched fewer than two fingers for this
            long, s (it does not come back).

    Gravity:
        gravity: m/s^2, along ``-up``.
        up: the "up" direction in the mesh frame; ACRONYM's meshes are stored z-up.

    Closing result and finger placement:
        min_opening: a final opening below this means the fingers closed on nothing, m.
        sample_area: mesh area per surface sample used to place the fingers, m^2.
    """

    # -- physics engine
    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    constraint_erp: float = 0.8
    # -- closing
    close_force: float = 70.0
    approach_force: float = 5.0
    close_speed: float = 0.1
    close_time: float = 0.3
    squeeze_time: float = 0.1
    preclose_gap: float | None = 0.003
    # -- lift and shake
    settle_time: float = 0.1
    lift_height: float = 0.05
    lift_time: float = 0.25
    shake_amplitude: float = 0.03
    shake_frequency: float = 3.0
    shake_cycles: int = 1
    shake_angle: float = 0.5
    # -- friction
    hand_friction: float = 0.5
    spinning_friction: float = 0.1
    object_friction: float | None = None
    # -- object collision shape
    collision_shape: str = "patches"
    patch_flatness: float = 0.0005
    patch_max_angle: float = 0.6
    patch_thickness: float = 0.0015
    vhacd_resolution: int = 100_000
    # -- contact checks
    check_interval: float = 0.05
    lost_time: float = 0.15
    # -- gravity
    gravity: float = 9.81
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    # -- closing result and finger placement
    min_opening: float = 0.0005
    sample_area: float = 1e-6

    def __post_init__(self) -> None:
        positive = ("time_step", "close_force", "approach_force", "close_speed", "close_time", "squeeze_time",
                    "shake_frequency", "gravity", "check_interval", "sample_area")
        non_negative = ("settle_time", "lift_height", "lift_time", "shake_amplitude", "shake_angle",
                        "hand_friction", "spinning_friction", "lost_time", "min_opening")
        numbers = [(name, "a positive value", True) for name in positive]
        numbers += [(name, "a non-negative value", False) for name in non_negative]
        if self.preclose_gap is not None:
            numbers.append(("preclose_gap", ">= 0 or None", False))
        for name, what, open_lo in numbers:
            value = getattr(self, name)
            number = check_number(value, name, 0.0, what=what, open_lo=open_lo)
            if not isinstance(value, int | float):  # Python numbers stay as given (asdict: cache keys)
                object.__setattr__(self, name, number)
        check_choice(self.collision_shape, "collision_shape", _COLLISION_SHAPES)
        for name, lowest in (("shake_cycles", 0), ("solver_iterations", 1)):
            object.__setattr__(self, name, check_int(getattr(self, name), name, lowest))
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

        pos, quat = self.client.getBasePositionAndOrientation(self.body)
        return pybullet_to_pose(pos, quat)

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
