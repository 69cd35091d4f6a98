# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.ros.depth_frames (pure Python, stand-in messages with header.stamp).

Which frames the matcher hands out and when: masked frames, depth-only frames while tracks
exist, late masks, the mask wait, stale and jumped-back stamps.
"""

from types import SimpleNamespace

import pytest

from cloudaae_ros.ros.depth_frames import DELAY_HISTORY, FrameMatcher


def _msg(t_sec, tag='', frame_id='cam'):
    """A stand-in message with ``header.stamp`` at ``t_sec`` seconds and ``frame_id``."""
    sec = int(t_sec)
    stamp = SimpleNamespace(sec=sec, nanosec=int(round((t_sec - sec) * 1e9)))
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp, frame_id=frame_id), tag=tag)


class _Clock:
    """A settable monotonic clock, seconds."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _pair(matcher, t, tracks=False, wait=0.0):
    """Add depth + camera_info at ``t``; return the handouts (of the camera_info)."""
    assert matcher.add('depth', _msg(t, f'd{t}'), tracks, wait) == []
    return matcher.add('camera_info', _msg(t, f'c{t}'), tracks, wait)


def _tags(handout):
    return [None if m is None else m.tag for m in handout.frame]


def test_without_tracks_a_pair_waits_for_its_mask_in_any_order():
    m = FrameMatcher(0.0)
    assert _pair(m, 1.0) == []  # no tracks: the pair waits
    out = m.add('mask', _msg(1.0, 'm1'))
    assert [(h.kind, _tags(h), h.wait) for h in out] == [('frame', ['d1.0', 'c1.0', 'm1'], 0)]
    assert m.add('mask', _msg(2.0, 'm2')) == []  # the mask first: it waits for its pair
    out = _pair(m, 2.0, tracks=True)  # tracks or not, its mask is there: a masked frame
    assert [(h.kind, _tags(h)) for h in out] == [('frame', ['d2.0', 'c2.0', 'm2'])]
    assert m.matched == 2 and m.pending() == {'depth': 0, 'camera_info': 0, 'mask': 0}
    assert m.dropped == {'depth': 0, 'camera_info': 0, 'mask': 0}


def test_with_tracks_a_pair_is_answered_at_once_and_its_mask_comes_late():
    m = FrameMatcher(0.0)
    out = _pair(m, 1.0, tracks=True)
    assert [(h.kind, _tags(h), h.wait) for h in out] == [('frame', ['d1.0', 'c1.0', None], 0)]
    assert m.pending()['depth'] == 1  # kept for its mask
    _pair(m, 1.1, tracks=True)
    out = m.add('mask', _msg(1.0, 'm1'))  # after both pairs were answered: a late mask
    assert [(h.kind, _tags(h)) for h in out] == [('mask', ['d1.0', 'c1.0', 'm1'])]
    assert m.pending()['depth'] == 1  # 1.0 went with its mask, 1.1 still waits for one
    # an older pair that was answered and never got its mask is not counted as dropped
    out = m.add('mask', _msg(1.1, 'm1.1'))
    assert [h.kind for h in out] == ['mask'] and m.dropped['depth'] == 0
    assert m.pending() == {'depth': 0, 'camera_info': 0, 'mask': 0}


def test_a_mask_of_a_pair_older_than_one_answered_is_late():
    m = FrameMatcher(0.0)
    _pair(m, 1.0)  # no tracks yet: it waits
    out = _pair(m, 1.1, tracks=True)  # tracks now: answered depth-only
    assert _tags(out[0]) == ['d1.1', 'c1.1', None]
    out = m.add('mask', _msg(1.0, 'm1'))  # the waiting pair's mask: older than 1.1
    assert [(h.kind, _tags(h)) for h in out] == [('mask', ['d1.0', 'c1.0', 'm1'])]
    assert _pair(m, 1.05, tracks=True) == []  # older than a frame handed out: never


def test_take_waiting_answers_the_newest_waiting_pair_once():
    m = FrameMatcher(0.0)
    _pair(m, 1.0)
    _pair(m, 1.1)
    assert m.take_waiting(lambda stamp, frame_id: stamp < 1.1e9) is None  # tracks cannot
    handout = m.take_waiting(True)
    assert _tags(handout) == ['d1.1', 'c1.1', None] and handout.kind == 'frame'
    assert m.take_waiting(True) is None  # 1.0 is older than the frame just handed out
    assert [h.kind for h in m.add('mask', _msg(1.1, 'm'))] == ['mask']
    assert m.dropped['depth'] == 1  # 1.0 never answered, older than the mask's pair


