"""Antipodal grasp candidates on a mesh for the Panda hand, collision-free at full opening.

Sampling, in the mesh frame (metres), vectorised over batches:

1. surface points ``p`` area-uniformly, with their outward face normals ``n_p``;
2. a closing direction ``d`` uniformly inside the friction cone of half-angle ``atan(friction)`` around
   the inward normal ``-n_p``;
3. the second contact ``q``: the first hit of the ray ``p + s d`` (``s > 0``); kept when the exit normal
   ``n_q`` is inside the cone too (``d . n_q >= cos(angle)``) and ``|q - p| <= max_width``;
4. ``approaches_per_pair`` approach directions ``a`` uniformly around the grasp axis ``d``; the pose is
   the one of :func:`pcfgrasp.geometry.grasp_poses` with contact 0 = ``p``, baseline ``d`` and width
   ``|q - p|``: ``R = [d, a x d, a]``, ``t = (p + q) / 2 - 0.1034 a`` (the finger-pad line through the
   contacts' midpoint, the hand centred on them);
5. rejection of poses where the hand at the open width (0.08 m) collides with the mesh
   (:class:`pcfgrasp.data.collision.GripperCollisionChecker`, exact FCL test).

Batches are drawn until ``n`` collision-free candidates exist (or ``max_rounds`` is reached).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from pcfgrasp.data.collision import GripperCollisionChecker
from pcfgrasp.data.contacts import first_hits
from pcfgrasp.geometry import MAX_OPENING
from pcfgrasp.gripper import PANDA, PandaGripper

__all__ = ["AntipodalConfig", "GraspCandidates", "sample_antipodal_grasps", "sample_surface"]


@dataclass(frozen=True)
class AntipodalConfig:
    """Parameters of the antipodal sampler.

    Attributes:
        friction: friction coefficient that sets the cone half-angle ``atan(friction)`` used both to draw
            the closing direction and to accept the second contact. 0.5 (26.6 degrees) is tighter than
            the physical coefficient 1.0 of the shake test, so that more candidates pass it.
        max_width: largest contact distance, metres (the hand opens 0.08 m).
        min_width: smallest contact distance, metres (rejects grazing self-hits).
        approaches_per_pair: approach directions drawn around each contact pair's axis.
        batch_size: surface points per round.
        max_rounds: give up after this many rounds.
        opening: hand opening for the collision test, metres.
        depth_jitter: if > 0, the pad line is moved along the approach by a uniform offset in
            ``[-depth_jitter, +depth_jitter]`` metres (0: exactly through the contacts' midpoint).
    """

    friction: float = 0.5
    max_width: float = MAX_OPENING
    min_width: float = 0.0005
    approaches_per_pair: int = 4
    batch_size: int = 2000
    max_rounds: int = 50
    opening: float = MAX_OPENING
    depth_jitter: float = 0.0

    def __post_init__(self) -> None:
        if not self.friction > 0:
            raise ValueError(f"friction: expected a positive coefficient, got {self.friction}")
        if not 0 < self.max_width <= MAX_OPENING + 1e-12:
            raise ValueError(f"max_width: expected a width in (0, {MAX_OPENING}], got {self.max_width}")
        if not 0 <= self.min_width < self.max_width:
            raise ValueError(f"min_width: expected 0 <= min_width < max_width, got {self.min_width}")
        for name in ("approaches_per_pair", "batch_size", "max_rounds"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if self.depth_jitter < 0:
            raise ValueError(f"depth_jitter: expected >= 0, got {self.depth_jitter}")


@dataclass
class GraspCandidates:
    """Collision-free antipodal grasp candidates in the mesh frame.

    Attributes:
        transforms: (N, 4, 4) gripper poses ``T_mesh_gripper``.
        contacts: (N, 2, 3) the sampled contact pair (row 0: the contact of the -x finger, ``p``;
            row 1: ``q``), metres.
        widths: (N,) ``|q - p|`` metres.
        n_sampled: surface points drawn.
        n_antipodal: contact pairs that passed the cone and width tests.
        n_poses: poses collision-checked.
        seconds: wall-clock time, s.
    """

    transforms: np.ndarray
    contacts: np.ndarray
    widths: np.ndarray
    n_sampled: int = 0
    n_antipodal: int = 0
    n_poses: int = 0
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.transforms)

    @property
    def candidates_per_second(self) -> float:
        """Collision-free candidates produced per second."""
        return len(self) / self.seconds if self.seconds > 0 else float("nan")


def sample_surface(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface points and their faces' outward normals.

    Args:
        mesh: triangle mesh.
        count: number of points.
        rng: NumPy Generator.

    Returns:
        ``(points (count, 3), normals (count, 3))`` in the mesh frame.
    """
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    if not area.sum() > 0:
        raise ValueError("mesh: has zero surface area")
    faces = rng.choice(len(area), size=int(count), p=area / area.sum())
    tri = np.asarray(mesh.triangles)[faces]
    u, v = rng.random((2, int(count)))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, np.asarray(mesh.face_normals)[faces]


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (N, 3) completing each unit ``axis`` (N, 3) to a right-handed frame."""
    helper = np.where(np.abs(axis[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(axis, e1)


def _cone_directions(axis: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Unit directions uniform (in solid angle) inside cones of ``half_angle`` around unit ``axis`` (N, 3)."""
    n = len(axis)
    cos_t = 1 - rng.random(n) * (1 - math.cos(half_angle))
    sin_t = np.sqrt(np.maximum(0.0, 1 - cos_t**2))
    phi = rng.random(n) * 2 * math.pi
    e1, e2 = _orthonormal_basis(axis)
    return cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def sample_antipodal_grasps(
    mesh: trimesh.Trimesh,
    n: int = 2000,
    config: AntipodalConfig | None = None,
    rng: np.random.Generator | int | None = None,
    checker: GripperCollisionChecker | None = None,
    gripper: PandaGripper = PANDA,
    accept: Callable[[np.ndarray], np.ndarray] | None = None,
) -> GraspCandidates:
    """Collision-free antipodal Panda grasp candidates on a mesh (see the module docstring).

    Args:
        mesh: the object, metres (watertight is best: rays then exit where the object ends).
        n: number of candidates wanted; the result has ``min(n, found)`` of them.
        config: sampler parameters.
        rng: a NumPy Generator or seed (deterministic for a given seed).
        checker: a prebuilt collision checker for ``mesh`` at ``config.opening`` (built if ``None``).
        gripper: the gripper model.
        accept: an extra test, ``accept(poses (M, 4, 4)) -> (M,) bool`` (True = keep), applied before the
            collision test (e.g. "the hand stays above the table"; cheap tests save FCL queries).

    Returns:
        :class:`GraspCandidates`.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
    if int(n) < 1:
        raise ValueError(f"n: expected >= 1, got {n}")
    cfg = config or AntipodalConfig()
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    t0 = time.perf_counter()
    checker = checker or GripperCollisionChecker(mesh, cfg.opening, gripper)
    half = math.atan(cfg.friction)
    cos_half = math.cos(half)
    eps = 1e-6 * max(1.0, float(np.linalg.norm(mesh.extents)))
    out_t: list[np.ndarray] = []
    out_c: list[np.ndarray] = []
    out_w: list[np.ndarray] = []
    found = n_sampled = n_pairs = n_poses = 0
    k = int(cfg.approaches_per_pair)
    for _ in range(int(cfg.max_rounds)):
        p, n_p = sample_surface(mesh, cfg.batch_size, gen)
        n_sampled += len(p)
        d = _cone_directions(-n_p, half, gen)
        hit, q, face = first_hits(mesh, p + eps * d, d)
        q_n = np.zeros_like(q)
        q_n[hit] = np.asarray(mesh.face_normals)[face[hit]]
        width = np.linalg.norm(np.nan_to_num(q - p), axis=1)
        exit_ok = np.einsum("ij,ij->i", d, q_n) >= cos_half  # second contact inside its friction cone
        ok = hit & (width >= cfg.min_width) & (width <= cfg.max_width) & exit_ok
        if not ok.any():
            continue
        p, q, d, width = p[ok], q[ok], d[ok], width[ok]
        n_pairs += len(p)
        # k approach directions around each axis d.
        e1, e2 = _orthonormal_basis(d)
        ang = gen.random((len(p), k)) * 2 * math.pi
        a = np.cos(ang)[..., None] * e1[:, None] + np.sin(ang)[..., None] * e2[:, None]  # (M, k, 3)
        dd = np.broadcast_to(d[:, None], a.shape)
        rot = np.stack([dd, np.cross(a, dd), a], axis=-1)  # columns b, a x b, a
        depth = gripper.gripper_depth
        if cfg.depth_jitter > 0:
            depth = depth + gen.uniform(-cfg.depth_jitter, cfg.depth_jitter, size=(len(p), k, 1))
        centre = ((p + q) / 2)[:, None]
        poses = np.zeros((len(p), k, 4, 4))
        poses[..., :3, :3] = rot
        poses[..., :3, 3] = centre - depth * a
        poses[..., 3, 3] = 1.0
        poses = poses.reshape(-1, 4, 4)
        n_poses += len(poses)
        free = np.ones(len(poses), dtype=bool) if accept is None else np.asarray(accept(poses), dtype=bool)
        if free.any():
            free[free] = ~checker.in_collision(poses[free])
        if free.any():
            pair = np.repeat(np.arange(len(p)), k)[free]
            out_t.append(poses[free])
            out_c.append(np.stack([p[pair], q[pair]], axis=1))
            out_w.append(width[pair])
            found += int(free.sum())
        if found >= n:
            break
    if found:
        transforms = np.concatenate(out_t)[:n]
        contacts = np.concatenate(out_c)[:n]
        widths = np.concatenate(out_w)[:n]
    else:
        transforms, contacts, widths = np.zeros((0, 4, 4)), np.zeros((0, 2, 3)), np.zeros(0)
    return GraspCandidates(
        transforms=transforms,
        contacts=contacts,
        widths=widths,
        n_sampled=n_sampled,
        n_antipodal=n_pairs,
        n_poses=n_poses,
        seconds=time.perf_counter() - t0,
    )
