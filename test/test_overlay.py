# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests of cloudaae_ros.evaluation.overlay (ROS-free): colour map, posed points, outlines."""

import numpy as np
import pytest

from cloudaae_ros.evaluation.overlay import (class_bgr, class_rgb, depth_colormap,
                                             draw_overlay, OUTLINE_BGR, OverlayPose, PALETTE)

K = np.array([[300.0, 0.0, 80.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])


def _scene(dtype=np.uint16):
    """(120, 160) depth: a wall at 1.2 m with a 0.9 m box, a hole of invalid pixels."""
    metres = np.full((120, 160), 1.2)
    metres[40:80, 60:100] = 0.9
    metres[:10, :10] = 0.0
    if dtype == np.uint16:
        return np.round(metres * 1000).astype(np.uint16), 0.001
    return metres.astype(dtype), None


@pytest.mark.parametrize('dtype', [np.uint16, np.float32, np.float64])
def test_colormap_plain_and_empty_overlay(dtype):
    depth, scale = _scene(dtype)
    plain = depth_colormap(depth, scale)
    assert plain.shape == (120, 160, 3) and plain.dtype == np.uint8
    assert np.all(plain[:10, :10] == 0)  # invalid: black
    assert plain[60, 80].sum() > plain[100, 20].sum()  # nearer is brighter
    np.testing.assert_array_equal(draw_overlay(depth, K, (), scale), plain)


@pytest.mark.parametrize('class_id', [0, 3, 14])
def test_projected_model_points_carry_the_class_colour(class_id, rng):
    depth, scale = _scene()
    points = rng.uniform(-0.03, 0.03, (200, 3))  # (N, 3) metres, object frame
    R, t = np.eye(3), np.array([0.01, -0.02, 0.9])
    pose = OverlayPose(class_id, points, R, t, 'mug 0.87')
    image = draw_overlay(depth, K, [pose], scale)
    cam = points @ R.T + t
    uv = np.round(cam[:, :2] / cam[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]])
    pixels = image[uv[:, 1].astype(int), uv[:, 0].astype(int)]  # (N, 3) BGR
    assert np.all(pixels == class_bgr(class_id))
    assert class_bgr(class_id) == tuple(int(round(255 * c)) for c in class_rgb(class_id)[::-1])
    plain = depth_colormap(depth, scale)
    far = image[100:, :40]  # away from the object and its label: untouched
    np.testing.assert_array_equal(far, plain[100:, :40])
    right = int(uv[:, 0].max()) + 4
    assert np.any(image[:, right:] != plain[:, right:])  # the label, right of the points


def test_ground_truth_outline_and_points_behind_the_camera(rng):
    depth, scale = _scene()
    points = rng.uniform(-0.03, 0.03, (400, 3))
    gt = OverlayPose(2, points, np.eye(3), np.array([0.0, 0.0, 0.9]))
    image = draw_overlay(depth, K, (), scale, ground_truth=[gt])
    white = np.all(image == OUTLINE_BGR, axis=2)  # (H, W)
    assert white.sum() > 20
    ys, xs = np.nonzero(white)
    assert 40 < xs.mean() < 120 and 30 < ys.mean() < 90  # around the object
    behind = OverlayPose(1, points, np.eye(3), np.array([0.0, 0.0, -1.0]), 'x 0.1')
    np.testing.assert_array_equal(draw_overlay(depth, K, [behind], scale),
                                  depth_colormap(depth, scale))


def test_overlay_errors():
    depth, scale = _scene()
    with pytest.raises(ValueError, match='class_id must be an integer >= 0'):
        class_bgr(-1)
    with pytest.raises(ValueError, match='near < far'):
        depth_colormap(depth, scale, (2.0, 1.0))
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\)'):
        draw_overlay(depth, K, [OverlayPose(0, np.zeros((5, 2)), np.eye(3), np.ones(3))],
                     scale)
    with pytest.raises(ValueError, match='max_points'):
        draw_overlay(depth, K, (), scale, max_points=0)
    with pytest.raises(ValueError, match='depth_scale'):
        draw_overlay(depth, K)  # integer depth needs its scale
    assert len(PALETTE) >= 10


def test_overlay_draws_on_the_colour_image(rng):
    depth, scale = _scene()
    color = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)  # RGB
    np.testing.assert_array_equal(draw_overlay(depth, K, (), scale, color=color),
                                  color[..., ::-1])  # no estimate: the image, as BGR
    points = rng.uniform(-0.03, 0.03, (200, 3))
    pose = OverlayPose(2, points, np.eye(3), np.array([0.0, 0.0, 0.9]), '')
    image = draw_overlay(depth, K, [pose], scale, color=color)
    cam = points + pose.t
    uv = np.round(cam[:, :2] / cam[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]])
    assert np.all(image[uv[:, 1].astype(int), uv[:, 0].astype(int)] == class_bgr(2))
    assert np.array_equal(image[5, 5], color[5, 5, ::-1])  # far from the points: the image
    with pytest.raises(ValueError, match='color must be'):
        draw_overlay(depth, K, (), scale, color=color[:100])
    with pytest.raises(ValueError, match='color must be'):
        draw_overlay(depth, K, (), scale, color=color.astype(np.float32))
