# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Input side of the pose estimator node (a mixin of PoseEstimatorNode).

Subscriptions that follow their publishers' reliability (``input_qos``), the callbacks that
check each message (:mod:`cloudaae_ros.ros.input_checks`), match it by stamp and put a
matched frame in the worker's single-slot mailbox, the worker loop, and the counting and
throttled logging of bad input. The mixin uses the node's attributes (params, stats, sync,
_inputs, _cv, _mailbox, _busy, _stop, _kind_loggers, _hinted).
"""

from sensor_msgs.msg import CameraInfo, Image

from cloudaae_ros.ros import input_checks
from cloudaae_ros.ros.input_qos import (input_profile, LARGE_IMAGE_BYTES, profile_hint,
                                        wanted_reliability)

#: input topic -> message type
INPUTS = (('depth', Image), ('camera_info', CameraInfo), ('mask', Image))


class FrameInputs:
    """Input subscriptions, message checks, mailbox and worker loop of the node."""

    def follow_publishers(self):
        """Give each input subscription the reliability ``input_qos`` asks for now.

        In ``auto`` mode the topic's publishers decide (reliable when all are reliable);
        a subscription whose reliability must change is destroyed and created again. Runs
        on activation and every :data:`QOS_CHECK_PERIOD` seconds while active (a graph poll).
        """
        mode = self.params.input_qos
        for key, msg_type in INPUTS:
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
                msg_type, key, self._callback(key), input_profile(wanted)), wanted)
            self.get_logger().info(f'input {key!r}: {wanted} (input_qos {mode}'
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

        The message is checked on its own (:func:`input_checks.check_message`), matched by
        stamp with the other two topics, and a matched triple that agrees goes to the
        worker's mailbox.

        Args:
            key: 'depth', 'camera_info' or 'mask'.
            msg: the message.

        """
        with self.stats.lock:
            self.stats.received[key] += 1
        params = self.params
        if params is None or not input_checks.check_message(key, msg, params, self._bad):
            return
        if key != 'camera_info':
            self._hint_large_image(msg)
        frame = self.sync.add(key, msg)
        if frame is not None and input_checks.check_frame(*frame, self._bad):
            self._offer(frame)

    def _offer(self, frame):
        """Put a matched (depth, camera_info, mask) triple in the mailbox, newest wins."""
        with self._cv:
            with self.stats.lock:
                self.stats.counts['frames_received'] += 1
                if self._mailbox is not None:
                    self.stats.counts['frames_dropped'] += 1
            self._mailbox = frame
            self._cv.notify_all()

    def _run(self):
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._stop or self._mailbox is not None)
                if self._stop:
                    return
                (frame, self._mailbox), self._busy = (self._mailbox, None), True
            try:
                self.process(*frame)
            except Exception as exc:  # noqa: BLE001 - the worker must survive any frame
                self._bad('estimator_error', f'frame failed: {type(exc).__name__}: {exc}')
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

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
        """Decode and cross-check one matched triple (:func:`input_checks.parse_frame`)."""
        return input_checks.parse_frame(
            depth_msg, info_msg, mask_msg, self.params, self._bad,
            lambda text: self._throttled('distorted').warning(text, throttle_duration_sec=30.0))
