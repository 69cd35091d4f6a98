# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Rotation conversions (axis-angle, matrix, quaternion) in numpy and batched torch.

Quaternions are ``(x, y, z, w)`` as in ROS geometry_msgs. Rotation matrices act on column
vectors: ``x_cam = R @ x_obj + t``.
"""

import numpy as np
import torch

_EPS = 1e-8


def _check_last(arr, size, name):
    if arr.ndim < 1 or arr.shape[-1] != size:
        raise ValueError(f'{name} must have shape (..., {size}), got {tuple(arr.shape)}')


def _check_mat(arr, name='R'):
    if arr.ndim < 2 or tuple(arr.shape[-2:]) != (3, 3):
        raise ValueError(f'{name} must have shape (..., 3, 3), got {tuple(arr.shape)}')


def axis_angle_to_matrix(rotvec):
    """Convert rotation vectors to rotation matrices (Rodrigues).

    Args:
        rotvec: (..., 3) float array or tensor, radians (axis times angle).

    Returns:
        (..., 3, 3) rotation matrices, same type and dtype as the input.

    """
    if isinstance(rotvec, torch.Tensor):
        return _axis_angle_to_matrix_torch(rotvec)
    rotvec = np.asarray(rotvec)
    if not np.issubdtype(rotvec.dtype, np.floating):
        rotvec = rotvec.astype(np.float64)
    _check_last(rotvec, 3, 'rotvec')
    theta = np.linalg.norm(rotvec, axis=-1, keepdims=True)  # (..., 1)
    axis = rotvec / np.maximum(theta, _EPS)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(
        rotvec.shape[:-1] + (3, 3))
    s = np.sin(theta)[..., None]
    c = np.cos(theta)[..., None]
    eye = np.broadcast_to(np.eye(3, dtype=rotvec.dtype), k.shape)
    return (eye + s * k + (1.0 - c) * (k @ k)).astype(rotvec.dtype)


def _axis_angle_to_matrix_torch(rotvec):
    _check_last(rotvec, 3, 'rotvec')
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)  # (..., 1)
    theta = torch.sqrt(theta2 + 1e-12)
    x, y, z = rotvec.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(
        rotvec.shape[:-1] + (3, 3))
    small = theta < 1e-4
    # sin(t)/t and (1-cos t)/t^2 with Taylor series near zero for finite gradients.
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)[..., None]
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(
        1e-12))[..., None]
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def matrix_to_axis_angle(R):
    """Convert rotation matrices to rotation vectors.

    Args:
        R: (..., 3, 3) rotation matrices (numpy array).

    Returns:
        (..., 3) rotation vectors, radians, angle in [0, pi].

    """
    R = np.asarray(R)
    _check_mat(R)
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def matrix_to_quaternion(R):
    """Convert rotation matrices to unit quaternions ``(x, y, z, w)`` with ``w >= 0``.

    Args:
        R: (..., 3, 3) rotation matrices (numpy array).

    Returns:
        (..., 4) unit quaternions.

    """
    R = np.asarray(R, dtype=np.result_type(np.asarray(R).dtype, np.float32))
    _check_mat(R)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)  # (B,)
    # Four candidate solutions, pick the numerically best per matrix (Shepperd).
    cand = np.stack([
        np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0],
                  m[:, 1, 0] - m[:, 0, 1], 1.0 + tr], -1),
        np.stack([1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], m[:, 0, 1] + m[:, 1, 0],
                  m[:, 0, 2] + m[:, 2, 0], m[:, 2, 1] - m[:, 1, 2]], -1),
        np.stack([m[:, 0, 1] + m[:, 1, 0], 1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
                  m[:, 1, 2] + m[:, 2, 1], m[:, 0, 2] - m[:, 2, 0]], -1),
        np.stack([m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1],
                  1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2], m[:, 1, 0] - m[:, 0, 1]], -1),
    ], axis=1)  # (B, 4, 4)
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], -1)  # (B, 4)
    best = np.argmax(diag, axis=1)
    q = cand[np.arange(len(m)), best]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,)).astype(R.dtype)


def quaternion_to_matrix(q):
    """Convert quaternions ``(x, y, z, w)`` (normalised here) to rotation matrices.

    Args:
        q: (..., 4) quaternions (numpy array), non-zero norm.

    Returns:
        (..., 3, 3) rotation matrices.

    """
    q = np.asarray(q)
    if not np.issubdtype(q.dtype, np.floating):
        q = q.astype(np.float64)
    _check_last(q, 4, 'q')
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < _EPS) or not np.all(np.isfinite(norm)):
        raise ValueError('q must be finite with non-zero norm')
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3)).astype(q.dtype)


def quaternion_to_axis_angle(q):
    """Convert quaternions ``(x, y, z, w)`` to rotation vectors.

    Args:
        q: (..., 4) quaternions (numpy array).

    Returns:
        (..., 3) rotation vectors, radians, angle in [0, pi].

    """
    q = np.asarray(q)
    _check_last(q, 4, 'q')
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)  # (..., 1)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    scale = np.where(s > _EPS, angle / np.maximum(s, _EPS), 2.0)
    return (q[..., :3] * scale).astype(q.dtype)


def axis_angle_to_quaternion(rotvec):
    """Convert rotation vectors (..., 3, radians) to quaternions (..., 4) ``(x, y, z, w)``."""
    rotvec = np.asarray(rotvec)
    _check_last(rotvec, 3, 'rotvec')
    theta = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * theta
    scale = np.where(theta > _EPS, np.sin(half) / np.maximum(theta, _EPS), 0.5)
    return np.concatenate([rotvec * scale, np.cos(half)], axis=-1).astype(
        np.result_type(rotvec.dtype, np.float32))


def random_rotations(count, rng):
    """Draw rotation matrices uniformly from SO(3).

    Args:
        count: number of rotations.
        rng: numpy.random.Generator.

    Returns:
        (count, 3, 3) float64 rotation matrices.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    q = rng.normal(size=(int(count), 4))
    return quaternion_to_matrix(q)


def geodesic_angle(R_a, R_b):
    """Angle of ``R_a R_b^T``, radians, in [0, pi].

    Args:
        R_a: (..., 3, 3) rotation matrices, numpy array or tensor.
        R_b: (..., 3, 3) rotation matrices, same type as ``R_a``.

    Returns:
        (...,) angles, radians.

    """
    if isinstance(R_a, torch.Tensor):
        tr = (R_a * R_b).sum((-1, -2))  # trace(R_a R_b^T), (...,)
        return torch.arccos(((tr - 1.0) / 2.0).clamp(-1.0, 1.0))
    R_a = np.asarray(R_a)
    R_b = np.asarray(R_b)
    _check_mat(R_a, 'R_a')
    _check_mat(R_b, 'R_b')
    tr = np.einsum('...ij,...ij->...', R_a, R_b)  # (...,)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
