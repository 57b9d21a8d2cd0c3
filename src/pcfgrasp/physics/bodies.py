"""Rigid bodies for PyBullet built from trimesh meshes (shared by the shake test and the robot cell).

PyBullet reports a multibody base's pose as the pose of its *inertial* frame. :func:`rigid_body` therefore
builds the collision geometry in the mesh's principal-axes frame B (origin at the centre of mass, axes the
principal axes of inertia), so that the pose PyBullet reports is ``T_world_B``; the mesh's own frame M
follows as ``T_world_M = T_world_B @ RigidBody.T_body_mesh``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pybullet
import trimesh

from pcfgrasp.geometry import matrix_to_quaternion, quaternion_to_matrix
from pcfgrasp.physics.shapes import surface_patches

__all__ = ["RigidBody", "collision_parts", "compound_shape", "rigid_body"]

#: Meshes with more faces are decimated (quadric, fast-simplification) before the plates are built (why:
#: ``docs/measurements.md``, section "Collision plates").
MAX_COLLISION_FACES = 12_000
_DECIMATE_TO = 8_000
_PARTS_CACHE: OrderedDict[str, list[trimesh.Trimesh]] = OrderedDict()
_PARTS_CACHE_SIZE = 16


def compound_shape(client, parts: list[trimesh.Trimesh]) -> int:
    """A PyBullet collision shape made of convex parts (one convex hull per part).

    Args:
        client: PyBullet client (``bullet_client.BulletClient``).
        parts: convex meshes in the body frame, metres.

    Returns:
        The collision shape id.
    """
    if not parts:
        raise ValueError("parts: expected at least one convex part")
    if len(parts) == 1:
        vertices = np.asarray(parts[0].vertices).tolist()
        return client.createCollisionShape(pybullet.GEOM_MESH, vertices=vertices)
    # createCollisionShapeArray has no vertex input: write the hulls to one OBJ (one object per hull),
    # which PyBullet turns into a compound of convex hulls.
    tmp = tempfile.mkdtemp(prefix="pcfgrasp_obj_")
    path = os.path.join(tmp, "parts.obj")
    try:
        lines = []
        offset = 1
        for i, p in enumerate(parts):
            lines.append(f"o part{i}")
            lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(p.vertices))
            lines.extend(f"f {a + offset} {b + offset} {d + offset}" for a, b, d in np.asarray(p.faces))
            offset += len(p.vertices)
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        return client.createCollisionShape(pybullet.GEOM_MESH, fileName=path)
    finally:
        if os.path.exists(path):
            os.unlink(path)
        os.rmdir(tmp)


def collision_parts(
    mesh: trimesh.Trimesh,
    collision: str = "patches",
    patch_args: tuple[float, float, float] = (0.0005, 0.6, 0.0015),
) -> list[trimesh.Trimesh]:
    """Convex collision parts of a mesh (cached per process by the mesh's bytes: trials rebuild worlds).

    Meshes with more than :data:`MAX_COLLISION_FACES` faces are first decimated to about 8000 faces
    (quadric decimation); the decimated mesh is used only when its surface stays within 3 mm of the
    original (checked on 2000 samples), else the full mesh is used.

    Args:
        mesh: the mesh in the body frame, metres.
        collision: ``"patches"`` or ``"hull"`` (see :func:`rigid_body`).
        patch_args: ``(flatness, max_angle, thickness)`` of
            :func:`~pcfgrasp.physics.shapes.surface_patches`.

    Returns:
        The convex parts (trimesh meshes, body frame).
    """
    if collision == "hull":
        return [mesh.convex_hull]
    h = hashlib.sha1(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(repr(patch_args).encode())
    key = h.hexdigest()
    if key in _PARTS_CACHE:
        _PARTS_CACHE.move_to_end(key)
        return _PARTS_CACHE[key]
    source = mesh
    if len(mesh.faces) > MAX_COLLISION_FACES:
        try:
            small = mesh.simplify_quadric_decimation(face_count=_DECIMATE_TO)
            pts, _ = trimesh.sample.sample_surface(mesh, 2000, seed=0)
            _, dist, _ = trimesh.proximity.closest_point(small, pts)
            if len(small.faces) and float(np.max(dist)) < 0.003:
                source = small
        except (ImportError, ValueError):  # fast-simplification missing or failed: keep the full mesh
            pass
    parts = surface_patches(source, *patch_args)
    _PARTS_CACHE[key] = parts
    while len(_PARTS_CACHE) > _PARTS_CACHE_SIZE:
        _PARTS_CACHE.popitem(last=False)
    return parts


@dataclass
class RigidBody:
    """A dynamic PyBullet body made from a mesh.

    Attributes:
        body: PyBullet body id.
        mesh: the mesh in its own frame M (metres), as given.
        T_body_mesh: (4, 4) mesh frame M in the body (principal-axes) frame B.
        mass: kg.
        n_parts: convex collision parts.
    """

    body: int
    mesh: trimesh.Trimesh
    T_body_mesh: np.ndarray
    mass: float
    n_parts: int

    def mesh_pose(self, client) -> np.ndarray:
        """(4, 4) current ``T_world_M`` of the mesh frame."""
        pos, quat = client.getBasePositionAndOrientation(self.body)
        T = np.eye(4)
        T[:3, :3] = np.asarray(quaternion_to_matrix(np.asarray(quat, dtype=np.float64)))
        T[:3, 3] = pos
        return T @ self.T_body_mesh

    def world_mesh(self, client) -> trimesh.Trimesh:
        """The mesh at its current pose in the world frame."""
        T = self.mesh_pose(client)
        v = np.asarray(self.mesh.vertices) @ T[:3, :3].T + T[:3, 3]
        return trimesh.Trimesh(v, self.mesh.faces, process=False)

    def set_mesh_pose(self, client, T_world_mesh: np.ndarray) -> None:
        """Teleport the body so that its mesh frame is at ``T_world_mesh`` (4, 4), at rest."""
        T = np.asarray(T_world_mesh, dtype=np.float64) @ np.linalg.inv(self.T_body_mesh)
        client.resetBasePositionAndOrientation(
            self.body, T[:3, 3].tolist(), np.asarray(matrix_to_quaternion(T[:3, :3])).tolist()
        )
        client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])


def rigid_body(
    client,
    mesh: trimesh.Trimesh,
    density: float = 150.0,
    mass: float | None = None,
    friction: float = 1.0,
    spinning_friction: float = 0.001,
    collision: str = "patches",
    patch_args: tuple[float, float, float] = (0.0005, 0.6, 0.0015),
) -> RigidBody:
    """Create a dynamic body from a mesh (mass properties from the mesh, or its hull if not watertight).

    Args:
        client: PyBullet client.
        mesh: the object, metres, in its own frame M.
        density: kg/m^3, used when ``mass`` is None.
        mass: kg (overrides ``density``).
        friction: Coulomb friction coefficient.
        spinning_friction: torsional friction, m.
        collision: ``"patches"`` (thin convex plates along the surface, keeps cavities and thin walls;
            :func:`pcfgrasp.physics.shapes.surface_patches`) or ``"hull"`` (one convex hull).
        patch_args: ``(flatness, max_angle, thickness)`` of the plates.

    Returns:
        A :class:`RigidBody`.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("mesh: expected a non-empty trimesh.Trimesh")
    if collision not in ("patches", "hull"):
        raise ValueError(f"collision: expected 'patches' or 'hull', got {collision!r}")
    solid = mesh if mesh.is_volume else mesh.convex_hull
    com = np.asarray(solid.center_mass, dtype=np.float64)
    if mass is None:
        if not density > 0:
            raise ValueError(f"density: expected a positive density, got {density}")
        mass = float(density * solid.volume)
    elif not mass > 0:
        raise ValueError(f"mass: expected a positive mass in kg, got {mass}")
    inertia = np.asarray(solid.moment_inertia, dtype=np.float64) * (mass / max(solid.volume, 1e-12))
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1
    local_v = (np.asarray(mesh.vertices) - com) @ axes
    local = trimesh.Trimesh(vertices=local_v, faces=mesh.faces, process=False)
    local.merge_vertices()
    parts = collision_parts(local, collision, patch_args)
    shape = compound_shape(client, parts)
    body = client.createMultiBody(baseMass=float(mass), baseCollisionShapeIndex=shape)
    client.changeDynamics(
        body,
        -1,
        lateralFriction=float(friction),
        spinningFriction=float(spinning_friction),
        rollingFriction=0.0,
        localInertiaDiagonal=np.maximum(moments, 1e-12).tolist(),
    )
    T_body_mesh = np.eye(4)
    T_body_mesh[:3, :3] = axes.T
    T_body_mesh[:3, 3] = -axes.T @ com
    return RigidBody(body, mesh, T_body_mesh, float(mass), len(parts))
