# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Fixed rotation sets and the rotations that relate poses of one object.

* :func:`super_fibonacci_rotations`: a deterministic near-uniform sample of SO(3) from
  the closed formula of Alexa, "Super-Fibonacci Spirals" (CVPR 2022).
* :func:`covering_radius`: the largest angle from any rotation to its nearest member of a
  set (estimated over probe rotations), the quantity that bounds how far a coarse search
  has to converge from.
* :func:`principal_axes` and :func:`half_turns`: the model's principal axes and the three
  half turns about them (the turns that a box's depth image cannot tell apart, and the
  symmetry equivalents of objects scored with ADD-S).
* :func:`align_principal_axes`: the rotations that map a model's principal axes onto a
  segment's (four sign choices with determinant +1).
"""

import numpy as np

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, quaternion_to_matrix

_PHI = np.sqrt(2.0)
_PSI = 1.533751168755204288118041  # the root of psi^4 = psi + 4 (Alexa 2022)


def super_fibonacci_rotations(count):
    """Return ``count`` near-uniformly spread rotations (super-Fibonacci spiral).

    Args:
        count: int >= 1.

    Returns:
        (count, 3, 3) float64 rotation matrices, the same for the same ``count``.

    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f'count must be an int >= 1, got {count!r}')
    s = np.arange(count, dtype=np.float64) + 0.5  # (count,)
    r, big_r = np.sqrt(s / count), np.sqrt(1.0 - s / count)
    alpha, beta = 2.0 * np.pi * s / _PHI, 2.0 * np.pi * s / _PSI
    q = np.stack([r * np.sin(alpha), r * np.cos(alpha), big_r * np.sin(beta),
                  big_r * np.cos(beta)], axis=1)  # (count, 4) unit quaternions
    return quaternion_to_matrix(q)


def covering_radius(rotations, probes):
    """Largest angle from a probe rotation to its nearest rotation of the set.

    Args:
        rotations: (K, 3, 3) float rotation matrices, the set.
        probes: (P, 3, 3) float rotation matrices (e.g. many uniform random ones); the
            result is a lower bound of the true covering radius that tightens with P.

    Returns:
        float, radians, in [0, pi].

    """
    rotations = np.asarray(rotations, dtype=np.float64)
    probes = np.asarray(probes, dtype=np.float64)
    for name, arr in (('rotations', rotations), ('probes', probes)):
        if arr.ndim != 3 or arr.shape[1:] != (3, 3) or len(arr) == 0:
            raise ValueError(f'{name} must have shape (K, 3, 3) with K > 0, got {arr.shape}')
    nearest = np.full(len(probes), np.pi)
    for start in range(0, len(probes), 4096):  # bounded (chunk, K) memory
        tr = np.einsum('pij,kij->pk', probes[start:start + 4096], rotations)  # (p, K)
        cos = np.clip((tr.max(axis=1) - 1.0) / 2.0, -1.0, 1.0)  # (p,)
        nearest[start:start + 4096] = np.arccos(cos)
    return float(nearest.max())


def principal_axes(points):
    """Principal axes of a point set, largest spread first, as a proper rotation.

    Args:
        points: (N, 3) float, metres, N >= 3.

    Returns:
        (centroid (3,) float64 metres, axes (3, 3) float64 with the axes as columns and
        determinant +1).

    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
        raise ValueError(f'points must have shape (N, 3) with N >= 3, got {pts.shape}')
    centroid = pts.mean(axis=0)  # (3,)
    _w, vecs = np.linalg.eigh(np.cov((pts - centroid).T))  # ascending eigenvalues
    axes = vecs[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return centroid, axes


def half_turns(axes):
    """Half turns about three axes.

    Args:
        axes: (3, 3) float, the axes as columns (e.g. from :func:`principal_axes`).

    Returns:
        (3, 3, 3) float64 rotation matrices, one half turn (pi) per axis.

    """
    axes = np.asarray(axes, dtype=np.float64)
    if axes.shape != (3, 3):
        raise ValueError(f'axes must have shape (3, 3), got {axes.shape}')
    return axis_angle_to_matrix(np.pi * (axes / np.linalg.norm(axes, axis=0)).T)


def align_principal_axes(model_axes, segment_axes):
    """Rotations taking the model's principal axes onto the segment's.

    Args:
        model_axes: (3, 3) float, object frame, axes as columns, determinant +1.
        segment_axes: (3, 3) float, camera frame, axes as columns, determinant +1.

    Returns:
        (4, 3, 3) float64 rotations ``R`` with ``R @ model_axes[:, k] = +-segment_axes[:, k]``
        (the four sign choices of determinant +1).

    """
    model_axes = np.asarray(model_axes, dtype=np.float64)
    segment_axes = np.asarray(segment_axes, dtype=np.float64)
    if model_axes.shape != (3, 3) or segment_axes.shape != (3, 3):
        raise ValueError('model_axes and segment_axes must have shape (3, 3), got '
                         f'{model_axes.shape} and {segment_axes.shape}')
    signs = np.array([[1, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1]], dtype=np.float64)
    return np.einsum('ij,kj,lj->kil', segment_axes, signs, model_axes)  # (4, 3, 3)
