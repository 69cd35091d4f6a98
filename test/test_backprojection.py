# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.geometry.backprojection: depth decoding, back-projection, segments."""

import cv2
import numpy as np
import pytest

from cloudaae_ros.geometry import backprojection as bp
import reference_ops as ref

K = np.array([[572.4, 0.0, 32.3], [0.0, 573.6, 24.1], [0.0, 0.0, 1.0]])
H, W = 48, 64


def _scene(rng, count=400, quantum=None):
    """Known points on pixel centres; returns them and a z-buffered depth image."""
    u = rng.integers(0, W, count)
    v = rng.integers(0, H, count)
    z = rng.uniform(0.5, 1.5, count)
    if quantum is not None:
        z = np.round(z / quantum) * quantum
    rays = np.stack([u, v, np.ones(count)], 1) @ np.linalg.inv(K).T
    pts = rays * z[:, None]  # (count, 3)
    uv = np.round(bp.project(pts, K)).astype(int)
    depth = np.full((H, W), np.inf)
    winner = -np.ones((H, W), dtype=int)
    for i, (uu, vv) in enumerate(uv):  # z-buffer: nearest point wins
        if pts[i, 2] < depth[vv, uu]:
            depth[vv, uu], winner[vv, uu] = pts[i, 2], i
    mask = winner >= 0
    order = winner[mask]  # row-major, like backproject
    return pts[order], np.where(mask, depth, 0.0), mask


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_round_trip_float_metres(dtype):
    rng = np.random.default_rng(0)
    expected, depth, mask = _scene(rng)
    got = bp.backproject(depth.astype(dtype), K.astype(dtype), mask)
    assert got.dtype == np.float32 and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, atol=1e-5)
    np.testing.assert_allclose(bp.project(got, K), bp.project(expected, K), atol=1e-3)


def test_round_trip_uint16_mm():
    rng = np.random.default_rng(1)
    expected, depth, mask = _scene(rng, quantum=0.001)
    depth_mm = np.round(depth * 1000).astype(np.uint16)
    got = bp.backproject(depth_mm, K, mask.astype(np.uint8) * 255, depth_scale=0.001)
    np.testing.assert_allclose(got, expected, atol=1e-5)


@pytest.mark.parametrize('skew', [0.0, 3.0])
def test_matches_naive_reference(skew):
    rng = np.random.default_rng(3)
    Ks = K.copy()
    Ks[0, 1] = skew
    depth = rng.uniform(0.0, 2.0, (12, 16)).astype(np.float32)
    depth[rng.random((12, 16)) < 0.2] = np.nan
    mask = rng.random((12, 16)) < 0.7
    fast = bp.backproject(depth, Ks, mask, depth_range=(0.3, 1.8))
    slow = ref.backproject_naive(depth, Ks, mask, depth_range=(0.3, 1.8))
    np.testing.assert_allclose(fast, slow, atol=1e-6)
    np.testing.assert_allclose(bp.project(fast, Ks), bp.project(fast, Ks).round(), atol=1e-3)


def test_invalid_pixels_ignored():
    depth = np.full((2, 3), 1.0, dtype=np.float32)
    depth[0, 0], depth[0, 1], depth[0, 2], depth[1, 0] = 0.0, np.nan, np.inf, -1.0
    metres = bp.depth_to_metres(depth)
    assert metres.dtype == np.float32
    np.testing.assert_array_equal(metres, [[0, 0, 0], [0, 1, 1]])
    pts = bp.backproject(depth, K, np.ones((2, 3), bool))
    assert pts.shape == (2, 3)
    np.testing.assert_allclose(pts[:, 2], 1.0)
    depth[1, 2] = 7.0  # beyond the far limit
    assert bp.backproject(depth, K, np.ones((2, 3), bool)).shape == (1, 3)


def test_depth_to_metres_uint16():
    d = np.array([[0, 1000], [65535, 250]], dtype=np.uint16)
    np.testing.assert_allclose(bp.depth_to_metres(d, 0.001), [[0, 1.0], [65.535, 0.25]],
                               rtol=1e-6)
    np.testing.assert_allclose(bp.depth_to_metres(d, 0.0001)[0, 1], 0.1, rtol=1e-6)


def test_validation_messages():
    depth = np.ones((4, 5), np.float32)
    mask = np.ones((4, 5), bool)
    with pytest.raises(ValueError, match='depth_scale .* is required for uint16'):
        bp.depth_to_metres(np.ones((2, 2), np.uint16))
    with pytest.raises(ValueError, match=r'depth must have shape \(H, W\)'):
        bp.depth_to_metres(np.ones((2, 2, 1)))
    with pytest.raises(TypeError, match='depth must be an integer or float'):
        bp.depth_to_metres(np.ones((2, 2), dtype=complex))
    with pytest.raises(ValueError, match=r'mask shape \(4, 4\) does not match depth shape'):
        bp.backproject(depth, K, np.ones((4, 4), bool))
    with pytest.raises(TypeError, match='mask must be bool or integer'):
        bp.backproject(depth, K, mask.astype(float))
    with pytest.raises(ValueError, match='positive fx and fy'):
        bp.backproject(depth, np.diag([-1.0, 1.0, 1.0]), mask)
    with pytest.raises(ValueError, match='K must be finite'):
        bp.backproject(depth, np.full((3, 3), np.nan), mask)
    with pytest.raises(ValueError, match=r'K must have shape \(3, 3\)'):
        bp.backproject(depth, np.eye(4), mask)
    with pytest.raises(ValueError, match='last row must be'):
        bp.backproject(depth, K + 1.0, mask)
    with pytest.raises(ValueError, match='depth_range must satisfy'):
        bp.backproject(depth, K, mask, depth_range=(2.0, 1.0))
    with pytest.raises(ValueError, match='z > 0'):
        bp.project(np.array([[0.0, 0.0, -1.0]]), K)


def _blob(rng, n=300, dtype=np.float64):
    return (rng.normal(0, 0.02, (n, 3)) + [0.0, 0.0, 0.8]).astype(dtype)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_outlier_mask_matches_naive(dtype):
    rng = np.random.default_rng(4)
    pts = np.concatenate([_blob(rng, 120, dtype), np.array([[0.3, 0.3, 1.2]], dtype)])
    fast = bp.statistical_outlier_mask(pts, 8, 2.0)
    np.testing.assert_array_equal(fast, ref.statistical_outlier_mask_naive(pts, 8, 2.0))
    assert not fast[-1]


def test_clean_segment_drops_far_and_outliers():
    rng = np.random.default_rng(5)
    blob = _blob(rng)
    far = np.array([[1.0, 1.0, 2.0], [-1.0, 0.5, 3.0]])
    stray = np.array([[0.0, 0.0, 0.8 + 0.15]])  # inside max_radius, but isolated
    pts = np.concatenate([blob, far, stray]).astype(np.float32)
    cleaned, counts = bp.clean_segment(pts, bp.SegmentConfig(max_radius=0.2))
    assert counts['input'] == 303 and counts['radius'] == 301
    assert counts['outlier'] == len(cleaned) <= 300
    assert cleaned.dtype == np.float32
    assert not np.any(np.all(np.isclose(cleaned, stray), axis=1))
    mean_cfg = bp.SegmentConfig(max_radius=0.2, centre='mean', outlier_k=0)
    assert bp.clean_segment(blob, mean_cfg)[1]['outlier'] == 300


def test_resample():
    rng = np.random.default_rng(6)
    pts = _blob(rng, 100)
    out = bp.resample(pts, 40, rng)
    assert out.shape == (40, 3)
    assert len(np.unique(out, axis=0)) == 40  # without replacement
    out = bp.resample(pts, 256, rng)
    assert out.shape == (256, 3)
    assert len(np.unique(out, axis=0)) == 100  # every point kept
    again = bp.resample(pts, 40, np.random.default_rng(7))
    np.testing.assert_array_equal(again, bp.resample(pts, 40, np.random.default_rng(7)))
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        bp.resample(pts, 10, 0)
    with pytest.raises(ValueError, match='empty point set'):
        bp.resample(np.zeros((0, 3)), 10, rng)
    with pytest.raises(ValueError, match='n must be a positive int'):
        bp.resample(pts, 0, rng)


