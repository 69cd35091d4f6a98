# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A tiny approximate-time synchroniser (replaces message_filters for our three topics).

Each key keeps only its newest few messages. When a message arrives, the newest message of
every other key whose stamp lies within ``slop`` of it is looked for; if every key has one
and the whole set spans at most ``slop``, the set is returned and those messages, together
with everything older, leave the queues. Messages that leave a queue unmatched (evicted by a
newer one or older than a returned set) are counted as dropped: stale frames are dropped,
never queued.

Pure Python: it only reads ``msg.header.stamp`` (``sec``, ``nanosec``).
"""

from collections import deque
import threading


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time (or anything with sec, nanosec) as int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class StampSynchronizer:
    """Match messages of several keys by header stamp.

    Args:
        slop_sec: float >= 0, largest stamp spread (seconds) of a matched set; 0 = exact.
        keys: tuple of str, the message kinds; :meth:`add` returns sets in this order.
        queue_size: int >= 1, messages kept per key.

    Attributes:
        dropped: dict key -> number of messages of that key dropped unmatched.
        matched: number of complete sets returned.

    """

    def __init__(self, slop_sec, keys=('depth', 'camera_info', 'mask'), queue_size=4):
        """Create an empty synchroniser (see the class docstring)."""
        keys = tuple(keys)
        if len(keys) < 1 or len(set(keys)) != len(keys):
            raise ValueError(f'keys must be unique and non-empty, got {keys!r}')
        if int(queue_size) < 1:
            raise ValueError(f'queue_size must be >= 1, got {queue_size}')
        self.keys = keys
        self.queue_size = int(queue_size)
        self._queues = {k: deque() for k in keys}
        self._lock = threading.Lock()
        self.dropped = {k: 0 for k in keys}
        self.matched = 0
        self.slop_sec = slop_sec

    @property
    def slop_sec(self):
        """Largest stamp spread of a matched set, seconds."""
        return self._slop_ns / 1e9

    @slop_sec.setter
    def slop_sec(self, value):
        value = float(value)
        if not value >= 0:
            raise ValueError(f'slop_sec must be >= 0, got {value}')
        self._slop_ns = int(round(value * 1e9))

    def add(self, key, msg):
        """Add a message; return a matched set if this message completes one.

        Args:
            key: str, one of :attr:`keys`.
            msg: a message with ``header.stamp``.

        Returns:
            tuple of messages in :attr:`keys` order, or None.

        """
        if key not in self._queues:
            raise KeyError(f'unknown key {key!r}; expected one of {", ".join(self.keys)}')
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            queue = self._queues[key]
            queue.append((stamp, msg))
            while len(queue) > self.queue_size:
                queue.popleft()
                self.dropped[key] += 1
            chosen = {key: (stamp, msg)}
            for other in self.keys:
                if other == key:
                    continue
                best = None
                for item in self._queues[other]:
                    if abs(item[0] - stamp) <= self._slop_ns and (
                            best is None or abs(item[0] - stamp) < abs(best[0] - stamp)):
                        best = item
                if best is None:
                    return None
                chosen[other] = best
            stamps = [s for s, _ in chosen.values()]
            if max(stamps) - min(stamps) > self._slop_ns:
                return None
            for k, (s, m) in chosen.items():
                kept = deque()
                for item in self._queues[k]:
                    if item[1] is m:
                        continue
                    if item[0] <= s:
                        self.dropped[k] += 1  # as old as the match: stale
                    else:
                        kept.append(item)
                self._queues[k] = kept
            self.matched += 1
            return tuple(chosen[k][1] for k in self.keys)

    def clear(self):
        """Forget every queued message (not counted as dropped)."""
        with self._lock:
            for queue in self._queues.values():
                queue.clear()

    def pending(self):
        """Return dict key -> number of queued messages."""
        with self._lock:
            return {k: len(q) for k, q in self._queues.items()}
