# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Which depth frames the pose estimator answers, and how: with their mask, without, or late.

:class:`FrameMatcher` takes the place of a three-topic synchroniser. Depth and camera_info
are matched by stamp first (a :class:`~cloudaae_ros.ros.sync.StampSynchronizer` of those
two); a matched pair then meets its mask here:

- Its mask is already there (it came first): a **masked frame** at once.
- No mask yet, and the tracker has tracks (the caller says so): a **depth-only frame** at
  once, for the worker to answer from the tracks; the pair is kept, and when its mask
  comes after all it is handed out as a **late mask** (the tracks are corrected as of its
  stamp, nothing is published). When the recent masks came within ``mask_wait`` seconds
  of their depth images (a mask for every frame, slightly behind), the depth-only frame
  carries that wait: the worker holds it that long for its mask, so that one masked update
  replaces a depth-only update plus a late correction.
- No mask and no tracks: the pair waits for its mask, as in a plain synchroniser.

Every frame handed out is at least as new as the previous one (published stamps never go
back); a mask of an older pair is a late mask. A mask that matches a pair removes that
pair and every older one (an older pair that was never answered is dropped and counted, as
an older unmatched message of a synchroniser: stale frames are dropped, never queued).
Pairs and masks wait ``max_age_sec`` seconds of stamp time (behind the newest stamp seen)
and at most ``queue_size`` of each are kept; stamps that jump back by more than
``max_age_sec`` (a bag played again) empty everything and matching starts afresh. Pure
Python, thread-safe; it reads ``msg.header.stamp`` only.
"""

from collections import deque, namedtuple
from dataclasses import dataclass
import threading
import time

from cloudaae_ros.ros.sync import StampSynchronizer, stamp_to_ns

#: recent pairs whose mask delays say whether a mask is expected (see :meth:`mask_expected`)
DELAY_HISTORY = 8
#: share of those pairs whose mask came within ``mask_wait`` for a depth frame to wait
EXPECTED_SHARE = 0.75

#: what :meth:`FrameMatcher.add` hands out: ``kind`` 'frame' (``frame`` = (depth,
#: camera_info, mask or None) for the worker's mailbox; ``wait`` seconds it may be held for
#: its mask) or 'mask' (the (depth, camera_info, mask) of a pair answered already, or older
#: than one that was: a late mask; ``wait`` 0)
Handout = namedtuple('Handout', 'kind frame wait')


@dataclass
class _Pair:
    """A matched depth + camera_info pair waiting for its mask."""

    stamp: int  # ns
    depth: object
    info: object
    arrival: float  # monotonic seconds
    offered: bool = False  # handed out as a depth-only frame


class FrameMatcher:
    """Match depth + camera_info pairs with masks; answer pairs without one (see above).

    Args:
        slop_sec: float >= 0, largest stamp spread (seconds) of a matched frame.
        max_age_sec: float > 0, seconds of stamp time a message waits for its partners.
        queue_size: int >= 1 messages kept per topic, or None (the synchroniser's default
            for ``max_age_sec``).
        clock: callable () -> float seconds (monotonic), for the mask delays.

    Attributes:
        keys: ('depth', 'camera_info', 'mask').
        matched: frames handed out (masked and depth-only).

    """

    keys = ('depth', 'camera_info', 'mask')

    def __init__(self, slop_sec, max_age_sec=1.0, queue_size=None, clock=time.monotonic):
        """Create an empty matcher (see the class docstring)."""
        self._pairs_sync = StampSynchronizer(slop_sec, ('depth', 'camera_info'), max_age_sec,
                                             queue_size)
        self._clock = clock
        self._lock = threading.Lock()
        self._pairs = deque()  # _Pair, oldest first
        self._masks = deque()  # (stamp ns, msg), oldest first
        self._delays = deque(maxlen=DELAY_HISTORY)  # seconds mask after depth, or None
        self._own_dropped = {k: 0 for k in self.keys}
        self._newest = {'pair': None, 'mask': None}  # ns
        self._handed = None  # ns, stamp of the newest frame handed out
        self.matched = 0

    # -- the synchroniser's face (diagnostics, parameter changes) -----------------------------
    @property
    def slop_sec(self):
        """Largest stamp spread of a matched frame, seconds."""
        return self._pairs_sync.slop_sec

    @slop_sec.setter
    def slop_sec(self, value):
        self._pairs_sync.slop_sec = value

    @property
    def max_age_sec(self):
        """Seconds of stamp time a message is kept behind the newest stamp seen."""
        return self._pairs_sync.max_age_sec

    @max_age_sec.setter
    def max_age_sec(self, value):
        self._pairs_sync.max_age_sec = value

    @property
    def queue_size(self):
        """Messages kept per topic at most."""
        return self._pairs_sync.queue_size

    @property
    def dropped(self):
        """Dict topic -> messages dropped unmatched (never answered)."""
        with self._lock:
            inner = dict(self._pairs_sync.dropped)
            return {k: self._own_dropped[k] + inner.get(k, 0) for k in self.keys}

    def pending(self):
        """Return dict topic -> messages held (waiting for partners, or for a late mask)."""
        inner = self._pairs_sync.pending()
        with self._lock:
            return {'depth': inner['depth'] + len(self._pairs),
                    'camera_info': inner['camera_info'] + len(self._pairs),
                    'mask': len(self._masks)}

    def mask_expected(self, mask_wait):
        """Whether a depth frame should wait up to ``mask_wait`` seconds for its mask.

        True when at least :data:`EXPECTED_SHARE` of the last :data:`DELAY_HISTORY` pairs
        got their mask within ``mask_wait`` of their depth, and while fewer than half of
        them have been seen (a stream starts by expecting its masks: the first frames after
        a track starts would otherwise be answered from depth and their masks come late).
        """
        with self._lock:
            return self._expected(mask_wait)

    def _expected(self, mask_wait):
        if not mask_wait > 0:
            return False
        if len(self._delays) < DELAY_HISTORY // 2:
            return True
        kept = sum(d is not None and d <= mask_wait for d in self._delays)
        return kept >= EXPECTED_SHARE * len(self._delays)

    # -- matching ----------------------------------------------------------------------------
    def add(self, key, msg, answer_without_mask=False, mask_wait=0.0, check=None):
        """Add one message; return what it completes.

        Args:
            key: 'depth', 'camera_info' or 'mask'.
            msg: the message (with ``header.stamp``).
            answer_without_mask: bool, or callable (stamp ns, frame_id str) -> bool: the
                tracks can answer a pair of that stamp and depth ``header.frame_id``:
                without its mask it is handed out as a depth-only frame instead of waiting.
            mask_wait: seconds a depth-only frame may be held for its mask (when one is
                expected, :meth:`mask_expected`); 0 = never.
            check: callable (depth, camera_info, mask or None) -> bool that cross-checks a
                pair or a frame before it is kept or handed out (False: it is discarded),
                or None.

        Returns:
            list of :data:`Handout` (empty, or one).

        """
        if key not in self.keys:
            raise KeyError(f'unknown key {key!r}; expected one of {", ".join(self.keys)}')
        if key == 'mask':
            out = self._add_mask(msg)
        else:
            pair = self._pairs_sync.add(key, msg)
            if pair is None or (check is not None and not check(*pair, None)):
                return []
            out = self._add_pair(pair, answer_without_mask, mask_wait)
        # checked outside the lock (the check counts and logs under the stats' lock)
        if check is not None and out and out[0].frame[2] is not None and \
                not check(*out[0].frame):
            return []
        return out

    def take_waiting(self, answer_without_mask):
        """Hand out the newest pair still waiting for its mask as a depth-only frame.

        For when tracks appeared after the pair came (the first masked frame was being
        estimated). ``answer_without_mask`` as in :meth:`add`. Returns a :data:`Handout`,
        or None when no pair waits, it is older than the newest frame handed out, or the
        tracks cannot answer it.
        """
        with self._lock:
            waiting = [p for p in self._pairs if not p.offered]
            if not waiting or (self._handed is not None and waiting[-1].stamp < self._handed) \
                    or not _answers(answer_without_mask, waiting[-1]):
                return None
            pair = waiting[-1]
            self._hand(pair.stamp)
            pair.offered = True
            return Handout('frame', (pair.depth, pair.info, None), 0.0)

    def _add_pair(self, pair, answer_without_mask, mask_wait):
        depth, info = pair
        stamp, now = stamp_to_ns(depth.header.stamp), self._clock()
        with self._lock:
            self._jumped('pair', stamp)
            mask = self._take_mask(stamp)
            if mask is not None:
                self._delays.append(0.0)  # the mask came first
                self._forget_pairs(stamp)
                return [self._frame_or_late(stamp, (depth, info, mask))]
            entry = _Pair(stamp, depth, info, now)
            self._pairs.append(entry)
            self._prune()
            if not _answers(answer_without_mask, entry) or (
                    self._handed is not None and stamp < self._handed):
                return []
            entry.offered = True
            self._hand(stamp)
            wait = float(mask_wait) if self._expected(mask_wait) else 0.0
            return [Handout('frame', (depth, info, None), wait)]

    def _add_mask(self, msg):
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            self._jumped('mask', stamp)
            if stamp < self._horizon():
                self._own_dropped['mask'] += 1  # arrived later than max_age_sec: stale
                return []
            pair = self._nearest_pair(stamp)
            if pair is None:
                self._masks.append((stamp, msg))
                self._prune()
                return []
            self._delays.append(max(0.0, self._clock() - pair.arrival))
            offered = pair.offered
            self._forget_pairs(pair.stamp, pair)
            frame = (pair.depth, pair.info, msg)
            if offered:
                return [Handout('mask', frame, 0.0)]
            return [self._frame_or_late(pair.stamp, frame)]

    def _frame_or_late(self, stamp, frame):
        """A masked frame, or a late mask when a newer frame was handed out (locked)."""
        if self._handed is not None and stamp < self._handed:
            return Handout('mask', frame, 0.0)
        self._hand(stamp)
        return Handout('frame', frame, 0.0)

    def _hand(self, stamp):
        self.matched += 1
        self._handed = stamp if self._handed is None else max(self._handed, stamp)

    def _nearest_pair(self, stamp):
        slop = int(round(self.slop_sec * 1e9))
        near = [p for p in self._pairs if abs(p.stamp - stamp) <= slop]
        return min(near, key=lambda p: abs(p.stamp - stamp)) if near else None

    def _take_mask(self, stamp):
        """Remove and return the mask nearest ``stamp`` within the slop (older ones go)."""
        slop = int(round(self.slop_sec * 1e9))
        near = [m for m in self._masks if abs(m[0] - stamp) <= slop]
        if not near:
            return None
        best = min(near, key=lambda m: abs(m[0] - stamp))
        kept = deque(m for m in self._masks if m[0] > best[0])
        self._own_dropped['mask'] += len(self._masks) - len(kept) - 1
        self._masks = kept
        return best[1]

    def _forget_pairs(self, stamp, matched=None):
        """Remove the pairs up to ``stamp``; count those never answered (but ``matched``)."""
        kept = deque()
        for p in self._pairs:
            if p.stamp > stamp:
                kept.append(p)
            elif p is not matched:
                self._gone(p)
        self._pairs = kept

    def _gone(self, pair):
        """A pair leaves without its mask (locked): its delay is None; dropped if unanswered."""
        self._delays.append(None)
        if not pair.offered:
            self._own_dropped['depth'] += 1
            self._own_dropped['camera_info'] += 1

    def _horizon(self):
        newest = [s for s in self._newest.values() if s is not None]
        return max(newest) - int(round(self.max_age_sec * 1e9)) if newest else None

    def _prune(self):
        """Drop pairs and masks older than the horizon or beyond queue_size (locked)."""
        horizon = self._horizon()
        while self._pairs and (self._pairs[0].stamp < horizon or
                               len(self._pairs) > self.queue_size):
            self._gone(self._pairs.popleft())
        while self._masks and (self._masks[0][0] < horizon or
                               len(self._masks) > self.queue_size):
            self._masks.popleft()
            self._own_dropped['mask'] += 1

    def _jumped(self, kind, stamp):
        """Note the newest stamp of ``kind``; a jump back beyond max_age_sec restarts."""
        last = self._newest[kind]
        if last is not None and stamp < last - int(round(self.max_age_sec * 1e9)):
            for p in self._pairs:
                self._gone(p)
            self._own_dropped['mask'] += len(self._masks)
            self._pairs, self._masks = deque(), deque()
            self._newest = {k: None for k in self._newest}
            self._handed = None
            last = None
        self._newest[kind] = stamp if last is None else max(last, stamp)


def _answers(answer_without_mask, pair):
    """Whether the tracks can answer the _Pair ``pair`` (see FrameMatcher.add)."""
    if not callable(answer_without_mask):
        return bool(answer_without_mask)
    return bool(answer_without_mask(pair.stamp, pair.depth.header.frame_id))
