# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.evaluation.metrics: ADD, ADD-S, correctness, accuracy curve, AUC."""

import numpy as np
import pytest

from cloudaae_ros.evaluation import metrics
import reference_ops as ref
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, random_rotations

DTYPES = [np.float32, np.float64]
EYE = np.eye(3)
ZERO = np.zeros(3)


def _cloud(rng, n=200, dtype=np.float64):
    return (rng.uniform(-0.05, 0.05, size=(n, 3))).astype(dtype)


def _cylinder(sectors=12, rings=5, radius=0.03, height=0.1):
    ang = np.arange(sectors) * 2 * np.pi / sectors
    z = np.linspace(-height / 2, height / 2, rings)
    a, zz = np.meshgrid(ang, z)
    return np.stack([radius * np.cos(a), radius * np.sin(a), zz], -1).reshape(-1, 3)


@pytest.mark.parametrize('dtype', DTYPES)
def test_zero_at_identity(dtype):
    rng = np.random.default_rng(0)
    pts = _cloud(rng, dtype=dtype)
    R = random_rotations(1, rng)[0].astype(dtype)
    t = np.array([0.1, -0.2, 0.8], dtype=dtype)
    assert metrics.add(R, t, R, t, pts) == pytest.approx(0.0, abs=1e-7)
    assert metrics.adds(R, t, R, t, pts) == pytest.approx(0.0, abs=1e-7)
    assert isinstance(metrics.add(R, t, R, t, pts), float)


@pytest.mark.parametrize('dtype', DTYPES)
def test_translation_offset_gives_d(dtype):
    rng = np.random.default_rng(1)
    pts = _cloud(rng, dtype=dtype)
    R = random_rotations(1, rng)[0].astype(dtype)
    t_gt = np.array([0.0, 0.0, 1.0], dtype=dtype)
    d = 0.03
    direction = np.array([1.0, 2.0, -2.0]) / 3.0
    t_est = (t_gt + d * direction).astype(dtype).reshape(3, 1)  # (3, 1) accepted
    assert metrics.add(R, t_est, R, t_gt, pts) == pytest.approx(d, rel=1e-5)


def test_hand_computed_rotation():
    # Two points at +-x; a rotation of pi about z swaps them: ADD = 2, ADD-S = 0.
    pts = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    R = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))
    assert metrics.add(R, ZERO, EYE, ZERO, pts) == pytest.approx(2.0)
    assert metrics.adds(R, ZERO, EYE, ZERO, pts) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('dtype', DTYPES)
def test_adds_le_add_and_matches_naive(dtype):
    rng = np.random.default_rng(2)
    pts = _cloud(rng, n=60, dtype=dtype)
    Rs = random_rotations(10, rng)
    for k in range(5):
        R_est, R_gt = Rs[2 * k].astype(dtype), Rs[2 * k + 1].astype(dtype)
        t_est = rng.normal(0, 0.02, 3).astype(dtype)
        t_gt = rng.normal(0, 0.02, 3).astype(dtype)
        e_add = metrics.add(R_est, t_est, R_gt, t_gt, pts)
        e_adds = metrics.adds(R_est, t_est, R_gt, t_gt, pts)
        e_naive = ref.adds_naive(R_est, t_est, R_gt, t_gt, pts)
        assert e_adds <= e_add + 1e-12
        assert e_adds == pytest.approx(e_naive, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('dtype', DTYPES)
def test_adds_invariant_to_symmetry(dtype):
    rng = np.random.default_rng(3)
    pts = _cylinder().astype(dtype)
    R_gt = random_rotations(1, rng)[0]
    t_gt = np.array([0.05, 0.0, 0.7])
    S = axis_angle_to_matrix(np.array([0.0, 0.0, 2 * np.pi / 12 * 5]))  # a symmetry
    R_est = (R_gt @ S).astype(dtype)
    e_adds = metrics.adds(R_est, t_gt.astype(dtype), R_gt.astype(dtype), t_gt, pts)
    e_add = metrics.add(R_est, t_gt.astype(dtype), R_gt.astype(dtype), t_gt, pts)
    assert e_adds == pytest.approx(0.0, abs=1e-6)
    assert e_add > 0.01
    sym = metrics.add_or_adds(R_est, t_gt, R_gt, t_gt, pts, True)
    asym = metrics.add_or_adds(R_est, t_gt, R_gt, t_gt, pts, False)
    assert sym == pytest.approx(e_adds, abs=1e-6)
    assert asym == pytest.approx(e_add, rel=1e-5)


def test_batch_agrees_with_single():
    rng = np.random.default_rng(4)
    pts = _cloud(rng, n=80)
    R_est, R_gt = random_rotations(4, rng), random_rotations(4, rng)
    t_est, t_gt = rng.normal(0, 0.05, (4, 3)), rng.normal(0, 0.05, (4, 3))
    a = metrics.add_batch(R_est, t_est, R_gt, t_gt, pts)
    s = metrics.adds_batch(R_est, t_est, R_gt, t_gt[:, :, None], pts)
    assert a.shape == s.shape == (4,)
    for k in range(4):
        assert a[k] == pytest.approx(metrics.add(R_est[k], t_est[k], R_gt[k], t_gt[k], pts))
        assert s[k] == pytest.approx(metrics.adds(R_est[k], t_est[k], R_gt[k], t_gt[k], pts))


def test_input_validation():
    pts = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r'pts must have shape \(N, 3\)'):
        metrics.add(EYE, ZERO, EYE, ZERO, np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r'R_est must have shape \(3, 3\)'):
        metrics.adds(np.eye(4), ZERO, EYE, ZERO, pts)
    with pytest.raises(ValueError, match=r't_gt must have shape'):
        metrics.add(EYE, ZERO, EYE, np.zeros(4), pts)
    with pytest.raises(ValueError, match='pts must be finite'):
        metrics.add(EYE, ZERO, EYE, ZERO, np.full((2, 3), np.nan))
    with pytest.raises(TypeError, match='symmetric must be a bool'):
        metrics.add_or_adds(EYE, ZERO, EYE, ZERO, pts, 'yes')
    with pytest.raises(ValueError, match=r'R_est must have shape \(K, 3, 3\)'):
        metrics.add_batch(EYE, ZERO, EYE, ZERO, pts)


