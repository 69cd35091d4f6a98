# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tracks of objects across a camera stream: stable ids, steady object frames, cheap updates.

Each frame (:meth:`Tracker.update`):

1. **Reset** when the stamps jump back (a bag looped) or leave a gap longer than
   ``reset_gap``: every track is dropped and ``TrackingResult.reset`` says so.
2. **Associate** segments with tracks of the same class: each track's observed centroid,
   moved by its constant-velocity prediction, is gated by ``gate_distance``; when several
   segments of a class are in view the mask overlap with the track's last mask counts as
   well; the assignment minimises the summed cost (Hungarian).
3. **Cheap path** for a matched track: the search's ICP stages from the predicted and the
   last pose (no network pass, no hypothesis set), the paper's ICP, verification. It is
   accepted while the score holds against the track's own recent scores (``score_drop``
   below their median, and at least ``min_score``).
4. **Full search** (network + ``hypotheses``) for new segments, for tracks whose cheap path
   failed, and on a schedule (every ``research_period`` frames of a track, staggered by
   id) so a wrong lock does not persist. Among the candidates within ``twin_margin`` of
   the best score (symmetry twins, box flips) the one nearest the track's rotation is
   taken. A different pose replaces the track's only when it beats the track's own
   pose by more than ``twin_margin`` on ``switch_votes`` consecutive searches (searched
   again on every frame until decided), at once when it beats it by more than
   ``switch_margin``, or when the track's pose fails: the track keeps the hypothesis that
   verifies best over time, not on one frame.
5. **Report** for classes with listed symmetries the twin nearest the previous estimate;
   tracks are confirmed after ``confirm_hits`` hits, dropped after ``max_misses`` misses
   (an unconfirmed one after its first miss) or ``max_age`` seconds unseen; at most
   ``max_tracks`` live at once, and each keeps ``history`` scores: memory is bounded.
"""

from collections import deque
from dataclasses import dataclass, field, replace
import math
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from cloudaae_ros.geometry.rotations import (axis_angle_to_matrix, geodesic_angle,
                                             matrix_to_axis_angle)

_NO_MATCH = 1e9  # cost of a gated-out pair
SAME_POSE = np.radians(15.0)  # a searched pose this near the track's is the track's pose


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker knobs (see the module docstring).

    Attributes:
        gate_distance: metres, largest distance of a segment's centroid from a track's
            predicted centroid.
        confirm_hits: hits before a track is confirmed.
        max_misses: consecutive frames without its object before a track is dropped.
        max_age: seconds without a hit before a track is dropped.
        reset_gap: seconds; a longer gap between frames, or a stamp going back, resets.
        min_score: the cheap path's verification score must reach this.
        score_drop: and must not fall more than this below the median of the track's
            recent scores.
        research_period: frames between full searches of a track (0 = only on failure).
        twin_margin: candidates scoring within this of the best are alike (twins).
        switch_votes: consecutive full searches a different pose must win to replace the
            track's pose.
        switch_margin: a different pose that beats the track's by more than this (a
            clearly better fit, not a twin) replaces it on one search.
        history: scores kept per track.
        max_tracks: most tracks kept at once (the longest unseen are dropped first).
        velocity: predict with the track's constant velocity (False: its last pose).
        max_angular_speed: rad/s; a faster apparent turn between two estimates (a jump, not
            motion) gives no velocity.
        max_speed: m/s; likewise for the translation.
        birth_hypotheses: fixed rotations of the search that starts a track (0 = as the
            estimator's search): a new track can pay for a wider search.
        birth_survivors: survivors of that search.
        track_icp_iterations: iterations of the paper's ICP on the cheap path (its start
            is already aligned by the search's ICP stages; 0 = none).

    """

    gate_distance: float = 0.1
    confirm_hits: int = 2
    max_misses: int = 5
    max_age: float = 1.0
    reset_gap: float = 2.0
    min_score: float = 0.3
    score_drop: float = 0.15
    research_period: int = 20
    twin_margin: float = 0.05
    switch_votes: int = 2
    switch_margin: float = 0.15
    history: int = 8
    max_tracks: int = 64
    velocity: bool = True
    max_angular_speed: float = 3.0
    max_speed: float = 2.0
    birth_hypotheses: int = 256
    birth_survivors: int = 64
    track_icp_iterations: int = 3

    def __post_init__(self):
        """Validate ranges."""
        for name in ('confirm_hits', 'max_misses', 'research_period', 'switch_votes',
                     'history', 'max_tracks', 'birth_hypotheses', 'birth_survivors',
                     'track_icp_iterations'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f'TrackerConfig.{name} must be an int, got {value!r}')
        for name in ('confirm_hits', 'switch_votes', 'history', 'max_tracks'):
            if getattr(self, name) < 1:
                raise ValueError(f'TrackerConfig.{name} must be >= 1, got {getattr(self, name)}')
        for name in ('max_misses', 'research_period', 'birth_hypotheses', 'birth_survivors',
                     'track_icp_iterations'):
            if getattr(self, name) < 0:
                raise ValueError(f'TrackerConfig.{name} must be >= 0, got {getattr(self, name)}')
        for name in ('gate_distance', 'max_age', 'reset_gap', 'max_angular_speed', 'max_speed'):
            if not getattr(self, name) > 0:
                raise ValueError(f'TrackerConfig.{name} must be > 0, got {getattr(self, name)}')
        for name in ('min_score', 'score_drop', 'twin_margin', 'switch_margin'):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f'TrackerConfig.{name} must be in [0, 1], got '
                                 f'{getattr(self, name)}')


