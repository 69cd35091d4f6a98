# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.geometry.point_components and the segments' component filter."""

import numpy as np
import pytest

from cloudaae_ros.geometry import backprojection as bp
from cloudaae_ros.geometry.point_components import component_labels, large_components_mask


def _labels_naive(points, voxel):
    """Slow reference: breadth-first search over every pair of points.

    Two points are linked when their voxels (edge ``voxel``, grid origin at the points'
    minimum corner) touch: indices at most 1 apart on every axis.
    """
    pts = np.asarray(points, np.float64)
    cells = np.floor((pts - pts.min(axis=0)) / voxel).astype(int)
    linked = np.abs(cells[:, None] - cells[None]).max(axis=2) <= 1  # (M, M)
    labels = -np.ones(len(pts), dtype=int)
    k = 0
    for start in range(len(pts)):
        if labels[start] >= 0:
            continue
        labels[start], queue = k, [start]
        while queue:
            i = queue.pop()
            for j in np.nonzero(linked[i] & (labels < 0))[0]:
                labels[j] = k
                queue.append(j)
        k += 1
    return k, labels


def _same_partition(a, b):
    """True when two labelings group the points alike (labels may be permuted)."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_component_labels_match_the_naive_reference(dtype, seed):
    rng = np.random.default_rng(seed)
    pts = (rng.random((300, 3)) * 0.15).astype(dtype)  # long chains and some islands
    k, labels = component_labels(pts, 0.01)
    k_ref, labels_ref = _labels_naive(pts, 0.01)
    assert k == k_ref > 1
    assert _same_partition(labels, labels_ref)


def test_points_closer_than_a_voxel_share_a_component_and_far_ones_do_not():
    rng = np.random.default_rng(7)
    pts = rng.random((400, 3)) * 0.4
    _k, labels = component_labels(pts, 0.02)
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)  # (M, M)
    near = dist < 0.02
    assert np.all((labels[:, None] == labels[None])[near])
    alone = np.array([[1.0, 1.0, 1.0]])  # 2 sqrt(3) voxels and more from every point
    k2, labels2 = component_labels(np.concatenate([pts, alone]), 0.02)
    assert k2 == _k + 1 and np.sum(labels2 == labels2[-1]) == 1
    shifted = component_labels(pts + 10.0, 0.02)[1]  # the grid follows the points
    assert _same_partition(labels, shifted)


def _patch(rng, centre, count, size=0.05):
    """A flat square of ``count`` points (metres), 5 cm on a side, facing the camera."""
    xy = rng.random((count, 2)) * size - size / 2
    return np.column_stack([xy, np.zeros(count)]) + np.asarray(centre)


def test_large_components_mask_keeps_both_halves_and_drops_a_patch_behind():
    rng = np.random.default_rng(3)
    left, right = _patch(rng, (-0.05, 0, 1.0), 400), _patch(rng, (0.04, 0, 1.0), 300)
    behind = _patch(rng, (0.0, 0.04, 1.12), 60)  # a background patch 12 cm farther
    pts = np.concatenate([left, right, behind]).astype(np.float32)
    keep = large_components_mask(pts, 0.015, 0.25)
    assert keep[:700].all() and not keep[700:].any()  # the 300 are 0.75 of the 400
    assert large_components_mask(pts, 0.015, 0.0).all()
    assert keep.sum() == large_components_mask(pts, 0.015, 0.7).sum()
    assert large_components_mask(pts, 0.015, 1.0).sum() == 400
    assert large_components_mask(pts, 0.5, 1.0).all()  # one component


def test_component_functions_reject_bad_input():
    with pytest.raises(ValueError, match=r'points must have shape \(M, 3\)'):
        component_labels(np.zeros((4, 2)), 0.01)
    with pytest.raises(TypeError, match='points must be a float array'):
        component_labels(np.zeros((4, 3), int), 0.01)
    with pytest.raises(ValueError, match='voxel must be > 0'):
        component_labels(np.zeros((4, 3)), 0.0)
    with pytest.raises(ValueError, match='points must be finite'):
        component_labels(np.full((4, 3), np.nan), 0.01)
    with pytest.raises(TypeError, match='voxel must be a number'):
        component_labels(np.zeros((4, 3)), True)
    with pytest.raises(TypeError, match='min_fraction must be a number'):
        large_components_mask(np.zeros((4, 3)), 0.01, '0.1')
    with pytest.raises(ValueError, match='points span more than 1000000 voxels'):
        component_labels(np.array([[0.0, 0, 0], [1.0, 0, 0]]), 1e-7)
    with pytest.raises(ValueError, match=r'min_fraction must be in \[0, 1\]'):
        large_components_mask(np.zeros((4, 3)), 0.01, 1.5)
    assert component_labels(np.zeros((0, 3)), 0.01)[0] == 0


def test_clean_segment_drops_small_components_unless_disabled():
    rng = np.random.default_rng(4)
    obj, behind = _patch(rng, (0, 0, 0.8), 500), _patch(rng, (0, 0.03, 0.95), 40)
    pts = np.concatenate([obj, behind]).astype(np.float32)
    cleaned, counts = bp.clean_segment(pts, bp.SegmentConfig(outlier_k=0))  # 0.1: auto
    assert counts['outlier'] == 540 and counts['component'] == len(cleaned) == 500
    assert np.all(cleaned[:, 2] < 0.85)
    kept, counts = bp.clean_segment(pts, bp.SegmentConfig(outlier_k=0, min_component=0.0))
    assert len(kept) == counts['component'] == 540
    assert len(bp.clean_segment(pts, bp.SegmentConfig(outlier_k=0, min_component=0.05))[0]) \
        == 540
    assert bp.SegmentConfig().min_component == bp.COMPONENT_AUTO == -1.0
    with pytest.raises(ValueError, match=r'min_component must be in \[0, 1\], or -1.0'):
        bp.SegmentConfig(min_component=2.0)
    with pytest.raises(ValueError, match='component_voxel must be > 0'):
        bp.SegmentConfig(component_voxel=0.0)


def test_prepare_segment_leaves_out_the_background_a_mask_bleeds_onto():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), 1.2, dtype=np.float32)  # the wall behind
    depth[200:260, 200:260] = 0.9  # the object
    mask = np.zeros((480, 640), bool)
    mask[200:260, 200:260] = True
    mask[260:265, 200:260] = True  # the mask bleeds 5 rows onto the wall
    config = bp.SegmentConfig(outlier_k=0, max_points=0, erode_px=0)
    seg = bp.prepare_segment(depth, K, mask, config, np.random.default_rng(0))
    assert seg.counts['valid'] == 65 * 60 and seg.counts['component'] == 60 * 60
    assert np.allclose(seg.cleaned[:, 2], 0.9)
