# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.evaluation.temporal: motion-compensated pose change over time."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from cloudaae_ros.evaluation.temporal import (format_summaries, InstanceTrack,
                                              motion_compensated_changes, PairChanges,
                                              rotation_angle_deg, summarize_changes,
                                              summarize_tracks, tracks_from_records)
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, random_rotations
from reference_ops import motion_compensated_changes_naive


def _trajectory(T, rng):
    """Ground truth of a static object seen by a moving camera: (T, 3, 3), (T, 3) metres."""
    R0 = random_rotations(1, rng)[0]
    step = axis_angle_to_matrix(np.array([0.0, 0.02, 0.01]))
    R = np.stack([np.linalg.matrix_power(step, k) @ R0 for k in range(T)])
    t = np.array([0.05, -0.02, 0.8]) + 0.01 * np.arange(T)[:, None] * np.array([1.0, 0.5, -1])
    return R, t


def test_estimate_equal_to_ground_truth_changes_by_zero():
    R, t = _trajectory(12, np.random.default_rng(0))
    ch = motion_compensated_changes(R, t, R, t)
    assert len(ch.first) == 11 and list(ch.first) == list(range(11))
    np.testing.assert_allclose(ch.rotation_deg, 0.0, atol=1e-6)
    np.testing.assert_allclose(ch.translation_m, 0.0, atol=1e-12)
    s = summarize_changes(ch)
    assert s.pairs == 11 and s.flips == 0.0 and s.median_rotation_deg < 1e-6


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_constant_object_frame_offset_is_steady(dtype):
    """est = gt composed with a fixed wrong object-frame transform: 0 change."""
    R, t = _trajectory(10, np.random.default_rng(1))
    R_off = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))  # a half-turn twin
    t_off = np.array([0.01, -0.02, 0.03])
    R_est = R @ R_off
    t_est = np.einsum('tij,j->ti', R, t_off) + t
    ch = motion_compensated_changes(R_est.astype(dtype), t_est.astype(dtype),
                                    R.astype(dtype), t.astype(dtype))
    tol = 1e-2 if dtype == np.float32 else 1e-6
    np.testing.assert_allclose(ch.rotation_deg, 0.0, atol=tol)
    np.testing.assert_allclose(ch.translation_m, 0.0, atol=tol * 1e-3)


def test_flip_every_other_frame_is_all_flips():
    R, t = _trajectory(9, np.random.default_rng(2))
    flip = axis_angle_to_matrix(np.array([np.pi, 0.0, 0.0]))
    R_est = np.stack([R[k] @ flip if k % 2 else R[k] for k in range(9)])
    s = summarize_changes(motion_compensated_changes(R_est, t, R, t))
    assert s.pairs == 8 and s.flips == 100.0 and s.over_large == 100.0
    assert s.median_rotation_deg == pytest.approx(180.0, abs=1e-6)
    assert s.median_translation_mm == pytest.approx(0.0, abs=1e-9)


def test_translation_jitter_and_thresholds():
    """Alternating +-2 mm along x and 30 deg turns: exact jitter, 20 deg but not 90 deg."""
    T = 6
    R = np.repeat(np.eye(3)[None], T, axis=0)
    t = np.tile([0.0, 0.0, 1.0], (T, 1))
    sign = np.where(np.arange(T) % 2, 1.0, -1.0)
    t_est = t + 0.002 * sign[:, None] * np.array([1.0, 0.0, 0.0])
    R_est = np.stack([axis_angle_to_matrix(np.array([0, 0, s * np.radians(15)])) for s in sign])
    s = summarize_changes(motion_compensated_changes(R_est, t_est, R, t))
    assert s.median_translation_mm == pytest.approx(4.0)
    assert s.rms_translation_mm == pytest.approx(4.0)
    assert s.median_rotation_deg == pytest.approx(30.0)
    assert s.flips == 0.0 and s.over_large == 100.0


def test_invalid_frames_and_id_gaps_break_pairs():
    R, t = _trajectory(6, np.random.default_rng(3))
    valid = np.array([True, True, False, True, True, True])
    ch = motion_compensated_changes(R, t, R, t, valid)
    assert list(ch.first) == [0, 3, 4]
    ch = motion_compensated_changes(R, t, R, t, valid, im_ids=np.array([0, 1, 2, 3, 5, 6]))
    assert list(ch.first) == [0, 4]
    ch = motion_compensated_changes(R, t, R, t, valid, im_ids=np.array([0, 1, 2, 3, 5, 6]),
                                    max_gap=2)
    assert list(ch.first) == [0, 3, 4]
    empty = summarize_changes(motion_compensated_changes(R[:1], t[:1], R[:1], t[:1]))
    assert empty.pairs == 0 and np.isnan(empty.flips)
    assert json.loads(json.dumps(empty.as_dict()))['flips'] is None


