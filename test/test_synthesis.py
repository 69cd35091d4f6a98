# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.data.synthesis on the real YCB-V models and poses."""

import copy
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cloudaae_ros.geometry.hpr import hpr_with_occluders
from cloudaae_ros.data.synthesis import (draw_occluders, encode_segments, LINEMOD_SYNTHESIS,
                                         sample_indices, SynthesisConfig, Synthesizer,
                                         YCBV_SYNTHESIS)
from reference_ops import hpr_naive

SIGMA = 0.0013
LARGE = np.array([1, 10, 15, 11])  # cracker box, pitcher, wood block, bleach: sparse points


@pytest.fixture(scope='module')
def synth(ycbv_points):
    return Synthesizer(ycbv_points)


def _posed(ycbv_points, class_ids, R, t):
    return np.einsum('bij,bnj->bni', R, ycbv_points[class_ids]) + t[:, None, :]


def _nearest(posed, points):
    """Distance and index of the nearest posed model point, per sample."""
    out = [cKDTree(p).query(q) for p, q in zip(posed, points)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def test_output_shapes_dtypes_and_one_hot(synth, ycbv_pose_source, rng):
    cid, R, t = ycbv_pose_source.draw(6, rng)
    b = synth.synthesize(cid, R, t, rng)
    assert b.inputs.shape == (6, 256, 24) and b.inputs.dtype == np.float32
    assert b.target.shape == (6, 1024, 3) and b.target.dtype == np.float32
    assert b.mean.shape == (6, 3) and b.mean.dtype == np.float32
    assert b.observed.shape == (6, 256, 3) and b.observed.dtype == np.float32
    assert b.R.shape == (6, 3, 3) and b.R.dtype == np.float32
    assert b.t.shape == (6, 3) and b.t.dtype == np.float32
    assert b.class_ids.dtype == np.int64 and b.visible_count.dtype == np.int64
    np.testing.assert_array_equal(b.class_ids, cid)
    onehot = b.inputs[:, :, 3:]
    np.testing.assert_array_equal(onehot.sum(-1), 1.0)
    np.testing.assert_array_equal(onehot.argmax(-1), np.repeat(cid[:, None], 256, 1))
    np.testing.assert_allclose(b.R, R, atol=1e-6)
    np.testing.assert_allclose(b.t, t, atol=1e-6)


def test_inputs_are_centred(synth, ycbv_pose_source, rng):
    cid, R, t = ycbv_pose_source.draw(6, rng)
    b = synth.synthesize(cid, R, t, rng)
    np.testing.assert_allclose(b.inputs[:, :, :3].mean(1), 0.0, atol=1e-6)
    np.testing.assert_allclose(b.inputs[:, :, :3] + b.mean[:, None], b.observed, atol=1e-6)
    np.testing.assert_allclose(b.observed.mean(1), b.mean, atol=1e-6)


def test_noise_sigma_is_1_3_mm(ycbv_points, ycbv_pose_source, rng):
    synth = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, num_occluders=0))
    cid, R, t = ycbv_pose_source.draw(12, rng, np.resize(LARGE, 12))
    b = synth.synthesize(cid, R, t, rng)
    posed = _posed(ycbv_points, cid, R, t)
    _, idx = _nearest(posed, b.observed)
    residual = b.observed - posed[np.arange(12)[:, None], idx]
    sigma = np.sqrt((residual ** 2).mean())  # per-axis standard deviation
    assert abs(sigma - SIGMA) < 0.15 * SIGMA, sigma
    np.testing.assert_allclose(residual.mean((0, 1)), 0.0, atol=2e-4)
    quiet = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, num_occluders=0, noise_sigma=0.0))
    b0 = quiet.synthesize(cid, R, t, rng)
    assert _nearest(posed, b0.observed)[0].max() < 1e-6


def test_every_point_is_near_the_posed_model(synth, ycbv_points, ycbv_pose_source, rng):
    cid, R, t = ycbv_pose_source.draw(8, rng)
    b = synth.synthesize(cid, R, t, rng)
    posed = _posed(ycbv_points, cid, R, t)
    dist, _ = _nearest(posed, b.observed)
    assert dist.max() < 5 * SIGMA
    # The target is P_vis - mu: noise-free visible model points.
    dist_t, idx_t = _nearest(posed, b.target + b.mean[:, None])
    assert dist_t.max() < 1e-5
    for i in range(len(cid)):
        clean = hpr_naive(posed[i])  # HPR without occluders
        assert clean[idx_t[i]].all()
        # Every clean visible point is used before any repeats (1024 of them when enough).
        assert len(np.unique(idx_t[i])) == min(1024, clean.sum())