def test_the_tracks_are_asked_about_the_stamp_and_frame_id_of_each_pair():
    m = FrameMatcher(0.0)
    asked = []

    def tracks(stamp, frame_id):  # tracks of camera 'cam' only
        asked.append((stamp, frame_id))
        return frame_id == 'cam'

    assert m.add('depth', _msg(1.0, 'd1'), tracks) == []
    out = m.add('camera_info', _msg(1.0, 'c1'), tracks)
    assert [_tags(h) for h in out] == [['d1', 'c1', None]]  # answered from the tracks
    assert m.add('depth', _msg(1.1, 'd2', 'other'), tracks) == []
    # the depth image's frame_id is the one asked about (not its camera_info's)
    assert m.add('camera_info', _msg(1.1, 'c2', 'cam'), tracks) == []  # held for its mask
    assert asked == [(1_000_000_000, 'cam'), (1_100_000_000, 'other')]
    assert m.take_waiting(tracks) is None
    out = m.add('mask', _msg(1.1, 'm2', 'other'))
    assert [(h.kind, _tags(h)) for h in out] == [('frame', ['d2', 'c2', 'm2'])]


def test_the_mask_wait_follows_the_recent_mask_delays():
    clock = _Clock()
    m = FrameMatcher(0.0, clock=clock)
    for k in range(DELAY_HISTORY):  # masks every frame, 10 ms after their depth images
        t = 1.0 + k / 30
        out = _pair(m, t, tracks=True, wait=0.05)
        assert out[0].wait == 0.05  # a stream starts by expecting its masks
        clock.now += 0.01
        assert [h.kind for h in m.add('mask', _msg(t))] == ['mask']
        clock.now += 0.02
    assert m.mask_expected(0.05) and not m.mask_expected(0.005) and not m.mask_expected(0)
    out = _pair(m, 2.0, tracks=True, wait=0.05)
    assert out[0].wait == 0.05  # held for its mask
    # masks every fifth frame: a depth frame is not held
    m = FrameMatcher(0.0, clock=clock)
    for k in range(20):
        t = 1.0 + k / 30
        _pair(m, t, tracks=True, wait=0.05)
        if k % 5 == 0:
            m.add('mask', _msg(t))
    assert not m.mask_expected(0.05)
    assert _pair(m, 2.0, tracks=True, wait=0.05)[0].wait == 0.0


def test_stale_and_unmatched_messages_are_dropped_and_bounded():
    m = FrameMatcher(0.0, max_age_sec=1.0, queue_size=3)
    for k in range(10):  # masks whose pairs never come, pairs whose masks never come
        if k < 6:
            m.add('mask', _msg(10.0 + k + 0.5))
        _pair(m, 10.0 + k)
    pending = m.pending()
    assert pending['mask'] <= 3 and pending['depth'] <= 3
    dropped = m.dropped
    assert dropped['mask'] >= 5 and dropped['depth'] >= 8 and dropped['camera_info'] >= 8
    assert m.add('mask', _msg(15.0)) == []  # 4 s behind the newest pair: stale
    assert m.dropped['mask'] == dropped['mask'] + 1
    assert m.matched == 0


def test_stamps_jumping_back_start_afresh():
    m = FrameMatcher(0.0)
    _pair(m, 50.0, tracks=True)
    out = _pair(m, 40.0, tracks=True)  # a bag played again: not older than what was handed
    assert [_tags(h) for h in out] == [['d40.0', 'c40.0', None]]
    out = m.add('mask', _msg(40.0, 'm'))
    assert [h.kind for h in out] == ['mask']


def test_checks_refuse_pairs_and_frames():
    m = FrameMatcher(0.0)
    seen = []

    def check(depth, info, mask):
        seen.append(mask is None)
        return mask is None or mask.tag != 'bad'
    m.add('depth', _msg(1.0))
    assert m.add('camera_info', _msg(1.0), True, 0.0, check)[0].frame[2] is None
    assert m.add('mask', _msg(1.0, 'bad'), True, 0.0, check) == []  # refused
    assert seen == [True, False]
    m.add('mask', _msg(2.0, 'bad'))
    m.add('depth', _msg(2.0))
    assert m.add('camera_info', _msg(2.0), True, 0.0, check) == []
    with pytest.raises(KeyError, match="unknown key 'rgb'"):
        m.add('rgb', _msg(1.0))
