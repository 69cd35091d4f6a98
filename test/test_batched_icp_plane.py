# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Point-to-plane coarse ICP: the step, the normals, and a spin that only a handle reveals."""

import numpy as np
import pytest
import torch

from cloudaae_ros.data.object_models import model_diameter, subsample_evenly
from cloudaae_ros.geometry.batched_icp import (
    coarse_icp, plane_step, point_normals, rotation_vectors_to_matrices)
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from cloudaae_ros.inference.hypotheses import HypothesisConfig, HypothesisSearch
from cloudaae_ros.inference.verification import explained_fractions


def _plane_step_loop(source, target, normals, weights, point_weight, damping):
    """One batch at a time, one pair at a time: the normal equations of plane_step."""
    out_R, out_t = [], []
    for src, tgt, nrm, w in zip(source, target, normals, weights):
        c = (w[:, None] * src).sum(0) / max(w.sum(), 1e-12)
        hess, grad = np.zeros((6, 6)), np.zeros(6)
        for p, q, n, wi in zip(src, tgt, nrm, w):
            arm = p - c
            row = np.concatenate([np.cross(arm, n), n])  # d((x - q) . n) / d(rotation, shift)
            hess += wi * np.outer(row, row)
            grad += wi * row * np.dot(p - q, n)
            jac = np.hstack([-_skew(arm), np.eye(3)])  # d(x - q) / d(rotation, shift)
            hess += point_weight * wi * jac.T @ jac
            grad += point_weight * wi * jac.T @ (p - q)
        hess += damping * np.trace(hess) / 6 * np.eye(6)
        x = -np.linalg.solve(hess, grad) if w.sum() >= 3 else np.zeros(6)
        R = axis_angle_to_matrix(x[:3])
        out_R.append(R)
        out_t.append(c - R @ c + x[3:])
    return np.stack(out_R), np.stack(out_t)


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def test_plane_step_equals_the_loop(rng):
    from cloudaae_ros.geometry import batched_icp
    source = rng.normal(0, 0.05, (3, 40, 3)) + [0.0, 0.0, 0.8]
    target = source + rng.normal(0, 0.003, source.shape)
    normals = rng.normal(size=source.shape)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    weights = (rng.uniform(size=(3, 40)) > 0.3).astype(float)
    weights[2, 2:] = 0.0  # two pairs: the identity
    for point_weight in (0.0, 0.03, 1.0):
        R, t = plane_step(*(torch.from_numpy(a) for a in (source, target, normals, weights)),
                          point_weight)
        R_ref, t_ref = _plane_step_loop(source, target, normals, weights, point_weight,
                                        batched_icp.PLANE_DAMPING)
        np.testing.assert_allclose(R.numpy(), R_ref, atol=1e-9)
        np.testing.assert_allclose(t.numpy(), t_ref, atol=1e-9)
    np.testing.assert_allclose(R[2].numpy(), np.eye(3))


def test_rotation_vectors_to_matrices_match_axis_angle(rng):
    w = np.concatenate([rng.normal(0, 1.0, (5, 3)), np.zeros((1, 3))])
    np.testing.assert_allclose(rotation_vectors_to_matrices(torch.from_numpy(w)).numpy(),
                               np.stack([axis_angle_to_matrix(v) for v in w]), atol=1e-12)


def test_point_normals_of_a_sphere_and_a_plane(rng):
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    n = point_normals(0.05 * sphere)
    assert n.shape == (2000, 3) and n.dtype == np.float32
    assert np.abs(np.sum(n * sphere, 1)).min() > 0.98  # radial, either sign
    plane = np.c_[rng.uniform(-0.1, 0.1, (500, 2)), np.zeros(500)]
    assert np.abs(point_normals(plane)[:, 2]).min() > 0.999
    with pytest.raises(ValueError, match=r'shape \(M, 3\) with M >= 3'):
        point_normals(np.zeros((2, 3)))
    with pytest.raises(ValueError, match='finite'):
        point_normals(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match='neighbours must be an int >= 3'):
        point_normals(plane, neighbours=2)


