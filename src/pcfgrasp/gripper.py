"""The Franka Emika Panda parallel-jaw hand, as one documented object.

Gripper frame (ACRONYM / Contact-GraspNet convention): origin at the hand base (the flange side of the
hand), +z the approach direction, +x the closing direction (fingers move along x), y = z x x. All
lengths are metres.

The meshes are read from the PyBullet package's ``pybullet_data/franka_panda`` model (Apache-2.0),
installed with ``pybullet``; nothing is copied into pcfgrasp. That URDF's hand frame has its fingers on the
y axis; :data:`T_GRIPPER_HAND` (a +90 degree turn about z) maps it onto the gripper frame, which makes
the assembled hand coincide with ACRONYM's ``franka_gripper_collision_mesh.stl`` (checked by a test).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import numpy as np
import trimesh

from pcfgrasp.geometry.grasp import GRIPPER_DEPTH, MAX_OPENING

#: (4, 4) pose of the PyBullet/URDF ``panda_hand`` frame in the gripper frame (rotation +90 deg about z).
T_GRIPPER_HAND: np.ndarray = np.array(
    [[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

#: (5, 3) Contact-GraspNet control points in the gripper frame: base, then the two finger-pad-level and
#: the two finger-tip-level points (x = +-0.052687).
CONTROL_POINTS: np.ndarray = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.052687, -6e-5, 0.075273],
        [-0.052687, 6e-5, 0.075273],
        [0.052687, -6e-5, 0.105273],
        [-0.052687, 6e-5, 0.105273],
    ]
)
#: (5, 3) the same points for the gripper turned 180 degrees about its approach axis (1<->2, 3<->4).
SYMMETRIC_CONTROL_POINTS: np.ndarray = CONTROL_POINTS[[0, 2, 1, 4, 3]]


def pybullet_data_dir() -> str:
    """Directory of the installed ``pybullet_data`` package (raises ImportError if pybullet is missing).

    The environment variable ``PCFGRASP_PYBULLET_DATA``, when set, names a folder laid out as
    ``pybullet_data`` instead: for machines where pybullet cannot be installed but the hand's meshes are
    needed (data generation on a GPU training machine; ``scripts/gpu_prepare.sh`` copies them).
    """
    override = os.environ.get("PCFGRASP_PYBULLET_DATA")
    if override:
        if not os.path.isdir(override):
            raise FileNotFoundError(f"PCFGRASP_PYBULLET_DATA: {override} is not a folder")
        return override
    import pybullet_data

    return pybullet_data.getDataPath()


def panda_urdf_path() -> str:
    """Path of the Franka Panda arm + hand URDF shipped in ``pybullet_data``."""
    return os.path.join(pybullet_data_dir(), "franka_panda", "panda.urdf")


@functools.lru_cache(maxsize=4)
def _load_part(kind: str, part: str) -> trimesh.Trimesh:
    path = os.path.join(pybullet_data_dir(), "franka_panda", "meshes", kind, f"{part}.obj")
    mesh = trimesh.load(path, force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RuntimeError(f"could not read the Panda {part} mesh from {path}")
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces), process=False)


@dataclass(frozen=True)
class PandaGripper:
    """Franka Panda hand dimensions, control points and meshes (gripper frame, metres).

    Attributes:
        max_opening: largest distance between the finger pads (0.08).
        gripper_depth: hand base to the line between the finger-pad centres along +z (0.1034); this is the
            ``d`` of the grasp representation.
        finger_joint_z: height of the finger joints (start of the fingers) above the base (0.0584, URDF).
        finger_tip_z: height of the finger tips above the base (0.112204).
        finger_length: finger length along z from the joint to the tip.
        finger_width: finger size along the gripper's y axis (0.021, from the mesh).
        finger_thickness: finger size along x, measured outward from the pad surface (0.0264, mesh).
        pad_center_x: |x| of the finger-pad centres at full opening (0.0399, as ACRONYM's ray origins).
        control_points: (5, 3) pose-loss control points; ``symmetric_control_points`` the swapped set.
    """

    max_opening: float = MAX_OPENING
    gripper_depth: float = GRIPPER_DEPTH
    finger_joint_z: float = 0.0584
    finger_tip_z: float = 0.112204
    finger_width: float = 0.021
    finger_thickness: float = 0.0264
    pad_center_x: float = 0.0399
    control_points: np.ndarray = field(default_factory=lambda: CONTROL_POINTS.copy(), repr=False)
    symmetric_control_points: np.ndarray = field(
        default_factory=lambda: SYMMETRIC_CONTROL_POINTS.copy(), repr=False
    )

    @property
    def finger_length(self) -> float:
        """Finger length along z, metres."""
        return self.finger_tip_z - self.finger_joint_z

    def check_opening(self, opening: float) -> float:
        """Return ``opening`` as float, or raise ValueError if it is outside [0, max_opening]."""
        o = float(opening)
        if not (0.0 <= o <= self.max_opening + 1e-9) or not np.isfinite(o):
            raise ValueError(f"opening: expected a value in [0, {self.max_opening}] m, got {opening}")
        return min(o, self.max_opening)

    def finger_pad_centers(self, opening: float | None = None) -> np.ndarray:
        """(2, 3) centres of the two finger pads (inner surfaces) at an opening, gripper frame.

        Args:
            opening: distance between the pads, metres; ``None`` uses ``2 * pad_center_x`` (ACRONYM's).
        """
        half = self.pad_center_x if opening is None else self.check_opening(opening) / 2
        return np.array([[half, 0.0, self.gripper_depth], [-half, 0.0, self.gripper_depth]])

    def finger_transforms(self, opening: float) -> tuple[np.ndarray, np.ndarray]:
        """(4, 4) poses of the URDF's left and right finger meshes in the gripper frame at an opening.

        The URDF's ``panda_leftfinger`` moves along the hand's +y, which is the gripper frame's -x; the
        right finger sits at +x.
        """
        q = self.check_opening(opening) / 2
        left = np.eye(4)
        left[:3, 3] = [0.0, q, self.finger_joint_z]
        right = np.eye(4)
        right[:3, :3] = np.diag([-1.0, -1.0, 1.0])  # the URDF turns the right finger 180 deg about z
        right[:3, 3] = [0.0, -q, self.finger_joint_z]
        return T_GRIPPER_HAND @ left, T_GRIPPER_HAND @ right

    def parts(self, opening: float = MAX_OPENING, kind: str = "collision") -> list[trimesh.Trimesh]:
        """Hand, left finger (at -x) and right finger (at +x) meshes posed in the gripper frame.

        Args:
            opening: distance between the finger pads, metres, in [0, max_opening].
            kind: ``"collision"`` (PyBullet's simplified meshes, 200 + 2x32 faces) or ``"visual"``.

        Returns:
            Three new :class:`trimesh.Trimesh` objects (callers may modify them).
        """
        if kind not in ("collision", "visual"):
            raise ValueError(f"kind: expected 'collision' or 'visual', got {kind!r}")
        left, right = self.finger_transforms(opening)
        hand = _load_part(kind, "hand").copy()
        hand.apply_transform(T_GRIPPER_HAND)
        f1 = _load_part(kind, "finger").copy()
        f1.apply_transform(left)
        f2 = _load_part(kind, "finger").copy()
        f2.apply_transform(right)
        return [hand, f1, f2]

    def mesh(self, opening: float = MAX_OPENING, kind: str = "collision") -> trimesh.Trimesh:
        """The whole hand as one mesh in the gripper frame at the given opening (see :meth:`parts`)."""
        return trimesh.util.concatenate(self.parts(opening, kind))

    def posed_control_points(self, poses: np.ndarray, symmetric: bool = False) -> np.ndarray:
        """Control points moved by gripper poses.

        Args:
            poses: (..., 4, 4) gripper poses in a frame F.
            symmetric: use the symmetric (swapped) set.

        Returns:
            (..., 5, 3) control points in F.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape[-2:] != (4, 4):
            raise ValueError(f"poses: expected shape (..., 4, 4), got {poses.shape}")
        pts = self.symmetric_control_points if symmetric else self.control_points
        return pts @ np.swapaxes(poses[..., :3, :3], -1, -2) + poses[..., None, :3, 3]


#: The default Panda hand.
PANDA = PandaGripper()


# ------------------------------------------------------------------------ frames a Panda controller uses


def _as_poses(poses: object, name: str) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape[-2:] != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4) or (N, 4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def hand_poses(poses: object) -> np.ndarray:
    """Franka's ``panda_hand`` frame for gripper poses: ``T_F_hand = T_F_gripper @ T_GRIPPER_HAND``.

    The ``panda_hand`` link (Franka's URDF and ``pybullet_data``'s) has the same origin as the gripper frame
    (the flange side of the hand) and is turned +90 degrees about the approach axis z: its fingers move
    along its y axis, the gripper frame's fingers along x. Controllers that take a flange or hand target
    (MoveIt's ``panda_hand`` end effector, ``franky``/``panda-py`` with the default end-effector frame unset)
    want this pose.

    Args:
        poses: (4, 4) or (N, 4, 4) gripper poses in a frame F (e.g. the robot base), metres.

    Returns:
        The ``panda_hand`` poses in F, same shape.
    """
    return _as_poses(poses, "poses") @ T_GRIPPER_HAND


def tcp_poses(poses: object, gripper: PandaGripper | None = None) -> np.ndarray:
    """Franka's tool centre point (``panda_hand_tcp``) for gripper poses: the ``panda_hand`` frame moved
    ``gripper_depth`` (0.1034 m) along its z, i.e. the point midway between the finger-pad centres.

    This is the end-effector frame a controller configured with Franka's default hand TCP (Desk's
    "Franka Hand" end effector, libfranka's ``NE_T_EE`` with 0.1034 m) moves to the target. The grasp is
    made when the TCP reaches this pose with the fingers open, then the fingers close along the TCP's y
    axis.

    Args:
        poses: (4, 4) or (N, 4, 4) gripper poses in a frame F, metres.
        gripper: the hand (default :data:`PANDA`).

    Returns:
        The TCP poses in F, same shape (orientation of ``panda_hand``).
    """
    g = PANDA if gripper is None else gripper
    T_hand_tcp = np.eye(4)
    T_hand_tcp[2, 3] = g.gripper_depth
    return hand_poses(poses) @ T_hand_tcp


def gripper_poses_from_tcp(tcp: object, gripper: PandaGripper | None = None) -> np.ndarray:
    """Inverse of :func:`tcp_poses`: (4, 4) or (N, 4, 4) TCP poses -> gripper poses, same frame."""
    g = PANDA if gripper is None else gripper
    T_tcp_hand = np.eye(4)
    T_tcp_hand[2, 3] = -g.gripper_depth
    return _as_poses(tcp, "tcp") @ T_tcp_hand @ np.linalg.inv(T_GRIPPER_HAND)
