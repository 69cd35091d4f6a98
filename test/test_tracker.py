# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tracker: association, steady frames over real and rendered sequences, re-finding, resets."""

from collections import deque
from dataclasses import replace

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.evaluation.metrics import adds
from cloudaae_ros.evaluation.temporal import motion_compensated_changes
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from cloudaae_ros.inference.estimator import PreparedFrame
from cloudaae_ros.inference.symmetry import SymmetryTwins
from cloudaae_ros.inference.tracker import Track, Tracker, TrackerConfig
from cloudaae_ros.resources import data_path


@pytest.fixture(scope='module')
def real_frames():
    """The 10 bundled consecutive real YCB-V frames (video 0001, 4 objects)."""
    return list(BopDataset(data_path('real_video'), 'test').frames())


@pytest.fixture(scope='module')
def rendered_frames():
    """The 30 frames of the bundled rendered sequence (5 objects, 30 Hz)."""
    return list(BopDataset(data_path('demo_sequence'), 'test').frames())


def _run(tracker, frames, rate=30.0, stamps=None):
    out = []
    for k, f in enumerate(frames):
        stamp = f.im_id / rate if stamps is None else stamps[k]
        out.append(tracker.update(f.depth_raw, f.K, frame_segments(f), stamp,
                                  depth_scale=f.depth_scale))
    return out


def _ids(result):
    return [e.track_id for e in result.estimates]


def test_tracking_needs_the_search(estimator):
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    with Estimator(EstimatorConfig(device='cpu', refinement='icp', threads=1)) as icp:
        with pytest.raises(ValueError, match='needs an estimator with refinement hypotheses'):
            Tracker(icp)
    with pytest.raises(ValueError, match='first_id must be an int >= 1'):
        Tracker(estimator, first_id=0)


def test_config_validation():
    with pytest.raises(ValueError, match='gate_distance must be > 0'):
        TrackerConfig(gate_distance=0.0)
    with pytest.raises(TypeError, match='max_tracks must be an int'):
        TrackerConfig(max_tracks=2.5)
    with pytest.raises(ValueError, match=r'twin_margin must be in \[0, 1\]'):
        TrackerConfig(twin_margin=2.0)
    with pytest.raises(ValueError, match=r'switch_margin must be in \[0, 1\]'):
        TrackerConfig(switch_margin=-0.1)


def test_real_frames_keep_ids_and_frames_steady(estimator, real_frames):
    results = _run(Tracker(estimator), real_frames)
    first = _ids(results[0])
    assert len(set(first)) == len(real_frames[0].gts)
    assert all(_ids(r) == first for r in results)  # same ids, segment for segment
    assert sum(r.searched for r in results[1:]) < sum(r.tracked for r in results[1:])
    for i in range(len(real_frames[0].gts)):
        R = np.stack([r.estimates[i].R for r in results])
        t = np.stack([r.estimates[i].t for r in results])
        R_gt = np.stack([f.gts[i].R for f in real_frames])
        t_gt = np.stack([f.gts[i].t for f in real_frames])
        change = motion_compensated_changes(R, t, R_gt, t_gt)
        assert change.rotation_deg.max() < 20.0 and np.median(change.rotation_deg) < 3.0


def test_symmetric_twin_held_across_a_rendered_sequence(estimator, rendered_frames):
    results = _run(Tracker(estimator), rendered_frames)
    names = estimator.class_table.names
    can = [i for i, g in enumerate(rendered_frames[0].gts)
           if names[g.obj_id - 1] == 'master_chef_can'][0]
    R = np.stack([r.estimates[can].R for r in results])
    t = np.stack([r.estimates[can].t for r in results])
    R_gt = np.stack([f.gts[can].R for f in rendered_frames])
    t_gt = np.stack([f.gts[can].t for f in rendered_frames])
    change = motion_compensated_changes(R, t, R_gt, t_gt)
    assert change.rotation_deg.max() < 20.0 and np.median(change.rotation_deg) < 3.0
    assert len({r.estimates[can].track_id for r in results}) == 1