def _handle_model(rng, n):
    """A pitcher-like shape: a capless cylinder (axis x, radius 5 cm, 20 cm) and a ridge."""
    k = n - n // 5
    a, x = rng.uniform(0, 2 * np.pi, k), rng.uniform(-0.1, 0.1, k)
    body = np.stack([x, 0.05 * np.cos(a), 0.05 * np.sin(a)], 1)
    lo, hi = np.array([-0.07, -0.012, 0.04]), np.array([0.07, 0.012, 0.075])
    size = hi - lo
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]])
    face = rng.choice(3, n // 5, p=areas / areas.sum())
    ridge = rng.uniform(lo, hi, (n // 5, 3))
    side = rng.integers(0, 2, n // 5).astype(bool)
    ridge[np.arange(n // 5), face] = np.where(side, hi[face], lo[face])
    return np.concatenate([body, ridge])


def _front_surface(points, R, t, f=1200.0):
    """The points a camera at the origin sees (nearest per pixel): (P, 3) camera frame."""
    cam = points @ R.T + t
    key = np.floor(f * cam[:, 0] / cam[:, 2]) * 1e5 + np.floor(f * cam[:, 1] / cam[:, 2])
    order = np.lexsort((cam[:, 2], key))
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    return cam[order[first]]


@pytest.fixture(scope='module')
def handle_scene():
    """(model (2048, 3), observed (256, 3), R_true, t_true): the ridge faces the camera."""
    model = subsample_evenly(_handle_model(np.random.default_rng(1), 20000), 2048)
    R = axis_angle_to_matrix(np.array([0.0, 0.0, 0.4])) @ axis_angle_to_matrix(
        np.array([np.pi, 0.0, 0.0]))
    t = np.array([0.0, 0.0, 0.6])
    observed = _front_surface(_handle_model(np.random.default_rng(0), 200000), R, t)
    return model.astype(np.float64), subsample_evenly(observed, 256), R, t


def test_plane_steps_turn_a_spun_handle_home_where_point_steps_stall(handle_scene):
    """Turned about the body's axis, only the ridge can turn it back: point-to-point pairs
    slide along the body and stall 10-17 degrees off; point-to-plane steps come nearer from
    every start, home (< 4 degrees) from 15 and 25 degrees."""
    model, observed, R_true, t_true = handle_scene
    cfg = HypothesisConfig()
    radii = [float(r[0]) for r in cfg.radii([model_diameter(model)])] + cfg.radii()
    errors = {}
    for name, normals in (('point', None), ('plane', point_normals(model).astype(np.float64))):
        R0 = np.stack([R_true @ axis_angle_to_matrix(np.array([np.radians(a), 0.0, 0.0]))
                       for a in (-25, -15, 15, 25)])
        R, _t, _d = coarse_icp(
            torch.from_numpy(observed[None]), torch.ones(1, len(observed), dtype=torch.bool),
            torch.from_numpy(model[None]), torch.from_numpy(R0[None]),
            torch.from_numpy(np.tile(t_true, (1, 4, 1))), radii, None,
            None if normals is None else torch.from_numpy(normals[None]))
        errors[name] = np.degrees([geodesic_angle(r, R_true) for r in R[0].numpy()])
    assert errors['point'].min() > 8.0, errors
    assert np.all(errors['plane'] < errors['point']), errors
    assert np.all(errors['plane'][2:] < 4.0), errors  # -15, -25: a local minimum 9 deg off


def test_search_turns_the_spun_handle_home(handle_scene):
    """The search's stages from spun starts, depth alone (no frame): within 5 degrees
    (with ``icp_metric`` 'point', the old steps, both stay more than 8 degrees off)."""
    model, observed, R_true, t_true = handle_scene
    R0 = np.stack([R_true @ axis_angle_to_matrix(np.array([np.radians(a), 0.0, 0.0]))
                   for a in (15, 25)])
    errors = {}
    for metric in ('point', 'plane'):
        search = HypothesisSearch([model.astype(np.float32)], HypothesisConfig(icp_metric=metric))
        R, _t, score = search.refine_starts([(0, observed)], R0[None],
                                            np.tile(t_true, (1, 2, 1)), None)
        errors[metric] = np.degrees([geodesic_angle(r, R_true) for r in R[0]])
    assert errors['point'].min() > 8.0 and errors['plane'].max() < 5.0, errors


def test_explained_fractions_equal_the_estimator_score(estimator, ycbv_points, rng):
    c = 10
    R = np.stack([axis_angle_to_matrix(rng.normal(0, 0.1, 3)) for _ in range(3)])
    t = np.array([0.0, 0.0, 0.7]) + rng.normal(0, 0.003, (3, 3))
    observed = (ycbv_points[c][:700] @ R[0].T + t[0]) + rng.normal(0, 0.002, (700, 3))
    got = explained_fractions([observed], [estimator.search.class_model(c).tree], R[None],
                              t[None], estimator.config.hypotheses.inlier_distance)
    want = [estimator.score(c, observed, R[k], t[k]) for k in range(3)]
    np.testing.assert_allclose(got[0], want)
    assert got[0, 0] > 0.5 > got[0, 1:].min()


def test_icp_metric_is_checked():
    with pytest.raises(ValueError, match="icp_metric must be 'plane' or 'point'"):
        HypothesisConfig(icp_metric='points')
