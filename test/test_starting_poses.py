# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.inference.starting_poses: the search's starting translations.

A cube seen face-on from the camera: its near side lands on the segment, the network's
centre is kept when it is near the segment and pushed back when it is not, a box posed from
its segment alone gets the box's axes; float32 and float64 inputs give the same result;
bad shapes and a segment centred on the camera raise.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cloudaae_ros.geometry.rotation_sets import principal_axes
from cloudaae_ros.inference.starting_poses import (
    centre_estimate, segment_start, surface_translations)


def _cube(rng, n=4000, half=0.05):
    """(n, 3) float64 points on the surface of a cube of side 2 * half, object frame."""
    pts = rng.uniform(-half, half, (n, 3))
    axis = rng.integers(0, 3, n)
    pts[np.arange(n), axis] = np.where(rng.random(n) < 0.5, -half, half)
    return pts


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_the_model_near_side_lands_on_the_segment(dtype):
    rng = np.random.default_rng(0)
    cube = _cube(rng)
    R = Rotation.random(5, random_state=1).as_matrix()
    # the segment: the cube's front face, 1 m straight ahead
    segment = np.c_[rng.uniform(-0.05, 0.05, (500, 2)), np.full(500, 0.95)]
    t = surface_translations(R.astype(dtype), cube.astype(dtype), segment.astype(dtype))
    assert t.shape == (5, 3) and t.dtype == np.float64
    for k in range(5):
        posed = cube @ R[k].T + t[k]
        assert posed[:, 2].min() > 0.90 and posed[:, 2].max() < 1.1  # behind the surface
        assert posed.mean(0)[2] > segment[:, 2].mean()  # not in front of what is seen
    t64 = surface_translations(R, cube, segment)
    np.testing.assert_allclose(t, t64, atol=1e-6)  # float32 input: the same translations
    identity = surface_translations(np.eye(3)[None], cube, segment, front=0.2)[0]
    np.testing.assert_allclose(identity, [0.0, 0.0, 1.0], atol=0.01)  # the cube's centre


def test_the_network_centre_is_kept_near_the_segment_and_pushed_back_when_far():
    segment = np.array([[0.0, 0.0, 1.0], [0.02, 0.0, 1.0], [0.0, 0.02, 1.0]])
    centroid = np.array([0.01, 0.0, 0.0])
    near = centre_estimate(np.eye(3), [0.0, 0.0, 1.03], centroid, segment, 0.1)
    np.testing.assert_allclose(near, [0.01, 0.0, 1.03])  # the network's own
    far = centre_estimate(np.eye(3), [0.5, 0.0, 1.0], centroid, segment, 0.1)
    seg_c = segment.mean(0)
    np.testing.assert_allclose(far, seg_c + 0.025 * seg_c / np.linalg.norm(seg_c))
    assert np.allclose(centre_estimate(np.eye(3, dtype=np.float32), np.float32([0.5, 0, 1]),
                                       centroid.astype(np.float32),
                                       segment.astype(np.float32), 0.1), far)


def test_a_box_posed_from_its_segment_alone_takes_its_axes():
    rng = np.random.default_rng(2)
    box = rng.uniform(-1, 1, (3000, 3)) * [0.1, 0.04, 0.01]  # a flat box, object frame
    centroid, axes = principal_axes(box)
    cm = SimpleNamespace(axes=axes, diameter=0.2, centroid=centroid)
    R_true = Rotation.from_euler('xyz', [20, -30, 50], degrees=True).as_matrix()
    segment = box @ R_true.T + [0.1, -0.05, 0.8]
    R, t = segment_start(cm, segment)
    assert np.isclose(np.linalg.det(R), 1.0)
    for k in range(3):  # each axis onto the segment's same axis, up to its sign
        assert abs(R[:, k] @ R_true[:, k]) > 0.99
    seg_c = segment.mean(0)
    centre = R @ centroid + t
    np.testing.assert_allclose(centre, seg_c + 0.05 * seg_c / np.linalg.norm(seg_c))


def test_bad_shapes_and_values_raise():
    seg = np.zeros((4, 3)) + [0, 0, 1]
    with pytest.raises(ValueError, match=r'R must have shape \(H, 3, 3\)'):
        surface_translations(np.eye(3), seg, seg)
    with pytest.raises(ValueError, match=r'model_points must have shape \(N, 3\)'):
        surface_translations(np.eye(3)[None], np.zeros((0, 3)), seg)
    with pytest.raises(ValueError, match=r'segment must have shape \(N, 3\)'):
        surface_translations(np.eye(3)[None], seg, seg[:, :2])
    with pytest.raises(ValueError, match=r'front must be in \(0, 1\]'):
        surface_translations(np.eye(3)[None], seg, seg, front=0.0)
    with pytest.raises(ValueError, match='R_net, t_net and centroid must have shapes'):
        centre_estimate(np.eye(3), np.zeros(2), np.zeros(3), seg, 0.1)
    with pytest.raises(ValueError, match='diameter must be > 0'):
        centre_estimate(np.eye(3), np.zeros(3), np.zeros(3), seg, 0.0)
    cm = SimpleNamespace(axes=np.eye(3), diameter=0.1, centroid=np.zeros(3))
    with pytest.raises(ValueError, match='segment must have at least 3 points, got 2'):
        segment_start(cm, seg[:2])
    at_origin = np.array([[0.01, 0, 0], [-0.01, 0, 0], [0, 0.01, 0], [0, -0.01, 0]])
    for call in (lambda: surface_translations(np.eye(3)[None], seg, at_origin),
                 lambda: centre_estimate(np.eye(3), np.zeros(3), np.zeros(3), at_origin, 0.1),
                 lambda: segment_start(cm, at_origin)):
        with pytest.raises(ValueError, match='centroid is at the camera origin'):
            call()