def test_segment_config_validation():
    with pytest.raises(ValueError, match='max_radius must be > 0'):
        bp.SegmentConfig(max_radius=0.0)
    with pytest.raises(TypeError, match='min_points must be an int'):
        bp.SegmentConfig(min_points=2.5)
    with pytest.raises(ValueError, match="centre must be 'median' or 'mean'"):
        bp.SegmentConfig(centre='mode')
    with pytest.raises(ValueError, match='depth_range'):
        bp.SegmentConfig(depth_range=(1.0,))


def _flat_scene():
    depth = np.zeros((H, W), np.uint16)
    depth[10:30, 20:40] = 800  # a 20 x 20 patch at 0.8 m
    mask = np.zeros((H, W), bool)
    mask[8:32, 18:42] = True
    return depth, mask


def test_prepare_segment_ok():
    depth, mask = _flat_scene()
    rng = np.random.default_rng(8)
    seg = bp.prepare_segment(depth, K, mask, bp.SegmentConfig(), rng, depth_scale=0.001)
    assert seg.points.shape == (256, 3) and seg.points.dtype == np.float32
    assert seg.counts['mask'] == 24 * 24 and seg.counts['valid'] == 400
    assert seg.cleaned.shape == (seg.counts['outlier'], 3)
    np.testing.assert_allclose(seg.points[:, 2], 0.8, rtol=1e-6)
    points, cleaned, counts = seg  # tuple unpacking works
    assert counts is seg.counts


@pytest.mark.parametrize('case, reason', [
    ('size', 'size_mismatch'), ('empty', 'empty_mask'), ('nodepth', 'no_valid_depth'),
    ('few', 'too_few_points')])
def test_prepare_segment_rejections(case, reason):
    depth, mask = _flat_scene()
    cfg = bp.SegmentConfig()
    if case == 'size':
        mask = mask[:-1]
    elif case == 'empty':
        mask = np.zeros_like(mask)
    elif case == 'nodepth':
        mask = np.zeros_like(mask)
        mask[40:, :5] = True
    else:
        cfg = bp.SegmentConfig(min_points=500)
    with pytest.raises(bp.SegmentRejected, match=reason) as info:
        bp.prepare_segment(depth, K, mask, cfg, np.random.default_rng(0), depth_scale=0.001)
    assert info.value.reason == reason
    assert isinstance(info.value, ValueError)
    if case == 'few':
        assert 300 < info.value.count < 500  # SOR trims the grid's corners


def test_prepare_segment_subsamples_large_segments():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), 0.8, dtype=np.float32)
    mask = np.zeros((480, 640), dtype=bool)
    mask[100:300, 100:300] = True  # 40000 pixels of a flat patch
    rng = np.random.default_rng(0)
    seg = bp.prepare_segment(depth, K, mask, bp.SegmentConfig(max_points=1000), rng)
    assert 900 <= len(seg.cleaned) <= 1000
    assert seg.points.shape == (256, 3)
    full = bp.prepare_segment(depth, K, mask, bp.SegmentConfig(max_points=0, outlier_k=0,
                                                               erode_px=0), rng)
    assert len(full.cleaned) == 40000
    inner = bp.prepare_segment(depth, K, mask, bp.SegmentConfig(max_points=0, outlier_k=0),
                               rng)
    assert len(inner.cleaned) == 198 * 198  # the default erode_px 1: the outer ring left out
    assert inner.counts['mask'] == 40000 and inner.counts['eroded'] == 198 * 198
    with pytest.raises(ValueError, match='max_points >= 0'):
        bp.SegmentConfig(max_points=-1)


def _naive_erosion(mask, radius):
    """Slow reference of erode_mask: a pixel stays when the disc about it is inside."""
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    h, w = mask.shape
    out = np.zeros_like(mask)
    for v in range(h):
        for u in range(w):
            ok = mask[v, u]
            for dv, du in zip(*np.nonzero(disc)):
                y = min(max(v + dv - radius, 0), h - 1)  # the image border replicates
                x = min(max(u + du - radius, 0), w - 1)
                ok = ok and mask[y, x]
            out[v, u] = ok
    return out


