# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""/diagnostics for the nodes: status and array messages, and the pose estimator's counters.

:class:`PipelineStats` keeps the pose estimator's counters and latencies (thread-safe: the
subscription callbacks and the worker thread both write) and turns them into one
DiagnosticStatus, WARN when bad input arrived since the last report.
"""

from collections import Counter
import math
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue


#: counters of the tracker's depth-only updates, late masks, mask waits and deferred searches
#: (:meth:`PipelineStats.add_tracking`), each a /diagnostics value
TRACKING_COUNTERS = (
    'depth_only_frames', 'depth_only_frame_updates', 'depth_only_updates',
    'depth_only_verified', 'coasts',
    'tracks_dropped', 'late_masks_used', 'late_masks_ignored', 'mask_waits',
    'mask_wait_hits', 'deferred_searches', 'deferred_segments', 'deferred_switched',
    'deferred_dropped', 'deferred_failed')
#: counters of the colour input (:meth:`PipelineStats.add_colour`), each a /diagnostics
#: value: frames (and late masks) estimated with / without a colour image matched by stamp,
#: colour images refused (also ``bad_color_<problem>``), and the estimates by what colour
#: decided (``PoseEstimate.colour``: 'colour' replaced the depth choice, 'kept', 'flat',
#: 'few_points', 'single')
COLOR_COUNTERS = ('color_frames_used', 'color_frames_without', 'color_images_refused',
                  'color_replaced', 'color_kept', 'color_flat', 'color_few_points',
                  'color_single', 'color_separable', 'color_waits', 'color_wait_hits')
#: ``PoseEstimate.colour`` -> its counter of :data:`COLOR_COUNTERS`
COLOR_DECISIONS = {'colour': 'color_replaced', 'kept': 'color_kept', 'flat': 'color_flat',
                   'few_points': 'color_few_points', 'single': 'color_single',
                   'separable': 'color_separable'}


class PipelineStats:
    """Counters and latencies of the pose estimator for /diagnostics (thread-safe).

    Attributes:
        lock: threading.Lock guarding every field.
        received: Counter of messages by topic.
        counts: Counter of frames_received, frames_processed, frames_dropped, segments,
            estimates.
        bad: Counter of bad inputs by kind.
        rejected: Counter of rejected segments by reason.
        latency_last: dict stage -> seconds of the latest frame.
        latency_mean: dict stage -> seconds, exponential moving average (0.9 old).
        last_bad: str 'kind: text' of the latest bad input.
        tracking: dict of the estimation mode's counters (see :meth:`add_estimation`):
            tracked_segments, searched_segments, cheap_segments, tracker_resets, tracks,
            tracks_max, tracked_seconds, search_seconds; and those of :meth:`add_tracking`
            (:data:`TRACKING_COUNTERS`, the gauge coasting).
        tracking_mode: str, 'on' or 'off (<why>)'.
        colour: Counter of :data:`COLOR_COUNTERS`.

    """

    def __init__(self):
        """Start every counter at zero."""
        self.lock = threading.Lock()
        self.received = Counter()
        self.counts = Counter()
        self.bad = Counter()
        self.rejected = Counter()
        self.latency_last = {}
        self.latency_mean = {}
        self.reported_bad = 0  # bad inputs counted in the last status
        self.last_bad = ''
        self.tracking = Counter()
        self.tracking_mode = 'off'
        self.colour = Counter()

    def add_estimation(self, searched, tracked=0, cheap=0, search_seconds=0.0,
                       tracked_seconds=0.0, tracks=None, reset=False):
        """Record one frame's estimation work (thread-safe).

        Args:
            searched: segments that took the full search (every estimated segment when
                frame by frame).
            tracked: segments answered by the tracker's cheap path alone.
            cheap: segments that took the cheap path (matched to a track; some were then
                searched as well).
            search_seconds: seconds spent in the full search (frame by frame: estimation
                after back-projection).
            tracked_seconds: seconds spent on the cheap path (association included).
            tracks: live track count after the frame, or None without tracking.
            reset: the tracker reset its tracks on this frame.

        """
        with self.lock:
            t = self.tracking
            t['searched_segments'] += int(searched)
            t['tracked_segments'] += int(tracked)
            t['cheap_segments'] += int(cheap)
            t['search_seconds'] += float(search_seconds)
            t['tracked_seconds'] += float(tracked_seconds)
            t['tracker_resets'] += int(bool(reset))
            if tracks is not None:
                t['tracks'] = int(tracks)
                t['tracks_max'] = max(t['tracks_max'], int(tracks))

    def add_tracking(self, counts, coasting=None):
        """Add to the tracking counters (thread-safe).

        Args:
            counts: dict name -> number: :data:`TRACKING_COUNTERS` (``depth_only_updates``
                counts the tracks updated without a segment on any frame,
                ``depth_only_frame_updates`` those on frames without a mask), and the
                seconds ``depth_only_seconds`` (the updates of the frames without a mask),
                ``late_seconds`` and ``deferred_seconds``.
            coasting: live tracks not reported on the latest frame (a gauge), or None.

        """
        with self.lock:
            self.tracking.update(counts)
            if coasting is not None:
                self.tracking['coasting'] = int(coasting)

    def add_colour(self, used, estimates=(), refused=False):
        """Count one estimated frame's colour input and decisions (thread-safe).

        Args:
            used: bool, the frame was estimated with a colour image; None: colour is off
                (``use_color`` false), only ``refused`` counts.
            estimates: iterable of PoseEstimate; each non-empty ``colour`` counts under
                :data:`COLOR_DECISIONS` (an unknown one is not counted).
            refused: bool, the frame's colour image was refused (bad encoding, size, ...).

        """
        with self.lock:
            c = self.colour
            if used is not None:
                c['color_frames_used' if used else 'color_frames_without'] += 1
            c['color_images_refused'] += int(bool(refused))
            for e in estimates:
                key = COLOR_DECISIONS.get(getattr(e, 'colour', ''))
                if key is not None:
                    c[key] += 1

    def add_colour_wait(self, hit):
        """Count one wait for a frame's colour image; ``hit``: it came in time."""
        with self.lock:
            self.colour['color_waits'] += 1
            self.colour['color_wait_hits'] += int(bool(hit))

    def add_latency(self, timings):
        """Record one frame's stage timings (dict stage -> seconds)."""
        with self.lock:
            for key, value in timings.items():
                self.latency_last[key] = value
                old = self.latency_mean.get(key)
                self.latency_mean[key] = value if old is None else 0.9 * old + 0.1 * value

    def _values(self, sync):
        """Return the counters as a dict key -> value (call under the lock)."""
        values = {key: self.counts[key] for key in (
            'frames_received', 'frames_processed', 'frames_dropped', 'segments', 'estimates')}
        values.update({f'messages_{k}': v for k, v in sorted(self.received.items())})
        values.update({f'sync_dropped_{k}': v for k, v in sync.dropped.items()})
        values.update({f'rejected_{k}': v for k, v in sorted(self.rejected.items())})
        values.update({f'bad_{k}': v for k, v in sorted(self.bad.items())})
        for key in self.latency_last:
            values[f'latency_{key}_ms'] = 1000.0 * self.latency_last[key]
            values[f'latency_{key}_mean_ms'] = 1000.0 * self.latency_mean[key]
        values['sync_pending'] = sum(sync.pending().values())
        t = self.tracking
        values['tracking'] = self.tracking_mode
        for key in ('tracks', 'tracks_max', 'tracker_resets', 'tracked_segments',
                    'searched_segments', 'cheap_segments'):
            values[key] = t[key]
        # per object: the cheap path per segment that took it, the search per searched one
        values['tracked_object_ms'] = 1000.0 * t['tracked_seconds'] / t['cheap_segments'] \
            if t['cheap_segments'] else float('nan')
        values['search_object_ms'] = 1000.0 * t['search_seconds'] / t['searched_segments'] \
            if t['searched_segments'] else float('nan')
        values['tracked_total_ms'] = 1000.0 * t['tracked_seconds']
        values['search_total_ms'] = 1000.0 * t['search_seconds']
        values['coasting'] = t['coasting']
        values.update({key: t[key] for key in TRACKING_COUNTERS})
        # per track on a depth-only frame (the whole update over its tracks)
        values['depth_only_object_ms'] = 1000.0 * t['depth_only_seconds'] / \
            t['depth_only_frame_updates'] if t['depth_only_frame_updates'] else float('nan')
        values['depth_only_total_ms'] = 1000.0 * t['depth_only_seconds']
        values['late_total_ms'] = 1000.0 * t['late_seconds']
        values['deferred_object_ms'] = 1000.0 * t['deferred_seconds'] / \
            t['deferred_segments'] if t['deferred_segments'] else float('nan')
        values['deferred_total_ms'] = 1000.0 * t['deferred_seconds']
        values.update({key: self.colour[key] for key in COLOR_COUNTERS})
        return values

    def status(self, name, sync, extra, device):
        """Return the pipeline's DiagnosticStatus and mark its bad inputs as reported.

        Args:
            name: str, status name (e.g. 'pose_estimator: pipeline').
            sync: the node's StampSynchronizer (dropped and pending messages).
            extra: dict key -> value added to the counters (e.g. input_qos_<topic>).
            device: str, the inference device (value 'device' and the hardware id).

        Returns:
            diagnostic_msgs/DiagnosticStatus: WARN with the number of bad inputs since the
            last status, else OK ('waiting for ...' before the first frame, 'running').

        """
        with self.lock:
            values = self._values(sync)
            values.update(extra)
            if self.last_bad:
                values['last_bad_input'] = self.last_bad
            total_bad = sum(self.bad.values())
            new_bad, self.reported_bad = total_bad - self.reported_bad, total_bad
        if new_bad:
            level, message = DiagnosticStatus.WARN, f'{new_bad} bad input frame(s) since the ' \
                'last report'
        elif not values['frames_processed']:
            level, message = DiagnosticStatus.OK, 'waiting for depth, camera_info and mask'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        values['device'] = device
        return diagnostic_status(name, values, level, message, hardware_id=device)


