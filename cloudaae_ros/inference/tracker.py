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
   ``switch_margin``, or when the track's pose fails and the search's beats it by more
   than ``twin_margin`` (even at the track's own rotation: a pose off by its translation
   alone): the track keeps the hypothesis that verifies best over time, not on one frame.
5. **Depth only** (``depth_only``) for a live track without a segment (a frame without
   masks, ``segments=None``, or a mask frame that misses it): its segment is cut from the
   depth image around its predicted pose (``inference.predicted_segments``: the posed
   model's visible silhouette, grown; depth near the predicted surface; minus the
   frame's masks, the other tracks' pixels and the plane it stands on), the cheap path
   runs on it, the segment is cut again tightly around the refined pose, refined and
   verified as in 3. A pose that fails is not reported: the track coasts on its
   prediction for at most ``max_unmasked`` seconds, then is dropped. Tracks start only
   from masks; a late mask (:meth:`Tracker.correct`) starts or corrects tracks as of its
   own stamp.
6. **Report** for classes with listed symmetries the twin nearest the previous estimate;
   tracks are confirmed after ``confirm_hits`` hits, dropped after ``max_misses`` mask
   frames without a pose (an unconfirmed one after its first) or ``max_age`` seconds
   unseen; at most ``max_tracks`` live at once, and each keeps ``history`` scores and
   64 poses: memory is bounded. With ``defer_research`` the scheduled searches of 4 are
   left for :meth:`Tracker.take_deferred` (another thread), not run in the frame.

