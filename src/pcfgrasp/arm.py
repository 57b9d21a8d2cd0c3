"""The Franka Panda arm: its rest pose and inverse kinematics verified by forward kinematics.

Used by the planner's reachability filter (:func:`pcfgrasp.inference.filters.reachability_filter`) and by
the simulated robot cell (:mod:`pcfgrasp.evaluation.cell`). The solver's world frame is the robot base
frame (``panda_link0``, z up); targets are gripper poses in the ACRONYM gripper frame (origin at the hand
base, +z approach, +x closing). Units are metres and radians.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pcfgrasp.geometry.transforms import matrix_to_quaternion
from pcfgrasp.gripper import T_GRIPPER_HAND, panda_urdf_path
from pcfgrasp.validation import check_poses, check_rigid

__all__ = ["PANDA_READY", "IKSolution", "PandaIK", "pregrasp_poses"]


#: A comfortable Panda configuration (the "ready" pose of Franka's examples), radians: the IK's rest pose.
PANDA_READY: np.ndarray = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])


class IKSolution(NamedTuple):
    """Result of :meth:`PandaIK.solve`.

    Attributes:
        ok: the solution reaches the target within the tolerances and respects the joint limits.
        joints: (7,) arm joint angles in radians (the best attempt, also when not ``ok``).
        position_error: hand position error in metres, by forward kinematics.
        orientation_error: hand orientation error in radians, by forward kinematics.
    """

    ok: bool
    joints: np.ndarray
    position_error: float
    orientation_error: float


def _quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    d = min(1.0, abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2))))
    return 2.0 * math.acos(d)


class PandaIK:
    """Inverse kinematics of the Franka Panda arm (PyBullet, DIRECT mode, no GUI), verified by FK.

    The arm is ``pybullet_data/franka_panda/panda.urdf`` with a fixed base at the origin: the solver's
    world frame is the robot base frame (``panda_link0``). Targets are gripper poses (ACRONYM gripper
    frame); the URDF link ``panda_hand`` is ``T_base_gripper @ T_GRIPPER_HAND`` (a +90 degree turn about z,
    same origin).

    Each :meth:`solve` tries seeds (the given seed, the rest pose, then random configurations): from each
    seed one null-space IK call (joint limits, ranges and the seed as rest pose) followed by up to
    ``refinements`` plain damped-least-squares calls, each with ``max_iterations`` iterations and
    ``residual_threshold``, restarting from the previous result; joints outside their limits are wrapped
    by +-2 pi where that brings them inside. The result is verified by forward kinematics (the URDF link
    frame, ``getLinkState`` items 4-5: PyBullet's IK targets that frame, not the link's centre of mass,
    which for ``panda_hand`` sits 0.04 m further along z) and accepted when the position error is below
    ``position_tolerance``, the orientation error below ``orientation_tolerance`` and all joints are within
    limits.

    Why these settings (PyBullet's defaults leave errors of centimetres): ``docs/measurements.md``, section
    "Panda inverse kinematics".

    Use as a context manager or call :meth:`close` to free the PyBullet client.

    Args:
        urdf_path: Panda URDF; default the one in ``pybullet_data``.
        max_iterations: iterations per PyBullet IK call (>= 100).
        residual_threshold: PyBullet's convergence threshold.
        refinements: plain IK calls after the null-space call, per seed.
        restarts: seeds tried per target (the first is the rest pose or the given seed).
        position_tolerance: accepted hand position error, metres.
        orientation_tolerance: accepted orientation error, radians.
        rest_pose: (7,) rest configuration, radians.
        seed: seed of the random restart configurations.
    """

    def __init__(
        self,
        urdf_path: str | None = None,
        max_iterations: int = 200,
        residual_threshold: float = 1e-5,
        refinements: int = 10,
        restarts: int = 8,
        position_tolerance: float = 0.005,
        orientation_tolerance: float = math.radians(3.0),
        rest_pose: np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        import pybullet as p

        for name, v in (("max_iterations", max_iterations), ("restarts", restarts)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        if isinstance(refinements, bool) or not isinstance(refinements, int) or refinements < 0:
            raise ValueError(f"refinements: expected a non-negative integer, got {refinements!r}")
        for name, v in (
            ("residual_threshold", residual_threshold),
            ("position_tolerance", position_tolerance),
            ("orientation_tolerance", orientation_tolerance),
        ):
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: expected a positive number, got {v!r}")
        self._p = p
        self.max_iterations = int(max_iterations)
        self.residual_threshold = float(residual_threshold)
        self.refinements = int(refinements)
        self.restarts = int(restarts)
        self.position_tolerance = float(position_tolerance)
        self.orientation_tolerance = float(orientation_tolerance)
        self._rng = np.random.default_rng(seed)
        self._client = p.connect(p.DIRECT)
        try:
            self._robot = p.loadURDF(
                urdf_path or panda_urdf_path(), useFixedBase=True, physicsClientId=self._client
            )
            n = p.getNumJoints(self._robot, physicsClientId=self._client)
            infos = [p.getJointInfo(self._robot, j, physicsClientId=self._client) for j in range(n)]
            names = {info[12].decode(): j for j, info in enumerate(infos)}
            if "panda_hand" not in names:
                raise ValueError(f"urdf_path: no link named 'panda_hand' in {urdf_path or panda_urdf_path()}")
            self.hand_link = names["panda_hand"]
            self._movable = [j for j, info in enumerate(infos) if info[2] != p.JOINT_FIXED]
            self._arm = [j for j in self._movable if infos[j][1].decode().startswith("panda_joint")][:7]
            if len(self._arm) != 7:
                raise ValueError("urdf_path: expected the 7 revolute joints panda_joint1..7")
            self.lower = np.array([infos[j][8] for j in self._arm])
            self.upper = np.array([infos[j][9] for j in self._arm])
            self._fingers = [j for j in self._movable if j not in self._arm]
            self._flo = [infos[j][8] for j in self._fingers]
            self._fhi = [infos[j][9] for j in self._fingers]
        except Exception:
            p.disconnect(self._client)
            raise
        rest = PANDA_READY if rest_pose is None else np.asarray(rest_pose, dtype=np.float64)
        if rest.shape != (7,) or not np.isfinite(rest).all():
            raise ValueError(f"rest_pose: expected 7 finite joint angles, got shape {rest.shape}")
        self.rest_pose = rest
        for j, hi in zip(self._fingers, self._fhi, strict=True):
            p.resetJointState(self._robot, j, hi, physicsClientId=self._client)

    # -- lifecycle
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if getattr(self, "_client", None) is not None:
            try:
                self._p.disconnect(self._client)
            except Exception:  # already disconnected
                pass
            self._client = None

    def __enter__(self) -> PandaIK:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    # -- kinematics
    def _set(self, q: np.ndarray) -> None:
        for j, v in zip(self._arm, q, strict=True):
            self._p.resetJointState(self._robot, j, float(v), physicsClientId=self._client)

    def _hand_pose(self) -> tuple[np.ndarray, np.ndarray]:
        s = self._p.getLinkState(
            self._robot, self.hand_link, computeForwardKinematics=True, physicsClientId=self._client
        )
        return np.array(s[4]), np.array(s[5])

    def forward(self, joints: np.ndarray) -> np.ndarray:
        """(4, 4) gripper pose ``T_base_gripper`` (ACRONYM gripper frame) for (7,) joint angles in radians."""
        if self._client is None:
            raise RuntimeError("PandaIK: the PyBullet client is closed")
        q = np.asarray(joints, dtype=np.float64)
        if q.shape != (7,) or not np.isfinite(q).all():
            raise ValueError(f"joints: expected 7 finite joint angles, got shape {q.shape}")
        self._set(q)
        pos, quat = self._hand_pose()
        T_base_hand = np.eye(4)
        T_base_hand[:3, :3] = np.array(self._p.getMatrixFromQuaternion(quat.tolist())).reshape(3, 3)
        T_base_hand[:3, 3] = pos
        return T_base_hand @ np.linalg.inv(T_GRIPPER_HAND)

    def random_joints(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """(7,) joint angles uniformly inside the joint limits."""
        return (rng or self._rng).uniform(self.lower, self.upper)

    def within_limits(self, joints: np.ndarray, tol: float = 1e-6) -> bool:
        """True if every arm joint lies within its limits (radians)."""
        q = np.asarray(joints)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def _wrap(self, q: np.ndarray) -> np.ndarray:
        q = q.copy()
        for k in range(7):
            for shift in (-2 * math.pi, 2 * math.pi):
                inside = self.lower[k] <= q[k] <= self.upper[k]
                if not inside and self.lower[k] <= q[k] + shift <= self.upper[k]:
                    q[k] += shift
        return q

    def _ik(self, pos: list[float], quat: list[float], rest: np.ndarray | None) -> np.ndarray:
        p = self._p
        kwargs: dict = {}
        if rest is not None:
            n_f = len(self._fingers)
            kwargs = dict(
                lowerLimits=[*self.lower, *self._flo],
                upperLimits=[*self.upper, *self._fhi],
                jointRanges=[*(self.upper - self.lower), *(np.array(self._fhi) - self._flo)],
                restPoses=[*rest, *self._fhi[:n_f]],
            )
        sol = p.calculateInverseKinematics(
            self._robot,
            self.hand_link,
            pos,
            quat,
            maxNumIterations=self.max_iterations,
            residualThreshold=self.residual_threshold,
            physicsClientId=self._client,
            **kwargs,
        )
        # the solution lists the movable joints in index order: the 7 arm joints come first
        order = {j: i for i, j in enumerate(self._movable)}
        return np.array([sol[order[j]] for j in self._arm])

    def _errors(self, pos: np.ndarray, quat: np.ndarray) -> tuple[float, float]:
        pp, qq = self._hand_pose()
        return float(np.linalg.norm(pp - pos)), _quat_angle(qq, quat)

    def _descend(
        self, seed: np.ndarray, pos: np.ndarray, quat: np.ndarray, clamp: bool
    ) -> tuple[np.ndarray, float, float]:
        """One null-space IK call from ``seed``, then plain refinements; returns (q, pos err, orn err)."""
        pos_l, quat_l = pos.tolist(), quat.tolist()

        def fix(q: np.ndarray) -> np.ndarray:
            q = self._wrap(q)
            return np.clip(q, self.lower, self.upper) if clamp else q

        self._set(seed)
        q = fix(self._ik(pos_l, quat_l, rest=seed))
        self._set(q)
        pe, oe = self._errors(pos, quat)
        for _ in range(self.refinements):
            if pe < 1e-4 and oe < 1e-3:
                break
            q = fix(self._ik(pos_l, quat_l, rest=None))
            self._set(q)
            pe, oe = self._errors(pos, quat)
        return q, pe, oe

    def solve(self, T_base_gripper: np.ndarray, seed: np.ndarray | None = None) -> IKSolution:
        """Joint angles that put the gripper at ``T_base_gripper``.

        Args:
            T_base_gripper: (4, 4) gripper pose in the robot base frame (ACRONYM gripper frame).
            seed: optional (7,) joint angles tried first (e.g. the pre-grasp solution).

        Returns:
            :class:`IKSolution` ``(ok, joints, position_error, orientation_error)``: the first attempt
            within a tenth of the tolerances, else the most accurate acceptable one, else (``ok`` False)
            the attempt with the smallest error.
        """
        if self._client is None:
            raise RuntimeError("PandaIK: the PyBullet client is closed")
        T = check_rigid(T_base_gripper, "T_base_gripper")
        T_hand = T @ T_GRIPPER_HAND
        pos = T_hand[:3, 3]
        q_xyzw = np.asarray(matrix_to_quaternion(T_hand[:3, :3]), dtype=np.float64)
        seeds = []
        if seed is not None:
            s = np.asarray(seed, dtype=np.float64)
            if s.shape != (7,) or not np.isfinite(s).all():
                raise ValueError(f"seed: expected 7 finite joint angles, got shape {s.shape}")
            seeds.append(s)
        seeds.append(self.rest_pose)
        while len(seeds) < self.restarts + (seed is not None):
            seeds.append(self.random_joints())
        best: IKSolution | None = None
        for s in seeds:
            q, pe, oe = self._descend(s, pos, q_xyzw, clamp=False)
            if not self.within_limits(q) and pe < self.position_tolerance:
                # accurate but outside the limits: retry from the clipped solution, clipping every step
                q, pe, oe = self._descend(np.clip(q, self.lower, self.upper), pos, q_xyzw, clamp=True)
            ok = pe < self.position_tolerance and oe < self.orientation_tolerance and self.within_limits(q)
            cand = IKSolution(bool(ok), q, pe, oe)
            if ok and pe < 0.1 * self.position_tolerance and oe < 0.1 * self.orientation_tolerance:
                return cand  # converged: no need to try more seeds
            if best is None or (ok, -(pe + 0.1 * oe)) > (
                best.ok,
                -(best.position_error + 0.1 * best.orientation_error),
            ):
                best = cand
        assert best is not None
        return best


def pregrasp_poses(poses: np.ndarray, offset: float = 0.1) -> np.ndarray:
    """(M, 4, 4) poses moved back by ``offset`` metres along their own -z (against the approach)."""
    poses = check_poses(poses)
    out = poses.copy()
    out[:, :3, 3] -= offset * poses[:, :3, 2]
    return out
