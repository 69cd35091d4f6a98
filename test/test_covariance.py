# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose covariance from the final ICP fit and the class's symmetry (inference.covariance)."""

import numpy as np
import pytest

from cloudaae_ros.geometry.rotations import random_rotations
from cloudaae_ros.inference.covariance import (
    CovarianceConfig, pose_covariance, UNIFORM_ANGLE_VARIANCE)
from cloudaae_ros.inference.symmetry import SymmetryTwins

RADIUS = 0.004
T = np.array([0.02, -0.03, 0.7])


def _asymmetric(rng, n=3000):
    """(n, 3) points of an L-shaped block with a bump: no symmetry, metres."""
    a = rng.uniform([-0.05, -0.03, -0.02], [0.05, 0.03, 0.02], (n // 2, 3))
    b = rng.uniform([0.02, 0.03, -0.02], [0.05, 0.08, 0.04], (n - n // 2, 3))
    return np.concatenate([a, b])


def _cylinder(rng, n=4000):
    th, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.05, 0.05, n)
    return np.stack([0.03 * np.cos(th), 0.03 * np.sin(th), z], 1)


def _view(model, R, noise, rng, count=900):
    """Observed points: the posed model's points facing the camera (z < centre), noisy."""
    posed = model @ R.T + T
    front = posed[posed[:, 2] < T[2] + 0.005][:count]
    return front + rng.normal(0.0, noise, front.shape)


@pytest.fixture
def rng():
    return np.random.default_rng(5)


def test_shape_symmetry_and_positive_semidefinite(rng):
    model = _asymmetric(rng)
    for R in random_rotations(4, rng):
        cov = pose_covariance(model, _view(model, R, 0.0005, rng), R, T, RADIUS)
        assert cov.shape == (6, 6) and cov.dtype == np.float64
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0  # floors make it definite


def test_well_constrained_asymmetric_object_is_small(rng):
    model = _asymmetric(rng)
    R = random_rotations(1, rng)[0]
    std = np.sqrt(np.diag(pose_covariance(model, _view(model, R, 0.0005, rng), R, T, RADIUS)))
    assert np.all(std[:3] < 0.005) and np.all(std[3:] < 0.1), std
    assert np.all(std[:3] >= CovarianceConfig().min_translation_std)


def test_can_has_a_large_variance_about_its_axis_only(rng):
    model = _cylinder(rng)
    R = random_rotations(1, rng)[0]
    observed = _view(model, R, 0.0005, rng)
    can = SymmetryTwins(np.eye(3)[None], np.zeros((1, 3)), axis=[0, 0, 1])
    cov = pose_covariance(model, observed, R, T, RADIUS, symmetry=can)
    axis = R[:, 2]  # the can's axis, camera frame
    assert axis @ cov[3:, 3:] @ axis == pytest.approx(UNIFORM_ANGLE_VARIANCE, rel=0.05)
    across = np.linalg.svd(np.eye(3) - np.outer(axis, axis))[0][:, :2]  # (3, 2)
    assert np.all(np.linalg.eigvalsh(across.T @ cov[3:, 3:] @ across) < 0.1 ** 2)
    plain = pose_covariance(model, observed, R, T, RADIUS)
    assert axis @ plain[3:, 3:] @ axis < 0.1 * UNIFORM_ANGLE_VARIANCE  # point-to-point sees it


def test_discrete_twin_and_alternatives_inflate_by_the_mixture_rule(rng):
    model = _asymmetric(rng)
    R = random_rotations(1, rng)[0]
    observed = _view(model, R, 0.0005, rng)
    base = pose_covariance(model, observed, R, T, RADIUS)
    flip = SymmetryTwins(np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0])]), np.zeros((2, 3)))
    cov = pose_covariance(model, observed, R, T, RADIUS, symmetry=flip)
    x = R[:, 0]  # the flip axis, camera frame
    assert x @ (cov - base)[3:, 3:] @ x == pytest.approx(np.pi ** 2 / 2, rel=1e-6)
    moved = pose_covariance(model, observed, R, T, RADIUS,
                            alternatives=[(R, T + [0.01, 0.0, 0.0])])
    assert moved[0, 0] - base[0, 0] == pytest.approx(0.01 ** 2 / 2)


def test_float32_and_float64_inputs_agree(rng):
    model = _asymmetric(rng)
    R = random_rotations(1, rng)[0]
    observed = _view(model, R, 0.0005, rng)
    c64 = pose_covariance(model, observed, R, T, RADIUS)
    c32 = pose_covariance(model.astype(np.float32), observed.astype(np.float32),
                          R.astype(np.float32), T.astype(np.float32), RADIUS)
    assert c32.dtype == np.float64
    np.testing.assert_allclose(c32, c64, rtol=0.05, atol=1e-9)


def test_too_few_pairs_give_the_unconstrained_covariance(rng):
    model = _asymmetric(rng)
    far = model[:50] + [1.0, 0.0, 0.0]
    cov = pose_covariance(model, far, np.eye(3), np.zeros(3), RADIUS)
    cfg = CovarianceConfig()
    np.testing.assert_allclose(np.diag(cov)[3:],
                               UNIFORM_ANGLE_VARIANCE + cfg.min_rotation_std ** 2)


def test_scale_multiplies_the_fit_term(rng):
    model = _asymmetric(rng)
    observed = _view(model, np.eye(3), 0.001, rng)
    plain = dict(min_translation_std=0.0, min_rotation_std=0.0)
    one = pose_covariance(model, observed, np.eye(3), T, RADIUS,
                          config=CovarianceConfig(scale=1.0, **plain))
    four = pose_covariance(model, observed, np.eye(3), T, RADIUS,
                           config=CovarianceConfig(scale=4.0, **plain))
    np.testing.assert_allclose(four, 4 * one, rtol=1e-9)


def test_input_validation(rng):
    model = _asymmetric(rng)
    obs = model[:100] + T
    with pytest.raises(ValueError, match='model_points must have shape'):
        pose_covariance(model[:, :2], obs, np.eye(3), T, RADIUS)
    with pytest.raises(ValueError, match='observed must be finite'):
        pose_covariance(model, np.full((4, 3), np.nan), np.eye(3), T, RADIUS)
    with pytest.raises(ValueError, match='R must be a rotation'):
        pose_covariance(model, obs, 2 * np.eye(3), T, RADIUS)
    with pytest.raises(ValueError, match='t must have 3 elements'):
        pose_covariance(model, obs, np.eye(3), T[:2], RADIUS)
    with pytest.raises(ValueError, match='radius must be'):
        pose_covariance(model, obs, np.eye(3), T, 0.0)
    with pytest.raises(TypeError, match='symmetry must be a SymmetryTwins'):
        pose_covariance(model, obs, np.eye(3), T, RADIUS, symmetry='can')
    with pytest.raises(ValueError, match=r'alternatives\[0\]'):
        pose_covariance(model, obs, np.eye(3), T, RADIUS, alternatives=[(np.eye(2), T)])
    with pytest.raises(TypeError, match='config must be a CovarianceConfig'):
        pose_covariance(model, obs, np.eye(3), T, RADIUS, config={})
    with pytest.raises(ValueError, match='scale must be'):
        CovarianceConfig(scale=0.0)
    with pytest.raises(ValueError, match='min_pairs must be'):
        CovarianceConfig(min_pairs=3)
