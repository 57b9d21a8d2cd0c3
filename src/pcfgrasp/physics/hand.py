"""A free-floating Franka Panda hand in PyBullet.

The hand is a three-link multibody built from a minimal URDF written at run time into a temporary
folder; the URDF names the collision and visual meshes of the installed ``pybullet_data/franka_panda``
model by absolute path (nothing is copied). Its base link frame *is* the gripper frame of
:mod:`pcfgrasp.gripper` (origin at the hand base, +z approach, +x closing): the hand mesh is attached with
the +90 degree turn about z of :data:`pcfgrasp.gripper.T_GRIPPER_HAND`, and the base's inertial frame is
put at the link origin so that PyBullet's base pose equals the gripper pose.

The two fingers are prismatic joints (0 to 0.04 m each, pad-to-pad opening = sum of both). PyBullet
ignores URDF ``mimic`` tags, so both joints are commanded independently with the same force.

The base is held by a ``JOINT_FIXED`` constraint to the world whose target is moved with
``changeConstraint``: the hand follows a prescribed path (kinematically driven) yet pushes on, and is
pushed by, the object through the physics solver. The constraint's error reduction is PyBullet's global
``erp`` (``setPhysicsEngineParameter(erp=...)``); at the default 0.2 the hand lags a moving target by
about four steps, so :class:`~pcfgrasp.physics.shake.GraspSimulator` raises it.
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from pcfgrasp.geometry import matrix_to_quaternion, quaternion_to_matrix
from pcfgrasp.gripper import PANDA, PandaGripper, pybullet_data_dir

__all__ = ["PandaHand", "hand_urdf", "new_client", "pose_to_pybullet"]


def new_client(gui: bool = False) -> bullet_client.BulletClient:
    """A new PyBullet physics client (headless ``DIRECT`` unless ``gui``), as an explicit object."""
    return bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


def pose_to_pybullet(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """(4, 4) transform -> (position [3], quaternion xyzw [4]) lists as PyBullet expects."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"pose: expected shape (4, 4), got {pose.shape}")
    return pose[:3, 3].tolist(), np.asarray(matrix_to_quaternion(pose[:3, :3])).tolist()


def pybullet_to_pose(pos: object, quat: object) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = np.asarray(quaternion_to_matrix(np.asarray(quat, dtype=np.float64)))
    out[:3, 3] = np.asarray(pos, dtype=np.float64)
    return out


def hand_urdf(
    gripper: PandaGripper = PANDA,
    hand_mass: float = 0.81,
    finger_mass: float = 0.1,
    finger_effort: float = 100.0,
) -> str:
    """URDF text of the hand-only Panda (base link = gripper frame; absolute mesh paths).

    Args:
        gripper: source of the finger joint height (``finger_joint_z``) and maximal opening.
        hand_mass: kg (PyBullet's Panda: 0.81).
        finger_mass: kg per finger (PyBullet's Panda: 0.1).
        finger_effort: joint effort limit written to the URDF, N (the motors set their own force).
    """
    mesh_dir = os.path.join(pybullet_data_dir(), "franka_panda", "meshes")
    for part in ("hand", "finger"):
        if not os.path.isfile(os.path.join(mesh_dir, "collision", f"{part}.obj")):
            raise FileNotFoundError(f"pybullet_data lacks the Panda {part} mesh under {mesh_dir}")
    half = gripper.max_opening / 2
    yaw = math.pi / 2  # T_GRIPPER_HAND: URDF hand frame -> gripper frame
    inertia = 'ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"'

    def geometry(part: str, rpy: str) -> str:
        return (
            f'<visual><origin rpy="{rpy}" xyz="0 0 0"/><geometry><mesh filename="'
            f'{os.path.join(mesh_dir, "visual", part + ".obj")}"/></geometry></visual>'
            f'<collision><origin rpy="{rpy}" xyz="0 0 0"/><geometry><mesh filename="'
            f'{os.path.join(mesh_dir, "collision", part + ".obj")}"/></geometry></collision>'
        )

    def finger(name: str, axis_sign: int, rpy: str) -> str:
        return (
            f'<link name="{name}"><inertial><origin xyz="0 0 0.02"/><mass value="{finger_mass}"/>'
            f"<inertia {inertia}/></inertial>{geometry('finger', rpy)}</link>"
            f'<joint name="{name}_joint" type="prismatic"><parent link="gripper"/><child link="{name}"/>'
            f'<origin rpy="0 0 {yaw}" xyz="0 0 {gripper.finger_joint_z}"/><axis xyz="0 {axis_sign} 0"/>'
            f'<limit effort="{finger_effort}" lower="0.0" upper="{half}" velocity="1.0"/></joint>'
        )

    return (
        '<?xml version="1.0"?><robot name="pcfgrasp_panda_hand">'
        f'<link name="gripper"><inertial><origin xyz="0 0 0"/><mass value="{hand_mass}"/>'
        f"<inertia {inertia}/></inertial>{geometry('hand', f'0 0 {yaw}')}</link>"
        f"{finger('finger_a', 1, '0 0 0')}{finger('finger_b', -1, '0 0 3.141592653589793')}"
        "</robot>"
    )