def test_is_correct():
    assert metrics.is_correct(0.009, 0.1) is True
    assert metrics.is_correct(0.01, 0.02, fraction=0.5) is False  # strict
    assert metrics.is_correct(0.019, 0.1, fraction=0.2) is True
    np.testing.assert_array_equal(metrics.is_correct([0.001, np.inf, 0.02], 0.1),
                                  [True, False, False])
    with pytest.raises(ValueError, match='diameter must be a positive'):
        metrics.is_correct(0.01, 0.0)
    with pytest.raises(ValueError, match=r'fraction must be in \(0, 1\]'):
        metrics.is_correct(0.01, 0.1, fraction=1.5)
    with pytest.raises(ValueError, match='must not be NaN'):
        metrics.is_correct(np.nan, 0.1)


def test_accuracy_curve():
    errors = np.array([0.0, 0.01, 0.05, np.inf])
    curve = metrics.accuracy_curve(errors, [0.0, 0.005, 0.02, 0.1])
    np.testing.assert_allclose(curve, [0.0, 0.25, 0.5, 0.75])
    assert metrics.accuracy_curve([], [0.1]).tolist() == [0.0]
    with pytest.raises(ValueError, match='errors must be non-negative'):
        metrics.accuracy_curve([-1.0], [0.1])
    with pytest.raises(ValueError, match='thresholds must be a finite'):
        metrics.accuracy_curve([0.1], [[0.1]])


def test_auc_hand_computed():
    assert metrics.auc([0.0, 0.0]) == pytest.approx(100.0)
    assert metrics.auc([0.1, np.inf, 0.5]) == pytest.approx(0.0)
    assert metrics.auc([0.05]) == pytest.approx(50.0)
    assert metrics.auc([0.0, 0.05, 0.2, np.inf]) == pytest.approx((100 + 50) / 4)
    assert metrics.auc([0.01], max_threshold=0.02) == pytest.approx(50.0)
    assert metrics.auc([]) == 0.0


def test_auc_exact_matches_sampled_reference():
    rng = np.random.default_rng(5)
    errors = np.concatenate([rng.exponential(0.02, 500), [np.inf] * 20])
    exact = metrics.auc(errors)
    for steps in (100, 1000):
        assert abs(metrics.auc(errors, steps=steps) - exact) <= 100.0 / steps
    with pytest.raises(ValueError, match='steps must be None or a positive int'):
        metrics.auc(errors, steps=0)
    with pytest.raises(ValueError, match='max_threshold must be positive'):
        metrics.auc(errors, max_threshold=-0.1)


def test_auc_losses_split_the_gap_to_100():
    rng = np.random.default_rng(11)
    errors = np.concatenate([rng.exponential(0.03, 300), [np.inf, 0.1, 0.0]])
    for threshold in (0.1, 0.02):
        losses = metrics.auc_losses(errors, threshold)
        assert losses.shape == errors.shape
        assert losses.sum() == pytest.approx(100.0 - metrics.auc(errors, threshold))
        assert losses.max() == pytest.approx(100.0 / errors.size)  # inf and >= threshold
        assert losses[-1] == 0.0
    assert metrics.auc_losses([0.05, np.inf]).tolist() == pytest.approx([25.0, 50.0])
    with pytest.raises(ValueError, match='at least one error'):
        metrics.auc_losses([])
    with pytest.raises(ValueError, match='max_threshold must be positive'):
        metrics.auc_losses([0.1], max_threshold=0.0)
    with pytest.raises(ValueError, match='errors must not be NaN'):
        metrics.auc_losses([np.nan])
