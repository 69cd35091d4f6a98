# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Input side of the pose estimator node (a mixin of PoseEstimatorNode).

Subscriptions that follow their publishers' reliability (``input_qos``), the callbacks that
check each message (:mod:`cloudaae_ros.ros.input_checks`) and match it
(:class:`~cloudaae_ros.ros.depth_frames.FrameMatcher`: a masked frame, a depth-only frame
while tracks exist, or a late mask), the worker's two single slots (the newest frame, held
at most ``tracking_mask_wait`` for a mask that usually comes; the newest late mask), the
worker loop, and the counting and throttled logging of bad input. With
``segmentation_input`` 'boxes' the ``detections_2d`` subscription (vision_msgs/
Detection2DArray) takes the mask's place: its messages are matched under the 'mask' key
and turned into boxes when the frame is decoded (:meth:`FrameInputs.parse`). With
``use_color`` the ``color`` subscription keeps each checked colour image in a
:class:`~cloudaae_ros.ros.sync.StampBuffer` that holds no frame back: the worker looks the
frame's stamp up when it estimates it, waiting at most ``color_wait`` while the colour
stream is live (:meth:`FrameInputs.frame_color`). The mixin uses the
node's attributes (params, stats, sync, colors, _tracking, _inputs, _cv, _mailbox, _late,
_slots, _busy, _stop, _kind_loggers, _hinted).
"""

import itertools
import time

from sensor_msgs.msg import CameraInfo, Image
from vision_msgs.msg import Detection2DArray

from cloudaae_ros.ros import input_checks
from cloudaae_ros.ros.box_conversions import detections_to_boxes
from cloudaae_ros.ros.input_qos import (input_profile, LARGE_IMAGE_BYTES, profile_hint,
                                        wanted_reliability)

#: input topic -> message type
INPUTS = (('depth', Image), ('camera_info', CameraInfo), ('mask', Image))
#: the topic and type that replace the mask's with ``segmentation_input`` 'boxes'
BOX_INPUT = ('detections_2d', Detection2DArray)
#: ``bad_<kind>`` of a Detection2DArray whose boxes cannot be read (rotated, not finite)
BOX_BAD_KIND = 'detections_2d_malformed'
#: the optional colour input (``use_color``): key, topic and message type
COLOR_INPUT = ('color', 'color', Image)


def input_topics(segmentation_input, use_color=False):
    """Return the node's inputs, (key, topic, message type), for a ``segmentation_input``.

    The key is the matcher's ('depth', 'camera_info', 'mask'); with 'boxes' the 'mask' key
    is the ``detections_2d`` topic of vision_msgs/Detection2DArray. ``use_color`` adds
    :data:`COLOR_INPUT` (matched by stamp when the frame is estimated).
    """
    topics = tuple((key, *(BOX_INPUT if key == 'mask' and segmentation_input == 'boxes'
                           else (key, msg_type))) for key, msg_type in INPUTS)
    return topics + ((COLOR_INPUT,) if use_color else ())


class FrameInputs:
    """Input subscriptions, message checks, mailbox and worker loop of the node."""

    def _empty_slots(self):
        """Empty the worker's slots: the mailbox (newest frame) and the late mask."""
        self._mailbox, self._late = None, None
        self._color_live = None  # the last frame found its colour image (None: no frame yet)
        self._order = getattr(self, '_order', None) or itertools.count()
        self._slots = {'frame': (0, 0.0, False), 'late': 0}  # order, ready at, held

    def follow_publishers(self):
        """Give each input subscription the reliability ``input_qos`` asks for now.

        In ``auto`` mode the topic's publishers decide (reliable when all are reliable);
        a subscription whose reliability must change is destroyed and created again. Runs
        on activation and every :data:`QOS_CHECK_PERIOD` seconds while active (a graph poll).
        """
        mode = self.params.input_qos
        topics = input_topics(self.params.segmentation_input, self.params.use_color)
        for key in set(self._inputs) - {key for key, _, _ in topics}:  # use_color went off
            self.destroy_subscription(self._inputs.pop(key)[0])
            self.get_logger().info(f'input {key!r}: unsubscribed')
        for key, topic, msg_type in topics:
            sub, current = self._inputs.get(key, (None, None))
            try:
                endpoints = self.get_publishers_info_by_topic(sub.topic_name) \
                    if sub is not None and mode == 'auto' else ()
            except RuntimeError as exc:  # rcl error (e.g. shutting down): keep the QoS
                self._throttled('input_qos').warning(f'cannot read the publishers of {key!r}: '
                                                     f'{exc}', throttle_duration_sec=5.0)
                continue
            wanted = wanted_reliability(mode, endpoints, current)
            if wanted == current:
                continue
            if sub is not None:
                self.destroy_subscription(sub)
            self._inputs[key] = (self.create_subscription(
                msg_type, topic, self._callback(key), input_profile(wanted)), wanted)
            self.get_logger().info(f'input {topic!r}: {wanted} (input_qos {mode}'
                                   + (', following its publishers)' if mode == 'auto' else ')'))

    def _hint_large_image(self, msg):
        """Log the bundled-profile hint once, at the first image too large for default SHM."""
        if self._hinted or len(msg.data) <= LARGE_IMAGE_BYTES:
            return
        self._hinted = True
        hint = profile_hint()
        if hint:
            self.get_logger().warning(hint)

    def _callback(self, key):
        def callback(msg):
            try:
                self.receive(key, msg)
            except Exception as exc:  # noqa: BLE001 - a callback must never raise
                self._bad('callback_error', f'{key} callback failed: {type(exc).__name__}: '
                          f'{exc}')
        return callback

    def receive(self, key, msg):
        """Handle one incoming message (the subscription callbacks call this).

        The message is checked on its own (:func:`input_checks.check_message`), then
        matched (:meth:`FrameMatcher.add`, cross-checked by :func:`input_checks.check_frame`):
        a frame goes to the worker's mailbox, a late mask to its late slot.

        Args:
            key: 'depth', 'camera_info', 'mask' (a Detection2DArray with
                ``segmentation_input`` 'boxes': checked when its frame is decoded) or
                'color' (kept for the frame of its stamp, see :meth:`frame_color`).
            msg: the message.

        """
        with self.stats.lock:
            self.stats.received[key] += 1
        params = self.params
        if params is None:
            return
        if key == 'color':
            if input_checks.check_message(key, msg, params, self._bad):
                self._hint_large_image(msg)
                self.colors.add(msg)
            else:
                self.stats.add_colour(None, refused=True)
            return
        boxes = key == 'mask' and params.segmentation_input == 'boxes'
        if not boxes and not input_checks.check_message(key, msg, params, self._bad):
            return
        if key != 'camera_info' and not boxes:
            self._hint_large_image(msg)
        check = self._check_box_frame if params.segmentation_input == 'boxes' else (
            lambda *frame: input_checks.check_frame(*frame, self._bad))
        handouts = self.sync.add(
            key, msg, self._tracking.answers_without_mask, params.tracking_mask_wait, check)
        for handout in handouts:
            if handout.kind == 'frame':
                self._offer(handout.frame, handout.wait)
            else:
                self._offer_mask(handout.frame)

    def _offer(self, frame, wait=0.0):
        """Put a frame (depth, camera_info, mask or None) in the mailbox, newest wins.

        A depth-only frame (mask None) with ``wait`` > 0 is held that many seconds for its
        mask (:meth:`_offer_mask` completes it) before the worker takes it. A masked frame
        that a depth-only one displaces is not dropped: its mask moves to the late slot (a
        mask starts and corrects tracks; the depth-only frame only follows them), where the
        worker takes it first (it is older).
        """
        with self._cv:
            old = self._mailbox
            keep = old is not None and old[2] is not None and frame[2] is None
            with self.stats.lock:
                self.stats.counts['frames_received'] += 1
                if old is not None and not keep:
                    self.stats.counts['frames_dropped'] += 1
            if keep:
                self._to_late(old, self._slots['frame'][0])
            self._mailbox = frame
            self._slots['frame'] = (next(self._order), time.monotonic() + wait, wait > 0)
            self._cv.notify_all()

    def _offer_mask(self, frame):
        """A mask whose depth frame was handed out: complete it in the mailbox, or late.

        Still in the mailbox (held for it, or not taken yet): it becomes a masked frame.
        Otherwise (answered, or replaced by a newer frame) it goes to the late slot (newest
        wins; a replaced one counts as ``late_masks_ignored``).
        """
        with self._cv:
            mailbox = self._mailbox
            if mailbox is not None and mailbox[2] is None and mailbox[0] is frame[0]:
                self._mailbox = frame
                if self._slots['frame'][2]:
                    self.stats.add_tracking({'mask_waits': 1, 'mask_wait_hits': 1})
                self._slots['frame'] = (self._slots['frame'][0], 0.0, False)
            else:
                self._to_late(frame, next(self._order))
            self._cv.notify_all()

    def _to_late(self, frame, order):
        """Put a masked frame in the late slot (called with ``_cv`` held), newest wins."""
        if self._late is not None:
            self.stats.add_tracking({'late_masks_ignored': 1})
        self._late = frame
        self._slots['late'] = order

    def _take_job(self):
        """Wait for and return the worker's next job, ('frame' | 'late', frame), or None.

        A late mask goes first: its stamp is older than the mailbox's frame (frames are
        handed out in stamp order), so while its depth frame is still the newest answered
        its result is published (see :meth:`FrameTracking.correct`) before the newer frame,
        which then follows the corrected tracks; taken after the newer frame it could only
        correct the tracks, unpublished (stamps never go back). A held depth-only frame goes
        only once its wait is over (its mask did not come). Called with ``_cv`` held; None
        when stopping.
        """
        while not self._stop:
            frame, late = self._mailbox, self._late
            now = time.monotonic()
            _, ready_at, held = self._slots['frame'] if frame is not None else (0, 0, 0)
            ready = frame is not None and (frame[2] is not None or now >= ready_at)
            if ready and late is None:
                self._mailbox = None
                if held and frame[2] is None:
                    self.stats.add_tracking({'mask_waits': 1})
                return 'frame', frame
            if late is not None:
                self._late = None
                return 'late', late
            self._cv.wait(None if frame is None else max(0.0, ready_at - now))
        return None

    def _run(self):
        while True:
            with self._cv:
                job = self._take_job()
                if job is None:
                    return
                self._busy = True
            kind, frame = job
            try:
                if kind == 'frame':
                    self.process(*frame)
                else:
                    self.correct(*frame)
            except Exception as exc:  # noqa: BLE001 - the worker must survive any frame
                self._bad('estimator_error', f'frame failed: {type(exc).__name__}: {exc}')
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
            # tracks may have started just now: answer the newest frame waiting for a mask
            handout = self.sync.take_waiting(self._tracking.answers_without_mask)
            if handout is not None:
                self._offer(handout.frame, handout.wait)

    def _check_box_frame(self, depth_msg, info_msg, detections_msg):
        """Cross-check a depth image, its camera_info and its Detection2DArray (or None).

        The boxes have no image size: only their frame_id is compared with the depth
        image's; the depth image and camera_info are checked as a depth-only frame.
        """
        if detections_msg is not None and \
                detections_msg.header.frame_id != depth_msg.header.frame_id:
            self._bad('frame_id_mismatch', f'depth {depth_msg.header.frame_id!r} and '
                      f'detections_2d {detections_msg.header.frame_id!r} must share one '
                      'frame_id')
            return False
        return input_checks.check_frame(depth_msg, info_msg, None, self._bad)

    def frame_color(self, depth_msg, shape):
        """Return the colour image of a frame's stamp, waiting a bounded time for it.

        A colour image not there yet is waited for, at most ``color_wait`` seconds, while
        the colour stream is live (:meth:`_color_expected`): a camera driver may deliver it
        just after the depth image and the mask.

        Args:
            depth_msg: sensor_msgs/Image, the frame's depth image (its stamp is looked up
                within ``sync_slop``).
            shape: (H, W) of the decoded depth image, pixels.

        Returns:
            (color, refused): (H, W, 3) uint8 RGB registered to the depth image, or None (no
            colour image of that stamp, ``use_color`` false, or refused: ``refused`` True,
            counted as bad input ``color_<problem>``; another frame_id or size than the
            depth image's is refused, see :func:`input_checks.parse_color`).

        """
        params = self.params
        if params is None or not params.use_color:
            return None, False
        stamp = depth_msg.header.stamp
        msg = self.colors.find(stamp)
        if msg is None and params.color_wait > 0 and self._color_expected():
            msg = self.colors.find(stamp, timeout=params.color_wait)
            self.stats.add_colour_wait(msg is not None)
        self._color_live = msg is not None
        if msg is None:
            return None, False
        color = input_checks.parse_color(msg, depth_msg, shape, params, self._bad)
        return color, color is None

    def _color_expected(self):
        """True while the colour stream is live: a colour image is worth waiting for.

        Live: the last frame estimated found its colour image; before the first frame, the
        colour subscription has a publisher. So a stream that stops costs one wait.
        """
        if self._color_live is not None:
            return self._color_live
        sub = self._inputs.get('color')
        try:
            return sub is not None and sub[0].get_publisher_count() > 0
        except Exception:  # noqa: BLE001 - a subscription destroyed meanwhile: do not wait
            return False

    def _bad(self, kind, text):
        """Count a bad input of ``kind`` (one of :data:`BAD_KINDS`) and log it, throttled."""
        if len(text) > 300:  # the text may quote message fields of any length
            text = text[:300] + '...'
        with self.stats.lock:
            self.stats.bad[kind] += 1
            self.stats.last_bad = f'{kind}: {text}'
        self._throttled(kind).warning(f'bad input ({kind}): {text}',
                                      throttle_duration_sec=5.0)

    def _throttled(self, kind):
        """Return the child logger of ``kind``: each kind has its own throttle."""
        logger = self._kind_loggers.get(kind)
        if logger is None:
            logger = self._kind_loggers[kind] = self.get_logger().get_child(kind)
        return logger

    def parse(self, depth_msg, info_msg, mask_msg):
        """Decode and cross-check one matched triple (:func:`input_checks.parse_frame`).

        With ``segmentation_input`` 'boxes', ``mask_msg`` is a Detection2DArray and the
        labels returned are its list of (class key, (4,) box pixels) (see
        :func:`~cloudaae_ros.ros.box_conversions.detections_to_boxes`); boxes it refuses
        count as bad input (:data:`BOX_BAD_KIND`) and the frame is refused (None).
        """
        boxes = mask_msg is not None and self.params.segmentation_input == 'boxes'
        parsed = input_checks.parse_frame(
            depth_msg, info_msg, None if boxes else mask_msg, self.params, self._bad,
            lambda text: self._throttled('distorted').warning(text, throttle_duration_sec=30.0))
        if parsed is None or not boxes:
            return parsed
        try:
            return (*parsed[:3], detections_to_boxes(mask_msg))
        except ValueError as exc:
            self._bad(BOX_BAD_KIND, f'detections_2d: {exc}')
            return None