def _value_text(value):
    if isinstance(value, float):
        return f'{value:.6g}' if math.isfinite(value) else str(value)
    return str(value)


def diagnostic_status(name, values, level=DiagnosticStatus.OK, message='',
                      hardware_id='cloudaae_ros'):
    """Build a diagnostic_msgs/DiagnosticStatus.

    Args:
        name: str, status name (e.g. 'pose_estimator: pipeline').
        values: mapping key -> value (numbers are formatted with 6 significant digits).
        level: DiagnosticStatus.OK, WARN, ERROR or STALE.
        message: str summary.
        hardware_id: str.

    Returns:
        diagnostic_msgs/DiagnosticStatus.

    """
    status = DiagnosticStatus()
    status.level = bytes([int.from_bytes(level, 'little')]) if isinstance(level, bytes) \
        else bytes([int(level)])
    status.name = str(name)
    status.message = str(message)
    status.hardware_id = str(hardware_id)
    status.values = [KeyValue(key=str(k), value=_value_text(v)) for k, v in values.items()]
    return status


def diagnostic_array(stamp, statuses):
    """Build a diagnostic_msgs/DiagnosticArray.

    Args:
        stamp: builtin_interfaces/Time of the report.
        statuses: list of DiagnosticStatus.

    Returns:
        diagnostic_msgs/DiagnosticArray.

    """
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg
