# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.geometry.rotations: conversions, round trips, geodesic angle, errors."""

import numpy as np
import pytest
import torch

from cloudaae_ros.geometry.rotations import (axis_angle_to_matrix, axis_angle_to_quaternion,
                                             geodesic_angle, matrix_to_axis_angle,
                                             matrix_to_quaternion, quaternion_to_axis_angle,
                                             quaternion_to_matrix, random_rotations)

DTYPES = [np.float32, np.float64]
ATOL = {np.float32: 2e-5, np.float64: 1e-10}


def _rotvecs(rng, n=64, dtype=np.float64):
    """Rotation vectors with angles in (0, pi - 0.01), plus a zero vector."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(1e-3, np.pi - 0.01, size=(n, 1))
    return np.vstack([axis * angle, np.zeros((1, 3))]).astype(dtype)


@pytest.mark.parametrize('dtype', DTYPES)
def test_matrix_is_orthonormal_with_det_one(dtype, rng):
    R = axis_angle_to_matrix(_rotvecs(rng, dtype=dtype))
    assert R.dtype == dtype and R.shape == (65, 3, 3)
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), eye, atol=ATOL[dtype] * 10)
    np.testing.assert_allclose(np.linalg.det(R.astype(np.float64)), 1.0, atol=ATOL[dtype] * 10)


@pytest.mark.parametrize('dtype', DTYPES)
def test_identity(dtype):
    zero = np.zeros(3, dtype=dtype)
    np.testing.assert_array_equal(axis_angle_to_matrix(zero), np.eye(3))
    np.testing.assert_allclose(matrix_to_axis_angle(np.eye(3, dtype=dtype)), zero, atol=1e-7)
    np.testing.assert_allclose(matrix_to_quaternion(np.eye(3, dtype=dtype)), [0, 0, 0, 1])
    np.testing.assert_allclose(axis_angle_to_quaternion(zero), [0, 0, 0, 1])
    np.testing.assert_allclose(quaternion_to_matrix(np.array([0, 0, 0, 2.0], dtype)),
                               np.eye(3))


def test_known_quarter_turn():
    R = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    q = axis_angle_to_quaternion(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


@pytest.mark.parametrize('dtype', DTYPES)
def test_round_trip_axis_angle_matrix(dtype, rng):
    v = _rotvecs(rng, dtype=dtype)
    back = matrix_to_axis_angle(axis_angle_to_matrix(v))
    assert back.dtype == dtype
    np.testing.assert_allclose(back, v, atol=ATOL[dtype] * 20)


@pytest.mark.parametrize('dtype', DTYPES)
def test_round_trip_quaternion(dtype, rng):
    v = _rotvecs(rng, dtype=dtype)
    q = axis_angle_to_quaternion(v)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=ATOL[dtype])
    np.testing.assert_allclose(quaternion_to_axis_angle(q), v, atol=ATOL[dtype] * 20)
    R = axis_angle_to_matrix(v)
    np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=ATOL[dtype] * 10)
    q2 = matrix_to_quaternion(R)
    assert np.all(q2[:, 3] >= 0)
    np.testing.assert_allclose(q2, q, atol=ATOL[dtype] * 10)
    np.testing.assert_allclose(quaternion_to_matrix(-q), R, atol=ATOL[dtype] * 10)


@pytest.mark.parametrize('dtype', DTYPES)
def test_round_trip_random_rotations_all_branches(dtype, rng):
    # Uniform rotations exercise every branch of Shepperd's method (incl. angles near pi).
    R = random_rotations(200, rng).astype(dtype)
    back = axis_angle_to_matrix(matrix_to_axis_angle(R))
    np.testing.assert_allclose(back, R, atol=ATOL[dtype] * 50)
    half_turns = axis_angle_to_matrix(np.pi * np.eye(3, dtype=dtype))
    np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(half_turns)),
                               half_turns, atol=ATOL[dtype] * 10)


@pytest.mark.parametrize('dtype', DTYPES)
def test_inverse_is_transpose(dtype, rng):
    v = _rotvecs(rng, dtype=dtype)
    np.testing.assert_allclose(axis_angle_to_matrix(-v),
                               np.swapaxes(axis_angle_to_matrix(v), 1, 2), atol=ATOL[dtype])


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_torch_batched_matches_numpy(dtype, rng):
    v = _rotvecs(rng).reshape(5, 13, 3)
    R_t = axis_angle_to_matrix(torch.tensor(v, dtype=dtype))
    assert R_t.shape == (5, 13, 3, 3) and R_t.dtype == dtype
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(R_t.numpy(), axis_angle_to_matrix(v), atol=atol)
    # Tiny angles (Taylor branch) agree with numpy too.
    small = np.array([[1e-6, -2e-6, 3e-7], [0.0, 0.0, 5e-5]])
    np.testing.assert_allclose(axis_angle_to_matrix(torch.tensor(small, dtype=dtype)).numpy(),
                               axis_angle_to_matrix(small), atol=atol)


def test_torch_gradient_finite_at_zero_angle():
    v = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    R = axis_angle_to_matrix(v)
    target = axis_angle_to_matrix(torch.tensor([[0.1, 0.2, 0.3]] * 4, dtype=torch.float64))
    ((R - target) ** 2).sum().backward()
    assert torch.all(torch.isfinite(v.grad))
    assert v.grad.abs().sum() > 0
    # At zero, dR/dv_x applied to e_y is the generator [v]_x: d(R e_y)/dv_x = e_z.
    w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    axis_angle_to_matrix(w)[2, 1].backward()
    np.testing.assert_allclose(w.grad.numpy(), [1.0, 0.0, 0.0], atol=1e-12)


def test_torch_gradcheck_away_from_zero():
    v = torch.tensor([[0.3, -0.2, 0.5], [1e-5, 2e-5, -1e-5]], dtype=torch.float64,
                     requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (v,))


@pytest.mark.parametrize('dtype', DTYPES)
def test_geodesic_angle(dtype, rng):
    R_a = random_rotations(20, rng).astype(dtype)
    R_b = random_rotations(20, rng).astype(dtype)
    np.testing.assert_allclose(geodesic_angle(R_a, R_a), 0.0, atol=2e-3 if
                               dtype == np.float32 else 1e-6)
    np.testing.assert_allclose(geodesic_angle(R_a, R_b), geodesic_angle(R_b, R_a), atol=1e-6)
    v = _rotvecs(rng, dtype=dtype)
    np.testing.assert_allclose(geodesic_angle(axis_angle_to_matrix(v), np.eye(3, dtype=dtype)),
                               np.linalg.norm(v, axis=1), atol=2e-3 if dtype == np.float32
                               else 1e-6)
    eye = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    assert torch.allclose(geodesic_angle(eye, eye), torch.zeros(3, dtype=torch.float64))


@pytest.mark.parametrize('func, arg, match', [
    (axis_angle_to_matrix, np.zeros(4), r'rotvec must have shape \(\.\.\., 3\)'),
    (axis_angle_to_matrix, torch.zeros(2, 2), r'rotvec must have shape \(\.\.\., 3\)'),
    (axis_angle_to_quaternion, np.zeros((2, 2)), r'rotvec must have shape'),
    (matrix_to_axis_angle, np.zeros((3, 4)), r'R must have shape \(\.\.\., 3, 3\)'),
    (matrix_to_quaternion, np.zeros(3), r'R must have shape \(\.\.\., 3, 3\)'),
    (quaternion_to_matrix, np.zeros(3), r'q must have shape \(\.\.\., 4\)'),
    (quaternion_to_matrix, np.zeros(4), 'q must be finite with non-zero norm'),
    (quaternion_to_matrix, np.array([np.nan, 0, 0, 1.0]), 'finite'),
    (quaternion_to_axis_angle, np.zeros(5), r'q must have shape \(\.\.\., 4\)'),
])
def test_validation_messages(func, arg, match):
    with pytest.raises(ValueError, match=match):
        func(arg)


def test_geodesic_angle_validation_and_rng_type():
    with pytest.raises(ValueError, match=r'R_a must have shape'):
        geodesic_angle(np.zeros((2, 3)), np.eye(3))
    with pytest.raises(ValueError, match=r'R_b must have shape'):
        geodesic_angle(np.eye(3), np.zeros(3))
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        random_rotations(3, 0)
