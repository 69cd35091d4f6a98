# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ICP: the vectorised loop equals Open3D's, it improves perturbed poses, it validates input."""

import numpy as np
import pytest

from cloudaae_ros.geometry.icp import IcpConfig, kabsch, refine_pose, refine_pose_open3d
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle


def _scene(points, rng, noise=0.001, keep=900):
    R = axis_angle_to_matrix(rng.normal(0, 1.0, 3))
    t = np.array([0.05, -0.02, 0.8])
    observed = points[:keep] @ R.T + t + rng.normal(0, noise, (keep, 3))
    return R, t, observed


def _perturb(R, t, rng, angle=0.08, shift=0.006):
    dR = axis_angle_to_matrix(rng.normal(0, 1, 3) / np.sqrt(3) * angle)
    return dR @ R, t + rng.uniform(-shift, shift, 3)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
@pytest.mark.parametrize('cls', [1, 4, 13])
def test_fast_icp_matches_open3d(ycbv_points, rng, dtype, cls):
    pts = ycbv_points[cls].astype(dtype)
    R, t, obs = _scene(pts, rng)
    R0, t0 = _perturb(R, t, rng)
    a = refine_pose(pts, obs.astype(dtype), R0, t0)
    b = refine_pose_open3d(pts, obs.astype(dtype), R0, t0)
    np.testing.assert_allclose(a.R, b.R, atol=1e-9)
    np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    assert a.fitness == pytest.approx(b.fitness, abs=1e-9)
    assert a.inlier_rmse == pytest.approx(b.inlier_rmse, abs=1e-9)


def test_icp_improves_a_perturbed_pose(ycbv_points, rng):
    pts = ycbv_points[1]
    R, t, obs = _scene(pts, rng)
    R0, t0 = _perturb(R, t, rng)
    res = refine_pose(pts, obs, R0, t0)
    assert np.linalg.norm(res.t - t) < 0.5 * np.linalg.norm(t0 - t)
    assert geodesic_angle(res.R, R) < geodesic_angle(R0, R)
    assert 0.9 < res.fitness <= 1.0
    assert res.inlier_rmse < 0.003


def test_zero_iterations_keep_the_pose(ycbv_points, rng):
    pts = ycbv_points[2]
    R, t, obs = _scene(pts, rng)
    res = refine_pose(pts, obs, R, t, IcpConfig(iterations=0))
    np.testing.assert_allclose(res.R, R)
    np.testing.assert_allclose(res.t, t)


def test_icp_far_away_keeps_pose_and_reports_no_fit(ycbv_points, rng):
    pts = ycbv_points[2]
    R, t, obs = _scene(pts, rng)
    res = refine_pose(pts, obs, R, t + np.array([0.5, 0, 0]))
    np.testing.assert_allclose(res.t, t + np.array([0.5, 0, 0]))
    assert res.fitness == 0.0


def test_kabsch_recovers_a_rigid_transform(rng):
    src = rng.normal(size=(50, 3))
    R = axis_angle_to_matrix(np.array([0.4, -1.0, 2.0]))
    t = np.array([1.0, 2.0, -0.5])
    R_est, t_est = kabsch(src, src @ R.T + t)
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)
    assert np.linalg.det(R_est) == pytest.approx(1.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'iterations': -1}, 'iterations'),
    ({'max_distance': 0.0}, 'max_distance'),
    ({'decay': 1.5}, 'decay'),
])
def test_icp_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        IcpConfig(**kwargs)


def test_icp_input_validation(ycbv_points):
    pts = ycbv_points[0]
    with pytest.raises(ValueError, match='observed must have shape'):
        refine_pose(pts, np.zeros((0, 3)), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match='model_points must have shape'):
        refine_pose(pts[:, :2], pts, np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match='initial pose must be finite'):
        refine_pose(pts, pts, np.eye(3), np.array([np.nan, 0, 0]))


def test_icp_pose_shape_validation(ycbv_points):
    pts = ycbv_points[0]
    with pytest.raises(ValueError, match=r'R must have shape \(3, 3\)'):
        refine_pose(pts, pts, np.ones(3), np.zeros(3))
    with pytest.raises(ValueError, match='t must have 3 elements'):
        refine_pose(pts, pts, np.eye(3), np.zeros(4))
