# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose estimator node's estimation mode: through the tracker, or frame by frame.

:class:`FrameTracking` holds the node's :class:`~cloudaae_ros.inference.tracker.Tracker`
(or none), rebuilds it when the estimator or the tracking parameters change (ids continue,
never reused), estimates one frame either way (a mask frame, or a depth-only one through
the tracks), uses a late mask (:meth:`FrameTracking.correct`), runs the deferred searches
beside the frames (:mod:`cloudaae_ros.ros.deferred_searches`), records the work in the
node's PipelineStats and logs why tracking is off (once) and why tracks reset (one line
each). The tracker is used under :attr:`FrameTracking.lock`: the worker's frames and the
deferred searches' decisions never interleave.
"""

import threading

from cloudaae_ros.inference.tracker import Tracker
from cloudaae_ros.ros.deferred_searches import DeferredSearches


class FrameTracking:
    """The tracker of the pose estimator node, or frame-by-frame estimation.

    Attributes:
        tracker: Tracker, or None (frame by frame).
        why_off: str, why tracking is off (None while it is on).
        lock: threading.Lock held while the tracker changes.

    """

    def __init__(self, logger, stats):
        """Start frame by frame; ``logger`` gets the log lines, ``stats`` the counters."""
        self._logger = logger
        self._stats = stats
        self.tracker = None
        self.why_off = None
        self.lock = threading.Lock()
        self._stamp = None  # seconds, stamp of the tracker's last frame
        self._frame_id = None  # header.frame_id of the tracker's last frame
        self._next_id = 1  # first id of the next tracker (ids continue across rebuilds)
        self.deferred = DeferredSearches(
            self.lock, lambda: self.tracker, stats.add_tracking,
            lambda text: logger.warning(text, throttle_duration_sec=5.0))

    def answers_without_mask(self, stamp_ns, frame_id):
        """Whether a depth frame stamped ``stamp_ns`` (int ns) can be answered without mask.

        True with depth-only tracking when a live track would still be updated at it: its
        last verified pose at most ``max_age`` before it, and no reset (the stamp neither
        goes back nor leaves a gap of more than ``reset_gap``, and ``frame_id``, the depth
        image's ``header.frame_id``, is the tracks' own). A frame the tracks cannot answer
        (none yet, or a gap or another camera frame that expires or resets them all) waits
        for its mask.
        """
        tracker = self.tracker
        if tracker is None or not tracker.config.depth_only:
            return False
        config, stamp, last = tracker.config, stamp_ns * 1e-9, self._stamp
        if last is not None and not 0 <= stamp - last <= config.reset_gap:
            return False
        if self._frame_id is not None and frame_id != self._frame_id:
            return False
        return any(0 <= stamp - tr.stamp <= config.max_age for tr in list(tracker.tracks))

    def rebuild(self, estimator, params):
        """(Re)build the tracker for ``params`` and ``estimator``, or none (frame by frame).

        Tracking needs refinement 'hypotheses' (and an estimator with its steps); otherwise
        frames are estimated one by one and the reason is logged once. A rebuilt tracker
        starts without tracks, and its ids continue after the old one's (never reused).

        Args:
            estimator: the node's estimator, or None (the node was cleaned up).
            params: PoseEstimatorParams.

        """
        self.deferred.idle()
        with self.lock:
            old, self.tracker, self._stamp, self._frame_id = self.tracker, None, None, None
        if old is not None:
            self._next_id = old.next_id
        refinement = getattr(getattr(estimator, 'config', None), 'refinement', None)
        if not params.tracking:
            why = 'tracking false'
        elif refinement != 'hypotheses':
            why = f'refinement {refinement}; tracking applies only with refinement hypotheses'
        elif not all(hasattr(estimator, a) for a in ('prepare_frame', 'search')):
            why = f'{type(estimator).__name__} has no tracking steps'
        else:
            why = None
            self.tracker = Tracker(estimator, params.tracker_config(), first_id=self._next_id)
        if why is not None and why != self.why_off and params.tracking:
            self._logger.info(f'tracking off, every frame estimated on its own: {why}')
        elif old is not None and self.tracker is not None:
            self._logger.info('tracks reset: tracking or estimator parameters changed')
        self.why_off = why
        self._stats.tracking_mode = 'on' if why is None else f'off ({why})'

    def release(self):
        """Drop the tracker (the estimator is being freed); the next ids are kept."""
        self.deferred.stop()
        if self.tracker is not None:
            self._next_id = self.tracker.next_id
        self.tracker, self._stamp, self._frame_id = None, None, None

    def estimate(self, estimator, depth, scale, K, segments, stamp, color=None,
                 frame_id=''):
        """Estimate one frame: through the tracker when tracking, else frame by frame.

        Tracks are poses in one camera's frame: a frame of another ``frame_id`` than the
        last one resets them (logged, and counted as a reset).

        Args:
            estimator: the node's estimator.
            depth: (H, W) uint16 (times ``scale`` metres) or float32 metres.
            scale: metres per unit, or None.
            K: (3, 3) float intrinsics, pixels.
            segments: list of (class_id, (H, W) bool mask), or None: a depth-only frame
                (answered from the tracks; None is returned without a tracker).
            stamp: builtin_interfaces/Time of the depth image.
            color: (H, W, 3) uint8 RGB image registered to ``depth``, or None (depth only;
                not passed to the estimator then).
            frame_id: str, the depth image's ``header.frame_id``.

        Returns:
            TrackingResult (estimates with track ids) or the estimator's FrameResult, or
            None.

        """
        tracker = self.tracker
        colour = {} if color is None else {'color': color}
        if tracker is None:
            if segments is None:
                return None
            result = estimator.estimate_frame(depth, K, segments, depth_scale=scale, **colour)
            t = result.timings
            self._stats.add_estimation(len(result.estimates), search_seconds=t.get(
                'total', 0.0) - t.get('backprojection', 0.0))
            return result
        seconds = stamp.sec + 1e-9 * stamp.nanosec
        switched = self._frame_id is not None and frame_id != self._frame_id
        with self.lock:
            if switched:
                tracker.reset()
            known = {tr.track_id for tr in tracker.tracks}
            result = tracker.update(depth, K, segments, seconds, depth_scale=scale, **colour)
            job = tracker.take_deferred() if tracker.config.defer_research else None
            tracks = len(tracker.tracks)
        if job is not None:
            self.deferred.offer(tracker, job)
        if switched:
            self._logger.info(f'tracks reset: frame_id changed from {self._frame_id!r} to '
                              f'{frame_id!r}')
        elif result.reset:
            self._log_reset(seconds)
        self._stamp, self._frame_id = seconds, frame_id
        cheap = sum(e.track_id in known for e in result.estimates
                    if e.segment_index >= 0)  # matched old tracks (not the depth-only ones)
        masked = segments is not None
        self._stats.add_estimation(
            result.searched, result.tracked, cheap,
            result.timings['search'] if masked else 0.0,
            result.timings['tracked'] if masked else 0.0, tracks, result.reset or switched)
        self._stats.add_tracking(_counts(result, masked), coasting=result.coasting)
        return result

    def correct(self, depth, scale, K, segments, stamp, color=None, frame_id=''):
        """Use a late mask (its depth frame was answered without it), as of its stamp.

        While its depth frame is still the newest the tracker has seen (the newest answer
        published, possibly with nothing), the mask is a plain masked frame and its result
        is published again under that stamp; after a newer frame it only corrects the
        tracks (published stamps never go back).

        Args:
            depth, scale, K, segments, color: as :meth:`estimate` (``segments`` a list).
            stamp: builtin_interfaces/Time of the mask's depth image.
            frame_id: str, its ``header.frame_id``; a late mask of another camera frame
                than the tracks' (they were reset since) is ignored.

        Returns:
            TrackingResult: ``late`` True (not to be published), or False when no newer
            frame came meanwhile (a plain mask frame, to publish); None without a tracker
            (the mask is ignored).

        """
        tracker = self.tracker
        if tracker is None:
            self._stats.add_tracking({'late_masks_ignored': 1})
            return None
        seconds = stamp.sec + 1e-9 * stamp.nanosec
        last = self._stamp
        if last is None or seconds >= last:
            return self.estimate(tracker.estimator, depth, scale, K, segments, stamp, color,
                                 frame_id)
        if frame_id != self._frame_id:  # a mask of the camera before the tracks' own
            self._stats.add_tracking({'late_masks_ignored': 1})
            return None
        with self.lock:
            result = tracker.correct(depth, K, segments, seconds, depth_scale=scale,
                                     **({} if color is None else {'color': color}))
            tracks = len(tracker.tracks)
        used = last - seconds <= tracker.config.max_mask_delay
        self._stats.add_tracking({'late_masks_used' if used else 'late_masks_ignored': 1,
                                  'late_seconds': result.timings.get('total', 0.0)})
        self._stats.add_estimation(result.searched, tracks=tracks)
        return result

    def _log_reset(self, stamp):
        """Log why the tracker reset its tracks at ``stamp`` seconds (one line per reset)."""
        last = self._stamp
        if last is None:
            return
        if stamp < last:
            why = f'stamp went back {last - stamp:.1f} s (bag looped?)'
        else:
            why = f'gap of {stamp - last:.1f} s (tracking_reset_gap ' \
                f'{self.tracker.config.reset_gap:g} s)'
        self._logger.info(f'tracks reset: {why}')


def _counts(result, masked):
    """The tracking counters of one frame's TrackingResult (see PipelineStats.add_tracking)."""
    counts = {'depth_only_updates': result.depth_only,
              'depth_only_verified': result.depth_only_verified,
              'coasts': result.coasting, 'tracks_dropped': result.dropped}
    if not masked:
        counts.update(depth_only_frames=1, depth_only_frame_updates=result.depth_only,
                      depth_only_seconds=result.timings.get('total', 0.0))
    return counts
