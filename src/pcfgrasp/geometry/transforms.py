"""Rigid transforms as 4x4 homogeneous matrices and unit quaternions in (x, y, z, w) order.

Conventions: a transform ``T_ab`` maps coordinates in frame ``b`` to frame ``a``: ``p_a = T_ab @ p_b``.
Quaternions are Hamilton, scalar last (x, y, z, w), the order of ROS, PyBullet and SciPy.
Every function is batched over leading dimensions and accepts NumPy arrays or torch tensors.
"""

from __future__ import annotations

import numpy as np
import torch

from pcfgrasp.geometry._backend import (
    Array,
    as_array,
    check_last_dims,
    eye4,
    is_torch,
    norm,
    stack,
    swap_last,
)


def make_transform(rotation: Array, translation: Array) -> Array:
    """Build homogeneous transforms from rotations and translations.

    Args:
        rotation: (..., 3, 3) rotation matrices.
        translation: (..., 3) translations in metres; leading dims must match ``rotation``'s.

    Returns:
        (..., 4, 4) transforms with ``T[..., :3, :3] = rotation`` and ``T[..., :3, 3] = translation``.
    """
    rotation = as_array(rotation, "rotation")
    translation = as_array(translation, "translation", like=rotation)
    check_last_dims(rotation, (3, 3), "rotation")
    check_last_dims(translation, (3,), "translation")
    if tuple(rotation.shape[:-2]) != tuple(translation.shape[:-1]):
        raise ValueError(
            f"translation: leading shape {tuple(translation.shape[:-1])} does not match rotation's "
            f"{tuple(rotation.shape[:-2])}"
        )
    out = eye4(tuple(rotation.shape[:-2]), rotation)
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    return out


def compose(*transforms: Array) -> Array:
    """Chain transforms left to right: ``compose(T_ab, T_bc) = T_ab @ T_bc = T_ac``.

    Args:
        *transforms: one or more (..., 4, 4) arrays with broadcastable leading dims.

    Returns:
        (..., 4, 4) product.
    """
    if not transforms:
        raise ValueError("transforms: expected at least one (..., 4, 4) transform")
    out = as_array(transforms[0], "transforms[0]")
    check_last_dims(out, (4, 4), "transforms[0]")
    for i, t in enumerate(transforms[1:], start=1):
        t = as_array(t, f"transforms[{i}]", like=out)
        check_last_dims(t, (4, 4), f"transforms[{i}]")
        out = out @ t
    return out


def invert(transform: Array) -> Array:
    """Invert rigid transforms exactly (``[R t] -> [R^T, -R^T t]``), not by a general matrix inverse.

    Args:
        transform: (..., 4, 4) rigid transforms.

    Returns:
        (..., 4, 4) inverses.
    """
    transform = as_array(transform, "transform")
    check_last_dims(transform, (4, 4), "transform")
    rt = swap_last(transform[..., :3, :3])
    t = transform[..., :3, 3:4]
    return make_transform(rt, -(rt @ t)[..., 0])


def transform_points(transform: Array, points: Array) -> Array:
    """Apply transforms to points: ``p' = R p + t``.

    Args:
        transform: (..., 4, 4) transforms; leading dims broadcast against ``points``' leading dims
            without the point axis, e.g. a (4, 4) transform with (N, 3) points or (B, 4, 4) with (B, N, 3).
        points: (..., N, 3) points.

    Returns:
        (..., N, 3) transformed points.
    """
    transform = as_array(transform, "transform")
    points = as_array(points, "points", like=transform)
    check_last_dims(transform, (4, 4), "transform")
    check_last_dims(points, (3,), "points")
    r = transform[..., :3, :3]
    t = transform[..., None, :3, 3]
    if is_torch(points):
        return points @ swap_last(r) + t
    # einsum: NumPy's matmul with a 3-wide inner dimension skips BLAS (why: docs/measurements.md, section
    # "Rigid transforms").
    return np.einsum("...ij,...nj->...ni", r, points) + t


