# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The 6x6 covariance of a pose, from the final ICP's fit and the class's symmetry.

Order and units are those of ``geometry_msgs/PoseWithCovariance``: (x, y, z, rotation about
x, y, z), translation in m^2, rotation in rad^2, all axes the camera's. The error model is a
small perturbation applied on the left in the camera frame::

    R_true = Exp(w) R,    t_true = t + v,    error = (v, w)

so ``w`` turns the object about its own origin with the camera's axes, and ``v`` moves that
origin. The covariance is the sum of three terms:

1. **The fit** (point-to-point Gauss-Newton): every observed point is paired with its
   nearest model point within ``radius`` (as ``geometry.icp.refine_pose`` pairs them); with
   ``p_i = R m_i`` the Jacobian of the posed model point is ``J_i = [I, -[p_i]x]`` and the
   covariance is ``sigma^2 inv(J^T J)``, ``sigma^2`` the residual variance
   (``sum |r_i|^2 / (3K - 6)``, at least ``min_residual_std^2``). Residuals of a depth
   segment are strongly correlated (one surface, one sensor), so this is far too small on
   its own: it is multiplied by the calibrated ``CovarianceConfig.scale``. Directions the
   pairs do not constrain (rank deficiency: a plane, a line, a sphere) are capped rather
   than inverted: in the size-normalised parameters (rotation times the object's RMS
   radius ``L``) no variance exceeds ``(L pi / sqrt(3))^2``, i.e. a rotation's never exceeds
   that of a uniform angle and a translation's that of the object's size.