@dataclass
class Track:
    """One tracked object (mutable state of the tracker).

    Attributes:
        track_id: stable int id, unique while the tracker lives (resets included).
        class_id: class index.
        R: (3, 3) float64 rotation; t: (3,) float64 translation, metres, at ``stamp``.
        score: last verification score.
        stamp: seconds of the last hit.
        centre: (3,) float64, metres, centroid of the last observed segment.
        hits, misses: counts (misses are consecutive).
        confirmed: True after ``confirm_hits`` hits.
        scores: deque of recent scores.
        velocity: (angular (3,) rad/s, linear (3,) m/s) or None.
        since_search: frames since the last full search.
        votes: consecutive searches a different pose won.
        box: (4,) int mask bounding box (x0, y0, x1, y1) of the last hit, pixels.

    """

    track_id: int
    class_id: int
    R: np.ndarray
    t: np.ndarray
    score: float
    stamp: float
    centre: np.ndarray
    box: np.ndarray
    hits: int = 1
    misses: int = 0
    confirmed: bool = False
    scores: deque = field(default_factory=deque)
    velocity: tuple = None
    since_search: int = 0
    votes: int = 0

    def predict(self, stamp, use_velocity=True):
        """Return the (R (3, 3), t (3,) metres) expected at ``stamp`` seconds."""
        if not use_velocity or self.velocity is None:
            return self.R, self.t
        dt = stamp - self.stamp
        w, v = self.velocity
        return axis_angle_to_matrix(w * dt) @ self.R, self.t + v * dt


@dataclass(frozen=True)
class TrackingResult:
    """One frame's tracked estimates.

    Attributes:
        estimates: list of PoseEstimate with ``track_id`` set, in segment order.
        rejected: list of (segment position, SegmentRejected).
        reset: True when this frame reset the tracks (stamp jump or gap).
        timings: dict of seconds: ``prepare``, ``tracked``, ``search``, ``total``.
        searched: number of segments that went through the full search.
        tracked: number that only took the cheap path.

    """

    estimates: list
    rejected: list
    reset: bool
    timings: dict
    searched: int
    tracked: int


