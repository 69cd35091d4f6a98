# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Depth-only track updates: segments cut around predicted poses, coasting, late masks."""

from dataclasses import replace

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.data.scene_rendering import load_meshes
from cloudaae_ros.evaluation.metrics import adds
from cloudaae_ros.inference.predicted_segments import (PredictedSegmentConfig, predicted_depth,
                                                       predicted_segments)
from cloudaae_ros.inference.tracker import Tracker, TrackerConfig
from cloudaae_ros.resources import data_path
from table_scene import TableScene

SOUP, SUGAR = 3, 2  # class ids: tomato_soup_can, sugar_box
RATE = 30.0


@pytest.fixture(scope='module')
def real_frames():
    """The 10 bundled consecutive real YCB-V frames (video 0001, 4 objects)."""
    return list(BopDataset(data_path('real_video'), 'test').frames())


@pytest.fixture(scope='module')
def meshes():
    return load_meshes()


def _adds(estimator, e, pose):
    return adds(e.R, e.t, pose[:3, :3], pose[:3, 3], estimator.model_points(e.class_id))


def test_config_validation():
    with pytest.raises(ValueError, match='depth_band must be > 0'):
        PredictedSegmentConfig(depth_band=0.0)
    with pytest.raises(TypeError, match='dilation_px must be an int'):
        PredictedSegmentConfig(dilation_px=2.5)
    with pytest.raises(ValueError, match='min_pixels must be >= 1'):
        PredictedSegmentConfig(min_pixels=0)
    with pytest.raises(ValueError, match='support_distance must be >= 0'):
        PredictedSegmentConfig(support_distance=-0.1)
    with pytest.raises(ValueError, match=r'TrackerConfig.segment_\*: .*verify_band'):
        TrackerConfig(segment_verify_band=0.0)
    with pytest.raises(TypeError, match='depth_only must be a bool'):
        TrackerConfig(depth_only=1)
    with pytest.raises(ValueError, match='max_unmasked must be > 0'):
        TrackerConfig(max_unmasked=0.0)


def test_bad_inputs_are_refused(estimator):
    pts = estimator.model_points(SOUP)
    with pytest.raises(ValueError, match=r'points must be \(P, 3\)'):
        predicted_depth(pts[:, :2], np.eye(3), [0, 0, 1], np.eye(3), (10, 10))
    with pytest.raises(ValueError, match=r'depth must be \(H, W\)'):
        predicted_segments(np.zeros((2, 3, 4)), np.eye(3), [])
    with pytest.raises(ValueError, match=r'claimed must be \(H, W\)'):
        predicted_segments(np.zeros((4, 4)), np.eye(3), [], claimed=np.zeros((3, 3), bool))


def test_model_behind_the_camera_renders_nothing(estimator):
    box, depth = predicted_depth(estimator.model_points(SOUP), np.eye(3), [0.0, 0.0, -1.0],
                                 np.diag([500.0, 500.0, 1.0]), (480, 640))
    assert depth.size == 0


def test_segment_is_the_object_not_the_table(meshes, estimator):
    scene = TableScene(meshes)
    depth, masks, poses = scene.render([(SUGAR, (0.0, 0.0))])
    exact = masks[0]
    for dtype in (np.float32, np.float64):
        seg = predicted_segments(depth.astype(dtype), scene.K.astype(dtype), [(
            estimator.model_points(SUGAR).astype(dtype), poses[0][:3, :3].astype(dtype),
            poses[0][:3, 3].astype(dtype))])[0]
        assert seg is not None
        inside = (seg & exact).sum() / seg.sum()  # the cut's share on the object
        covered = (seg & exact).sum() / exact.sum()
        assert inside > 0.97 and covered > 0.8, (inside, covered)
    # without the support-plane test the 2 cm band takes in the table at the box's foot
    wide = predicted_segments(depth, scene.K, [(estimator.model_points(SUGAR), poses[0][:3, :3],
                                                poses[0][:3, 3])],
                              config=PredictedSegmentConfig(support_distance=0.0))[0]
    assert (wide & ~exact).sum() > (seg & ~exact).sum()


def test_claimed_pixels_and_neighbours_are_not_taken(meshes, estimator):
    scene = TableScene(meshes)
    depth, masks, poses = scene.render([(SUGAR, (-0.05, 0.0)), (SOUP, (0.05, 0.0))])
    preds = [(estimator.model_points(c), p[:3, :3], p[:3, 3]) for c, p in zip((SUGAR, SOUP),
                                                                              poses)]
    segs = predicted_segments(depth, scene.K, preds)
    assert not (segs[0] & segs[1]).any()  # a pixel has one owner
    for seg, mask in zip(segs, masks):
        assert (seg & mask).sum() > 0.95 * seg.sum()
    claimed = predicted_segments(depth, scene.K, preds, claimed=masks[1])
    assert claimed[1] is None and claimed[0] is not None  # the soup's pixels are a mask's