def test_a_wrong_lock_is_corrected_within_a_few_frames(estimator, real_frames):
    tracker = Tracker(estimator, TrackerConfig(research_period=3))
    first = _run(tracker, real_frames[:1])[0]
    gts = real_frames[0].gts
    track = tracker.tracks[0]
    k = [e.segment_index for e in first.estimates if e.track_id == track.track_id][0]
    right = first.estimates[k]
    twins = SymmetryTwins.of_class(estimator.class_table.classes[right.class_id])
    track.R = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2])) @ track.R  # 90 deg off
    track.velocity = None
    errors, back = [], []
    for f in real_frames[1:6]:
        e = _run(tracker, [f])[0].estimates[k]
        assert e.track_id == track.track_id
        errors.append(adds(e.R, e.t, f.gts[k].R, f.gts[k].t, estimator.model_points(e.class_id)))
        motion = f.gts[k].R @ gts[k].R.T  # the object's turn since the first frame
        twin = twins.nearest(e.R, e.t, motion @ right.R)[0]  # the right pose up to symmetry
        back.append(np.degrees(geodesic_angle(twin, motion @ right.R)))
    assert max(errors[2:]) < 0.01 and max(back[2:]) < 10.0  # the first lock, within 3 frames


@pytest.mark.parametrize('better, margin, votes_needed', [
    (0.3, 0.15, 1),   # beats the track's pose by far: replaces it on one search
    (0.1, 0.15, 2),   # beats it, but not by the margin: needs switch_votes searches
    (0.3, 1.0, 2),    # no margin can be passed: votes only
])
def test_a_clearly_better_search_replaces_the_pose_at_once(estimator, real_frames, better,
                                                           margin, votes_needed):
    tracker = Tracker(estimator, TrackerConfig(switch_margin=margin))
    first = _run(tracker, real_frames[:1])[0].estimates[0]
    track = [tr for tr in tracker.tracks if tr.track_id == first.track_id][0]
    turn = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    cheap = replace(first, R=turn @ first.R, score=0.4)  # the track's (wrong) pose
    found = replace(first, score=0.4 + better)
    track.scores = deque([0.4] * 4, maxlen=8)  # the cheap pose holds against its history
    for vote in range(1, votes_needed + 1):
        taken = tracker._decide(track, cheap, found, True)
        assert (taken is found) == (vote == votes_needed)


def test_a_failed_track_takes_the_search_even_at_its_own_rotation(estimator, real_frames):
    """The demo's pitcher: the cheap path failed 5 cm off, at the search's rotation."""
    tracker = Tracker(estimator)
    first = _run(tracker, real_frames[:1])[0].estimates[0]
    track = [tr for tr in tracker.tracks if tr.track_id == first.track_id][0]
    track.scores = deque([0.86] * 2, maxlen=8)
    cheap = replace(first, t=first.t + [0.05, 0.0, 0.0], score=0.18)  # fails: below 0.3
    found = replace(first, score=0.83)
    assert not tracker._holds(track, cheap) and tracker._decide(track, cheap, found, True) \
        is found
    assert track.votes == 0
    # a failed track's pose still beats a search that verifies worse
    assert tracker._decide(track, cheap, replace(found, score=0.1), True) is cheap


def test_a_lost_object_is_refound_by_the_search(estimator, real_frames):
    tracker = Tracker(estimator)
    first = _run(tracker, real_frames[:2])[-1]
    later = real_frames[-1]  # 8 frames later: the object moved, the cheap path starts off
    track = tracker.tracks[0]
    # far off (2.5 rad, 5 cm): beyond the cheap path's point-to-plane basin, so it fails
    track.R = axis_angle_to_matrix(np.array([0.0, 2.5, 0.0])) @ track.R
    track.t = track.t + np.array([0.05, 0.0, 0.0])
    res = _run(tracker, [later])[0]
    assert _ids(res) == _ids(first)
    for e in res.estimates:
        g = later.gts[e.segment_index]
        assert adds(e.R, e.t, g.R, g.t, estimator.model_points(e.class_id)) < 0.01
    assert res.searched >= 1