class Tracker:
    """Track the objects of a stream with an :class:`~cloudaae_ros.inference.Estimator`."""

    def __init__(self, estimator, config=TrackerConfig(), first_id=1):
        """Keep the estimator (it must use refinement 'hypotheses').

        Args:
            estimator: inference.estimator.Estimator.
            config: TrackerConfig.
            first_id: int >= 1, the first track id (e.g. another tracker's ``next_id``, so
                a rebuilt tracker never reuses an id).

        """
        if isinstance(first_id, bool) or not isinstance(first_id, (int, np.integer)) or \
                first_id < 1:
            raise ValueError(f'first_id must be an int >= 1, got {first_id!r}')
        if not isinstance(config, TrackerConfig):
            raise TypeError(f'config must be a TrackerConfig, got {type(config).__name__}')
        if estimator.config.refinement != 'hypotheses':
            raise ValueError('tracking needs an estimator with refinement hypotheses, got '
                             f'{estimator.config.refinement!r}')
        self.estimator, self.config = estimator, config
        self.tracks = []
        self._next_id = int(first_id)
        self._last_stamp = None
        self._frame = 0
        base = estimator.search.config
        self._birth = None if not config.birth_hypotheses else estimator.make_search(
            replace(base, num_hypotheses=config.birth_hypotheses,
                    survivors=config.birth_survivors))

    @property
    def next_id(self):
        """The id the next new track gets."""
        return self._next_id

    def reset(self):
        """Drop every track (ids keep counting up, so no id is reused)."""
        self.tracks = []
        self._last_stamp = None

    def update(self, depth, K, segments, stamp, depth_scale=None, rng=None):
        """Estimate one frame of the stream.

        Args:
            depth: (H, W) uint16 (with ``depth_scale``) or float32 metres.
            K: (3, 3) float intrinsics, pixels.
            segments: list of (class_id, (H, W) bool mask).
            stamp: float seconds of the frame (e.g. its header stamp).
            depth_scale: metres per unit of integer depth.
            rng: numpy.random.Generator for resampling (default seeded with 0).

        Returns:
            TrackingResult.

        """
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f'stamp must be finite seconds, got {stamp}')
        t0 = time.perf_counter()
        reset = self._last_stamp is not None and not (
            0 <= stamp - self._last_stamp <= self.config.reset_gap)
        if reset:
            self.reset()
        prepared = self.estimator.prepare_frame(depth, K, segments, depth_scale, rng)
        t1 = time.perf_counter()
        self._expire(stamp)
        pairs = self.associate(prepared, stamp)
        estimates, rejected, search, t2 = self._estimate(prepared, pairs, stamp)
        self._last_stamp = stamp
        estimates = [replace(e, segment_index=prepared.index[e.segment_index])
                     for e in estimates]
        rejected = prepared.rejected + [(prepared.index[k], exc) for k, exc in rejected]
        t3 = time.perf_counter()
        return TrackingResult(
            sorted(estimates, key=lambda e: e.segment_index), sorted(rejected, key=lambda r: r[0]),
            reset, {'prepare': t1 - t0, 'tracked': t2 - t1, 'search': t3 - t2, 'total': t3 - t0},
            search, len(prepared.segments) - search)

    def _expire(self, stamp):
        cfg = self.config
        self.tracks = [tr for tr in self.tracks if stamp - tr.stamp <= cfg.max_age]

    def associate(self, prepared, stamp):
        """Match the segments of a frame with the live tracks.

        Args:
            prepared: inference.estimator.PreparedFrame of the frame.
            stamp: float seconds of the frame.

        Returns:
            dict position in ``prepared.segments`` -> Track, for the matched segments.

        """
        pairs = {}
        classes = {c for c, _s, _o in prepared.segments}
        for c in classes:
            rows = [k for k, s in enumerate(prepared.segments) if s[0] == c]
            tracks = [tr for tr in self.tracks if tr.class_id == c]
            if not tracks:
                continue
            cost = np.full((len(rows), len(tracks)), _NO_MATCH)
            for a, k in enumerate(rows):
                centre = prepared.segments[k][2].mean(axis=0)  # (3,)
                box = _box(prepared.masks[k])
                for b, tr in enumerate(tracks):
                    _R, t_pred = tr.predict(stamp, self.config.velocity)
                    dist = np.linalg.norm(centre - (tr.centre + t_pred - tr.t))
                    if dist <= self.config.gate_distance:
                        overlap = _iou(box, tr.box) if len(rows) > 1 else 1.0
                        cost[a, b] = dist / self.config.gate_distance + (1.0 - overlap)
            ra, rb = linear_sum_assignment(cost)
            pairs.update({rows[a]: tracks[b] for a, b in zip(ra, rb)
                          if cost[a, b] < _NO_MATCH})
        return pairs

    def _estimate(self, prepared, pairs, stamp):
        """Cheap path for matched tracks, full search for the rest; update the tracks."""
        est = self.estimator
        observed = [(c, o) for c, _s, o in prepared.segments]
        cheap = {}
        due = {k for k, tr in pairs.items() if self._due(tr)}
        rows = sorted(pairs)
        if rows:
            cheap = self._track_poses(observed, prepared.tensors, rows, pairs, stamp)
        t_cheap = time.perf_counter()
        search = [k for k in range(len(observed))
                  if k not in pairs or k in due or not self._holds(pairs[k], cheap.get(k))]
        found, rejected = {}, {}
        for rows, wide in (([k for k in search if k not in pairs], self._birth),
                           ([k for k in search if k in pairs], None)):
            if not rows:
                continue
            result = est.estimate_segments([prepared.segments[k] for k in rows],
                                           _subset(prepared.tensors, rows), wide)
            found.update({rows[e.segment_index]: replace(e, segment_index=rows[e.segment_index])
                          for e in result.estimates})
            rejected.update({rows[k]: exc for k, exc in result.rejected})
        out, hit = [], set()
        for k in range(len(observed)):
            e = self._decide(pairs.get(k), cheap.get(k), found.get(k), k in search)
            if e is None:
                continue
            out.append(self._commit(k, e, pairs.get(k), prepared, stamp, k in search))
            hit.add(out[-1].track_id)
            rejected.pop(k, None)
        self._miss([tr for tr in self.tracks if tr.track_id not in hit])
        self._frame += 1
        return out, sorted(rejected.items()), len(search), t_cheap

    def _due(self, track):
        period = self.config.research_period
        if track.votes:
            return True  # a challenger is pending: decide on the next frames
        return period > 0 and (self._frame + track.track_id) % period == 0  # staggered

    def _holds(self, track, estimate):
        if estimate is None:
            return False
        cfg = self.config
        floor = cfg.min_score
        if track.scores:
            floor = max(floor, float(np.median(track.scores)) - cfg.score_drop)
        return estimate.score >= floor

    def _track_poses(self, observed, frame, rows, pairs, stamp):
        """Cheap path: the search's ICP stages from predicted and last poses, then ICP."""
        est = self.estimator
        R0 = np.stack([np.stack([pairs[k].predict(stamp, self.config.velocity)[0], pairs[k].R])
                       for k in rows])  # (S, 2, 3, 3)
        t0 = np.stack([np.stack([pairs[k].predict(stamp, self.config.velocity)[1], pairs[k].t])
                       for k in rows])  # (S, 2, 3)
        sub = [observed[k] for k in rows]
        frame_sub = _subset(frame, rows)
        R, t, _score = est.search.refine_starts(sub, R0, t0, frame_sub)
        icp = replace(est.config.icp, iterations=self.config.track_icp_iterations)
        out, _failed = est.finish_poses(sub, R[:, 0], t[:, 0], frame_sub, range(len(rows)), icp)
        return {rows[e.segment_index]: replace(e, segment_index=rows[e.segment_index])
                for e in out}

    def _decide(self, track, cheap, found, searched):
        """Pick the frame's estimate of one segment (None: not answered)."""
        if track is None:
            return found
        if not searched or found is None:
            return cheap
        if cheap is None:
            return found
        if found.score <= cheap.score + self.config.twin_margin or \
                geodesic_angle(self._twin(found, cheap.R)[0], cheap.R) < SAME_POSE:
            track.votes = 0
            return cheap  # alike (twins, or the same pose): keep the track's
        track.votes += 1
        if track.votes >= self.config.switch_votes or not self._holds(track, cheap) or \
                found.score > cheap.score + self.config.switch_margin:
            track.votes = 0
            return found  # it won on enough searches, or by far, or the track's failed
        return cheap

    def _twin(self, estimate, R_ref):
        twins = self.estimator.twins(estimate.class_id)
        return (estimate.R, estimate.t) if twins.trivial else \
            twins.nearest(estimate.R, estimate.t, R_ref)

    def _commit(self, k, estimate, track, prepared, stamp, searched):
        """Update (or create) the track of segment ``k``; return the reported estimate."""
        cfg = self.config
        centre = prepared.segments[k][2].mean(axis=0)
        box = _box(prepared.masks[k])
        if track is None:
            track = self._new_track(estimate, stamp, centre, box)
        else:
            R, t = self._twin(estimate, track.predict(stamp, cfg.velocity)[0])
            estimate = replace(estimate, R=R, t=t)
            dt = stamp - track.stamp
            track.velocity = None
            if dt > 0 and track.misses == 0:
                w = matrix_to_axis_angle(estimate.R @ track.R.T) / dt
                v = (estimate.t - track.t) / dt
                if np.linalg.norm(w) <= cfg.max_angular_speed and \
                        np.linalg.norm(v) <= cfg.max_speed:
                    track.velocity = (w, v)
            track.R, track.t, track.stamp = estimate.R, estimate.t, stamp
            track.centre, track.box = centre, box
            track.hits += 1
            track.misses = 0
            track.confirmed = track.confirmed or track.hits >= cfg.confirm_hits
            track.since_search = 0 if searched else track.since_search + 1
        track.score = estimate.score
        track.scores.append(estimate.score)
        return replace(estimate, track_id=track.track_id)

    def _new_track(self, estimate, stamp, centre, box):
        cfg = self.config
        if len(self.tracks) >= cfg.max_tracks:
            self.tracks.sort(key=lambda tr: (tr.stamp, -tr.misses))
            del self.tracks[:len(self.tracks) - cfg.max_tracks + 1]  # the longest unseen
        track = Track(self._next_id, estimate.class_id, estimate.R, estimate.t, estimate.score,
                      stamp, centre, box, confirmed=cfg.confirm_hits <= 1,
                      scores=deque(maxlen=cfg.history))
        self._next_id += 1
        self.tracks.append(track)
        return track

    def _miss(self, missed):
        cfg = self.config
        for tr in missed:
            tr.misses += 1
            tr.velocity = None
        self.tracks = [tr for tr in self.tracks
                       if tr.misses <= (cfg.max_misses if tr.confirmed else 0)]


def _box(mask):
    """(4,) int bounding box (x0, y0, x1, y1) of a (H, W) bool mask, pixels."""
    ys = np.flatnonzero(mask.any(axis=1))
    xs = np.flatnonzero(mask.any(axis=0))
    return np.array([xs[0], ys[0], xs[-1] + 1, ys[-1] + 1])


def _iou(a, b):
    """Intersection over union of two (4,) boxes."""
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _subset(frame, rows):
    """Return the frame tensors restricted to the masks of ``rows``, or None."""
    return None if frame is None else frame.subset(rows)