def transform_vectors(transform: Array, vectors: Array) -> Array:
    """Rotate direction vectors by the rotation part of transforms (no translation).

    Args:
        transform: (..., 4, 4) transforms (or (..., 3, 3) rotations).
        vectors: (..., N, 3) directions.

    Returns:
        (..., N, 3) rotated directions.
    """
    transform = as_array(transform, "transform")
    vectors = as_array(vectors, "vectors", like=transform)
    if tuple(transform.shape[-2:]) not in ((4, 4), (3, 3)):
        raise ValueError(
            f"transform: expected shape (..., 4, 4) or (..., 3, 3), got {tuple(transform.shape)}"
        )
    check_last_dims(vectors, (3,), "vectors")
    r = transform[..., :3, :3]
    if is_torch(vectors):
        return vectors @ swap_last(r)
    return np.einsum("...ij,...nj->...ni", r, vectors)


def quaternion_to_matrix(quaternion: Array) -> Array:
    """Rotation matrices from quaternions in (x, y, z, w) order.

    Args:
        quaternion: (..., 4) quaternions, normalised here (must be non-zero).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    q = as_array(quaternion, "quaternion")
    check_last_dims(q, (4,), "quaternion")
    n = norm(q)
    if (n <= 1e-12).any():
        raise ValueError("quaternion: expected non-zero quaternions")
    q = q / n
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ]
    return stack(rows, -2)


def matrix_to_quaternion(matrix: Array) -> Array:
    """Quaternions in (x, y, z, w) order, with w >= 0, from rotation matrices (or 4x4 transforms).

    Shepperd's method: of the four algebraically equivalent formulas, each item uses the one whose
    pivot (1 + trace, or 1 + 2 R_ii - trace) is largest, which keeps it accurate near 180 degrees.

    Args:
        matrix: (..., 3, 3) rotations or (..., 4, 4) transforms.

    Returns:
        (..., 4) unit quaternions, sign chosen so that w >= 0.
    """
    m = as_array(matrix, "matrix")
    if tuple(m.shape[-2:]) not in ((3, 3), (4, 4)):
        raise ValueError(f"matrix: expected shape (..., 3, 3) or (..., 4, 4), got {tuple(m.shape)}")
    r = m[..., :3, :3]
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    t0 = 1 + m00 + m11 + m22
    t1 = 1 + m00 - m11 - m22
    t2 = 1 - m00 + m11 - m22
    t3 = 1 - m00 - m11 + m22
    # Each candidate is the quaternion times 4 * (its pivot component).
    cands = stack(
        [
            stack([m21 - m12, m02 - m20, m10 - m01, t0], -1),
            stack([t1, m01 + m10, m02 + m20, m21 - m12], -1),
            stack([m01 + m10, t2, m12 + m21, m02 - m20], -1),
            stack([m02 + m20, m12 + m21, t3, m10 - m01], -1),
        ],
        -2,
    )  # (..., 4 candidates, 4)
    pivots = stack([t0, t1, t2, t3], -1)
    if is_torch(m):
        best = pivots.argmax(dim=-1)
        q = torch.take_along_dim(cands, best[..., None, None].expand(*best.shape, 1, 4), dim=-2)[..., 0, :]
        q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
        return torch.where(q[..., 3:4] < 0, -q, q)
    best = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def random_rotation(n: int | None = None, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """Uniformly random rotation matrices (normalised Gaussian quaternions).

    Args:
        n: number of rotations; ``None`` returns a single (3, 3) matrix.
        rng: a NumPy Generator or seed.

    Returns:
        (3, 3) or (n, 3, 3) float64 rotation matrices.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    q = gen.normal(size=(1 if n is None else int(n), 4))
    r = quaternion_to_matrix(q)
    return r[0] if n is None else r
