# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Verification z-buffer: the visible side of a posed model, wherever its origin is."""

import numpy as np
import pytest
import torch

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix
from cloudaae_ros.inference.verification import visible_surface

K = torch.tensor([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def _cube_surface(edge=0.1, per_side=12):
    g = (np.arange(per_side) + 0.5) / per_side * edge - edge / 2
    a, b = np.meshgrid(g, g)
    a, b = a.ravel(), b.ravel()
    h = np.full_like(a, edge / 2)
    faces = [np.stack(p, 1) for p in ((a, b, h), (a, b, -h), (a, h, b), (a, -h, b),
                                      (h, a, b), (-h, a, b))]
    return np.concatenate(faces)  # (6 per_side^2, 3) metres, centred


def _visible(points, R, t, extent=0.1732):
    posed = torch.from_numpy((points @ R.T + t)[None].astype(np.float32))
    return visible_surface(posed, K, torch.tensor([extent]), 24, 0.01)[0].numpy()


@pytest.mark.parametrize('offset', [(0.0, 0.0, 0.1), (0.1, 0.0, 0.0), (0.07, -0.07, 0.05)])
def test_visible_points_do_not_depend_on_the_model_origin(offset):
    cube = _cube_surface()
    R = axis_angle_to_matrix(np.array([0.5, -0.4, 0.3]))
    t = np.array([0.05, -0.02, 0.7])  # where the cube's centre goes
    centred = _visible(cube, R, t)
    offset = np.asarray(offset)
    shifted = _visible(cube - offset, R, t + R @ offset)  # same surface, origin moved
    np.testing.assert_array_equal(shifted, centred)
    assert 0.1 < centred.mean() < 0.5  # at most half the cube faces the camera


def test_visible_side_faces_the_camera():
    cube = _cube_surface()
    vis = _visible(cube, np.eye(3), np.array([0.0, 0.0, 0.8]))
    front = cube[:, 2] < -0.0499  # the face nearest the camera (z toward it is smaller)
    back = cube[:, 2] > 0.0499
    assert vis[front].all() and not vis[back].any()
