# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.ros.sync (pure Python, stand-in messages with header.stamp)."""

from types import SimpleNamespace

import pytest

from cloudaae_ros.ros.sync import StampSynchronizer, stamp_to_ns


def _msg(t_sec, tag=''):
    """A stand-in message with ``header.stamp`` at ``t_sec`` seconds."""
    sec = int(t_sec)
    stamp = SimpleNamespace(sec=sec, nanosec=int(round((t_sec - sec) * 1e9)))
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp), tag=tag)


def test_stamp_to_ns():
    assert stamp_to_ns(_msg(3.25).header.stamp) == 3_250_000_000


def test_exact_match_in_key_order():
    sync = StampSynchronizer(0.0)
    d, c, m = _msg(1.0, 'd'), _msg(1.0, 'c'), _msg(1.0, 'm')
    assert sync.add('mask', m) is None
    assert sync.add('depth', d) is None
    assert sync.add('camera_info', c) == (d, c, m)
    assert sync.matched == 1 and sync.pending() == {'depth': 0, 'camera_info': 0, 'mask': 0}
    assert sync.dropped == {'depth': 0, 'camera_info': 0, 'mask': 0}


def test_slop_and_nearest():
    sync = StampSynchronizer(0.01)
    sync.add('depth', _msg(1.0, 'd'))
    sync.add('camera_info', _msg(1.02, 'c_far'))
    assert sync.add('mask', _msg(1.005, 'm')) is None  # camera_info 15 ms away
    out = sync.add('camera_info', _msg(1.004, 'c'))
    assert [x.tag for x in out] == ['d', 'c', 'm']
    # c_far is newer than the match: kept for a later frame
    assert sync.pending()['camera_info'] == 1


def test_spread_over_slop_refused():
    sync = StampSynchronizer(0.01)
    sync.add('depth', _msg(1.0))
    sync.add('mask', _msg(1.02))
    # 1.01 is within slop of both, but the set spans 20 ms
    assert sync.add('camera_info', _msg(1.01)) is None


def test_stale_messages_dropped_and_counted():
    sync = StampSynchronizer(0.0, queue_size=2)
    for t in (1.0, 2.0, 3.0):
        sync.add('depth', _msg(t, f'd{t}'))
    assert sync.dropped['depth'] == 1 and sync.pending()['depth'] == 2
    sync.add('camera_info', _msg(3.0))
    out = sync.add('mask', _msg(3.0))
    assert out[0].tag == 'd3.0'
    assert sync.dropped['depth'] == 2  # d2.0 older than the match: stale
    assert sync.pending() == {'depth': 0, 'camera_info': 0, 'mask': 0}


def test_custom_keys_slop_setter_and_errors():
    sync = StampSynchronizer(0.0, keys=('a', 'b'))
    sync.add('a', _msg(5.0))
    sync.slop_sec = 0.5
    assert sync.slop_sec == 0.5
    assert len(sync.add('b', _msg(5.4))) == 2
    sync.add('a', _msg(6.0))
    sync.clear()
    assert sync.pending() == {'a': 0, 'b': 0}
    with pytest.raises(KeyError, match="unknown key 'c'"):
        sync.add('c', _msg(1.0))
    with pytest.raises(ValueError, match='slop_sec must be >= 0'):
        sync.slop_sec = -1.0
    with pytest.raises(ValueError, match='unique'):
        StampSynchronizer(0.0, keys=('a', 'a'))
    with pytest.raises(ValueError, match='queue_size'):
        StampSynchronizer(0.0, queue_size=0)


def _stream(mask_latency, frames=300, rate_hz=30.0, mask_every=10):
    """Arrival-ordered (key, msg) of depth + camera_info at ``rate_hz`` and masks of every
    ``mask_every``-th frame arriving ``mask_latency`` s after their depth."""
    events = []
    for i in range(frames):
        t = 100.0 + i / rate_hz
        events += [(t, 0, 'depth', _msg(t, f'd{i}')), (t, 1, 'camera_info', _msg(t, f'c{i}'))]
        if i % mask_every == 0:
            events.append((t + mask_latency, 2, 'mask', _msg(t, f'm{i}')))
    return [(key, msg) for _, _, key, msg in sorted(events, key=lambda e: e[:2])]


@pytest.mark.parametrize('latency', [0.0, 0.1, 0.25, 0.5, 0.9])
def test_late_masks_still_find_their_depth(latency):
    sync = StampSynchronizer(0.005, max_age_sec=1.0)
    out = [sync.add(key, msg) for key, msg in _stream(latency)]
    matched = [m for m in out if m is not None]
    assert len(matched) == 30 and sync.matched == 30  # every mask answered
    assert all(d.tag[1:] == c.tag[1:] == m.tag[1:] for d, c, m in matched)
    # bounded: at most max_age_sec of messages (plus the newest) wait per topic
    assert max(sync.pending().values()) <= sync.queue_size == 62


def test_mask_later_than_max_age_is_dropped_and_counted():
    sync = StampSynchronizer(0.005, max_age_sec=0.2)
    out = [sync.add(key, msg) for key, msg in _stream(0.25, frames=100)]
    assert not any(out) and sync.matched == 0
    # every mask came too late (counted), every depth aged out (counted)
    assert sync.dropped['mask'] == 10 and sync.dropped['depth'] >= 90
    assert sync.pending()['depth'] <= 7  # 0.2 s at 30 Hz


def test_queue_size_bounds_a_fast_topic():
    sync = StampSynchronizer(0.0, max_age_sec=1.0, queue_size=5)
    for i in range(20):  # 1 kHz: all within max_age, but only queue_size kept
        sync.add('depth', _msg(1.0 + i / 1000.0))
    assert sync.pending()['depth'] == 5 and sync.dropped['depth'] == 15
    auto = StampSynchronizer(0.0, max_age_sec=0.5)
    assert auto.queue_size == 32  # 0.5 s at 60 Hz, + 2
    auto.max_age_sec = 2.0
    assert auto.queue_size == 122 and auto.max_age_sec == 2.0
    with pytest.raises(ValueError, match='max_age_sec must be finite and > 0'):
        auto.max_age_sec = 0.0


def test_stamps_jumping_back_restart_matching():
    sync = StampSynchronizer(0.0, max_age_sec=1.0)
    sync.add('depth', _msg(500.0))
    sync.add('camera_info', _msg(500.0))
    # the bag starts again at 10 s: queued messages are dropped, the new timeline matches
    sync.add('depth', _msg(10.0, 'd'))
    assert sync.dropped['depth'] == 1 and sync.dropped['camera_info'] == 1
    sync.add('camera_info', _msg(10.0, 'c'))
    assert [m.tag for m in sync.add('mask', _msg(10.0, 'm'))] == ['d', 'c', 'm']
