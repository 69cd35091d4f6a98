# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.model.losses: Chamfer (fast vs naive), geodesic, translation, total."""

import math

import numpy as np
import pytest
import torch

from cloudaae_ros.model.losses import (chamfer_distance, geodesic_loss, LossConfig,
                                       nearest_indices, total_loss, translation_loss)
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix
from reference_ops import chamfer_distance_naive

DTYPES = [torch.float32, torch.float64]


def _clouds(dtype, b=3, n=40, m=27, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(b, n, 3, generator=g, dtype=dtype) * 0.05
    c = torch.randn(b, m, 3, generator=g, dtype=dtype) * 0.05 + 0.01
    return a, c


@pytest.mark.parametrize('dtype', DTYPES)
@pytest.mark.parametrize('squared', [False, True])
def test_chamfer_fast_matches_naive_with_gradients(dtype, squared):
    a, b = _clouds(dtype)
    a1, b1 = a.clone().requires_grad_(), b.clone().requires_grad_()
    a2, b2 = a.clone().requires_grad_(), b.clone().requires_grad_()
    fast = chamfer_distance(a1, b1, squared)
    naive = chamfer_distance_naive(a2, b2, squared)
    assert fast.shape == (3,) and fast.dtype == dtype
    # float64: the fast path's 1e-12 under the square root shifts distances by ~1e-10.
    if dtype == torch.float32:
        tol = {'atol': 1e-6, 'rtol': 1e-5}
    else:
        tol = {'atol': 1e-8, 'rtol': 1e-6}
    torch.testing.assert_close(fast, naive, **tol)
    (fast * torch.arange(1.0, 4.0, dtype=dtype)).sum().backward()
    (naive * torch.arange(1.0, 4.0, dtype=dtype)).sum().backward()
    torch.testing.assert_close(a1.grad, a2.grad, **tol)
    torch.testing.assert_close(b1.grad, b2.grad, **tol)


@pytest.mark.parametrize('dtype', DTYPES)
def test_chamfer_zero_for_identical_and_symmetric(dtype):
    a, b = _clouds(dtype)
    np.testing.assert_allclose(chamfer_distance(a, a).numpy(), 0.0, atol=1e-5)
    np.testing.assert_allclose(chamfer_distance(a, a, squared=True).numpy(), 0.0, atol=1e-12)
    perm = a[:, torch.randperm(a.shape[1])]
    np.testing.assert_allclose(chamfer_distance(a, perm, squared=True).numpy(), 0.0,
                               atol=1e-12)
    torch.testing.assert_close(chamfer_distance(a, b), chamfer_distance(b, a))
    torch.testing.assert_close(chamfer_distance(a, b, True), chamfer_distance(b, a, True))
    # Identical clouds: the gradient stays finite (epsilon under the square root).
    x = a.clone().requires_grad_()
    chamfer_distance(x, a).sum().backward()
    assert torch.all(torch.isfinite(x.grad))


def test_chamfer_hand_case():
    a = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]])
    b = torch.tensor([[[0.0, 0, 0.5]]])
    d = math.sqrt(1.25)
    assert chamfer_distance(a, b).item() == pytest.approx((0.5 + d) / 2 + 0.5, rel=1e-5)
    assert chamfer_distance(a, b, squared=True).item() == pytest.approx(
        (0.25 + 1.25) / 2 + 0.25, rel=1e-6)


def test_nearest_indices_match_brute_force():
    a, b = _clouds(torch.float64)
    idx = nearest_indices(a, b)
    assert idx.dtype == torch.int64 and idx.shape == (3, 40)
    assert torch.equal(idx, torch.cdist(a, b).argmin(2))


def test_chamfer_errors():
    a = torch.zeros(2, 5, 3)
    with pytest.raises(ValueError, match=r'clouds must be \(B, N, 3\) and \(B, M, 3\)'):
        chamfer_distance(a, torch.zeros(3, 5, 3))
    with pytest.raises(ValueError, match=r'clouds must be \(B, N, 3\)'):
        chamfer_distance(torch.zeros(2, 5, 2), a)
    with pytest.raises(ValueError, match=r'clouds must be \(B, N, 3\)'):
        chamfer_distance_naive(torch.zeros(5, 3), a)
    with pytest.raises(ValueError, match=r'clouds must be \(B, N, 3\)'):
        nearest_indices(a, torch.zeros(2, 5))