@pytest.mark.parametrize('radius', [0, 1, 2, 3])
def test_erode_mask_matches_naive_reference(radius):
    rng = np.random.default_rng(radius)
    mask = cv2.dilate((rng.random((24, 30)) < 0.08).astype(np.uint8), np.ones((5, 5))) > 0
    mask[:, :6] = True  # a segment cut by the image's left edge keeps its pixels there
    out = bp.erode_mask(mask.astype(np.uint8), radius)
    assert out.dtype == np.bool_
    np.testing.assert_array_equal(out, _naive_erosion(mask, radius))
    assert not (out & ~mask).any()
    if radius:
        assert out[:, 0].all() and out.sum() < mask.sum()


def test_erode_mask_rejects_bad_input():
    with pytest.raises(ValueError, match='radius must be an int >= 0'):
        bp.erode_mask(np.ones((4, 4), bool), -1)
    with pytest.raises(ValueError, match='radius must be an int >= 0'):
        bp.erode_mask(np.ones((4, 4), bool), 1.5)
    with pytest.raises(ValueError, match=r'mask must have shape \(H, W\)'):
        bp.erode_mask(np.ones((4, 4, 1), bool), 1)
    with pytest.raises(TypeError, match='mask must be bool or integer'):
        bp.erode_mask(np.ones((4, 4), np.float32), 1)
    with pytest.raises(ValueError, match=r'erode_px must be >= 0, or -1 \(auto\), got -2'):
        bp.SegmentConfig(erode_px=-2)
    assert bp.SegmentConfig().erode_px == bp.ERODE_AUTO == -1
    with pytest.raises(TypeError, match='SegmentConfig.erode_px must be an int'):
        bp.SegmentConfig(erode_px=1.0)


def test_prepare_segment_keeps_a_thin_mask_whole():
    """A segment the erosion would leave with too few points keeps its border."""
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), 0.8, dtype=np.float32)
    mask = np.zeros((480, 640), dtype=bool)
    mask[200:203, 100:160] = True  # 3 px wide: a 1 px erosion leaves 58 points, too few
    cfg = bp.SegmentConfig(outlier_k=0, min_points=100)
    seg = bp.prepare_segment(depth, K, mask, cfg, np.random.default_rng(0))
    assert seg.counts['eroded'] == seg.counts['mask'] == 180
    assert len(seg.cleaned) == 180
    wide = mask.copy()
    wide[196:206, 100:160] = True  # 10 px wide: eroded to 8 x 58 px
    seg = bp.prepare_segment(depth, K, wide, cfg, np.random.default_rng(0))
    assert seg.counts['mask'] == 600 and seg.counts['eroded'] == len(seg.cleaned) == 8 * 58


def test_prepare_segment_uses_the_whole_mask_when_the_eroded_one_is_a_line():
    """An eroded mask rejected after cleaning (here: a line) is tried again whole."""
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), 0.8, dtype=np.float32)
    mask = np.zeros((480, 640), dtype=bool)
    mask[200:203, 100:300] = True  # 3 px wide: eroded, a 1 px line of 198 points
    cfg = bp.SegmentConfig(outlier_k=0, min_points=50)
    with pytest.raises(bp.SegmentRejected, match='degenerate'):
        bp.prepare_segment(depth, K, bp.erode_mask(mask, 1), cfg, np.random.default_rng(0))
    seg = bp.prepare_segment(depth, K, mask, cfg, np.random.default_rng(0))
    assert seg.counts['mask'] == seg.counts['eroded'] == len(seg.cleaned) == 600
    # ERODE_AUTO alone is DEFAULT_ERODE_PX; 0 keeps the whole mask
    square = np.zeros((480, 640), dtype=bool)
    square[100:120, 100:120] = True
    for px in (bp.ERODE_AUTO, 0, 2):
        seg = bp.prepare_segment(depth, K, square, bp.SegmentConfig(outlier_k=0, erode_px=px),
                                 np.random.default_rng(0))
        assert seg.counts['eroded'] == int(bp.erode_mask(square, 1 if px < 0 else px).sum())
    assert bp.DEFAULT_ERODE_PX == 1
