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
