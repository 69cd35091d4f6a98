# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""One frame of the pose estimator node (a mixin of PoseEstimatorNode), on the worker thread.

:meth:`FrameProcessing.process` estimates and publishes a frame: a masked one (the label
image's segments, through the tracker or frame by frame), or a depth-only one (no mask:
the tracks are updated from the depth image, only their verified poses are published).
:meth:`FrameProcessing.correct` uses a late mask: the tracks are started or corrected as
of its stamp and nothing is published (its poses are older than those published since),
unless no newer frame was answered meanwhile (then it is a plain masked frame, published
again under its stamp). Either takes the colour image of its stamp when one came
(:meth:`FrameInputs.frame_color`): the estimator, the tracker and the overlay use it. The
mixin uses the node's attributes (params, _applied, estimator, stats, _tracking,
_label_ids) and methods (parse, frame_color, publish, _apply_params, _bad, _throttled).
"""

from collections import Counter
import dataclasses
import time

from cloudaae_ros.data.object_models import model_diameter
from cloudaae_ros.inference.box_segments import boxes_to_segments
from cloudaae_ros.inference.segmentation import any_depth_in_range, labels_to_segments


class FrameProcessing:
    """Estimate, publish and count one frame, or use a late mask."""

    def _no_valid_depth(self, depth, scale, params):
        """Return True (after counting 'depth_no_valid') if no depth pixel is in range.

        The range is compared in the image's own units (no metre copy of the image).
        """
        if any_depth_in_range(depth, scale, params.depth_min, params.depth_max):
            return False
        self._bad('depth_no_valid', f'no depth pixel in [{params.depth_min}, '
                  f'{params.depth_max}] m (all zero, NaN, infinite or out of range)')
        return True

    def _diameter(self, class_id):
        """Return a class's model diameter, metres (cached while its model points stay)."""
        cache = self.__dict__.setdefault('_diameters', {})
        points = self.estimator.model_points(class_id)
        hit = cache.get(class_id)
        if hit is None or hit[0] is not points:
            hit = cache[class_id] = (points, model_diameter(points))
        return hit[1]

    def _segments(self, depth, scale, labels, params, K=None):
        """Return (segments, skipped) of a decoded frame (see labels_to_segments).

        ``labels`` None (a depth-only frame) gives segments None; a list (boxes, with
        ``segmentation_input`` 'boxes') is cut by :func:`boxes_to_segments` with K (3, 3).
        """
        if self._no_valid_depth(depth, scale, params):
            return ([] if labels is not None else None), Counter()
        if labels is None:
            return None, Counter()
        if isinstance(labels, list):
            segments, skipped = boxes_to_segments(
                depth, K, labels, self.estimator.class_table.names, diameter=self._diameter,
                label_ids=self._label_ids, depth_scale=scale,
                max_segments=params.max_segments)
        else:
            segments, skipped = labels_to_segments(
                labels, len(self.estimator.class_table), self._label_ids,
                params.split_instances, params.min_segment_points, params.max_segments)
        if skipped['too_many_segments']:
            self._throttled('too_many_segments').warning(
                f'{skipped["too_many_segments"]} segment(s) beyond max_segments = '
                f'{params.max_segments} rejected (too_many_segments)',
                throttle_duration_sec=5.0)
        return segments, skipped

    def _frame_segments(self, depth_msg, info_msg, mask_msg):
        """Return (params, depth, scale, K, segments, skipped, color) of a frame, or None.

        None: the frame is refused. ``color`` is the (H, W, 3) uint8 RGB image of its stamp,
        or None (none came, or refused: the frame goes on with depth alone).
        """
        params = self.params
        if params is None:
            return None
        if params is not self._applied:
            self._apply_params(params)
        parsed = self.parse(depth_msg, info_msg, mask_msg)
        if parsed is None:
            return None
        depth, scale, K, labels = parsed
        color, refused = self.frame_color(depth_msg, depth.shape)
        if params.use_color:
            self.stats.add_colour(color is not None, refused=refused)
        return (params, depth, scale, K, *self._segments(depth, scale, labels, params, K),
                color)

    def process(self, depth_msg, info_msg, mask_msg=None):
        """Estimate and publish the poses of one matched frame (worker thread).

        Args:
            depth_msg: sensor_msgs/Image, depth.
            info_msg: sensor_msgs/CameraInfo.
            mask_msg: sensor_msgs/Image, labels; or None: a depth-only frame, answered from
                the tracks (refused, None, without a tracker).

        Returns:
            the estimator's FrameResult (or the tracker's TrackingResult) without the
            estimates below ``min_score``, or None when the frame was refused (or the node
            is not configured).

        """
        t0 = time.perf_counter()
        frame = self._frame_segments(depth_msg, info_msg, mask_msg)
        if frame is None:
            return None
        params, depth, scale, K, segments, skipped, color = frame
        t1 = time.perf_counter()
        result = self._tracking.estimate(self.estimator, depth, scale, K, segments,
                                         depth_msg.header.stamp, color,
                                         depth_msg.header.frame_id)
        if result is None:
            return None  # a depth-only frame, and tracking went off meanwhile
        return self._publish_result(depth_msg.header, result, params,
                                    (depth, scale, K, color), segments, skipped, (t0, t1))

    def correct(self, depth_msg, info_msg, mask_msg):
        """Use a late mask: start or correct the tracks as of its stamp (worker thread).

        Nothing is published, unless no newer frame was answered since (the mask is then
        a plain masked frame, see :meth:`FrameTracking.correct`).

        Args:
            depth_msg, info_msg, mask_msg: the mask's frame (its depth image and
                camera_info were kept since they were answered without it; its colour
                image is looked up by its stamp).

        Returns:
            TrackingResult (``late`` True: not published), or None (refused, or no tracker).

        """
        t0 = time.perf_counter()
        frame = self._frame_segments(depth_msg, info_msg, mask_msg)
        if frame is None:
            return None
        params, depth, scale, K, segments, skipped, color = frame
        t1 = time.perf_counter()
        result = self._tracking.correct(depth, scale, K, segments, depth_msg.header.stamp,
                                        color, depth_msg.header.frame_id)
        if result is None or not result.late:
            return result if result is None else self._publish_result(
                depth_msg.header, result, params, (depth, scale, K, color), segments,
                skipped, (t0, t1))
        self.stats.add_colour(None, result.estimates)
        with self.stats.lock:
            for _, exc in result.rejected:
                self.stats.rejected[getattr(exc, 'reason', 'rejected')] += 1
        self._warn_search_errors(result.rejected)
        self.stats.add_latency({'late_mask': time.perf_counter() - t0})
        return result

    def _warn_search_errors(self, rejected):
        """Log (rate-limited) the segments lost to a failure that is not theirs."""
        for i, exc in rejected:
            if getattr(exc, 'reason', None) == 'search_error':
                self._throttled('search_error').warning(
                    f'segment {i}: {exc} (torch, device or memory; counted as '
                    'rejected_search_error)', throttle_duration_sec=5.0)

    def _publish_result(self, header, result, params, image, segments, skipped, clock):
        """Drop the low scores, publish the frame and count it; return the kept result."""
        t0, t1 = clock
        kept = [e for e in result.estimates if not e.score < params.min_score]
        skipped['low_score'] += len(result.estimates) - len(kept)
        self.stats.add_colour(None, result.estimates)
        result = dataclasses.replace(result, estimates=kept)
        t2 = time.perf_counter()
        self.publish(header, result, params.publish_markers,
                     image if params.publish_overlay else None,
                     params.tf_prefix if params.publish_tf else None)
        t3 = time.perf_counter()
        with self.stats.lock:
            self.stats.counts['frames_processed'] += 1
            self.stats.counts['segments'] += len(segments or ())
            self.stats.counts['estimates'] += len(kept)
            for reason, n in skipped.items():
                self.stats.rejected[reason] += n
            for _, exc in result.rejected:
                self.stats.rejected[getattr(exc, 'reason', 'rejected')] += 1
        self._warn_search_errors(result.rejected)
        timings = {'parse': t1 - t0, **result.timings, 'estimate': t2 - t1,
                   'publish': t3 - t2, 'frame': t3 - t0}
        if segments is None:
            timings['depth_only_frame'] = t3 - t0
        self.stats.add_latency(timings)
        return result