def test_vectorised_equals_naive_reference():
    rng = np.random.default_rng(4)
    T = 30
    R_gt, t_gt = random_rotations(T, rng), rng.normal(size=(T, 3))
    R_est, t_est = random_rotations(T, rng), rng.normal(size=(T, 3))
    valid = rng.random(T) < 0.8
    ch = motion_compensated_changes(R_est, t_est, R_gt, t_gt, valid)
    first, rot, trans = motion_compensated_changes_naive(R_est, t_est, R_gt, t_gt, valid)
    np.testing.assert_array_equal(ch.first, first)
    np.testing.assert_allclose(ch.rotation_deg, rot, atol=1e-5)
    np.testing.assert_allclose(ch.translation_m, trans, atol=1e-9)


def test_rotation_angle_is_accurate_near_zero_and_half_turn():
    for angle in (1e-7, 0.3, np.pi - 1e-7, np.pi):
        R = axis_angle_to_matrix(np.array([0.0, angle, 0.0]))
        assert rotation_angle_deg(R) == pytest.approx(np.degrees(angle), rel=1e-6, abs=1e-9)


def test_summaries_per_object_and_pooled():
    R, t = _trajectory(5, np.random.default_rng(5))
    flip = axis_angle_to_matrix(np.array([0.0, np.pi, 0.0]))
    R_flip = np.stack([R[k] @ flip if k % 2 else R[k] for k in range(5)])
    ids, ok = np.arange(5), np.ones(5, bool)
    tracks = [InstanceTrack(15, 0, ids, R_flip, t, R, t, ok),
              InstanceTrack(3, 0, ids, R, t, R, t, ok), InstanceTrack(3, 1, ids, R, t, R, t, ok)]
    per_object, pooled = summarize_tracks(tracks)
    assert list(per_object) == [3, 15]
    assert per_object[15].flips == 100.0 and per_object[15].pairs == 4
    assert per_object[3].flips == 0.0 and per_object[3].pairs == 8
    assert pooled.pairs == 12 and pooled.flips == pytest.approx(100.0 / 3)
    text = format_summaries(per_object, pooled, names={15: 'power_drill'})
    assert 'power_drill' in text and 'obj_000003' in text and text.count('\n') == 6


def test_tracks_from_records_groups_and_orders():
    R, t = _trajectory(4, np.random.default_rng(6))
    recs = [SimpleNamespace(scene_id=2, im_id=k, obj_id=7, R_est=None if k == 1 else R[k],
                            t_est=None if k == 1 else t[k], R_gt=R[k], t_gt=t[k])
            for k in (3, 1, 0, 2)]
    (track,) = tracks_from_records(recs)
    assert track.obj_id == 7 and track.scene_id == 2 and list(track.im_ids) == [0, 1, 2, 3]
    assert list(track.valid) == [True, False, True, True]
    np.testing.assert_allclose(track.R_gt, R)
    with pytest.raises(ValueError, match='appears twice in scene 2 image 3'):
        tracks_from_records(recs + recs[:1])


def test_input_validation():
    R, t = _trajectory(4, np.random.default_rng(7))
    with pytest.raises(ValueError, match=r'R_est must have shape \(T, 3, 3\)'):
        motion_compensated_changes(R[:, :2], t, R, t)
    with pytest.raises(ValueError, match=r't_gt must have shape \(T, 3\)'):
        motion_compensated_changes(R, t, R, t[:, :2])
    with pytest.raises(ValueError, match='the same length T'):
        motion_compensated_changes(R[:3], t[:3], R, t)
    with pytest.raises(TypeError, match='numeric array'):
        motion_compensated_changes(R.astype(str), t, R, t)
    with pytest.raises(ValueError, match=r'valid must be a \(T,\) = \(4,\) bool'):
        motion_compensated_changes(R, t, R, t, valid=np.ones(4))
    with pytest.raises(ValueError, match='im_ids must be strictly increasing'):
        motion_compensated_changes(R, t, R, t, im_ids=np.array([0, 2, 1, 3]))
    with pytest.raises(ValueError, match='max_gap must be an int >= 1'):
        motion_compensated_changes(R, t, R, t, max_gap=0)
    bad = t.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match='t_gt must be finite'):
        motion_compensated_changes(R, t, R, bad)
    with pytest.raises(ValueError, match='finite where valid'):
        motion_compensated_changes(R, bad, R, t)
    motion_compensated_changes(R, bad, R, t, valid=np.array([True, False, True, True]))
    with pytest.raises(ValueError, match=r'flip_deg must lie in \(0, 180\)'):
        summarize_changes(PairChanges(np.zeros(0, int), np.zeros(0), np.zeros(0)), flip_deg=0)
    with pytest.raises(TypeError, match='PairChanges or an iterable'):
        summarize_changes([np.zeros(3)])
