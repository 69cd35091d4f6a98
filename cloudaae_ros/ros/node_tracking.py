# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose estimator node's estimation mode: through the tracker, or frame by frame.

:class:`FrameTracking` holds the node's :class:`~cloudaae_ros.inference.tracker.Tracker`
(or none), rebuilds it when the estimator or the tracking parameters change (ids continue,
never reused), estimates one frame either way, records the work in the node's
PipelineStats and logs why tracking is off (once) and why tracks reset (one line each).
"""

from cloudaae_ros.inference.tracker import Tracker


class FrameTracking:
    """The tracker of the pose estimator node, or frame-by-frame estimation.

    Attributes:
        tracker: Tracker, or None (frame by frame).
        why_off: str, why tracking is off (None while it is on).

    """

    def __init__(self, logger, stats):
        """Start frame by frame; ``logger`` gets the log lines, ``stats`` the counters."""
        self._logger = logger
        self._stats = stats
        self.tracker = None
        self.why_off = None
        self._stamp = None  # seconds, stamp of the tracker's last frame
        self._next_id = 1  # first id of the next tracker (ids continue across rebuilds)

    def rebuild(self, estimator, params):
        """(Re)build the tracker for ``params`` and ``estimator``, or none (frame by frame).

        Tracking needs refinement 'hypotheses' (and an estimator with its steps); otherwise
        frames are estimated one by one and the reason is logged once. A rebuilt tracker
        starts without tracks, and its ids continue after the old one's (never reused).

        Args:
            estimator: the node's estimator, or None (the node was cleaned up).
            params: PoseEstimatorParams.

        """
        old, self.tracker, self._stamp = self.tracker, None, None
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
        if self.tracker is not None:
            self._next_id = self.tracker.next_id
        self.tracker, self._stamp = None, None

    def estimate(self, estimator, depth, scale, K, segments, stamp):
        """Estimate one frame: through the tracker when tracking, else frame by frame.

        Args:
            estimator: the node's estimator.
            depth: (H, W) uint16 (times ``scale`` metres) or float32 metres.
            scale: metres per unit, or None.
            K: (3, 3) float intrinsics, pixels.
            segments: list of (class_id, (H, W) bool mask).
            stamp: builtin_interfaces/Time of the depth image.

        Returns:
            TrackingResult (estimates with track ids) or the estimator's FrameResult.

        """
        tracker = self.tracker
        if tracker is None:
            result = estimator.estimate_frame(depth, K, segments, depth_scale=scale)
            t = result.timings
            self._stats.add_estimation(len(result.estimates), search_seconds=t.get(
                'total', 0.0) - t.get('backprojection', 0.0))
            return result
        seconds = stamp.sec + 1e-9 * stamp.nanosec
        known = {tr.track_id for tr in tracker.tracks}
        result = tracker.update(depth, K, segments, seconds, depth_scale=scale)
        if result.reset:
            self._log_reset(seconds)
        self._stamp = seconds
        cheap = sum(e.track_id in known for e in result.estimates)  # matched old tracks
        self._stats.add_estimation(
            result.searched, result.tracked, cheap, result.timings['search'],
            result.timings['tracked'], len(tracker.tracks), result.reset)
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
