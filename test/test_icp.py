# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ICP: the fast loop equals its reference, it improves perturbed poses, it validates input.

Thin objects: refine_pose (observed-to-model) is unbiased where Open3D's model-to-observed
loop (the paper's) pulls the model toward the camera.
"""

import numpy as np
import pytest

from cloudaae_ros.geometry.icp import IcpConfig, kabsch, refine_pose, refine_pose_open3d
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from reference_ops import refine_pose_naive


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
def test_fast_icp_matches_the_reference_loop(ycbv_points, rng, dtype, cls):
    pts = ycbv_points[cls][::4].astype(dtype)  # 512 points: the reference is brute force
    R, t, obs = _scene(pts, rng, keep=300)
    R0, t0 = _perturb(R, t, rng)
    a = refine_pose(pts, obs.astype(dtype), R0, t0)
    R_ref, t_ref, fitness, rmse = refine_pose_naive(pts, obs.astype(dtype), R0, t0, IcpConfig())
    np.testing.assert_allclose(a.R, R_ref, atol=1e-9)
    np.testing.assert_allclose(a.t, t_ref, atol=1e-9)
    assert a.fitness == pytest.approx(fitness, abs=1e-9)
    assert a.inlier_rmse == pytest.approx(rmse, abs=1e-9)


@pytest.mark.parametrize('icp', [refine_pose, refine_pose_open3d])
def test_icp_improves_a_perturbed_pose_both_directions(ycbv_points, rng, icp):
    pts = ycbv_points[4]
    R, t, obs = _scene(pts, rng)
    R0, t0 = _perturb(R, t, rng)
    res = icp(pts, obs, R0, t0)
    assert np.linalg.norm(res.t - t) < 0.5 * np.linalg.norm(t0 - t)
    assert geodesic_angle(res.R, R) < geodesic_angle(R0, R)
    assert 0.9 < res.fitness <= 1.0


def _plate(rng, n, size=0.1, thickness=0.004):
    """(n, 3) points on all faces of a plate (object frame, z across), area-weighted."""
    faces = np.array([size * size] * 2 + [size * thickness] * 4)
    face = rng.choice(6, n, p=faces / faces.sum())
    half = np.array([size, size, thickness]) / 2
    pts = rng.uniform(-half, half, (n, 3))
    axis = np.array([2, 2, 0, 0, 1, 1])[face]
    pts[np.arange(n), axis] = np.where(face % 2 == 0, -1, 1) * half[axis]
    return pts


@pytest.mark.parametrize('start', ['true', 'offset'])
def test_thin_plate_from_the_front_is_not_pulled_toward_the_camera(rng, start):
    """4 mm plate facing the camera: only its front face (z = -2 mm) is observed.

    The bias is the error along the plate's normal; from the offset start the error in
    the plane (held only by the plate's rim) must shrink; it does not vanish in 10
    iterations.
    """
    model = _plate(rng, 3000)
    R, t = axis_angle_to_matrix(np.array([0.2, -0.1, 0.0])), np.array([0.03, -0.02, 0.6])
    front = _plate(rng, 6000)
    front = front[front[:, 2] == -0.002] @ R.T + t
    observed = front + rng.normal(0, 0.0005, front.shape)
    R0, t0 = (R, t) if start == 'true' else (
        axis_angle_to_matrix(np.array([0.0, 0.03, 0.02])) @ R, t + np.array([2, -3, 1]) * 1e-3)
    normal = R[:, 2]  # the plate's normal, camera frame
    res = refine_pose(model, observed, R0, t0)
    assert abs((res.t - t) @ normal) <= 0.0003
    assert geodesic_angle(res.R, R) < np.radians(0.5)
    assert res.fitness > 0.95
    if start == 'true':  # in the plane: sampling noise only
        assert np.linalg.norm(res.t - t) <= 0.0005
    else:
        assert np.linalg.norm(res.t - t) < np.linalg.norm(t0 - t)
    paper = refine_pose_open3d(model, observed, R0, t0)
    assert abs((paper.t - t) @ normal) > 0.001  # the model-to-observed pull, for contrast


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