def test_real_video_answered_from_one_mask(real_frames, estimator):
    """Masks on the first real frame only: every object is answered on the nine others."""
    tracker = Tracker(estimator, TrackerConfig())
    first = real_frames[0]
    tracker.update(first.depth_raw, first.K, frame_segments(first), first.im_id / RATE,
                   depth_scale=first.depth_scale)
    ids = {tr.track_id for tr in tracker.tracks}
    for f in real_frames[1:]:
        res = tracker.update(f.depth_raw, f.K, None, f.im_id / RATE, depth_scale=f.depth_scale)
        assert res.depth_only == 4 and res.depth_only_verified == 4 and res.searched == 0
        assert {e.track_id for e in res.estimates} == ids
        assert all(e.segment_index == -1 for e in res.estimates)
        truth = {g.obj_id - 1: g for g in f.gts}
        for e in res.estimates:
            g = truth[e.class_id]
            err = adds(e.R, e.t, g.R, g.t, estimator.model_points(e.class_id))
            assert err < 0.02, (e.name, err)


def test_removed_object_is_not_published_and_dropped(meshes, estimator):
    scene = TableScene(meshes)
    both = [(SUGAR, (-0.06, 0.0)), (SOUP, (0.06, 0.02))]
    cfg = TrackerConfig(max_unmasked=0.2)
    tracker = Tracker(estimator, cfg)
    depth, masks, _poses = scene.render(both)
    tracker.update(depth, scene.K, [(c, m) for (c, _), m in zip(both, masks)], 0.0)
    for k in (1, 2):
        res = tracker.update(scene.render(both, k)[0], scene.K, None, k / RATE)
        assert sorted(e.class_id for e in res.estimates) == [SUGAR, SOUP]
    gone = scene.render(both[:1], 3)[0]  # the soup can taken away: the table behind it
    stamps = [k / RATE for k in range(3, 12)]
    for stamp in stamps:
        res = tracker.update(gone, scene.K, None, stamp)
        assert [e.class_id for e in res.estimates] == [SUGAR]  # never the soup again
    assert [tr.class_id for tr in tracker.tracks] == [SUGAR]  # dropped past max_unmasked
    assert stamps[-1] - 2 / RATE > cfg.max_unmasked


def test_same_objects_passing_each_other_keep_their_ids(meshes, estimator):
    scene = TableScene(meshes)
    tracker = Tracker(estimator, TrackerConfig())
    steps = 12
    owner = {}
    for k in range(steps + 1):
        a = -0.08 + 0.16 * k / steps  # one can crosses in front of the other
        objects = [(SOUP, (a, -0.06)), (SOUP, (-a, 0.06))]
        depth, masks, poses = scene.render(objects, k)
        segs = [(c, m) for (c, _), m in zip(objects, masks)] if k == 0 else None
        res = tracker.update(depth, scene.K, segs, k / RATE)
        for e in res.estimates:
            nearest = int(np.argmin([np.linalg.norm(e.t - p[:3, 3]) for p in poses]))
            assert owner.setdefault(e.track_id, nearest) == nearest, (k, e.track_id)
    assert len(owner) == 2


def test_track_pushed_onto_the_background_is_not_published(meshes, estimator):
    scene = TableScene(meshes)
    objects = [(SUGAR, (0.0, 0.0))]
    depth, masks, poses = scene.render(objects)
    tracker = Tracker(estimator, TrackerConfig())
    tracker.update(depth, scene.K, [(SUGAR, masks[0])], 0.0)
    track = tracker.tracks[0]
    bad = scene.pose(SUGAR, (0.15, 0.0))  # the same box 15 cm along the table: empty table
    track.R, track.t, track.velocity = bad[:3, :3], bad[:3, 3], None
    res = tracker.update(scene.render(objects, 1)[0], scene.K, None, 1 / RATE)
    assert res.estimates == [] and res.coasting == 1


def test_late_mask_starts_a_track_as_of_its_stamp(real_frames, estimator):
    tracker = Tracker(estimator, TrackerConfig())
    first = real_frames[0]
    three = [s for s in frame_segments(first) if s[0] != 4]  # no mustard bottle mask
    tracker.update(first.depth_raw, first.K, three, first.im_id / RATE,
                   depth_scale=first.depth_scale)
    for f in real_frames[1:5]:
        res = tracker.update(f.depth_raw, f.K, None, f.im_id / RATE, depth_scale=f.depth_scale)
        assert 4 not in {e.class_id for e in res.estimates}
    late = real_frames[2]  # its mask comes after frame 5's depth
    res = tracker.correct(late.depth_raw, late.K, frame_segments(late), late.im_id / RATE,
                          depth_scale=late.depth_scale)
    assert res.late and 4 in {e.class_id for e in res.estimates}
    f = real_frames[5]
    res = tracker.update(f.depth_raw, f.K, None, f.im_id / RATE, depth_scale=f.depth_scale)
    assert sorted(e.class_id for e in res.estimates) == [0, 1, 2, 4]
    g = [g for g in f.gts if g.obj_id == 5][0]
    e = [e for e in res.estimates if e.class_id == 4][0]
    assert adds(e.R, e.t, g.R, g.t, estimator.model_points(4)) < 0.02
    # a mask older than max_mask_delay behind the newest frame is ignored
    old = tracker.correct(first.depth_raw, first.K, frame_segments(first), -5.0,
                          depth_scale=first.depth_scale)
    assert old.late and old.estimates == []