**Colour** (``color`` of :meth:`Tracker.update`, a registered RGB image): the full
searches re-rank their poses by colour (``inference.colour_check``: a new track starts on
the twin its first image shows), and every tracked pose (3 and 5) is compared with its
symmetry twins by colour before its final ICP; the leads are summed over the track's
frames (``inference.twin_evidence``) and move the track to a twin only when they add up
to ``colour_threshold``; the report of 6 keeps the twin colour chose instead of the one
nearest the previous estimate. Without colour nothing changes.
"""

from collections import deque
from dataclasses import replace
import math
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from cloudaae_ros.geometry.rotations import geodesic_angle, matrix_to_axis_angle
from cloudaae_ros.inference.class_colours import colour_image
from cloudaae_ros.inference.tracked_updates import frame_subset, TrackedUpdates
from cloudaae_ros.inference.tracks import (  # noqa: F401
    box_iou, carry_correction, DeferredSearch, mask_box, past_view, Track, TrackerConfig,
    TrackingResult)

_NO_MATCH = 1e9  # cost of a gated-out pair
SAME_POSE = np.radians(15.0)  # a searched pose this near the track's is the track's pose


class Tracker(TrackedUpdates):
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
        self._mask_frames = 0  # mask frames seen: the full-search schedule counts these
        self._deferred = None  # DeferredSearch of the last update (defer_research)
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

    def update(self, depth, K, segments, stamp, depth_scale=None, rng=None, color=None):
        """Estimate one frame of the stream.

        Args:
            depth: (H, W) uint16 (with ``depth_scale``) or float32 metres.
            K: (3, 3) float intrinsics, pixels.
            segments: list of (class_id, (H, W) bool mask): a mask frame (an empty list
                says no object is segmented); or None: a depth-only frame (no mask came):
                only the live tracks are updated, no track starts and none counts a miss.
            stamp: float seconds of the frame (e.g. its header stamp).
            depth_scale: metres per unit of integer depth.
            rng: numpy.random.Generator for resampling (default seeded with 0).
            color: (H, W, 3) uint8 RGB image registered to ``depth`` (same size and K), a
                ColourImage, or None: see the module docstring.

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
        masked = segments is not None
        segments = [] if segments is None else segments
        image = colour_image(color, K, np.shape(depth))
        prepared = self.estimator.prepare_frame(depth, K, segments, depth_scale, rng)
        t1 = time.perf_counter()
        self._expire(stamp)
        pairs = self.associate(prepared, stamp)
        estimates, rejected, search, t2 = self._estimate(prepared, pairs, stamp, masked, image)
        estimates = [replace(e, segment_index=prepared.index[e.segment_index])
                     for e in estimates]
        hit = {e.track_id for e in estimates}
        claimed = np.zeros(np.shape(depth), bool)
        for _class_id, mask in segments:
            claimed |= np.asarray(mask, bool)
        waiting = [tr for tr in self.tracks if tr.track_id not in hit]
        extra = self._depth_only(depth, K, depth_scale, waiting, claimed, stamp, rng, image)
        hit |= {e.track_id for e in extra}
        dropped = self._miss([tr for tr in self.tracks if tr.track_id not in hit], stamp,
                             masked)
        self._last_stamp = stamp
        self._mask_frames += int(masked)
        rejected = prepared.rejected + [(prepared.index[k], exc) for k, exc in rejected]
        t3 = time.perf_counter()
        return TrackingResult(
            sorted(estimates + extra, key=lambda e: e.segment_index),
            sorted(rejected, key=lambda r: r[0]), reset,
            {'prepare': t1 - t0, 'tracked': t2 - t1, 'search': t3 - t2, 'total': t3 - t0},
            search, len(prepared.segments) - search, len(waiting), len(extra),
            len(waiting) - len(extra) - dropped, dropped)

    def correct(self, depth, K, segments, stamp, depth_scale=None, rng=None, color=None):
        """Use a late mask: start or correct tracks as of its own (earlier) stamp.

        A mask that arrives after the tracks have been updated on later (depth-only)
        frames: its segments are matched with the tracks as they were at ``stamp`` (their
        recent poses), searched, and a matched track's correction (the decided pose
        against its pose then, in the object frame) is carried to its current pose; an
        unmatched segment starts a track as of ``stamp``. No miss is counted and the
        newest stamp stays as it was. A mask no later than the newest frame is a plain
        :meth:`update`; one more than ``max_mask_delay`` older is ignored.

        Args:
            depth, K, segments, stamp, depth_scale, rng, color: as :meth:`update`
                (``segments`` a list; the depth and colour images of the mask's own frame).

        Returns:
            TrackingResult with ``late`` True (for the record: its estimates are as of
            ``stamp``, not to be published after later frames).

        """
        stamp = float(stamp)
        if self._last_stamp is None or stamp >= self._last_stamp:
            return self.update(depth, K, list(segments), stamp, depth_scale, rng, color)
        t0 = time.perf_counter()
        if self._last_stamp - stamp > self.config.max_mask_delay:
            return TrackingResult([], [], False, {'total': 0.0}, 0, 0, late=True)
        image = colour_image(color, K, np.shape(depth))
        prepared = self.estimator.prepare_frame(depth, K, list(segments), depth_scale, rng)
        views = [(past_view(tr, stamp), tr) for tr in self.tracks]  # the tracks then
        views = [(v, tr) for v, tr in views if v is not None]
        live = {id(v): tr for v, tr in views}
        pairs = self.associate(prepared, stamp, [v for v, _tr in views])
        observed = [(c, o) for c, _s, o in prepared.segments]
        cheap = self._track_poses(observed, prepared.tensors, sorted(pairs), pairs, stamp,
                                  image) if pairs else {}
        found = self.estimator.estimate_segments(prepared.segments, prepared.tensors,
                                                 color=image)
        found = {e.segment_index: e for e in found.estimates}
        out = []
        for k in range(len(observed)):
            view = pairs.get(k)
            e = self._decide(view, cheap.get(k), found.get(k), True)
            if e is None:
                continue
            if view is None:
                centre, box = prepared.segments[k][2].mean(axis=0), mask_box(prepared.masks[k])
                track = self._new_track(e, stamp, centre, box)
            else:
                track = live[id(view)]
                R, t = self._twin(e, view.R)
                carry_correction(track, view, R, t)
                e = replace(e, R=R, t=t)
            out.append(replace(e, track_id=track.track_id,
                               segment_index=prepared.index[k]))
        return TrackingResult(out, prepared.rejected, False,
                              {'total': time.perf_counter() - t0}, len(observed), 0,
                              late=True)

    def take_deferred(self):
        """Return the scheduled full searches the last update left out, or None.

        With ``defer_research`` the scheduled searches of tracked objects (every
        ``research_period`` frames, and a pending challenger's) are not run inside
        :meth:`update`, so a frame costs the same whichever tracks are due: the last mask
        frame's due segments wait here (a newer frame's replace them) for
        :meth:`run_deferred`, e.g. on another thread, and :meth:`apply_deferred`.
        """
        job, self._deferred = self._deferred, None
        return job

    def run_deferred(self, job):
        """Run a DeferredSearch's full searches (the heavy part; no tracker state is used).

        Returns:
            list, one per searched segment, of PoseEstimate or None (rejected).

        """
        result = self.estimator.estimate_segments(job.segments, job.tensors, color=job.color)
        found = {e.segment_index: e for e in result.estimates}
        return [found.get(k) for k in range(len(job.segments))]

    def apply_deferred(self, job, found):
        """Decide each searched track as :meth:`update` would, as of the job's stamp.

        A search whose pose wins (see the module docstring) replaces the track's pose as
        of then; the correction is carried to the track's current pose. Tracks that are
        gone are skipped.

        Args:
            job: DeferredSearch.
            found: the list :meth:`run_deferred` returned.

        Returns:
            int, the tracks whose pose the searches replaced.

        """
        live = {tr.track_id: tr for tr in self.tracks}
        changed = 0
        for track_id, cheap, e in zip(job.track_ids, job.cheap, found):
            track = live.get(track_id)
            if track is None:
                continue
            track.since_search = 0
            decided = self._decide(track, cheap, e, True)
            if decided is e and e is not None:
                view = replace(track, R=np.asarray(cheap.R), t=np.asarray(cheap.t))
                carry_correction(track, view, *self._twin(e, cheap.R))
                changed += 1
        return changed

    def _expire(self, stamp):
        cfg = self.config
        self.tracks = [tr for tr in self.tracks if stamp - tr.stamp <= cfg.max_age]

    def associate(self, prepared, stamp, tracks=None):
        """Match the segments of a frame with the live tracks.

        Args:
            prepared: inference.estimator.PreparedFrame of the frame.
            stamp: float seconds of the frame.
            tracks: list of Track to match (default: the live tracks).

        Returns:
            dict position in ``prepared.segments`` -> Track, for the matched segments.

        """
        pairs = {}
        classes = {c for c, _s, _o in prepared.segments}
        live = self.tracks if tracks is None else tracks
        for c in classes:
            rows = [k for k, s in enumerate(prepared.segments) if s[0] == c]
            tracks = [tr for tr in live if tr.class_id == c]
            if not tracks:
                continue
            cost = np.full((len(rows), len(tracks)), _NO_MATCH)
            for a, k in enumerate(rows):
                centre = prepared.segments[k][2].mean(axis=0)  # (3,)
                box = mask_box(prepared.masks[k])
                for b, tr in enumerate(tracks):
                    _R, t_pred = tr.predict(stamp, self.config.velocity)
                    dist = np.linalg.norm(centre - (tr.centre + t_pred - tr.t))
                    if dist <= self.config.gate_distance:
                        overlap = box_iou(box, tr.box) if len(rows) > 1 else 1.0
                        cost[a, b] = dist / self.config.gate_distance + (1.0 - overlap)
            ra, rb = linear_sum_assignment(cost)
            pairs.update({rows[a]: tracks[b] for a, b in zip(ra, rb)
                          if cost[a, b] < _NO_MATCH})
        return pairs

    def _estimate(self, prepared, pairs, stamp, masked=True, image=None):
        """Cheap path for matched tracks, full search for the rest; update the tracks."""
        est = self.estimator
        observed = [(c, o) for c, _s, o in prepared.segments]
        cheap = {}
        due = {k for k, tr in pairs.items() if masked and self._due(tr)}
        rows = sorted(pairs)
        if rows:
            cheap = self._track_poses(observed, prepared.tensors, rows, pairs, stamp, image)
        t_cheap = time.perf_counter()
        defer = self.config.defer_research
        search = [k for k in range(len(observed)) if k not in pairs or (k in due and not defer)
                  or not self._holds(pairs[k], cheap.get(k))]
        if defer and any(k not in search for k in due):
            rows = [k for k in sorted(due) if k not in search]
            self._deferred = DeferredSearch([prepared.segments[k] for k in rows],
                                            frame_subset(prepared.tensors, rows),
                                            [pairs[k].track_id for k in rows],
                                            [cheap[k] for k in rows], stamp, image)
        found, rejected = {}, {}
        for rows, wide in (([k for k in search if k not in pairs], self._birth),
                           ([k for k in search if k in pairs], None)):
            if not rows:
                continue
            result = est.estimate_segments([prepared.segments[k] for k in rows],
                                           frame_subset(prepared.tensors, rows), wide, image)
            found.update({rows[e.segment_index]: replace(e, segment_index=rows[e.segment_index])
                          for e in result.estimates})
            rejected.update({rows[k]: exc for k, exc in result.rejected})
        out = []
        for k in range(len(observed)):
            e = self._decide(pairs.get(k), cheap.get(k), found.get(k), k in search)
            if e is None:
                continue
            out.append(self._commit(k, e, pairs.get(k), prepared, stamp, k in search))
            rejected.pop(k, None)
        return out, sorted(rejected.items()), len(search), t_cheap

    def _due(self, track):
        period = self.config.research_period
        if track.votes:
            return True  # a challenger is pending: decide on the next frames
        return period > 0 and (self._mask_frames + track.track_id) % period == 0  # staggered

    def _holds(self, track, estimate):
        if estimate is None:
            return False
        cfg = self.config
        floor = cfg.min_score
        if track.scores:
            floor = max(floor, float(np.median(track.scores)) - cfg.score_drop)
        return estimate.score >= floor

    def _decide(self, track, cheap, found, searched):
        """Pick the frame's estimate of one segment (None: not answered)."""
        if track is None:
            return found
        if not searched or found is None:
            return cheap
        if cheap is None:
            return found
        if not self._holds(track, cheap):  # failed: the search's, if clearly better
            track.votes = 0
            return found if found.score > cheap.score + self.config.twin_margin else cheap
        if found.score <= cheap.score + self.config.twin_margin or \
                geodesic_angle(self._twin(found, cheap.R)[0], cheap.R) < SAME_POSE:
            track.votes = 0
            return cheap  # alike (twins, or the same pose): keep the track's
        track.votes += 1
        if track.votes >= self.config.switch_votes or \
                found.score > cheap.score + self.config.switch_margin:
            track.votes = 0
            return found  # it won on enough searches, or by far
        return cheap

    def _twin(self, estimate, R_ref):
        """The estimate's symmetry twin nearest ``R_ref`` (the estimate if colour chose it)."""
        twins = self.estimator.twins(estimate.class_id)
        return (estimate.R, estimate.t) if twins.trivial or estimate.colour == 'colour' else \
            twins.nearest(estimate.R, estimate.t, R_ref)

    def _commit(self, k, estimate, track, prepared, stamp, searched):
        """Update (or create) the track of segment ``k``; return the reported estimate."""
        cfg = self.config
        centre = prepared.segments[k][2].mean(axis=0)
        box = mask_box(prepared.masks[k])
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
        track.poses.append((stamp, np.array(track.R), np.array(track.t)))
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

    def _miss(self, missed, stamp, masked):
        """Count the misses of tracks without a pose this frame; return how many dropped."""
        cfg = self.config
        for tr in missed:
            tr.misses += int(masked)  # a depth-only frame says nothing of the masks
            if not cfg.depth_only:
                tr.velocity = None  # (a coasting track keeps predicting with its velocity)
        before = len(self.tracks)
        self.tracks = [tr for tr in self.tracks
                       if tr.misses <= (cfg.max_misses if tr.confirmed else 0) and
                       (not cfg.depth_only or stamp - tr.stamp <= cfg.max_unmasked)]
        return before - len(self.tracks)
