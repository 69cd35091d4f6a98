# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.geometry.hpr: batched exact HPR vs the naive reference and Open3D."""

import numpy as np
import pytest

from cloudaae_ros.geometry.hpr import (flip_radius, hpr_open3d, hpr_with_occluders,
                                       REFERENCE_GAMMA, spherical_flip)
from cloudaae_ros.data.synthesis import draw_occluders, SynthesisConfig
from reference_ops import hpr_naive


def _posed(ycbv_points, source, count, rng, class_ids=None):
    cid, R, t = source.draw(count, rng, class_ids)
    return np.einsum('bij,bnj->bni', R, ycbv_points[cid]) + t[:, None, :], t


def _sphere(n, rng, centre=(0.0, 0.0, 1.0), radius=0.1):
    d = rng.normal(size=(n, 3))
    return np.asarray(centre) + radius * d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize('parallel', [True, False])
def test_batched_matches_naive_on_real_models(ycbv_points, ycbv_pose_source, parallel):
    rng = np.random.default_rng(3)
    objects, t = _posed(ycbv_points, ycbv_pose_source, 6, rng)
    occluders = draw_occluders(t, SynthesisConfig(), rng)
    vis_clean, vis_occ, vis_s = hpr_with_occluders(objects, occluders, parallel=parallel)
    n = objects.shape[1]
    assert vis_clean.shape == vis_occ.shape == (6, n) and vis_s.shape == occluders.shape[:2]
    occluded_somewhere = False
    for i in range(len(objects)):
        np.testing.assert_array_equal(vis_clean[i], hpr_naive(objects[i]))
        full = hpr_naive(np.vstack([objects[i], occluders[i]]))
        np.testing.assert_array_equal(vis_occ[i], full[:n])
        np.testing.assert_array_equal(vis_s[i], full[n:])
        assert not np.any(vis_occ[i] & ~vis_clean[i])  # occluders only ever hide points
        occluded_somewhere |= vis_occ[i].sum() < vis_clean[i].sum()
    assert occluded_somewhere


def test_batched_matches_naive_when_an_occluder_sets_the_flip_radius(ycbv_points,
                                                                     ycbv_pose_source):
    # Occluders beyond the object: the farthest point is an occluder, the full-hull branch.
    rng = np.random.default_rng(5)
    objects, t = _posed(ycbv_points, ycbv_pose_source, 3, rng)
    far = t[:, None, :] * 1.5 + rng.normal(0.0, 0.01, (3, 100, 3))
    near = t[:, None, :] * 0.6 + rng.normal(0.0, 0.01, (3, 100, 3))
    occluders = np.concatenate([near, far], 1)
    assert np.all(flip_radius(occluders) > flip_radius(objects))
    vis_clean, vis_occ, vis_s = hpr_with_occluders(objects, occluders)
    n = objects.shape[1]
    for i in range(3):
        full = hpr_naive(np.vstack([objects[i], occluders[i]]))
        np.testing.assert_array_equal(vis_occ[i], full[:n])
        np.testing.assert_array_equal(vis_s[i], full[n:])
        np.testing.assert_array_equal(vis_clean[i], hpr_naive(objects[i]))


def test_no_occluders(ycbv_points, ycbv_pose_source):
    objects, _ = _posed(ycbv_points, ycbv_pose_source, 2, np.random.default_rng(1))
    vis_clean, vis_occ, vis_s = hpr_with_occluders(objects, np.zeros((2, 0, 3)))
    np.testing.assert_array_equal(vis_clean, vis_occ)
    assert vis_s.shape == (2, 0)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_sphere_shows_about_half(dtype, rng):
    pts = _sphere(3000, rng).astype(dtype)
    vis = hpr_naive(pts)
    # From 0.9 m the visible cap of a 0.1 m sphere is (1 - 0.1) / 2 of its area: 45%.
    assert 0.40 < vis.mean() < 0.50, vis.mean()
    # The near cap is seen, the far cap never (HPR is lenient only near the silhouette).
    normal_z = (pts[:, 2] - 1.0) / 0.1
    assert vis[normal_z < -0.3].mean() > 0.95
    assert not np.any(vis[normal_z > 0.3])
    fast, _, _ = hpr_with_occluders(pts[None], np.zeros((1, 0, 3), dtype))
    np.testing.assert_array_equal(fast[0], vis)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_open3d_agrees_with_naive(dtype, ycbv_points, ycbv_pose_source):
    objects, _ = _posed(ycbv_points, ycbv_pose_source, 3, np.random.default_rng(11))
    for obj in objects.astype(dtype):
        np.testing.assert_array_equal(hpr_open3d(obj), hpr_naive(obj))


def test_spherical_flip_and_radius(rng):
    pts = _sphere(50, rng)
    r = flip_radius(pts)
    assert r == pytest.approx(np.linalg.norm(pts, axis=1).max() * 10 ** REFERENCE_GAMMA)
    flipped = spherical_flip(pts, r)
    np.testing.assert_allclose(np.linalg.norm(flipped, axis=1),
                               2 * r - np.linalg.norm(pts, axis=1))
    # Same direction from the camera.
    cos = (flipped * pts).sum(1) / np.linalg.norm(flipped, axis=1) / np.linalg.norm(pts, axis=1)
    np.testing.assert_allclose(cos, 1.0)
    np.testing.assert_allclose(flip_radius(np.stack([pts, 2 * pts])), [r, 2 * r])


def test_tiny_and_degenerate_sets():
    np.testing.assert_array_equal(hpr_naive(np.array([[0, 0, 1.0], [0, 1, 1.0]])), [1, 1])
    plane = np.c_[np.random.default_rng(0).random((20, 2)), np.ones(20)]
    assert hpr_naive(plane).shape == (20,)


def test_errors():
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\)'):
        hpr_naive(np.zeros((4, 2)))
    with pytest.raises(ValueError, match='points is empty'):
        hpr_naive(np.zeros((0, 3)))
    with pytest.raises(ValueError, match='HPR is undefined for a point at the camera origin'):
        hpr_naive(np.array([[0, 0, 0.0], [0, 0, 1.0], [0, 1, 1], [1, 0, 1], [1, 1, 2]]))
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\)'):
        hpr_open3d(np.zeros((4, 4)))
    with pytest.raises(ValueError, match=r'objects must have shape \(B, N, 3\)'):
        hpr_with_occluders(np.zeros((4, 3)), np.zeros((4, 0, 3)))
    with pytest.raises(ValueError, match='objects is empty'):
        hpr_with_occluders(np.zeros((1, 0, 3)), np.zeros((1, 0, 3)))
    with pytest.raises(ValueError, match=r'occluders must have shape \(B, S, 3\) with B=2'):
        hpr_with_occluders(np.ones((2, 5, 3)), np.ones((3, 5, 3)))