def test_late_mask_corrects_a_track(real_frames, estimator):
    """A track knocked 2 cm off is put back by a late mask of a frame after the knock."""
    tracker = Tracker(estimator, TrackerConfig())
    f0 = real_frames[0]
    tracker.update(f0.depth_raw, f0.K, frame_segments(f0), f0.im_id / RATE,
                   depth_scale=f0.depth_scale)
    f1, f2 = real_frames[1:3]
    tracker.update(f1.depth_raw, f1.K, None, f1.im_id / RATE, depth_scale=f1.depth_scale)
    can = [tr for tr in tracker.tracks if tr.class_id == 0][0]
    tracker.update(f2.depth_raw, f2.K, None, f2.im_id / RATE, depth_scale=f2.depth_scale)
    view = replace(can, t=can.t + np.array([0.0, 0.0, 0.02]))
    can.poses[-1] = (can.poses[-1][0], can.R, view.t)  # its pose at f2 was 2 cm deep
    can.t = view.t
    tracker.correct(f2.depth_raw, f2.K, frame_segments(f2), f2.im_id / RATE,
                    depth_scale=f2.depth_scale)
    g = [g for g in f2.gts if g.obj_id == 1][0]
    assert adds(can.R, can.t, g.R, g.t, estimator.model_points(0)) < 0.01


def test_gap_resets_a_depth_only_frame(real_frames, estimator):
    tracker = Tracker(estimator, TrackerConfig(reset_gap=1.0))
    f = real_frames[0]
    tracker.update(f.depth_raw, f.K, frame_segments(f), 0.0, depth_scale=f.depth_scale)
    res = tracker.update(f.depth_raw, f.K, None, 5.0, depth_scale=f.depth_scale)
    assert res.reset and res.estimates == [] and tracker.tracks == []


def test_depth_only_off_keeps_the_old_behaviour(real_frames, estimator):
    tracker = Tracker(estimator, TrackerConfig(depth_only=False))
    f0, f1 = real_frames[:2]
    tracker.update(f0.depth_raw, f0.K, frame_segments(f0), 0.0, depth_scale=f0.depth_scale)
    res = tracker.update(f1.depth_raw, f1.K, None, 1 / RATE, depth_scale=f1.depth_scale)
    assert res.estimates == [] and res.depth_only == 4 and res.coasting == 4


def test_deferred_searches_leave_the_frame(real_frames, estimator):
    tracker = Tracker(estimator, TrackerConfig(defer_research=True, research_period=2))
    searched = 0
    for f in real_frames[:4]:
        res = tracker.update(f.depth_raw, f.K, frame_segments(f), f.im_id / RATE,
                             depth_scale=f.depth_scale)
        if f is not real_frames[0]:
            assert res.searched == 0  # the due tracks were not searched in the frame
        job = tracker.take_deferred()
        if job is not None:
            searched += len(job.track_ids)
            found = tracker.run_deferred(job)
            assert len(found) == len(job.track_ids) and all(e is not None for e in found)
            assert tracker.apply_deferred(job, found) == 0  # the tracks were right
        assert tracker.take_deferred() is None
    assert searched >= 4


@pytest.mark.parametrize('masked', [False, True])
@pytest.mark.parametrize('before, after', [((1, 0), (0, 0)), ((1, 2), (0, 2))])
def test_objects_gone_behind_others_are_not_published(estimator, before, after, masked):
    """A track whose object is gone does not verify on the table behind another object.

    The demo's scenes played in a loop: scene 1's objects are tracked, then scene 0's view
    comes. Where scene 1's soup can and marker stood, scene 0 has other objects in front
    and the table behind them; the ring around each ghost's silhouette is those objects
    and the table. Only the table is support (an object nearer than the ghost is not, nor
    are pixels a mask claims), so the table at the ghost's foot is not its segment, with
    scene 0's masks (``masked``) or without (a depth-only frame).
    """
    scenes = BopDataset(data_path('demo_scenes'), 'test')
    first, second = (scenes.load_frame(*key) for key in (before, after))
    tracker = Tracker(estimator, TrackerConfig())
    res = tracker.update(first.depth_raw, first.K, frame_segments(first), 0.0,
                         depth_scale=first.depth_scale)
    assert len(res.estimates) == len(first.gts)
    res = tracker.update(second.depth_raw, second.K,
                         frame_segments(second) if masked else None, 1 / 3,
                         depth_scale=second.depth_scale)
    there = {g.obj_id - 1 for g in second.gts}
    assert {e.class_id for e in res.estimates} <= there, [(e.name, e.t) for e in res.estimates]
