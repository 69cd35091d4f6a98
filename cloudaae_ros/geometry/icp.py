# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ICP refinement (SPEC section 5): point-to-point with a shrinking correspondence radius.

``refine_pose`` pairs each observed point with its nearest model point (found in the
object frame, with a k-d tree of the model built once per call), keeps the pairs within
the radius and solves Kabsch for the pose. ``refine_pose_open3d`` is the paper's literal
loop, Open3D's ``registration_icp`` (point-to-point, one iteration per radius), which
pairs the other way: every posed model point, back side included, with its nearest
observed point. Depth sees only the front of an object, so there the back side pulls the
model toward the camera: a 4 mm plate ends about half its thickness (2 mm) off. Pairing
observed-to-model has no such pull (the observed front face matches the model's front
face), so ``refine_pose`` keeps the paper's schedule but not its direction.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class IcpConfig:
    """ICP schedule.

    Attributes:
        iterations: ICP iterations (reference 10).
        max_distance: first correspondence distance, metres (reference 0.01).
        decay: factor applied to the distance after each iteration (reference 0.9).

    """

    iterations: int = 10
    max_distance: float = 0.01
    decay: float = 0.9

    def __post_init__(self):
        """Validate ranges."""
        if self.iterations < 0:
            raise ValueError(f'iterations must be >= 0, got {self.iterations}')
        if not self.max_distance > 0:
            raise ValueError(f'max_distance must be > 0, got {self.max_distance}')
        if not 0 < self.decay <= 1:
            raise ValueError(f'decay must be in (0, 1], got {self.decay}')


@dataclass(frozen=True)
class IcpResult:
    """Refined pose and fit quality.

    Attributes:
        R: (3, 3) float64 rotation, object to camera.
        t: (3,) float64 translation, metres.
        fitness: fraction of observed points with a model point within the last radius.
        inlier_rmse: RMS distance of those inliers, metres.

    """

    R: np.ndarray
    t: np.ndarray
    fitness: float
    inlier_rmse: float


def _cloud(points):
    import open3d as o3d
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
        np.asarray(points, dtype=np.float64)))


def refine_pose_open3d(model_points, observed, R, t, config=IcpConfig()):
    """Reference ICP with Open3D's ``registration_icp``, one call per iteration.

    Same arguments and result as :func:`refine_pose`, but the paper's literal loop: it
    pairs every posed model point (back side included) with its nearest observed point,
    so a thin object seen from the front ends pulled toward the camera by about half its
    thickness; ``refine_pose`` pairs observed-to-model instead (see the module notes).
    Its Kabsch has no degenerate (collinear) rule.
    """
    import open3d as o3d
    model_points, observed, pose = _check_inputs(model_points, observed, R, t)
    source, target = _cloud(model_points), _cloud(observed)
    method = o3d.pipelines.registration.TransformationEstimationPointToPoint()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=1)
    radius = config.max_distance
    for _ in range(config.iterations):
        reg = o3d.pipelines.registration.registration_icp(
            source, target, radius, pose, method, criteria)
        pose = np.asarray(reg.transformation)
        radius *= config.decay
    fit = o3d.pipelines.registration.evaluate_registration(
        target, source.transform(pose), radius / config.decay if config.iterations else radius)
    return IcpResult(pose[:3, :3].copy(), pose[:3, 3].copy(), float(fit.fitness),
                     float(fit.inlier_rmse))


def _check_inputs(model_points, observed, R, t):
    model_points = np.asarray(model_points, dtype=np.float64)
    observed = np.asarray(observed, dtype=np.float64)
    for name, arr in (('model_points', model_points), ('observed', observed)):
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise ValueError(f'{name} must have shape (N, 3) with N > 0, got {arr.shape}')
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f'R must have shape (3, 3), got {R.shape}')
    if t.size != 3:
        raise ValueError(f't must have 3 elements, got shape {t.shape}')
    pose = np.eye(4)
    pose[:3, :3] = R
    pose[:3, 3] = t.reshape(3)
    if not np.all(np.isfinite(pose)):
        raise ValueError('initial pose must be finite')
    return model_points, observed, pose


RANK_TOLERANCE = 1e-3
"""A cross-covariance whose second singular value is at most this fraction of its first is
treated as rank <= 1 (collinear or coincident correspondences): Kabsch then returns a
translation-only step (``R = I``), since the turn about the line is undetermined."""


def kabsch(source, target):
    """Least-squares rigid transform mapping ``source`` onto ``target``.

    With a near-rank-1 (or rank-0) cross-covariance (second singular value at most
    ``RANK_TOLERANCE`` times the first: collinear or coincident points on either side) the
    rotation about the line is undetermined and the SVD would pick an arbitrary one (up to
    180 degrees); the step is then translation-only: ``R = I``, ``t = mean(target) -
    mean(source)``.

    Args:
        source: (K, 3) float, metres.
        target: (K, 3) float, metres, paired row by row.

    Returns:
        R (3, 3), t (3,) metres with ``target ~ source @ R.T + t``.

    """
    mu_s, mu_t = source.mean(0), target.mean(0)
    h = (source - mu_s).T @ (target - mu_t)  # (3, 3)
    u, s, vt = np.linalg.svd(h)
    if s[1] <= RANK_TOLERANCE * s[0]:
        return np.eye(3, dtype=h.dtype), mu_t - mu_s
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, mu_t - R @ mu_s


def refine_pose(model_points, observed, R, t, config=IcpConfig()):
    """Align the posed model to the observed segment: observed-to-model point-to-point ICP.

    Every iteration pairs each observed point with its nearest model point (object
    frame), keeps the pairs closer than the radius (``config.max_distance``, times
    ``config.decay`` after each iteration) and solves :func:`kabsch` for the step from
    the posed model points to them (collinear pairs: a translation-only step).

    Args:
        model_points: (N, 3) float, metres, object frame.
        observed: (M, 3) float, metres, camera frame.
        R: (3, 3) initial rotation, object to camera.
        t: (3,) initial translation, metres.
        config: IcpConfig.

    Returns:
        IcpResult; fitness is the fraction of observed points with a posed model point
        within the last radius, inlier_rmse their RMS distance (metres). With fewer than
        three pairs in an iteration the pose does not change in it.

    """
    model_points, observed, pose = _check_inputs(model_points, observed, R, t)
    R, t = pose[:3, :3], pose[:3, 3]
    tree = cKDTree(model_points)
    radius = config.max_distance
    for _ in range(config.iterations):
        dist, idx = tree.query((observed - t) @ R, distance_upper_bound=radius)  # R^T (x - t)
        pair = dist < radius  # (M,)
        if pair.sum() >= 3:  # step from the posed model (a degenerate one keeps R)
            dR, dt = kabsch(model_points[idx[pair]] @ R.T + t, observed[pair])
            R, t = dR @ R, dR @ t + dt
        radius *= config.decay
    last = radius / config.decay if config.iterations else radius
    dist, _ = tree.query((observed - t) @ R, distance_upper_bound=last)
    inl = dist < last  # (M,)
    rmse = float(np.sqrt(np.mean(dist[inl] ** 2))) if inl.any() else 0.0
    return IcpResult(R.copy(), t.copy(), float(inl.mean()), rmse)