def test_observed_points_come_from_the_occluded_visible_set(synth, ycbv_points,
                                                            ycbv_pose_source):
    rng = np.random.default_rng(21)
    cid, R, t = ycbv_pose_source.draw(8, rng, np.resize(LARGE, 8))
    twin = copy.deepcopy(rng)  # synthesize draws the occluders first
    b = synth.synthesize(cid, R, t, rng)
    posed = _posed(ycbv_points, cid, R, t)
    occluders = draw_occluders(t, synth.config, twin)
    vis_clean, vis_occ, _ = hpr_with_occluders(posed, occluders)
    fallback = vis_occ.sum(1) < synth.config.min_visible
    vis_occ[fallback] = vis_clean[fallback]
    np.testing.assert_array_equal(b.visible_count, vis_occ.sum(1))
    _, idx = _nearest(posed, b.observed)
    assert np.take_along_axis(vis_occ, idx, 1).mean() > 0.98


def test_occluders_remove_points(ycbv_points, ycbv_pose_source):
    rng = np.random.default_rng(8)
    cid, R, t = ycbv_pose_source.draw(16, rng)
    occ = Synthesizer(ycbv_points).synthesize(cid, R, t, np.random.default_rng(1))
    clean = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, num_occluders=0)).synthesize(
        cid, R, t, np.random.default_rng(1))
    assert occ.visible_count.mean() < clean.visible_count.mean()
    assert np.all(occ.visible_count <= clean.visible_count)
    assert np.all(clean.visible_count > 100)


def test_min_visible_fallback_uses_the_clean_set(ycbv_points, ycbv_pose_source, rng):
    cid, R, t = ycbv_pose_source.draw(4, rng)
    always = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, min_visible=10 ** 6))
    clean = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, num_occluders=0))
    a = always.synthesize(cid, R, t, np.random.default_rng(0))
    c = clean.synthesize(cid, R, t, np.random.default_rng(0))
    np.testing.assert_array_equal(a.visible_count, c.visible_count)


def test_determinism(synth, ycbv_pose_source):
    cid, R, t = ycbv_pose_source.draw(4, np.random.default_rng(2))
    a = synth.synthesize(cid, R, t, np.random.default_rng(99))
    b = synth.synthesize(cid, R, t, np.random.default_rng(99))
    c = synth.synthesize(cid, R, t, np.random.default_rng(100))
    for name in ('inputs', 'target', 'mean', 'observed', 'visible_count'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.inputs, c.inputs)


def test_serial_equals_parallel(ycbv_points, ycbv_pose_source):
    cid, R, t = ycbv_pose_source.draw(4, np.random.default_rng(4))
    a = Synthesizer(ycbv_points).synthesize(cid, R, t, np.random.default_rng(5))
    b = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, parallel=False)).synthesize(
        cid, R, t, np.random.default_rng(5))
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.target, b.target)


def test_draw_occluders_reference_scheme(rng):
    t = np.tile([0.0, 0.0, 1.1], (4000, 1))
    cfg = SynthesisConfig()
    occ = draw_occluders(t, cfg, rng)
    assert occ.shape == (4000, 400, 3)
    centres = occ.reshape(4000, 2, 200, 3).mean(2).reshape(-1, 3)
    h_near = 2 * np.tan(np.radians(22.5)) * 0.5
    np.testing.assert_allclose(centres.std(0), [h_near * 58 / 45 / 10, h_near / 10, 0.1],
                               rtol=0.05)
    np.testing.assert_allclose(centres.mean(0), [0, 0, 0.8], atol=3e-3)
    blob = occ[0, :200]
    np.testing.assert_allclose(blob.std(0), 0.01, rtol=0.25)
    assert draw_occluders(t[:2], replace(cfg, num_occluders=0), rng).shape == (2, 0, 3)


def test_sample_indices(rng):
    mask = np.zeros((3, 10), dtype=bool)
    mask[0, :8] = True
    mask[1, [2, 5]] = True
    mask[2, :] = True
    idx = sample_indices(mask, 6, rng)
    assert idx.shape == (3, 6) and idx.dtype == np.int64
    assert np.all(np.take_along_axis(mask, idx, 1))
    assert len(np.unique(idx[0])) == 6 and len(np.unique(idx[2])) == 6  # no replacement
    assert set(idx[1]) <= {2, 5}
    big = sample_indices(mask, 25, rng)  # more than N columns: with replacement
    assert big.shape == (3, 25) and np.all(np.take_along_axis(mask, big, 1))
    with pytest.raises(ValueError, match='every row of mask needs at least one True entry'):
        sample_indices(np.zeros((2, 4), dtype=bool), 3, rng)