2. **Floors**: ``min_translation_std`` and ``min_rotation_std`` per axis (errors that no
   fit residual shows: a start in the wrong basin, the depth's own bias).
3. **Symmetry**: a continuous symmetry axis (a can's turn about its axis is unknown) gets
   the variance of a uniform angle, ``pi^2 / 3`` rad^2, about the axis in the camera frame
   (the fit's information along that turn is removed first), with the translation that
   the turn causes when the axis misses the object origin. Discrete symmetries and
   ``alternatives`` (poses the verification cannot separate) are the components of an
   equal-weight mixture about the estimate: each adds ``delta delta^T / K`` with ``delta``
   its pose offset ``(t_k - t, log(R_k R^T))`` and K the number of candidates (the estimate
   included).
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

UNIFORM_ANGLE_VARIANCE = np.pi ** 2 / 3
"""Variance of an angle uniform on [-pi, pi): (pi / sqrt(3))^2 rad^2."""

TURN_SAMPLES = 72
"""Angles (uniform grid over a full turn) that the continuous-symmetry term averages over."""


@dataclass(frozen=True)
class CovarianceConfig:
    """Covariance knobs (defaults calibrated with ``benchmarks/covariance.py``).

    ``scale`` was fitted (95 % of translation errors inside the 95 % region, with the floors
    below) on a rendered set (seed 21, 220 estimates): 1.22e4, i.e. the fit's standard
    deviations times about 110; see the README for the share on another seed.

    Attributes:
        scale: factor on the Gauss-Newton covariance (> 0; correlated residuals).
        min_translation_std: per-axis floor of the translation standard deviation, metres.
        min_rotation_std: per-axis floor of the rotation standard deviation, radians.
        min_residual_std: floor of the residual standard deviation, metres (a perfect
            fit on noise-free depth still has an uncertainty).
        min_pairs: fewer correspondences than this give the unconstrained covariance.
        unconstrained_translation_std: translation standard deviation, metres, of a fit
            with too few pairs (its rotation gets ``UNIFORM_ANGLE_VARIANCE``).

    """

    scale: float = 12000.0
    min_translation_std: float = 0.001
    min_rotation_std: float = 0.05
    min_residual_std: float = 0.0005
    min_pairs: int = 6
    unconstrained_translation_std: float = 0.1

    def __post_init__(self):
        """Validate ranges."""
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f'scale must be a finite number > 0, got {self.scale}')
        for name in ('min_translation_std', 'min_rotation_std'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be a finite number >= 0, got {value}')
        if not (np.isfinite(self.min_residual_std) and self.min_residual_std > 0):
            raise ValueError(f'min_residual_std must be a finite number > 0, got '
                             f'{self.min_residual_std}')
        if self.min_pairs < 6:
            raise ValueError(f'min_pairs must be >= 6 (six unknowns), got {self.min_pairs}')
        if not self.unconstrained_translation_std > 0:
            raise ValueError('unconstrained_translation_std must be > 0, got '
                             f'{self.unconstrained_translation_std}')


def _check_pose_inputs(model_points, observed, R, t, radius):
    arrays = []
    for name, arr in (('model_points', model_points), ('observed', observed)):
        if not isinstance(arr, np.ndarray) and not isinstance(arr, (list, tuple)):
            raise TypeError(f'{name} must be an array, got {type(arr).__name__}')
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise ValueError(f'{name} must have shape (N, 3) with N > 0, got {arr.shape}')
        if not np.all(np.isfinite(arr)):
            raise ValueError(f'{name} must be finite')
        arrays.append(arr)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f'R must have shape (3, 3), got {R.shape}')
    if t.size != 3:
        raise ValueError(f't must have 3 elements, got shape {t.shape}')
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError('R and t must be finite')
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError('R must be a rotation matrix (orthonormal, det +1)')
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f'radius must be a finite number > 0, metres, got {radius}')
    return arrays[0], arrays[1], R, t.reshape(3)


def correspondences(model_points, observed, R, t, radius):
    """Pair each observed point with its nearest posed model point within ``radius``.

    Args:
        model_points: (N, 3) float, metres, object frame.
        observed: (M, 3) float, metres, camera frame.
        R: (3, 3) float rotation, object to camera; t: (3,) float translation, metres.
        radius: float > 0, metres (the final ICP iteration's radius).

    Returns:
        (posed (K, 3) float64 model points ``R m + t`` relative to t, i.e. ``R m``, metres,
        residuals (K, 3) float64 ``R m + t - observed``, metres) of the K pairs.

    """
    model_points, observed, R, t = _check_pose_inputs(model_points, observed, R, t, radius)
    dist, idx = cKDTree(model_points).query((observed - t) @ R, distance_upper_bound=radius)
    pair = dist < radius  # (M,)
    arm = model_points[idx[pair]] @ R.T  # (K, 3): R m, camera axes
    return arm, arm + t - observed[pair]


def _skew(v):
    """(K, 3, 3) cross-product matrices of (K, 3) vectors."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def _capped_inverse(A, floor):
    """Inverse of a symmetric PSD matrix with its eigenvalues floored at ``floor`` (> 0)."""
    lam, U = np.linalg.eigh(0.5 * (A + A.T))
    return (U / np.maximum(lam, floor)) @ U.T


def fit_covariance(arm, residuals, unconstrained=None, scale=1.0, min_residual_std=0.0005):
    """Gauss-Newton covariance ``scale sigma^2 inv(J^T J)`` of point-to-point pairs.

    Args:
        arm: (K, 3) float, metres: ``R m_i`` of the paired model points (camera axes).
        residuals: (K, 3) float, metres: posed model point minus observed point.
        unconstrained: None or (6,) float direction (v, w) the fit does not see (a
            continuous symmetry's turn): the fit's covariance is taken orthogonal to it.
        scale: float > 0, factor on the covariance.
        min_residual_std: float > 0, floor of sigma, metres.

    Returns:
        (6, 6) float64 covariance, (x, y, z, rx, ry, rz), m^2 / rad^2; no variance of the
        size-normalised parameters exceeds ``(L pi / sqrt(3))^2`` (see the module notes).

    """
    K = len(arm)
    size = max(float(np.sqrt(np.mean(np.sum(arm ** 2, 1)))), 1e-3)  # L, metres
    J = np.concatenate([np.broadcast_to(np.eye(3), (K, 3, 3)),
                        -_skew(arm) / size], 2)  # (K, 3, 6), rotation scaled by size
    A = np.einsum('kij,kil->jl', J, J)  # (6, 6)
    sigma2 = scale * max(float(np.sum(residuals ** 2)) / max(3 * K - 6, 1),
                         min_residual_std ** 2)
    floor = sigma2 / (size ** 2 * UNIFORM_ANGLE_VARIANCE)  # information of the cap
    D = np.diag([1.0, 1.0, 1.0, 1 / size, 1 / size, 1 / size])
    if unconstrained is None:
        return sigma2 * D @ _capped_inverse(A, floor) @ D
    u = np.asarray(unconstrained, np.float64) * np.array([1, 1, 1, size, size, size])
    basis = np.linalg.svd(np.eye(6) - np.outer(u, u) / (u @ u))[0][:, :5]  # (6, 5)
    inner = _capped_inverse(basis.T @ A @ basis, floor)  # (5, 5)
    return sigma2 * D @ basis @ inner @ basis.T @ D


def _turn_direction(R, symmetry):
    """(6,) float64 (v, w) of a unit turn about the continuous axis (camera frame)."""
    axis = R @ symmetry.axis  # (3,)
    return np.concatenate([-np.cross(axis, R @ symmetry.axis_offset), axis])


def turn_covariance(R, symmetry, samples=TURN_SAMPLES):
    """Second moment of the pose offset of a uniform unknown turn about the symmetry axis.

    Args:
        R: (3, 3) float rotation, object to camera.
        symmetry: SymmetryTwins with a continuous ``axis`` (object frame).
        samples: angles of the uniform grid over a full turn.

    Returns:
        (6, 6) float64, m^2 / rad^2: ``mean(delta delta^T)`` over the turns, ``delta = (v,
        w)`` with ``w = phi * R axis`` and ``v`` the move of the object origin when the turn
        is about an axis through ``axis_offset`` (zero for an axis through the origin).

    """
    axis, arm = R @ symmetry.axis, R @ symmetry.axis_offset  # camera axes
    phi = -np.pi + 2 * np.pi * (np.arange(samples) + 0.5) / samples  # (S,)
    turns = Rotation.from_rotvec(phi[:, None] * axis).as_matrix()  # (S, 3, 3)
    delta = np.concatenate([arm - turns @ arm, phi[:, None] * axis], 1)  # (S, 6)
    return delta.T @ delta / samples


def twin_covariance(R, t, twins):
    """Equal-weight mixture second moment of candidate poses about the estimate.

    Args:
        R: (3, 3) float rotation; t: (3,) float translation, metres (the estimate).
        twins: list of (R_k (3, 3), t_k (3,) metres): the other candidates (the estimate is
            one more candidate, with offset zero).

    Returns:
        (6, 6) float64, m^2 / rad^2: ``sum_k delta_k delta_k^T / (len(twins) + 1)``,
        ``delta_k = (t_k - t, log(R_k R^T))``.

    """
    out = np.zeros((6, 6))
    for R_k, t_k in twins:
        w = Rotation.from_matrix(np.asarray(R_k, np.float64) @ R.T).as_rotvec()  # (3,)
        delta = np.concatenate([np.asarray(t_k, np.float64).reshape(3) - t, w])
        out += np.outer(delta, delta)
    return out / (len(twins) + 1)


def _check_alternatives(alternatives):
    out = []
    for k, pose in enumerate(alternatives):
        try:
            R_k, t_k = (np.asarray(a, np.float64) for a in pose)
        except (TypeError, ValueError) as exc:
            raise ValueError(f'alternatives[{k}] must be a pair (R (3, 3), t (3,))') from exc
        if R_k.shape != (3, 3) or t_k.size != 3 or not (
                np.all(np.isfinite(R_k)) and np.all(np.isfinite(t_k))):
            raise ValueError(f'alternatives[{k}] must be a finite pair (R (3, 3), t (3,)), got '
                             f'shapes {R_k.shape} and {t_k.shape}')
        out.append((R_k, t_k.reshape(3)))
    return out


def pose_covariance(model_points, observed, R, t, radius, symmetry=None, alternatives=(),
                    config=CovarianceConfig()):
    """The 6x6 covariance of an ICP-refined pose (rule in the module docstring).

    Args:
        model_points: (N, 3) float32/float64, metres, object frame: the points ICP aligned.
        observed: (M, 3) float32/float64, metres, camera frame: the cleaned segment.
        R: (3, 3) float rotation, object to camera; t: (3,) float translation, metres.
        radius: float > 0, metres: the correspondence radius of the final ICP iteration.
        symmetry: None or inference.symmetry.SymmetryTwins of the class.
        alternatives: list of (R_k (3, 3), t_k (3,) metres) poses the verification cannot
            separate from the estimate (mixture components, see the module docstring).
        config: CovarianceConfig.

    Returns:
        (6, 6) float64 symmetric positive semi-definite covariance in the order (x, y, z,
        rotation about x, y, z), m^2 and rad^2, camera frame, rotation on the left.

    Raises:
        ValueError: bad shapes, non-finite values, R not a rotation, radius <= 0.
        TypeError: symmetry or config of the wrong type.

    """
    from cloudaae_ros.inference.symmetry import SymmetryTwins
    if symmetry is not None and not isinstance(symmetry, SymmetryTwins):
        raise TypeError(f'symmetry must be a SymmetryTwins or None, got '
                        f'{type(symmetry).__name__}')
    if not isinstance(config, CovarianceConfig):
        raise TypeError(f'config must be a CovarianceConfig, got {type(config).__name__}')
    model_points, observed, R, t = _check_pose_inputs(model_points, observed, R, t, radius)
    twins = _check_alternatives(alternatives)
    arm, residuals = correspondences(model_points, observed, R, t, radius)
    turn = None if symmetry is None or symmetry.axis is None else _turn_direction(R, symmetry)
    if len(arm) < config.min_pairs:
        cov = np.diag([config.unconstrained_translation_std ** 2] * 3 +
                      [UNIFORM_ANGLE_VARIANCE] * 3)
    else:
        cov = fit_covariance(arm, residuals, turn, config.scale, config.min_residual_std)
    cov = cov + np.diag([config.min_translation_std ** 2] * 3 + [config.min_rotation_std ** 2] * 3)
    if turn is not None:
        cov = cov + turn_covariance(R, symmetry)
    if symmetry is not None:
        discrete = zip(symmetry.rotations[1:], symmetry.offsets[1:])
        twins = [(R @ S, t + R @ s) for S, s in discrete] + twins
    if twins:
        cov = cov + twin_covariance(R, t, twins)
    return 0.5 * (cov + cov.T)