def test_stamp_jump_back_resets_with_new_ids(estimator, real_frames):
    tracker = Tracker(estimator)
    a = _run(tracker, real_frames[:2], stamps=[10.0, 10.033])
    b = _run(tracker, real_frames[2:3], stamps=[5.0])[0]
    c = _run(tracker, real_frames[3:4], stamps=[9.0])[0]  # a 4 s gap: reset too
    assert not a[1].reset and b.reset and c.reset
    assert not set(_ids(b)) & set(_ids(a[1])) and not set(_ids(c)) & set(_ids(b))


def test_track_table_is_bounded(estimator, real_frames):
    tracker = Tracker(estimator, TrackerConfig(max_tracks=2, history=3))
    for f in real_frames[:4]:
        _run(tracker, [f])
        assert len(tracker.tracks) <= 2
    assert all(len(tr.scores) <= 3 for tr in tracker.tracks)


def _track(track_id, centre, velocity):
    return Track(track_id, 3, np.eye(3), np.asarray(centre, float), 0.9, 0.0,
                 np.asarray(centre, float), np.array([0, 0, 10, 10]), hits=3, confirmed=True,
                 scores=deque([0.9]), velocity=(np.zeros(3), np.asarray(velocity, float)))


def test_two_crossing_instances_of_one_class_keep_their_tracks(estimator):
    tracker = Tracker(estimator)
    # Two cans 4 cm apart moving toward each other at 0.3 m/s: after 0.1 s they have
    # crossed (each 1 cm past the other's old place); velocity keeps them apart.
    a = _track(1, [-0.02, 0.0, 0.8], [0.3, 0.0, 0.0])
    b = _track(2, [0.02, 0.0, 0.8], [-0.3, 0.0, 0.0])
    tracker.tracks = [a, b]
    rng = np.random.default_rng(0)
    seg_b = rng.normal([-0.01, 0.0, 0.8], 0.002, (100, 3))  # where b went
    seg_a = rng.normal([0.01, 0.0, 0.8], 0.002, (100, 3))  # where a went
    masks = [np.zeros((20, 20), bool) for _ in range(2)]
    for m in masks:
        m[2:8, 2:8] = True
    frame = PreparedFrame([(3, seg_b[:50], seg_b), (3, seg_a[:50], seg_a)], [0, 1], masks,
                          [], None, 0.0)
    pairs = tracker.associate(frame, 0.1)
    assert pairs[0] is b and pairs[1] is a
    no_velocity = replace(tracker.config, velocity=False)
    tracker.config = no_velocity
    pairs = tracker.associate(frame, 0.1)
    assert pairs[0] is a and pairs[1] is b  # without the prediction they would swap


def test_symmetry_twins_nearest(rng):
    twins = SymmetryTwins(np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0])]),
                          np.zeros((2, 3)), axis=[0.0, 0.0, 1.0])
    R = axis_angle_to_matrix(np.array([0.3, -0.2, 0.5]))
    t = np.array([0.0, 0.1, 0.7])
    for _ in range(5):
        flip = np.diag([1.0, -1.0, -1.0]) if rng.random() < 0.5 else np.eye(3)
        turn = axis_angle_to_matrix(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
        R_ref = R @ flip @ turn  # a twin of R
        R_n, t_n = twins.nearest(R, t, R_ref)
        np.testing.assert_allclose(R_n, R_ref, atol=1e-9)
        np.testing.assert_allclose(t_n, t)
    with pytest.raises(ValueError, match='same K >= 1 rows'):
        SymmetryTwins(np.zeros((2, 3, 3)), np.zeros((1, 3)))
