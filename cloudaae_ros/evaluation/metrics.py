# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose error metrics: ADD, ADD-S, the 10%-of-diameter test and the YCB-V AUC.

Argument order follows bop_toolkit's ``pose_error``: ``(R_est, t_est, R_gt, t_gt, pts)``.
Poses map model points into the camera frame: ``x_cam = R @ x_model + t``. All lengths are
metres. Internally everything is computed in float64 whatever the input dtype.

ADD (Hinterstoisser et al. 2012) is the mean distance between corresponding model points
under the two poses. ADD-S is, for every model point under the ground-truth pose, the
distance to the closest model point under the estimated pose, averaged (bop_toolkit
``adi``).

The AUC is the YCB-Video one of PoseCNN (Xiang et al. 2018, ``VOCap`` in the
YCB_Video_toolbox): the area under the accuracy-vs-threshold curve for thresholds in
``[0, max_threshold]`` (0.1 m), divided by ``max_threshold`` and scaled to 0..100.
"""

import numpy as np
from scipy.spatial import cKDTree


def _as_points(pts, name='pts'):
    pts = np.asarray(pts)
    if not np.issubdtype(pts.dtype, np.number):
        raise TypeError(f'{name} must be a numeric array, got dtype {pts.dtype}')
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f'{name} must have shape (N, 3) with N > 0, got {pts.shape}')
    pts = pts.astype(np.float64)
    if not np.all(np.isfinite(pts)):
        raise ValueError(f'{name} must be finite')
    return pts


def _as_pose(R, t, tag):
    R = np.asarray(R)
    t = np.asarray(t)
    if not np.issubdtype(R.dtype, np.number) or not np.issubdtype(t.dtype, np.number):
        raise TypeError(f'R_{tag} and t_{tag} must be numeric arrays')
    if R.shape != (3, 3):
        raise ValueError(f'R_{tag} must have shape (3, 3), got {R.shape}')
    if t.shape not in ((3,), (3, 1)):
        raise ValueError(f't_{tag} must have shape (3,) or (3, 1), got {t.shape}')
    R = R.astype(np.float64)
    t = t.astype(np.float64).reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError(f'R_{tag} and t_{tag} must be finite')
    return R, t


def _transform(R, t, pts):
    return pts @ R.T + t  # (N, 3)


def add(R_est, t_est, R_gt, t_gt, pts):
    """Average distance of corresponding model points (ADD).

    Args:
        R_est: (3, 3) float, estimated rotation.
        t_est: (3,) or (3, 1) float, estimated translation, metres.
        R_gt: (3, 3) float, ground-truth rotation.
        t_gt: (3,) or (3, 1) float, ground-truth translation, metres.
        pts: (N, 3) float, model points in the model frame, metres.

    Returns:
        float, metres.

    """
    R_est, t_est = _as_pose(R_est, t_est, 'est')
    R_gt, t_gt = _as_pose(R_gt, t_gt, 'gt')
    pts = _as_points(pts)
    diff = _transform(R_est, t_est, pts) - _transform(R_gt, t_gt, pts)  # (N, 3)
    return float(np.linalg.norm(diff, axis=1).mean())


def adds(R_est, t_est, R_gt, t_gt, pts):
    """Average closest-point distance (ADD-S), vectorised with a k-d tree.

    For every model point under the ground-truth pose, the distance to the closest model
    point under the estimated pose is taken; the result is their mean (bop_toolkit ``adi``).

    Args:
        R_est: (3, 3) float, estimated rotation.
        t_est: (3,) or (3, 1) float, estimated translation, metres.
        R_gt: (3, 3) float, ground-truth rotation.
        t_gt: (3,) or (3, 1) float, ground-truth translation, metres.
        pts: (N, 3) float, model points in the model frame, metres.

    Returns:
        float, metres.

    """
    R_est, t_est = _as_pose(R_est, t_est, 'est')
    R_gt, t_gt = _as_pose(R_gt, t_gt, 'gt')
    pts = _as_points(pts)
    dists, _ = cKDTree(_transform(R_est, t_est, pts)).query(_transform(R_gt, t_gt, pts))
    return float(dists.mean())  # mean over (N,)


def add_or_adds(R_est, t_est, R_gt, t_gt, pts, symmetric):
    """ADD-S for symmetric objects, ADD otherwise (the LineMOD protocol).

    Args:
        R_est: (3, 3) float, estimated rotation.
        t_est: (3,) or (3, 1) float, estimated translation, metres.
        R_gt: (3, 3) float, ground-truth rotation.
        t_gt: (3,) or (3, 1) float, ground-truth translation, metres.
        pts: (N, 3) float, model points in the model frame, metres.
        symmetric: bool, whether the object is treated as symmetric.

    Returns:
        float, metres.

    """
    if not isinstance(symmetric, (bool, np.bool_)):
        raise TypeError(f'symmetric must be a bool, got {type(symmetric).__name__}')
    fn = adds if symmetric else add
    return fn(R_est, t_est, R_gt, t_gt, pts)


def _as_pose_batch(R, t, tag):
    R = np.asarray(R)
    t = np.asarray(t)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f'R_{tag} must have shape (K, 3, 3), got {R.shape}')
    if t.shape not in ((R.shape[0], 3), (R.shape[0], 3, 1)):
        raise ValueError(f't_{tag} must have shape ({R.shape[0]}, 3), got {t.shape}')
    return R, t.reshape(R.shape[0], 3)


def _pose_batches(R_est, t_est, R_gt, t_gt):
    """Validate two pose batches of equal size; return them with t as (K, 3)."""
    R_est, t_est = _as_pose_batch(R_est, t_est, 'est')
    R_gt, t_gt = _as_pose_batch(R_gt, t_gt, 'gt')
    if R_gt.shape != R_est.shape:
        raise ValueError(f'R_gt {R_gt.shape} and R_est {R_est.shape} must have equal shapes')
    return R_est, t_est, R_gt, t_gt


def add_batch(R_est, t_est, R_gt, t_gt, pts):
    """ADD for K pose pairs sharing one model.

    Args:
        R_est: (K, 3, 3) float, estimated rotations.
        t_est: (K, 3) or (K, 3, 1) float, estimated translations, metres.
        R_gt: (K, 3, 3) float, ground-truth rotations.
        t_gt: (K, 3) or (K, 3, 1) float, ground-truth translations, metres.
        pts: (N, 3) float, model points, metres.

    Returns:
        (K,) float64, metres.

    """
    R_est, t_est, R_gt, t_gt = _pose_batches(R_est, t_est, R_gt, t_gt)
    pts = _as_points(pts)
    dR = R_est.astype(np.float64) - R_gt.astype(np.float64)  # (K, 3, 3)
    dt = t_est.astype(np.float64) - t_gt.astype(np.float64)  # (K, 3)
    diff = np.einsum('kij,nj->kni', dR, pts) + dt[:, None, :]  # (K, N, 3)
    return np.linalg.norm(diff, axis=2).mean(axis=1)  # (K,)


def adds_batch(R_est, t_est, R_gt, t_gt, pts):
    """ADD-S for K pose pairs sharing one model (one k-d tree per pair).

    Args:
        R_est: (K, 3, 3) float, estimated rotations.
        t_est: (K, 3) or (K, 3, 1) float, estimated translations, metres.
        R_gt: (K, 3, 3) float, ground-truth rotations.
        t_gt: (K, 3) or (K, 3, 1) float, ground-truth translations, metres.
        pts: (N, 3) float, model points, metres.

    Returns:
        (K,) float64, metres.

    """
    R_est, t_est, R_gt, t_gt = _pose_batches(R_est, t_est, R_gt, t_gt)
    return np.array([adds(R_est[k], t_est[k], R_gt[k], t_gt[k], pts)
                     for k in range(R_est.shape[0])], dtype=np.float64)  # (K,)


def is_correct(error, diameter, fraction=0.1):
    """Apply the LineMOD test: error strictly below ``fraction`` of the diameter.

    Args:
        error: float or (K,) float array, metres (ADD or ADD-S); ``inf`` = failure.
        diameter: float, object diameter, metres, > 0.
        fraction: float in (0, 1], threshold as a fraction of the diameter.

    Returns:
        bool for a scalar ``error``, else (K,) bool array.

    """
    if not np.isfinite(diameter) or diameter <= 0:
        raise ValueError(f'diameter must be a positive finite number of metres, got {diameter}')
    if not 0 < fraction <= 1:
        raise ValueError(f'fraction must be in (0, 1], got {fraction}')
    err = _as_errors(error, allow_scalar=True)
    ok = err < fraction * diameter
    return bool(ok) if ok.ndim == 0 else ok


def _as_errors(errors, allow_scalar=False):
    err = np.asarray(errors, dtype=np.float64)
    if err.ndim != 1 and not (allow_scalar and err.ndim == 0):
        raise ValueError(f'errors must have shape (K,), got {err.shape}')
    if np.any(np.isnan(err)):
        raise ValueError('errors must not be NaN (use inf for failed estimates)')
    if np.any(err < 0):
        raise ValueError('errors must be non-negative')
    return err


def _check_threshold(max_threshold):
    """Raise ValueError unless the AUC's ``max_threshold`` is positive and finite."""
    if not np.isfinite(max_threshold) or max_threshold <= 0:
        raise ValueError(f'max_threshold must be positive and finite, got {max_threshold}')


