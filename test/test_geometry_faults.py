# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Geometry faults of issue 20: degenerate Kabsch, large-object grids, thin-object ICP bias."""

import numpy as np
import pytest
import torch

from cloudaae_ros.geometry.batched_icp import kabsch_batched
from cloudaae_ros.geometry.icp import kabsch
from cloudaae_ros.geometry.rotations import geodesic_angle, random_rotations


def _collinear(rng, n=12, length=0.2):
    """(n, 3) float64 points on a random line through (0.1, -0.05, 0.8), metres."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return np.array([0.1, -0.05, 0.8]) + rng.uniform(-length / 2, length / 2, (n, 1)) * direction


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
@pytest.mark.parametrize('n', [3, 5, 40])
def test_kabsch_collinear_points_give_a_translation_only_step(rng, dtype, n):
    src = _collinear(rng, n).astype(dtype)
    shift = np.array([0.001, 0.0, 0.0], dtype=dtype)
    R, t = kabsch(src, src + shift)
    assert geodesic_angle(np.asarray(R, np.float64), np.eye(3)) < 1e-6
    np.testing.assert_allclose(t, shift, atol=1e-6)


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_kabsch_batched_collinear_items_give_translation_only_steps(rng, dtype):
    """Collinear, coincident and general items in one batch: each gets its own rule."""
    line = _collinear(rng, 40)
    general = rng.normal(0, 0.05, (40, 3)) + np.array([0, 0, 0.8])
    coincident = np.broadcast_to(line[:1], (40, 3))
    src = np.stack([line, general, coincident, line])
    shift = np.array([[0.001, 0, 0], [0, 0.002, 0], [0, 0, -0.001], [0.0005, 0.0005, 0]])
    R_true = random_rotations(1, rng)[0]
    dst = src + shift[:, None]
    dst[1] = (general - general.mean(0)) @ R_true.T + general.mean(0) + shift[1]
    w = np.ones((4, 40))
    w[3, 20:] = 0.0  # partial weights, still collinear
    R, t = kabsch_batched(*(torch.as_tensor(a, dtype=dtype) for a in (src, dst, w)))
    R, t = R.double().numpy(), t.double().numpy()
    for b in (0, 2, 3):
        assert geodesic_angle(R[b], np.eye(3)) < 1e-5, b
        np.testing.assert_allclose(t[b], shift[b], atol=2e-5 if dtype == torch.float32 else 1e-9)
    np.testing.assert_allclose(R[1], R_true, atol=1e-4 if dtype == torch.float32 else 1e-9)


def test_kabsch_batched_agrees_with_kabsch_on_degenerate_items(rng):
    src = np.stack([_collinear(rng, 30), rng.normal(size=(30, 3))])
    dst = src + rng.normal(0, 0.001, (2, 30, 3))
    w = torch.ones(2, 30, dtype=torch.float64)
    R, t = kabsch_batched(torch.from_numpy(src), torch.from_numpy(dst), w)
    for b in range(2):
        Rb, tb = kabsch(src[b], dst[b])
        np.testing.assert_allclose(R[b].numpy(), Rb, atol=1e-9)
        np.testing.assert_allclose(t[b].numpy(), tb, atol=1e-9)