def test_encode_segments():
    pts = np.arange(24, dtype=np.float64).reshape(2, 4, 3)
    inputs, mean = encode_segments(pts, [2, 0], 5)
    assert inputs.shape == (2, 4, 8) and inputs.dtype == np.float32
    np.testing.assert_allclose(mean, pts.mean(1))
    np.testing.assert_allclose(inputs[:, :, :3], pts - pts.mean(1, keepdims=True))
    np.testing.assert_array_equal(inputs[0, :, 3:], np.tile([0, 0, 1, 0, 0], (4, 1)))
    np.testing.assert_array_equal(inputs[1, :, 3:], np.tile([1, 0, 0, 0, 0], (4, 1)))
    with pytest.raises(ValueError, match=r'points must have shape \(B, n, 3\) with n > 0'):
        encode_segments(np.zeros((1, 0, 3)), [0], 5)
    with pytest.raises(ValueError, match=r'class ids must be in 0\.\.4'):
        encode_segments(pts, [5, 0], 5)
    with pytest.raises(ValueError, match='1 class ids for 2 segments'):
        encode_segments(pts, [1], 5)


def test_synthesis_inputs_are_encoded_segments(ycbv_points, ycbv_pose_source):
    rng = np.random.default_rng(3)
    synth = Synthesizer(ycbv_points, SynthesisConfig(parallel=False))
    ids, R, t = ycbv_pose_source.draw(3, rng)
    batch = synth.synthesize(ids, R, t, rng)
    inputs, mean = encode_segments(batch.observed, ids, 21)
    np.testing.assert_allclose(batch.inputs, inputs, atol=1e-6)
    np.testing.assert_allclose(batch.mean, mean, atol=1e-6)


def test_presets():
    assert LINEMOD_SYNTHESIS.z_near == 0.4 and LINEMOD_SYNTHESIS.aspect == 57.5 / 45
    assert YCBV_SYNTHESIS.z_near == 0.5 and YCBV_SYNTHESIS.aspect == 58 / 45
    assert (YCBV_SYNTHESIS.n_points, YCBV_SYNTHESIS.n_target) == (256, 1024)
    assert YCBV_SYNTHESIS.noise_sigma == SIGMA


@pytest.mark.parametrize('kwargs, match', [
    ({'n_points': 0}, 'n_points must be >= 1, got 0'),
    ({'n_target': 0}, 'n_target must be >= 1, got 0'),
    ({'num_occluders': -1}, 'num_occluders must be >= 0, got -1'),
    ({'occluder_points': -2}, 'occluder_points must be >= 0, got -2'),
    ({'min_visible': -1}, 'min_visible must be >= 0, got -1'),
    ({'occluder_sigma': -0.1}, 'occluder_sigma must be >= 0'),
    ({'noise_sigma': float('nan')}, 'noise_sigma must be >= 0, got nan'),
    ({'z_near': 0.0}, 'z_near must be > 0, got 0.0'),
    ({'fov_deg': 180.0}, r'fov_deg must be in \(0, 180\), got 180.0'),
    ({'aspect': -1.0}, 'aspect must be > 0, got -1.0'),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SynthesisConfig(**kwargs)


def test_synthesizer_validation(synth, rng):
    eye = np.eye(3)[None]
    t = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match=r'model_points must have shape \(C, N, 3\)'):
        Synthesizer(np.zeros((10, 3)))
    with pytest.raises(TypeError, match='config must be a SynthesisConfig'):
        Synthesizer(np.zeros((1, 10, 3)), config={'n_points': 4})
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        synth.synthesize([0], eye, t, 0)
    with pytest.raises(ValueError, match=r'class_ids must have shape \(B,\) with B > 0'):
        synth.synthesize([], eye, t, rng)
    with pytest.raises(ValueError, match=r'class ids must be in 0\.\.20'):
        synth.synthesize([21], eye, t, rng)
    with pytest.raises(ValueError, match=r'R must have shape \(1, 3, 3\)'):
        synth.synthesize([0], np.eye(3), t, rng)
    with pytest.raises(ValueError, match=r't must have shape \(1, 3\)'):
        synth.synthesize([0], eye, t[0], rng)
    with pytest.raises(ValueError, match=r'in front of the camera \(t_z > 0\)'):
        synth.synthesize([0], eye, -t, rng)
