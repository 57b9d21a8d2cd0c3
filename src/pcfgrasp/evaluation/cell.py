"""A simulated robot cell: Franka Panda arm on a table, objects, a depth camera, grasp execution.

The world frame is the robot base frame (``panda_link0`` of ``pybullet_data/franka_panda/panda.urdf``, x
forward, z up); the table top is the plane z = 0 in front of the robot. Objects are dropped in random
stable poses (trimesh's stable poses, random yaw) inside the workspace and settle under gravity.

The camera has RealSense D435 intrinsics and is placed as in the paper's Fig. 8 (METHOD.md section 6):

- ``"opposite"``: across the table, looking back at the robot (the paper's default),
- ``"right"``: on the robot's right-hand side (-y), looking across the workspace,
- ``"robot"``: behind the workspace on the robot's side, looking away from the robot.

Depth and segmentation are ray cast with embree (:class:`pcfgrasp.data.render.Renderer`) from the bodies'
simulated poses; the arm is not rendered (it is taken to be out of view while the camera captures). The
segmentation stands in for the paper's Detectron2 masks. Depth noise is the data issue's sensor model by
default.

Grasp execution (:meth:`RobotCell.execute`):

1. inverse kinematics (:class:`pcfgrasp.arm.PandaIK`, verified by forward kinematics) of
   the pre-grasp (``pregrasp_offset`` behind the grasp along -approach) and of the grasp; failure or joint
   limits: ``"unreachable"``;
2. the arm is placed at the pre-grasp configuration, fingers open (collision-free motion planning from
   the home pose to the pre-grasp is out of scope); contact with anything there: ``"collision"``;
3. a straight approach along the approach axis (Cartesian waypoints, each solved by IK, tracked by the
   joint position controllers); contact of the arm or hand with the table or another object, or the
   target pushed by more than ``max_push``: ``"collision"``;
4. the fingers close with a gentle velocity motor, then squeeze with force (torque) control; nothing
   between the fingers: ``"empty"``;
5. lift by ``lift_height`` (>= 15 cm), hold, shake; success = the object rose by at least half the lift
   and is still touching both fingers, else ``"slipped"``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pybullet
import trimesh

from pcfgrasp.arm import PANDA_READY, PandaIK, pregrasp_poses
from pcfgrasp.camera import REALSENSE_D435, Intrinsics, look_at
from pcfgrasp.data.noise import GaussianNoise, SensorNoise, add_depth_noise
from pcfgrasp.data.objects import ObjectSpec
from pcfgrasp.data.render import Renderer
from pcfgrasp.data.scenes import stable_pose
from pcfgrasp.geometry import quaternion_to_matrix
from pcfgrasp.gripper import T_GRIPPER_HAND, panda_urdf_path
from pcfgrasp.observation import Observation
from pcfgrasp.physics.bodies import RigidBody, rigid_body
from pcfgrasp.physics.hand import new_client
from pcfgrasp.validation import check_bool, check_choice, check_int, check_number, check_pair, check_rigid

__all__ = [
    "CAMERA_PLACEMENTS",
    "FAILURE_CAUSES",
    "CellConfig",
    "ExecutionResult",
    "RobotCell",
]

CAMERA_PLACEMENTS: tuple[str, ...] = ("opposite", "right", "robot")
#: Outcomes of :meth:`RobotCell.execute` (``"success"`` or one failure cause); ``"no_grasp"`` is used by
#: the experiments when a method returned nothing.
FAILURE_CAUSES: tuple[str, ...] = ("unreachable", "collision", "empty", "slipped", "no_grasp")
TABLE_ID = 0
#: ``CellConfig.noise`` choices.
_NOISE_MODELS: tuple[str, ...] = ("sensor", "gaussian", "none")


@dataclass(frozen=True)
class CellConfig:
    """Settings of the simulated cell (SI units: metres, seconds, newtons, radians unless noted).

    Table and workspace (robot frame):
        table_x, table_y: table top extent in the robot frame (the top is z = 0).
        workspace_x, workspace_y: where object centres are placed (within the Panda's comfortable reach).

    Camera (the paper's Fig. 8, METHOD.md section 6):
        camera: ``"opposite"``, ``"right"`` or ``"robot"`` (see the module docstring).
        camera_distance: camera distance from the workspace centre (training views: 0.9-1.3).
        camera_elevation_deg: camera elevation above the table plane, degrees.
        camera_jitter: random offset of the camera position and of its look-at point, metres (uniform in a
            cube of this half-size).
        intrinsics: camera model (RealSense D435, 640x480).
        noise: depth noise: ``"sensor"`` (multiplicative + correlated + edge dropout, the data issue's
            heavier model), ``"gaussian"`` (METHOD.md) or ``"none"``.

    Physics:
        time_step: physics step (PyBullet's default 1/240).
        solver_iterations: PyBullet solver iterations.
        settle_time: how long dropped objects settle before the camera captures.

    Objects and friction:
        object_friction: Coulomb friction of the objects (ACRONYM's labels assume 1.0 with fingers of 1.0).
        finger_friction: friction of the finger pads.
        object_density: kg/m^3 for objects without a given mass (ACRONYM: 150).

    Approach (execution steps 1-3 of the module docstring):
        pregrasp_offset: pre-grasp distance behind the grasp along -approach (the issue: 10 cm).
        approach_time: duration of the approach from pre-grasp to grasp.
        approach_waypoints: Cartesian waypoints of the approach, each solved by IK.

    Closing (step 4):
        close_speed: finger closing speed of the approach phase, m/s (Franka hand: 0.1 m/s).
        close_force: force limit of the closing velocity motor, N (small; why: ``docs/measurements.md``,
            section "Shake test").
        grip_force: squeezing force per finger, N (the Franka hand's continuous 70 N).
        close_time: time limit of the closing phase; squeeze_time: force ramp + hold.

    Lift and shake (step 5):
        lift_height: lift distance (>= 0.15 as the issue asks); lift_time: its duration.
        hold_time: hold at the top before shaking.
        shake_amplitude: vertical shake amplitude; shake_frequency (Hz) and shake_cycles.

    Outcome checks:
        max_push: a target pushed further than this before closing counts as a collision.
        min_opening: a final opening below this means the fingers closed on nothing.

    Robot driver:
        arm_position_gain: gain of PyBullet's joint position controllers (tracking of the waypoints).
        open_fully: approach with the fingers fully open (0.08 m) whatever opening the planner commands,
            as a robot driver that always opens the hand before a grasp would; False (default): the
            planner's opening, clipped to [0.01, 0.08].
    """

    # -- table and workspace (robot frame)
    table_x: tuple[float, float] = (0.15, 1.1)
    table_y: tuple[float, float] = (-0.6, 0.6)
    workspace_x: tuple[float, float] = (0.45, 0.6)
    workspace_y: tuple[float, float] = (-0.12, 0.12)
    # -- camera
    camera: str = "opposite"
    camera_distance: float = 1.0
    camera_elevation_deg: float = 40.0
    camera_jitter: float = 0.02
    intrinsics: Intrinsics = REALSENSE_D435
    noise: str = "sensor"
    # -- physics
    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    settle_time: float = 0.6
    # -- objects and friction
    object_friction: float = 1.0
    finger_friction: float = 1.0
    object_density: float = 150.0
    # -- approach
    pregrasp_offset: float = 0.1
    approach_time: float = 1.0
    approach_waypoints: int = 10
    # -- closing
    close_speed: float = 0.1
    close_force: float = 5.0
    grip_force: float = 70.0
    close_time: float = 0.6
    squeeze_time: float = 0.2
    # -- lift and shake
    lift_height: float = 0.15
    lift_time: float = 1.5
    hold_time: float = 0.5
    shake_amplitude: float = 0.02
    shake_frequency: float = 2.0
    shake_cycles: int = 2
    # -- outcome checks
    max_push: float = 0.02
    min_opening: float = 0.001
    # -- robot driver
    arm_position_gain: float = 0.3
    open_fully: bool = False

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("table_x", "table_y", "workspace_x", "workspace_y"):
            put(self, name, check_pair(getattr(self, name), name))
        check_choice(self.camera, "camera", CAMERA_PLACEMENTS)
        check_choice(self.noise, "noise", _NOISE_MODELS)
        if not isinstance(self.intrinsics, Intrinsics):
            raise ValueError(f"intrinsics: expected an Intrinsics, got {type(self.intrinsics).__name__}")
        positive = ("camera_distance", "time_step", "settle_time", "object_friction", "finger_friction",
                    "object_density", "approach_time", "close_speed", "close_force", "grip_force",
                    "close_time", "squeeze_time", "lift_time", "shake_frequency", "max_push",
                    "arm_position_gain")
        non_negative = ("camera_jitter", "pregrasp_offset", "hold_time", "shake_amplitude", "min_opening")
        numbers = [(name, 0.0, math.inf, "a positive number", True) for name in positive]
        numbers += [(name, 0.0, math.inf, "a non-negative number", False) for name in non_negative]
        numbers += [("camera_elevation_deg", 0.0, math.nextafter(90.0, 0.0), "(0, 90) degrees", True),
                    ("lift_height", 0.15, math.inf, "at least 0.15 m", False)]
        for name, lo, hi, what, open_lo in numbers:
            value = getattr(self, name)
            number = check_number(value, name, lo, hi, what, open_lo=open_lo)
            if not isinstance(value, int | float):  # Python numbers stay as given (to_dict: setup ids)
                put(self, name, number)
        check_bool(self.open_fully, "open_fully")
        for name, lowest in (("solver_iterations", 1), ("approach_waypoints", 1), ("shake_cycles", 0)):
            put(self, name, check_int(getattr(self, name), name, lowest))

    @property
    def workspace_centre(self) -> np.ndarray:
        """(3,) centre of the workspace on the table, robot frame."""
        return np.array([np.mean(self.workspace_x), np.mean(self.workspace_y), 0.0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings (the intrinsics as a dict)."""
        d = asdict(self)
        d["intrinsics"] = asdict(self.intrinsics)
        return d


def camera_pose(
    config: CellConfig, rng: np.random.Generator | None = None, target: np.ndarray | None = None
) -> np.ndarray:
    """``T_robot_camera`` (4, 4) of the configured placement looking at ``target`` (default: workspace).

    The camera is ``camera_distance`` from the target at ``camera_elevation_deg`` above the table: at
    azimuth 0 (+x, across the table) for ``"opposite"``, -90 degrees (the robot's right, -y) for
    ``"right"`` and 180 degrees (over the robot) for ``"robot"``; ``rng`` adds the jitter.
    """
    target = config.workspace_centre + np.array([0.0, 0.0, 0.05]) if target is None else np.asarray(target)
    az = {"opposite": 0.0, "right": -math.pi / 2, "robot": math.pi}[config.camera]
    el = math.radians(config.camera_elevation_deg)
    d = config.camera_distance
    eye = target + d * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    look = np.array(target, dtype=np.float64)
    if rng is not None and config.camera_jitter > 0:
        eye = eye + rng.uniform(-config.camera_jitter, config.camera_jitter, 3)
        look = look + rng.uniform(-config.camera_jitter, config.camera_jitter, 3)
    return look_at(eye, look)


@dataclass
class ExecutionResult:
    """Outcome of one grasp execution.

    Attributes:
        outcome: ``"success"`` or the failure cause (:data:`FAILURE_CAUSES`).
        lift: how far the target's centre rose, metres (NaN when it was not attempted).
        final_opening: finger opening at the end, metres.
        ik_error: (2,) position error of the pre-grasp and grasp IK solutions, metres.
        detail: a short human-readable note (what collided, ...).
    """

    outcome: str
    lift: float = float("nan")
    final_opening: float = float("nan")
    ik_error: tuple[float, float] = (float("nan"), float("nan"))
    detail: str = ""

    @property
    def success(self) -> bool:
        """Whether the grasp held through lift and shake."""
        return self.outcome == "success"


class RobotCell:
    """One headless PyBullet world with the Panda arm, a table and objects.

    Args:
        config: cell settings.
        seed: seed of the camera jitter and the object placement.

    Use as a context manager (or call :meth:`close`).
    """

    def __init__(self, config: CellConfig | None = None, seed: int = 0) -> None:
        self.config = config or CellConfig()
        if not isinstance(self.config, CellConfig):
            raise ValueError(f"config: expected a CellConfig, got {type(self.config).__name__}")
        cfg = self.config
        self.rng = np.random.default_rng([int(seed), 0xCE11])
        self.client = new_client()
        c = self.client
        c.setPhysicsEngineParameter(fixedTimeStep=cfg.time_step, numSolverIterations=cfg.solver_iterations)
        c.setGravity(0, 0, -9.81)
        x0, x1 = cfg.table_x
        y0, y1 = cfg.table_y
        half = [(x1 - x0) / 2, (y1 - y0) / 2, 0.025]
        self.table_mesh = trimesh.creation.box(extents=[2 * h for h in half])
        self.table_mesh.apply_translation([(x0 + x1) / 2, (y0 + y1) / 2, -0.025])
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        self.table = c.createMultiBody(0.0, shape, basePosition=[(x0 + x1) / 2, (y0 + y1) / 2, -0.025])
        c.changeDynamics(self.table, -1, lateralFriction=1.0)
        self.robot = c.loadURDF(panda_urdf_path(), useFixedBase=True)
        names = {c.getJointInfo(self.robot, j)[1].decode(): j for j in range(c.getNumJoints(self.robot))}
        self.arm_joints = [names[f"panda_joint{i}"] for i in range(1, 8)]
        self.finger_joints = [names["panda_finger_joint1"], names["panda_finger_joint2"]]
        self.hand_link = names["panda_hand_joint"]  # joint index == child link index (panda_hand)
        self.arm_forces = [c.getJointInfo(self.robot, j)[10] for j in self.arm_joints]
        for link in self.finger_joints:
            c.changeDynamics(
                self.robot,
                link,
                lateralFriction=cfg.finger_friction,
                spinningFriction=0.1,
                frictionAnchor=True,
            )
        # the hand moves both fingers with one motor: a gear constraint keeps them symmetric
        gear = c.createConstraint(
            self.robot,
            self.finger_joints[0],
            self.robot,
            self.finger_joints[1],
            pybullet.JOINT_GEAR,
            [1, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
        )
        c.changeConstraint(gear, gearRatio=-1.0, erp=0.2, maxForce=1000.0)
        self.ik = PandaIK()
        self.objects: dict[int, RigidBody] = {}
        self.specs: dict[int, ObjectSpec] = {}
        self._next_id = 1
        self._grip = 0.0
        self.home()
        self.T_robot_camera = camera_pose(cfg, self.rng)

    # ---------------------------------------------------------------------------------------------- life
    def close(self) -> None:
        """Disconnect PyBullet and the IK solver (idempotent)."""
        if getattr(self, "client", None) is not None:
            self.client.disconnect()
            self.client = None  # type: ignore[assignment]
        if getattr(self, "ik", None) is not None:
            self.ik.close()
            self.ik = None  # type: ignore[assignment]

    def __enter__(self) -> RobotCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------- objects
    def add_object(
        self,
        spec: ObjectSpec,
        xy: tuple[float, float] | None = None,
        yaw: float | None = None,
        drop_height: float = 0.002,
    ) -> int:
        """Drop an object in a random stable pose at ``xy`` (random in the workspace by default).

        Args:
            spec: the object (mesh in metres).
            xy: (x, y) of its centre of mass in the robot frame, metres.
            yaw: rotation about z, radians (random by default).
            drop_height: gap between its lowest point and the table (or what lies below), metres.

        Returns:
            The object id (its segmentation label, >= 1). Call :meth:`settle` after adding objects.
        """
        if not isinstance(spec, ObjectSpec):
            raise ValueError(f"spec: expected an ObjectSpec, got {type(spec).__name__}")
        cfg = self.config
        T_rest, _, _ = stable_pose(spec.mesh, self.rng)
        yaw = self.rng.uniform(0, 2 * math.pi) if yaw is None else float(yaw)
        if xy is None:
            xy = (self.rng.uniform(*cfg.workspace_x), self.rng.uniform(*cfg.workspace_y))
        cz, sz = math.cos(yaw), math.sin(yaw)
        T = np.array([[cz, -sz, 0, 0], [sz, cz, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ T_rest
        v = np.asarray(spec.mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        com = T[:3, :3] @ np.asarray(spec.mesh.center_mass if spec.mesh.is_volume else spec.mesh.centroid)
        com = com + T[:3, 3]
        ground = self._support_height(v - [com[0], com[1], 0] + [xy[0], xy[1], 0])
        T[:3, 3] += np.array([xy[0] - com[0], xy[1] - com[1], ground + drop_height - v[:, 2].min()])
        body = rigid_body(
            self.client,
            spec.mesh,
            density=spec.density or cfg.object_density,
            mass=spec.mass,
            friction=cfg.object_friction,
        )
        body.set_mesh_pose(self.client, T)
        oid = self._next_id
        self._next_id += 1
        self.objects[oid] = body
        self.specs[oid] = spec
        return oid

    def _support_height(self, vertices: np.ndarray) -> float:
        """Top of what lies below the footprint of ``vertices`` (table or objects already placed)."""
        z = 0.0
        lo, hi = vertices[:, :2].min(axis=0), vertices[:, :2].max(axis=0)
        for body in self.objects.values():
            b = body.world_mesh(self.client).bounds
            if np.all(b[0, :2] <= hi) and np.all(b[1, :2] >= lo):
                z = max(z, float(b[1, 2]))
        return z

    def remove_object(self, object_id: int) -> None:
        """Take an object out of the world."""
        body = self.objects.pop(object_id)
        self.specs.pop(object_id)
        self.client.removeBody(body.body)

    def settle(self, seconds: float | None = None) -> None:
        """Step the physics with the arm holding its pose (objects come to rest)."""
        n = round((self.config.settle_time if seconds is None else seconds) / self.config.time_step)
        for _ in range(max(1, n)):
            self._step()

    def object_position(self, object_id: int) -> np.ndarray:
        """(3,) centre of mass of an object, robot frame."""
        return np.asarray(self.client.getBasePositionAndOrientation(self.objects[object_id].body)[0])

    def on_table(self, object_id: int, margin: float = 0.05) -> bool:
        """Whether the object's centre is above the table top's extent and has not fallen below it."""
        p = self.object_position(object_id)
        cfg = self.config
        return (
            cfg.table_x[0] - margin <= p[0] <= cfg.table_x[1] + margin
            and cfg.table_y[0] - margin <= p[1] <= cfg.table_y[1] + margin
            and p[2] > -0.01
        )

    # -------------------------------------------------------------------------------------------- camera
    def observe(self, seed: int | None = None) -> Observation:
        """Render depth (with the configured noise) and segmentation of the table and objects.

        Returns:
            An :class:`~pcfgrasp.observation.Observation`: (H, W) float32 depth in metres (0 = invalid),
            ``segmap`` (H, W) int32 ids (-1 nothing, 0 table, ``k >= 1`` the object with that id; choose
            the target with ``obs.replace(segment_id=k)``), ``K``, ``T_robot_camera`` and
            ``meta["visible"]``: object id -> number of its pixels with valid depth.
        """
        cfg = self.config
        ids = sorted(self.objects)
        meshes = [self.table_mesh] + [self.objects[i].world_mesh(self.client) for i in ids]
        renderer = Renderer(meshes, ids=[TABLE_ID, *ids])
        T_world_camera = self.T_robot_camera
        depth, seg = renderer.render(T_world_camera, cfg.intrinsics)
        model = {"sensor": SensorNoise(), "gaussian": GaussianNoise(), "none": None}[cfg.noise]
        rng = self.rng if seed is None else np.random.default_rng(seed)
        depth = add_depth_noise(depth, rng, model).astype(np.float32)
        visible = {i: int(np.count_nonzero((seg == i) & (depth > 0))) for i in ids}
        return Observation(
            depth=depth, K=cfg.intrinsics.K.copy(), segmap=seg.astype(np.int32),
            T_robot_camera=T_world_camera.copy(), source="cell", meta={"visible": visible},
        )

    # ----------------------------------------------------------------------------------------------- arm
    def home(self) -> None:
        """Teleport the arm to its ready pose with the fingers open."""
        self.set_joints(PANDA_READY)

    def set_joints(self, q: np.ndarray, opening: float = 0.08) -> None:
        """Teleport the arm to joint angles ``q`` (7,) radians with the fingers at ``opening`` metres."""
        c = self.client
        for j, v in zip(self.arm_joints, np.asarray(q, dtype=np.float64), strict=True):
            c.resetJointState(self.robot, j, float(v), 0.0)
        for j in self.finger_joints:
            c.resetJointState(self.robot, j, opening / 2, 0.0)
            c.setJointMotorControl2(self.robot, j, pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        self._grip = 0.0
        self._hold = np.asarray(q, dtype=np.float64).copy()
        self._command(self._hold)

    def joints(self) -> np.ndarray:
        """(7,) current arm joint angles, radians."""
        return np.array([s[0] for s in self.client.getJointStates(self.robot, self.arm_joints)])

    def gripper_pose(self) -> np.ndarray:
        """(4, 4) current gripper pose (ACRONYM gripper frame) in the robot frame."""
        st = self.client.getLinkState(self.robot, self.hand_link, computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3] = np.asarray(quaternion_to_matrix(np.asarray(st[5], dtype=np.float64)))
        T[:3, 3] = st[4]
        return T @ np.linalg.inv(T_GRIPPER_HAND)

    def opening(self) -> float:
        """Current pad-to-pad opening, metres."""
        return float(sum(s[0] for s in self.client.getJointStates(self.robot, self.finger_joints)))

    def _command(self, q: np.ndarray) -> None:
        self.client.setJointMotorControlArray(
            self.robot,
            self.arm_joints,
            pybullet.POSITION_CONTROL,
            targetPositions=list(map(float, q)),
            forces=self.arm_forces,
            positionGains=[self.config.arm_position_gain] * 7,
        )

    def _step(self) -> None:
        if self._grip > 0:
            for j in self.finger_joints:
                self.client.setJointMotorControl2(self.robot, j, pybullet.TORQUE_CONTROL, force=-self._grip)
        self.client.stepSimulation()

    def _contacts(self, other: int, links: list[int] | None = None) -> bool:
        return self._contact_link(other, links) is not None

    def _contact_link(self, other: int, links: list[int] | None = None) -> str | None:
        """The name of a robot link touching body ``other`` (of ``links`` if given), else ``None``."""
        for p in self.client.getContactPoints(bodyA=self.robot, bodyB=other):
            if p[8] < 0.0005 and (links is None or p[3] in links):
                if p[3] < 0:
                    return "base"
                return self.client.getJointInfo(self.robot, p[3])[12].decode()
        return None

    def _finger_touch(self, object_id: int) -> tuple[bool, bool]:
        body = self.objects[object_id].body
        pts = self.client.getContactPoints(bodyA=self.robot, bodyB=body)
        return tuple(any(p[3] == link and p[8] < 0.001 for p in pts) for link in self.finger_joints)  # type: ignore

    def _obstacles(self, target: int) -> list[int]:
        return [self.table] + [b.body for i, b in self.objects.items() if i != target]

    def _move(
        self,
        path: list[np.ndarray],
        seconds: float,
        target: int | None = None,
        check: bool = False,
        start: np.ndarray | None = None,
    ) -> str:
        """Track joint waypoints over ``seconds``; returns "" or a collision note when ``check``."""
        n = max(1, round(seconds / self.config.time_step))
        pts = [self.joints() if start is None else start, *path]
        seg = len(pts) - 1
        p0 = self.object_position(target) if target is not None else None
        obstacles = self._obstacles(target) if (check and target is not None) else [self.table]
        for k in range(1, n + 1):
            s = k / n * seg
            i = min(int(s), seg - 1)
            f = s - i
            q = (1 - f) * pts[i] + f * pts[i + 1]
            self._command(q)
            self._step()
            if check and k % 4 == 0:
                for ob in obstacles:
                    link = self._contact_link(ob)
                    if link is not None:
                        what = "the table" if ob == self.table else "another object"
                        return f"arm or hand touched {what} ({link})"
                if (
                    target is not None
                    and np.linalg.norm(self.object_position(target) - p0) > self.config.max_push
                ):
                    return "target pushed before closing"
        self._hold = np.asarray(pts[-1], dtype=np.float64)
        return ""

    def _cartesian(
        self, start: np.ndarray, end: np.ndarray, n: int, seed: np.ndarray
    ) -> list[np.ndarray] | None:
        """IK of ``n`` poses on the line from ``start`` to ``end`` (positions; ``end``'s orientation)."""
        out = []
        q = seed
        for s in np.linspace(0, 1, n + 1)[1:]:
            T = end.copy()
            T[:3, 3] = (1 - s) * start[:3, 3] + s * end[:3, 3]
            sol = self.ik.solve(T, seed=q)
            if not sol.ok:
                return None
            q = sol.joints
            out.append(q)
        return out

    def execute(self, T_robot_gripper: np.ndarray, opening: float, target: int) -> ExecutionResult:
        """Execute one grasp on object ``target`` and report the outcome (see the module docstring).

        Args:
            T_robot_gripper: (4, 4) grasp pose (ACRONYM gripper frame) in the robot base frame.
            opening: commanded pre-grasp finger opening, metres (clipped to [0.01, 0.08]; the fingers
                start fully open unless the grasp's opening is smaller, as the planner commands it;
                ``config.open_fully`` ignores it).
            target: the object id to be grasped.

        Returns:
            An :class:`ExecutionResult`. The arm is sent home afterwards; a lifted object stays lifted.
        """
        T = check_rigid(T_robot_gripper, "T_robot_gripper")
        if target not in self.objects:
            raise ValueError(f"target: no object with id {target} (have {sorted(self.objects)})")
        cfg = self.config
        open_w = 0.08 if cfg.open_fully else float(np.clip(opening, 0.01, 0.08))
        pre = pregrasp_poses(T[None], cfg.pregrasp_offset)[0]
        s_pre = self.ik.solve(pre)
        s_grasp = self.ik.solve(T, seed=s_pre.joints)
        errs = (s_pre.position_error, s_grasp.position_error)
        if not (s_pre.ok and s_grasp.ok):
            self.home()
            return ExecutionResult("unreachable", ik_error=errs, detail="IK failed or outside joint limits")
        path = self._cartesian(pre, T, cfg.approach_waypoints, s_pre.joints)
        if path is None:
            self.home()
            return ExecutionResult("unreachable", ik_error=errs, detail="approach path not solvable")
        p_start = self.object_position(target)
        self.set_joints(s_pre.joints, open_w)
        self.client.performCollisionDetection()
        for ob in [*self._obstacles(target), self.objects[target].body]:
            if self._contacts(ob):
                self.home()
                return ExecutionResult("collision", ik_error=errs, detail="pre-grasp pose in collision")
        note = self._move(path, cfg.approach_time, target=target, check=True, start=s_pre.joints)
        if note:
            self.home()
            self.settle(0.2)
            return ExecutionResult("collision", ik_error=errs, detail=note)
        # close: gentle velocity motor until both fingers touch, then force-controlled squeeze
        c = self.client
        for j in self.finger_joints:
            c.setJointMotorControl2(
                self.robot,
                j,
                pybullet.VELOCITY_CONTROL,
                targetVelocity=-cfg.close_speed,
                force=cfg.close_force,
            )
        n_close = max(1, round(cfg.close_time / cfg.time_step))
        for k in range(n_close):
            self._step()
            if k % 2 == 1 and (all(self._finger_touch(target)) or self.opening() < cfg.min_opening):
                break
        for j in self.finger_joints:
            c.setJointMotorControl2(self.robot, j, pybullet.VELOCITY_CONTROL, force=0.0)
        n_sq = max(1, round(cfg.squeeze_time / cfg.time_step))
        for k in range(n_sq):
            self._grip = cfg.grip_force * min(1.0, (k + 1) / (0.5 * n_sq))
            self._step()
        if self.opening() < cfg.min_opening or not all(self._finger_touch(target)):
            w = self.opening()
            self._release()
            return ExecutionResult(
                "empty", final_opening=w, ik_error=errs, detail="fingers closed on nothing"
            )
        # lift, hold, shake
        top = T.copy()
        top[:3, 3] += [0.0, 0.0, cfg.lift_height]
        lift_path = self._cartesian(T, top, 6, self.joints())
        if lift_path is None:
            w = self.opening()
            self._release()
            return ExecutionResult("unreachable", final_opening=w, ik_error=errs, detail="lift not solvable")
        self._move(lift_path, cfg.lift_time)
        self._move([lift_path[-1]], cfg.hold_time)
        if cfg.shake_cycles > 0 and cfg.shake_amplitude > 0:
            ups, downs = top.copy(), top.copy()
            ups[:3, 3] += [0, 0, cfg.shake_amplitude]
            downs[:3, 3] -= [0, 0, cfg.shake_amplitude]
            q_up, q_dn = self.ik.solve(ups, seed=lift_path[-1]), self.ik.solve(downs, seed=lift_path[-1])
            if q_up.ok and q_dn.ok:
                n = max(1, round(cfg.shake_cycles / cfg.shake_frequency / cfg.time_step))
                q0 = lift_path[-1]
                for k in range(1, n + 1):
                    s = math.sin(2 * math.pi * cfg.shake_frequency * k * cfg.time_step)
                    q = q0 + s * ((q_up.joints - q0) if s > 0 else (q0 - q_dn.joints))
                    self._command(q)
                    self._step()
                self._move([q0], 0.3)
        lift = float(self.object_position(target)[2] - p_start[2])
        touching = all(self._finger_touch(target))
        w = self.opening()
        ok = touching and lift > 0.5 * cfg.lift_height and w >= cfg.min_opening
        return ExecutionResult(
            "success" if ok else "slipped",
            lift=lift,
            final_opening=w,
            ik_error=errs,
            detail="" if ok else ("dropped" if not touching else "not lifted"),
        )

    def _release(self) -> None:
        self._grip = 0.0
        self.home()
        self.settle(0.2)