def accuracy_curve(errors, thresholds):
    """Fraction of errors strictly below each threshold.

    Args:
        errors: (K,) float, metres; ``inf`` counts as a failure.
        thresholds: (T,) float, metres.

    Returns:
        (T,) float64 fractions in [0, 1] (all zero when K == 0).

    """
    err = _as_errors(errors)
    thr = np.asarray(thresholds, dtype=np.float64)
    if thr.ndim != 1 or not np.all(np.isfinite(thr)):
        raise ValueError(f'thresholds must be a finite (T,) array, got shape {thr.shape}')
    if err.size == 0:
        return np.zeros(thr.shape, dtype=np.float64)
    return (err[None, :] < thr[:, None]).mean(axis=1)  # (T,)


def auc(errors, max_threshold=0.1, steps=None):
    """Area under the accuracy-threshold curve on ``[0, max_threshold]``, scaled to 0..100.

    With ``steps=None`` the area is exact (PoseCNN's ``VOCap``: the curve is a step
    function, and each error ``e`` contributes ``max(0, max_threshold - e)``). With an
    integer ``steps`` the curve is sampled at ``steps`` midpoints instead (the slow
    reference; it agrees with the exact value to within ``100 / steps``).

    Args:
        errors: (K,) float, metres; ``inf`` counts as a failure. K may be 0 (AUC 0).
        max_threshold: float, metres, > 0 (0.1 for YCB-Video).
        steps: None, or int > 0, number of sampled thresholds.

    Returns:
        float in [0, 100].

    """
    _check_threshold(max_threshold)
    err = _as_errors(errors)
    if err.size == 0:
        return 0.0
    if steps is None:
        gain = np.clip(max_threshold - err, 0.0, max_threshold)  # (K,)
        return float(100.0 * gain.mean() / max_threshold)
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps <= 0:
        raise ValueError(f'steps must be None or a positive int, got {steps!r}')
    thr = (np.arange(steps) + 0.5) * (max_threshold / steps)  # (steps,)
    return float(100.0 * accuracy_curve(err, thr).mean())


def auc_losses(errors, max_threshold=0.1):
    """The AUC points each error costs: they sum to ``100 - auc(errors, max_threshold)``.

    The exact AUC is ``100 - sum_k 100 * min(e_k, max_threshold) / (max_threshold * K)``, so
    its gap to 100 splits exactly into the instances' shares (an error of ``max_threshold``
    or more, ``inf`` included, costs the most, ``100 / K``).

    Args:
        errors: (K,) float, metres; ``inf`` for a failed estimate; K >= 1.
        max_threshold: float, metres, > 0 (0.1 for YCB-Video).

    Returns:
        (K,) float64 AUC points, each in [0, 100 / K].

    """
    _check_threshold(max_threshold)
    err = _as_errors(errors)
    if err.size == 0:
        raise ValueError('errors must hold at least one error')
    return 100.0 * np.minimum(err, max_threshold) / (max_threshold * err.size)  # (K,)
