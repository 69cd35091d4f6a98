# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""One bad segment never loses the frame's others: degenerate, non-finite and failing ones.

A failure that is not the segment's (torch, CUDA, memory) is a ``search_error``: counted
apart, logged once per type, and raised when it takes every segment.
"""

import logging

import numpy as np
import pytest
import torch

from cloudaae_ros.data.bop_dataset import frame_segments
from cloudaae_ros.geometry.backprojection import (
    check_spread, MIN_POINTS_FLOOR, SegmentConfig, SegmentRejected)
from cloudaae_ros.inference import segment_search
from cloudaae_ros.inference.segment_search import (
    ErrorLog, is_search_error, SearchError, SearchFailure)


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


@pytest.mark.parametrize('exc, machine', [
    (torch.OutOfMemoryError('CUDA out of memory. Tried to allocate 2.00 GiB'), True),
    (RuntimeError('Expected all tensors to be on the same device, but found at least two '
                  'devices, cuda:0 and cpu!'), True),
    (NotImplementedError("Could not run 'aten::foo' with arguments from the 'CUDA' backend"),
     True),
    (TypeError("can't convert cuda:0 device type tensor to numpy"), True),
    (MemoryError(), True), (OSError('numba cache'), True), (AttributeError('x'), True),
    (ValueError('bad segment'), False), (SegmentRejected('degenerate', 3, 'line'), False),
    (IndexError('index 9 is out of bounds'), False), (KeyError(3), False),
    (ZeroDivisionError(), False), (np.linalg.LinAlgError('SVD did not converge'), False),
    (torch.linalg.LinAlgError('linalg.svd: the algorithm failed to converge'), False)])
def test_which_failures_are_not_the_segments(exc, machine):
    assert is_search_error(exc) is machine


def _failing(estimator, monkeypatch, fail):
    """Make the search raise ``fail(segments)`` (an exception or None) and log afresh."""
    search = estimator.search.search_candidates

    def flaky(segments, R, t, frame_tensors):
        exc = fail(segments)
        if exc is not None:
            raise exc
        return search(segments, R, t, frame_tensors)
    monkeypatch.setattr(estimator.search, 'search_candidates', flaky)
    monkeypatch.setattr(estimator, 'errors', ErrorLog())


def test_a_search_error_is_counted_apart_and_logged_once(estimator, frame, monkeypatch,
                                                         caplog):
    good = frame_segments(frame)
    bad_class = good[1][0]
    oom = torch.OutOfMemoryError('CUDA out of memory. Tried to allocate 2.00 GiB')
    _failing(estimator, monkeypatch,
             lambda segs: oom if any(c == bad_class for c, _o in segs) else None)
    with caplog.at_level(logging.WARNING, logger=segment_search.__name__):
        res = _estimate(estimator, frame, good)
        again = _estimate(estimator, frame, good)
    for r in (res, again):
        assert [(i, exc.reason) for i, exc in r.rejected] == [(1, 'search_error')]
        assert [e.segment_index for e in r.estimates] == [0] + list(range(2, len(good)))
    failure = res.rejected[0][1]
    assert isinstance(failure, SearchFailure) and isinstance(failure, SegmentRejected)
    assert failure.cause is oom and failure.stage == 'search' and failure.count > 0
    assert 'search_error: search failed: OutOfMemoryError: CUDA out of memory' in str(failure)
    logged = [r for r in caplog.records if r.name == segment_search.__name__]
    assert len(logged) == 1  # the batched search's; not again per segment, nor next frame
    assert 'OutOfMemoryError: CUDA out of memory. Tried to allocate 2.00 GiB' in \
        logged[0].getMessage()
    assert logged[0].levelno == logging.WARNING and logged[0].exc_info[1] is oom


def test_a_search_error_on_every_segment_is_raised(estimator, frame, monkeypatch):
    good = frame_segments(frame)
    mismatch = RuntimeError('Expected all tensors to be on the same device, but found at '
                            'least two devices, cuda:0 and cpu!')
    _failing(estimator, monkeypatch, lambda segs: mismatch)
    with pytest.raises(SearchError, match=rf'every segment \({len(good)}\) failed with '
                                          r'RuntimeError: Expected all tensors') as info:
        _estimate(estimator, frame, good)
    assert info.value.__cause__ is mismatch
    assert not isinstance(info.value, ValueError)  # no caller takes it for a bad input


def test_mixed_search_errors_and_segment_errors_are_not_raised(estimator, frame, monkeypatch):
    good = frame_segments(frame)
    first = good[0][0]

    def fail(segs):
        if len(segs) > 1:
            return RuntimeError('CUDA error: an illegal memory access was encountered')
        return TypeError('cannot convert') if segs[0][0] == first else IndexError('index 7')
    _failing(estimator, monkeypatch, fail)
    res = _estimate(estimator, frame, good)
    assert not res.estimates
    reasons = [exc.reason for _i, exc in res.rejected]
    assert reasons[0] == 'search_error' and set(reasons[1:]) == {'estimation_failed'}


def test_a_memory_error_in_icp_is_a_search_error(estimator, frame, monkeypatch):
    good = frame_segments(frame)
    refine = estimator.refine
    bad_class = good[2][0]

    def refine_or_fail(class_id, *args, **kwargs):
        if class_id == bad_class:
            raise MemoryError('cannot allocate the ICP correspondences')
        return refine(class_id, *args, **kwargs)
    monkeypatch.setattr(estimator, 'refine', refine_or_fail)
    monkeypatch.setattr(estimator, 'errors', ErrorLog())
    res = _estimate(estimator, frame, good)
    assert [(i, exc.reason, exc.stage) for i, exc in res.rejected] == [(2, 'search_error', 'ICP')]
    assert len(res.estimates) == len(good) - 1
