# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests of cloudaae_ros.inference.segmentation (ROS-free): label images to segments, and
the frame-level depth-range check of the pose estimator node."""

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from cloudaae_ros.inference.segmentation import any_depth_in_range, labels_to_segments
from reference_ops import any_depth_in_range_naive


def test_labels_to_segments():
    labels = np.zeros((6, 8), np.int32)
    labels[0:2, 0:2] = 3
    labels[4:6, 6:8] = 3
    labels[3, 3] = 30  # beyond 21 classes
    labels[0, 7] = 5
    segs, skipped = labels_to_segments(labels, 21)
    assert [c for c, _ in segs] == [2, 4] and segs[0][1].sum() == 8
    assert skipped == {'unknown_label': 1}
    segs, skipped = labels_to_segments(labels, 21, split_instances=True, min_pixels=2)
    assert [(c, m.sum()) for c, m in segs] == [(2, 4), (2, 4)]
    assert skipped == {'unknown_label': 1, 'small_component': 1}
    segs, skipped = labels_to_segments(labels, 21, label_ids={30: 0})
    assert [(c, m.sum()) for c, m in segs] == [(0, 1)] and skipped['unknown_label'] == 2
    with pytest.raises(ValueError, match=r'labels must be a \(H, W\) image'):
        labels_to_segments(np.zeros((2, 2, 2), np.int32), 21)


def test_segments_capped_before_masks_are_built():
    labels = np.arange(1, 601, dtype=np.int32).reshape(20, 30)
    segments, skipped = labels_to_segments(labels, 21, max_segments=8)
    assert [c for c, _ in segments] == list(range(8))
    assert skipped == {'too_many_segments': 13, 'unknown_label': 579}
    segments, skipped = labels_to_segments(np.pad(np.ones((3, 3), int), 1).repeat(3, 1), 21,
                                           split_instances=True, max_segments=1)
    assert len(segments) == 1 and skipped == {}


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(['uint16', 'float32', 'float64']),
       st.lists(st.sampled_from([0.0, 0.05, 0.1, 0.1005, 2.5, 4.999, 5.0, 5.001, 60.0,
                                 float('nan'), float('inf')]), min_size=1, max_size=12),
       st.sampled_from([(0.1, 5.0), (0.0, 1.0), (2.5, 2.5), (0.3, 0.4)]))
def test_any_depth_in_range_matches_reference(dtype, values, depth_range):
    metres = np.array(values, dtype=np.float64).reshape(1, -1)
    if dtype == 'uint16':
        depth, scale = np.round(np.nan_to_num(metres, posinf=0.0) * 1000).astype(np.uint16), \
            0.001
    else:
        depth, scale = metres.astype(dtype), None
    assert any_depth_in_range(depth, scale, *depth_range) == \
        any_depth_in_range_naive(depth, scale, *depth_range)


def test_any_depth_in_range_errors():
    with pytest.raises(ValueError, match='depth_scale must be > 0 for uint16'):
        any_depth_in_range(np.ones((2, 2), np.uint16), None, 0.1, 5.0)
    with pytest.raises(ValueError, match='depth_scale must be None for float'):
        any_depth_in_range(np.ones((2, 2), np.float32), 0.001, 0.1, 5.0)
    with pytest.raises(ValueError, match=r'\(H, W\) image'):
        any_depth_in_range(np.ones(4, np.float32), None, 0.1, 5.0)
    with pytest.raises(TypeError, match='integer or float'):
        any_depth_in_range(np.ones((2, 2), bool), None, 0.1, 5.0)


def _split_naive(labels, num_classes, min_pixels, max_segments):
    """One full-image comparison per component (the old way): the reference."""
    import cv2
    segments, skipped = [], {}
    for label in np.unique(labels):
        if label <= 0 or label - 1 >= num_classes:
            continue
        count, comp = cv2.connectedComponents((labels == label).astype(np.uint8),
                                              connectivity=8)
        for c in range(1, count):
            part = comp == c
            reason = 'small_component' if part.sum() < min_pixels else \
                'too_many_segments' if len(segments) >= max_segments else None
            if reason:
                skipped[reason] = skipped.get(reason, 0) + 1
            else:
                segments.append((int(label) - 1, part))
    return segments, skipped


def test_split_instances_matches_reference_on_a_speckled_mask(rng):
    labels = np.zeros((60, 80), np.int32)
    labels[::2, ::2] = 4  # isolated pixels: 1200 one-pixel components
    labels[rng.random(labels.shape) < 0.2] = 7  # random blobs of another label
    labels[10:30, 10:40] = 2  # one large component
    for min_pixels, cap in ((1, 10_000), (2, 5), (3, 10_000)):
        got = labels_to_segments(labels, 21, split_instances=True, min_pixels=min_pixels,
                                 max_segments=cap)
        want = _split_naive(labels, 21, min_pixels, cap)
        assert [c for c, _m in got[0]] == [c for c, _m in want[0]]
        assert all(np.array_equal(a, b) for (_c, a), (_d, b) in zip(got[0], want[0]))
        assert dict(got[1]) == want[1]
