# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A tiny approximate-time synchroniser (replaces message_filters for our three topics).

Each key keeps its messages for ``max_age_sec`` seconds of stamp time: a message whose
stamp is more than ``max_age_sec`` older than the newest stamp seen on any key is dropped,
so a mask that arrives up to that long after its depth image still finds it (segmentation
networks are often slower than a camera's frame period). Each queue is bounded in count as
well (``queue_size``, by default enough for ``max_age_sec`` at :data:`MAX_RATE_HZ`).

When a message arrives, the newest message of every other key whose stamp lies within
``slop`` of it is looked for; if every key has one and the whole set spans at most
``slop``, the set is returned and those messages, together with everything older, leave the
queues. Messages that leave a queue unmatched (too old, evicted by count, or older than a
returned set) are counted as dropped: stale frames are dropped, never queued.

Age is judged by stamps, not by the wall clock, so bag playback and simulated time work. A
key whose stamps jump back by more than ``max_age_sec`` (a bag played again from its start)
empties every queue (counted as dropped) and matching starts afresh.

:class:`StampBuffer` keeps the recent messages of an optional topic (the colour image)
that holds no frame back: a frame looks its stamp up there when it is estimated (waiting a
bounded time for one on its way, :meth:`StampBuffer.find`).

Pure Python: it only reads ``msg.header.stamp`` (``sec``, ``nanosec``).
"""

from collections import deque
import math
import threading
import time

#: highest message rate (Hz) the default queue size keeps ``max_age_sec`` of
MAX_RATE_HZ = 60.0


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time (or anything with sec, nanosec) as int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def default_queue_size(max_age_sec):
    """Return the messages per key that hold ``max_age_sec`` s at :data:`MAX_RATE_HZ` (>= 4)."""
    return max(4, int(math.ceil(float(max_age_sec) * MAX_RATE_HZ)) + 2)


class StampSynchronizer:
    """Match messages of several keys by header stamp.

    Args:
        slop_sec: float >= 0, largest stamp spread (seconds) of a matched set; 0 = exact.
        keys: tuple of str, the message kinds; :meth:`add` returns sets in this order.
        max_age_sec: float > 0, seconds (of stamp time, behind the newest stamp seen) a
            message waits for its partners.
        queue_size: int >= 1, messages kept per key at most, or None for
            :func:`default_queue_size` of ``max_age_sec`` (follows it when it changes).

    Attributes:
        dropped: dict key -> number of messages of that key dropped unmatched.
        matched: number of complete sets returned.

    """

    def __init__(self, slop_sec, keys=('depth', 'camera_info', 'mask'), max_age_sec=1.0,
                 queue_size=None):
        """Create an empty synchroniser (see the class docstring)."""
        keys = tuple(keys)
        if len(keys) < 1 or len(set(keys)) != len(keys):
            raise ValueError(f'keys must be unique and non-empty, got {keys!r}')
        if queue_size is not None and int(queue_size) < 1:
            raise ValueError(f'queue_size must be >= 1, got {queue_size}')
        self.keys = keys
        self._fixed_queue_size = None if queue_size is None else int(queue_size)
        self._queues = {k: deque() for k in keys}
        self._newest = {k: None for k in keys}  # newest stamp ns seen per key
        self._lock = threading.Lock()
        self.dropped = {k: 0 for k in keys}
        self.matched = 0
        self.slop_sec = slop_sec
        self.max_age_sec = max_age_sec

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

    @property
    def max_age_sec(self):
        """Seconds of stamp time a message is kept behind the newest stamp seen."""
        return self._max_age_ns / 1e9

    @max_age_sec.setter
    def max_age_sec(self, value):
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f'max_age_sec must be finite and > 0, got {value}')
        self._max_age_ns = int(round(value * 1e9))
        self.queue_size = self._fixed_queue_size or default_queue_size(value)

    def _restart(self):
        """Empty every queue (counted as dropped) and forget the newest stamps (locked)."""
        for k, queue in self._queues.items():
            self.dropped[k] += len(queue)
            queue.clear()
            self._newest[k] = None

    def _prune(self, horizon):
        """Drop (and count) messages stamped before ``horizon`` ns or beyond queue_size."""
        for k, queue in self._queues.items():
            if any(s < horizon for s, _ in queue):
                kept = deque(item for item in queue if item[0] >= horizon)
                self.dropped[k] += len(queue) - len(kept)
                self._queues[k] = queue = kept
            while len(queue) > self.queue_size:
                queue.popleft()
                self.dropped[k] += 1

    def add(self, key, msg):
        """Add a message; return a matched set if this message completes one.

        Args:
            key: str, one of :attr:`keys`.
            msg: a message with ``header.stamp``.

        Returns:
            tuple of messages in :attr:`keys` order, or None (also when ``msg`` itself is
            already more than ``max_age_sec`` older than the newest stamp: dropped).

        """
        if key not in self._queues:
            raise KeyError(f'unknown key {key!r}; expected one of {", ".join(self.keys)}')
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            last = self._newest[key]
            if last is not None and stamp < last - self._max_age_ns:
                self._restart()  # this key's time jumped back (bag replayed): start afresh
                last = None
            self._newest[key] = stamp if last is None else max(last, stamp)
            horizon = max(s for s in self._newest.values() if s is not None) \
                - self._max_age_ns
            if stamp < horizon:
                self.dropped[key] += 1  # arrived later than max_age_sec: stale
                return None
            self._queues[key].append((stamp, msg))
            self._prune(horizon)
            return self._match(key, stamp, msg)

    def _match(self, key, stamp, msg):
        """Return the set completed by ``msg`` (removing it from the queues) or None."""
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
        """Forget every queued message and the newest stamps (not counted as dropped)."""
        with self._lock:
            for k, queue in self._queues.items():
                queue.clear()
                self._newest[k] = None

    def pending(self):
        """Return dict key -> number of queued messages."""
        with self._lock:
            return {k: len(q) for k, q in self._queues.items()}


class StampBuffer:
    """The recent messages of one optional topic (the colour image), looked up by stamp.

    Unlike :class:`StampSynchronizer` no frame is held for these messages: a frame takes
    the one stamped within ``slop_sec`` of it if it is there when the frame is estimated
    (:meth:`find`, which leaves it for a late mask of the same frame; it may wait a bounded
    ``timeout`` for one on its way), else goes on without it. A message is kept
    ``max_age_sec`` seconds of stamp time behind the newest one and at most ``queue_size``
    of them (by default as :func:`default_queue_size`); stamps that
    jump back by more than ``max_age_sec`` (a bag played again) empty the buffer. Messages
    that leave without being found count as ``dropped``.

    Args:
        slop_sec: float >= 0, largest stamp difference (seconds) of a match.
        max_age_sec: float > 0, seconds of stamp time a message is kept.
        queue_size: int >= 1 messages kept at most, or None (follows ``max_age_sec``).

    Attributes:
        dropped: int, messages that left the buffer without being found.

    """

    def __init__(self, slop_sec, max_age_sec=1.0, queue_size=None):
        """Create an empty buffer (see the class docstring)."""
        self._limits = StampSynchronizer(slop_sec, ('buffer',), max_age_sec, queue_size)
        self._lock = threading.Lock()
        self._added = threading.Condition(self._lock)  # notified by add
        self._items = deque()  # [stamp ns, msg, found], oldest first
        self.dropped = 0

    @property
    def slop_sec(self):
        """Largest stamp difference of a match, seconds."""
        return self._limits.slop_sec

    @slop_sec.setter
    def slop_sec(self, value):
        self._limits.slop_sec = value

    @property
    def max_age_sec(self):
        """Seconds of stamp time a message is kept behind the newest one."""
        return self._limits.max_age_sec

    @max_age_sec.setter
    def max_age_sec(self, value):
        self._limits.max_age_sec = value

    def __len__(self):
        """Messages held now."""
        with self._lock:
            return len(self._items)

    def add(self, msg):
        """Keep a message (with ``header.stamp``); older ones beyond the limits leave."""
        stamp = stamp_to_ns(msg.header.stamp)
        max_age = int(round(self.max_age_sec * 1e9))
        with self._lock:
            if self._items and stamp < self._items[-1][0] - max_age:
                self._leave(len(self._items))  # stamps went back: start afresh
            self._items.append([stamp, msg, False])
            if len(self._items) > 1 and stamp < self._items[-2][0]:  # out of order
                self._items = deque(sorted(self._items, key=lambda item: item[0]))
            newest = self._items[-1][0]
            old = sum(1 for item in self._items if item[0] < newest - max_age)
            self._leave(max(old, len(self._items) - self._limits.queue_size))
            self._added.notify_all()

    def _leave(self, count):
        """Drop the ``count`` oldest messages (locked), counting those never found."""
        for _ in range(count):
            self.dropped += not self._items.popleft()[2]

    def find(self, stamp, timeout=0.0):
        """Return the message stamped nearest ``stamp`` within the slop, or None.

        Args:
            stamp: builtin_interfaces/Time (or anything with sec, nanosec) of the frame.
            timeout: float >= 0, seconds to wait for such a message to be added when none
                is there yet (0: look once).

        Raises:
            ValueError: a negative or non-finite ``timeout``.

        """
        timeout = float(timeout)
        if not (math.isfinite(timeout) and timeout >= 0):
            raise ValueError(f'timeout must be finite and >= 0, got {timeout}')
        stamp, slop = stamp_to_ns(stamp), int(round(self.slop_sec * 1e9))
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                near = [item for item in self._items if abs(item[0] - stamp) <= slop]
                left = deadline - time.monotonic()
                if near or left <= 0:
                    break
                self._added.wait(left)
            if not near:
                return None
            best = min(near, key=lambda item: abs(item[0] - stamp))
            best[2] = True
            return best[1]

    def clear(self):
        """Forget every message (not counted as dropped)."""
        with self._lock:
            self._items.clear()