@pytest.mark.parametrize('dtype', DTYPES)
def test_geodesic_loss_values(dtype):
    eye = torch.eye(3, dtype=dtype).expand(2, 3, 3)
    np.testing.assert_allclose(geodesic_loss(eye, eye).numpy(), 0.0, atol=3e-3)
    half = axis_angle_to_matrix(torch.tensor([[math.pi, 0, 0], [0, 0, math.pi]], dtype=dtype))
    np.testing.assert_allclose(geodesic_loss(half, eye).numpy(), math.pi, atol=3e-3)
    v = torch.tensor([[0.3, 0.0, 0.4], [0.0, -1.0, 0.0]], dtype=dtype)
    np.testing.assert_allclose(geodesic_loss(axis_angle_to_matrix(v), eye).numpy(),
                               [0.5, 1.0], rtol=1e-5)


@pytest.mark.parametrize('dtype', DTYPES)
@pytest.mark.parametrize('angle', [0.0, math.pi])
def test_geodesic_gradient_finite_at_zero_and_pi(dtype, angle):
    v = torch.tensor([[angle, 0.0, 0.0]], dtype=dtype, requires_grad=True)
    loss = geodesic_loss(axis_angle_to_matrix(v), torch.eye(3, dtype=dtype)[None])
    loss.sum().backward()
    assert torch.all(torch.isfinite(v.grad))
    R = torch.eye(3, dtype=dtype)[None].requires_grad_()
    geodesic_loss(R, torch.eye(3, dtype=dtype)[None]).sum().backward()
    assert torch.all(torch.isfinite(R.grad))


def test_geodesic_errors():
    with pytest.raises(ValueError, match=r'rotations must both be \(B, 3, 3\)'):
        geodesic_loss(torch.zeros(2, 3, 3), torch.zeros(3, 3, 3))
    with pytest.raises(ValueError, match=r'rotations must both be \(B, 3, 3\)'):
        geodesic_loss(torch.zeros(2, 4, 4), torch.zeros(2, 4, 4))


def test_translation_loss_hand_case():
    pred = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 2.0]])
    gt = torch.tensor([[0.3, 0.4, 0.0], [1.0, 2.0, 2.0]])
    np.testing.assert_allclose(translation_loss(pred, gt).numpy(), [0.5, 0.0], atol=1e-7)
    with pytest.raises(ValueError, match=r'translations must both be \(B, 3\)'):
        translation_loss(torch.zeros(2, 3), torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r'translations must both be \(B, 3\)'):
        translation_loss(torch.zeros(2, 3), torch.zeros(3, 3))


def test_total_loss_weights():
    cfg = LossConfig()
    assert (cfg.w_chamfer, cfg.w_translation, cfg.w_rotation) == (1000.0, 10.0, 1.0)
    assert cfg.squared_chamfer is False
    a, b = _clouds(torch.float64, b=2)
    v = torch.tensor([[0.3, 0.0, 0.4], [0.0, -1.0, 0.0]], dtype=torch.float64)
    t_pred = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]], dtype=torch.float64)
    t_gt = torch.tensor([[0.3, 0.4, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    outputs = {'reconstruction': a, 'axis_angle': v, 'translation': t_pred}
    eye = torch.eye(3, dtype=torch.float64).expand(2, 3, 3)
    loss, terms = total_loss(outputs, b, eye, t_gt)
    cd = chamfer_distance(a, b).mean().item()
    assert terms['chamfer'] == pytest.approx(cd)
    assert terms['rotation'] == pytest.approx(0.75, rel=1e-6)
    assert terms['translation'] == pytest.approx(0.3, rel=1e-9)
    assert loss.item() == pytest.approx(1000 * cd + 10 * 0.3 + 0.75, rel=1e-6)
    assert terms['total'] == pytest.approx(loss.item())
    sq, sq_terms = total_loss(outputs, b, eye, t_gt, LossConfig(
        w_chamfer=1.0, w_translation=0.0, w_rotation=0.0, squared_chamfer=True))
    assert sq.item() == pytest.approx(chamfer_distance(a, b, squared=True).mean().item())