class PandaHand:
    """The free-floating Panda hand in one PyBullet client.

    Args:
        client: the PyBullet client (``pybullet_utils.bullet_client.BulletClient``).
        gripper: gripper model (dimensions).
        lateral_friction: Coulomb friction of the finger pads (and hand body).
        spinning_friction: torsional friction of the finger contacts (PyBullet's Panda URDF: 0.1).
        max_force: force limit of the base constraint, N (large: the hand follows its target rigidly).
        coupling_force: force limit of the gear constraint that keeps both fingers symmetric, N.

    Attributes:
        body: PyBullet body id.
        finger_joints: the two prismatic joint indices (each 0..0.04 m; opening = their sum): the first
            moves the finger on the gripper's -x side, the second the one on +x.
        finger_links: the two finger link indices (equal to the joint indices).
        constraint: id of the fixed base constraint.
    """

    def __init__(
        self,
        client: bullet_client.BulletClient,
        gripper: PandaGripper = PANDA,
        lateral_friction: float = 1.0,
        spinning_friction: float = 0.1,
        max_force: float = 2000.0,
        coupling_force: float = 1000.0,
    ) -> None:
        self.client = client
        self.gripper = gripper
        self.max_force = float(max_force)
        with tempfile.TemporaryDirectory(prefix="pcfgrasp_hand_") as tmp:
            path = os.path.join(tmp, "panda_hand.urdf")
            with open(path, "w") as f:
                f.write(hand_urdf(gripper))
            self.body = client.loadURDF(path, useFixedBase=False, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self.finger_joints = (0, 1)
        self.finger_links = (0, 1)
        for link in (-1, *self.finger_links):
            client.changeDynamics(
                self.body,
                link,
                lateralFriction=float(lateral_friction),
                spinningFriction=float(spinning_friction),
                rollingFriction=0.0,
                linearDamping=0.0,
                angularDamping=0.0,
                frictionAnchor=True,
            )
        self.constraint = client.createConstraint(
            self.body, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 0]
        )
        client.changeConstraint(self.constraint, maxForce=self.max_force)
        # The Franka hand moves both fingers with one motor: couple the joints (q_a = q_b) with a gear
        # constraint, otherwise the clamped object and both fingers slide freely along the closing axis.
        self.coupling = client.createConstraint(
            self.body,
            self.finger_links[0],
            self.body,
            self.finger_links[1],
            pybullet.JOINT_GEAR,
            [0, 1, 0],
            [0, 0, 0],
            [0, 0, 0],
        )
        client.changeConstraint(self.coupling, gearRatio=-1.0, maxForce=float(coupling_force), erp=0.2)
        self._target = np.eye(4)
        self._grip: float | None = None

    def reset(
        self, pose: np.ndarray, opening: float | None = None, fingers: tuple[float, float] | None = None
    ) -> None:
        """Teleport the hand to a pose with the fingers at an opening, at rest.

        Args:
            pose: (4, 4) gripper pose in the world, metres.
            opening: pad-to-pad opening, metres (``None``: fully open, 0.08); each finger at half of it.
            fingers: instead of ``opening``, the two finger joint positions (finger at gripper -x, finger
                at +x), metres from the centre line, each in [0, max_opening / 2].
        """
        if fingers is None:
            opening = self.gripper.max_opening if opening is None else self.gripper.check_opening(opening)
            q = (opening / 2, opening / 2)
        else:
            half = self.gripper.max_opening / 2
            q = tuple(float(np.clip(v, 0.0, half)) for v in fingers)
        pos, quat = pose_to_pybullet(pose)
        c = self.client
        c.resetBasePositionAndOrientation(self.body, pos, quat)
        c.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for j, qj in zip(self.finger_joints, q, strict=True):
            c.resetJointState(self.body, j, qj, 0.0)
            c.setJointMotorControl2(self.body, j, pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        self._grip = None
        self.move_to(pose)

    def move_to(self, pose: np.ndarray) -> None:
        """Set the constraint target (the pose the base is pulled to from the next step on)."""
        self._target = np.asarray(pose, dtype=np.float64)
        pos, quat = pose_to_pybullet(self._target)
        self.client.changeConstraint(
            self.constraint, jointChildPivot=pos, jointChildFrameOrientation=quat, maxForce=self.max_force
        )

    def close(self, force: float, speed: float) -> None:
        """Drive both fingers closed at up to ``speed`` m/s with a velocity motor of at most ``force`` N.

        Use a small force (a few newtons) for the approach to the object: PyBullet's velocity motors with
        large forces overpower contacts on light objects (the finger sinks into them). Squeeze with
        :meth:`grip` instead.
        """
        if not force > 0:
            raise ValueError(f"force: expected a positive force, got {force}")
        if not speed > 0:
            raise ValueError(f"speed: expected a positive speed, got {speed}")
        self._grip = 0.0
        for j in self.finger_joints:
            self.client.setJointMotorControl2(
                self.body, j, pybullet.VELOCITY_CONTROL, targetVelocity=-float(speed), force=float(force)
            )

    def grip(self, force: float) -> None:
        """Squeeze with a constant closing force of ``force`` N per finger (force control).

        Switches the velocity motors off; the force is applied by :meth:`apply_grip`, which must be
        called before every ``stepSimulation`` (PyBullet's torque control lasts one step).
        """
        if not force >= 0:
            raise ValueError(f"force: expected a non-negative force, got {force}")
        if self._grip is None or self._grip == 0.0:
            for j in self.finger_joints:
                self.client.setJointMotorControl2(self.body, j, pybullet.VELOCITY_CONTROL, force=0.0)
        self._grip = float(force)

    def apply_grip(self) -> None:
        """Apply the grip force for the next step (no-op when not gripping)."""
        if self._grip:
            for j in self.finger_joints:
                self.client.setJointMotorControl2(self.body, j, pybullet.TORQUE_CONTROL, force=-self._grip)

    def finger_positions(self) -> np.ndarray:
        """(2,) joint positions of the fingers, metres from the centre line."""
        return np.array([s[0] for s in self.client.getJointStates(self.body, list(self.finger_joints))])

    def opening(self) -> float:
        """Current pad-to-pad opening, metres."""
        return float(self.finger_positions().sum())

    def pose(self) -> np.ndarray:
        """(4, 4) current base (gripper) pose in the world."""
        pos, quat = self.client.getBasePositionAndOrientation(self.body)
        return pybullet_to_pose(pos, quat)

    def finger_contact(self, body: int, tolerance: float = 0.001) -> tuple[bool, bool]:
        """Whether each finger touches ``body`` (a contact point of the last step within ``tolerance`` m)."""
        c = self.client
        return tuple(
            any(cp[8] <= tolerance for cp in c.getContactPoints(bodyA=self.body, bodyB=body, linkIndexA=link))
            for link in self.finger_links
        )  # type: ignore[return-value]
