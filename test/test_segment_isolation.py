# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""One bad segment never loses the frame's others: degenerate, non-finite and failing ones."""

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import frame_segments
from cloudaae_ros.geometry.backprojection import (
    check_spread, MIN_POINTS_FLOOR, SegmentConfig, SegmentRejected)


def _estimate(estimator, frame, segments, depth=None):
    return estimator.estimate_frame(frame.depth_raw if depth is None else depth, frame.K,
                                    segments, depth_scale=frame.depth_scale)


def test_min_points_has_a_floor():
    with pytest.raises(ValueError, match=f'min_points must be >= {MIN_POINTS_FLOOR}'):
        SegmentConfig(min_points=2)
    assert SegmentConfig(min_points=MIN_POINTS_FLOOR).min_points == MIN_POINTS_FLOOR


def test_check_spread_rejects_lines_and_nan(rng):
    line = np.linspace(0, 0.1, 50)[:, None] * np.array([1.0, 0.5, 0.2]) + [0, 0, 0.8]
    with pytest.raises(SegmentRejected, match='degenerate: the points lie on a line'):
        check_spread(line + rng.normal(0, 1e-5, line.shape))
    bad = rng.normal(0, 0.01, (50, 3))
    bad[3, 1] = np.nan
    with pytest.raises(SegmentRejected, match='non_finite'):
        check_spread(bad)
    check_spread(rng.normal(0, 0.01, (50, 3)))  # a blob passes


def test_speck_and_line_segments_are_rejected_alone(estimator, frame):
    good = frame_segments(frame)
    speck = np.zeros_like(good[0][1])
    ys, xs = np.nonzero(good[0][1])
    speck[ys[0], xs[0]:xs[0] + 2] = True  # a 2-pixel segment
    # A one-pixel-wide column at one depth back-projects to a straight line in 3D.
    line = np.zeros_like(speck)
    free = ~np.any([m for _c, m in good], axis=0)
    column = int(np.argmax(free.sum(0)))
    line[:, column] = free[:, column]
    depth = frame.depth_raw.copy()
    depth[line] = int(0.8 / frame.depth_scale)
    res = _estimate(estimator, frame, good + [(good[0][0], speck), (good[0][0], line)],
                    depth)
    assert [e.segment_index for e in res.estimates] == list(range(len(good)))
    reasons = {i: exc.reason for i, exc in res.rejected}
    assert reasons == {len(good): 'too_few_points', len(good) + 1: 'degenerate'}


def test_a_failing_search_loses_only_its_segment(estimator, frame, monkeypatch):
    good = frame_segments(frame)
    bad_class = good[1][0]
    assert [c for c, _m in good].count(bad_class) == 1
    search = estimator.search.search_candidates
    calls = []

    def flaky(segments, R, t, frame_tensors):
        calls.append(len(segments))
        if any(c == bad_class for c, _o in segments):
            raise IndexError('index 123456789 is out of bounds')
        return search(segments, R, t, frame_tensors)
    monkeypatch.setattr(estimator.search, 'search_candidates', flaky)
    res = _estimate(estimator, frame, good)
    assert [(i, exc.reason) for i, exc in res.rejected] == [(1, 'estimation_failed')]
    assert 'IndexError' in str(res.rejected[0][1])
    assert [e.segment_index for e in res.estimates] == [0] + list(range(2, len(good)))
    assert calls == [len(good)] + [1] * len(good)  # all at once, then one at a time
    alone = _estimate(estimator, frame, [good[0]])
    np.testing.assert_allclose(res.estimates[0].t, alone.estimates[0].t, atol=2e-3)


def test_a_non_finite_network_pose_loses_only_its_segment(estimator, frame, monkeypatch):
    good = frame_segments(frame)
    predict = estimator.predict

    def nan_first(points, class_ids):
        R, t = predict(points, class_ids)
        t[0] = np.nan
        return R, t
    monkeypatch.setattr(estimator, 'predict', nan_first)
    res = _estimate(estimator, frame, good)
    assert [(i, exc.reason) for i, exc in res.rejected] == [(0, 'non_finite')]
    assert [e.segment_index for e in res.estimates] == list(range(1, len(good)))
    assert all(np.all(np.isfinite(e.t)) for e in res.estimates)
