# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose estimator's output topics: publishers, per-class caches and one frame's messages.

:class:`PoseOutputs` owns every publisher of the frame outputs (``poses``,
``pose/<class>``, ``markers``, ``overlay``, ``detections``, the object frames on
``/tf``) and of the latched ``detection_info`` / ``label_info``, plus the per-class
caches built from the model points (marker points and the model's box). It is created
when the node is configured and destroyed at clean-up. Publishing is guarded:
:attr:`PoseOutputs.enabled` (set while the node is active) and :meth:`PoseOutputs.close`
(destroying) are checked under one lock, so nothing is published by a frame that ends
after deactivation or during shutdown.
"""

import threading

from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from vision_msgs.msg import Detection3DArray, LabelInfo, VisionInfo
from visualization_msgs.msg import MarkerArray

from cloudaae_ros.ros import conversions as conv
from cloudaae_ros.ros import detection_conversions as det
from cloudaae_ros.ros import marker_conversions as marker_conv
from cloudaae_ros.ros import tf_conversions

#: QoS of ``detection_info`` and ``label_info``: latched (a late subscriber gets the last)
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def marker_ids(estimates):
    """Return the RViz marker id of each estimate of one frame, unique within the frame.

    RViz keys a marker by (ns, id) and each MarkerArray starts with a DELETEALL, so an id
    need only be unique within its message. A tracked estimate gets its track id (the
    object keeps its marker id across frames); one without a track id gets the smallest
    id >= 0 not taken in this frame, i.e. its index in the frame without tracking (an index
    names no object across frames: the detections' id is empty then).

    Args:
        estimates: sequence of PoseEstimate (``track_id``: int, -1 without tracking).

    Returns:
        list of int, one per estimate, in order, all different.

    """
    taken = {e.track_id for e in estimates if e.track_id >= 0}
    ids, free = [], 0
    for e in estimates:
        if e.track_id >= 0:
            ids.append(int(e.track_id))
            continue
        while free in taken:
            free += 1
        ids.append(free)
        taken.add(free)
    return ids


class PoseOutputs:
    """Publishers and per-class caches of the pose estimator's outputs (see module doc).

    Attributes:
        poses, markers, overlay, detections, detection_info, label_info, tf: the
            publishers (``tf``: tf2_msgs/TFMessage on ``/tf``, as a TransformBroadcaster's).
        pose_class: dict class name -> ``pose/<name>`` publisher.
        enabled: bool, frame outputs are published (the node is active).
        lock: threading.Lock held while publishing and to change ``enabled`` / close.

    """

    def __init__(self, node, class_names):
        """Create every publisher on ``node`` (one ``pose/<name>`` per class name)."""
        self._node = node
        self.lock = threading.Lock()
        self.enabled = False
        self._closed = False
        self.poses = node.create_publisher(PoseArray, 'poses', 10)
        self.markers = node.create_publisher(MarkerArray, 'markers', 10)
        self.detections = node.create_publisher(Detection3DArray, 'detections', 10)
        self.detection_info = node.create_publisher(VisionInfo, 'detection_info', LATCHED)
        self.label_info = node.create_publisher(LabelInfo, 'label_info', LATCHED)
        self.overlay = node.create_publisher(Image, 'overlay', qos_profile_sensor_data)
        self.tf = tf_conversions.create_tf_publisher(node)
        self._tf_sent = (None, frozenset())  # (stamp, child frame ids) of the newest /tf
        # every class's publisher now: one created on demand loses its first messages to
        # discovery
        self.pose_class = {}
        self.add_class_publishers(class_names)
        self._marker_cache = {}  # class id -> tuple of Point, object frame
        self._box_cache = {}  # class id -> (centre (3,), size (3,)), metres, object frame

    # -- publishers -----------------------------------------------------------------------
    def add_class_publishers(self, names):
        """Create the ``pose/<name>`` publishers that do not exist yet."""
        with self.lock:
            if self._closed:
                return
            for name in names:
                if name not in self.pose_class:
                    self.pose_class[name] = self._node.create_publisher(
                        PoseStamped, f'pose/{name}', 10)

    def sync_class_publishers(self, names):
        """One ``pose/<name>`` publisher per name of ``names``, none for other names."""
        names = set(names)
        self.add_class_publishers(sorted(names))
        with self.lock:
            if self._closed:
                return
            for name in sorted(set(self.pose_class) - names):
                self._node.destroy_publisher(self.pose_class.pop(name))

    def _class_publisher(self, name):
        pub = self.pose_class.get(name)
        if pub is None:  # a class outside the configured table (estimator swapped)
            pub = self.pose_class[name] = self._node.create_publisher(
                PoseStamped, f'pose/{name}', 10)
        return pub

    def close(self):
        """Stop publishing for good and destroy every publisher (once; waits for a publish).

        Returns:
            False if it was closed already, else True.

        """
        with self.lock:
            if self._closed:
                return False
            self._closed, self.enabled = True, False
        for pub in (self.poses, self.markers, self.detections, self.detection_info,
                    self.label_info, self.overlay, self.tf, *self.pose_class.values()):
            self._node.destroy_publisher(pub)
        self.pose_class.clear()
        return True

    def set_enabled(self, enabled):
        """Publish frame outputs from now on (True) or no longer (False; waits for a publish)."""
        with self.lock:
            self.enabled = bool(enabled) and not self._closed

    # -- per-class caches -----------------------------------------------------------------
    def forget_models(self):
        """Drop the per-class caches (the estimator or its objects changed)."""
        self._marker_cache = {}
        self._box_cache = {}

    def marker_points(self, estimator, class_id):
        """Return the cached marker points of a class (object frame, built once per class)."""
        points = self._marker_cache.get(class_id)
        if points is None:
            points = self._marker_cache[class_id] = marker_conv.points_to_msgs(
                estimator.model_points(class_id))
        return points

    def box(self, estimator, class_id):
        """Return the cached model box of a class: (centre, size), (3,) and (3,) metres."""
        box = self._box_cache.get(class_id)
        if box is None:
            box = self._box_cache[class_id] = det.points_to_box(
                estimator.model_points(class_id))
        return box

    # -- messages -------------------------------------------------------------------------
    def publish_frame(self, estimator, header, estimates, markers=True, overlay=None,
                      tf_prefix=None):
        """Publish the outputs of one frame with the input header (nothing unless enabled).

        Args:
            estimator: the estimator that made the estimates (model points, boxes).
            header: std_msgs/Header of the depth image (stamp and frame_id are copied).
            estimates: list of PoseEstimate (already gated by ``min_score``).
            markers: also publish the MarkerArray (marker ids: see :func:`marker_ids`).
            overlay: callable () -> (H, W, 3) uint8 BGR image, called only while the overlay
                topic has a subscriber, or None.
            tf_prefix: str, also publish the estimates on ``/tf`` (child frames
                ``<tf_prefix><class>_<id>``, see :mod:`cloudaae_ros.ros.tf_conversions`;
                nothing for a frame without estimates), or None for no ``/tf``. A frame
                published again under the same stamp (a late mask) sends only the child
                frames not sent at that stamp yet: tf2 ignores a repeated (child, stamp)
                and warns TF_REPEATED_DATA.

        Returns:
            True if the frame was published.

        Raises:
            ValueError: ``tf_prefix`` given and the header has an empty frame_id (the
                other outputs are published first).

        """
        with self.lock:
            if not self.enabled:
                return False
            poses = [conv.pose_to_msg(e.R, e.t) for e in estimates]
            self.poses.publish(PoseArray(header=header, poses=poses))
            for estimate, pose in zip(estimates, poses):
                self._class_publisher(estimate.name).publish(PoseStamped(header=header,
                                                                         pose=pose))
            self.detections.publish(det.estimates_to_detections(
                estimates, header, lambda c: self.box(estimator, c)))
            if markers:
                self.markers.publish(self._marker_array(estimator, header, estimates))
            if overlay is not None and self.overlay.get_subscription_count() > 0:
                self.overlay.publish(conv.bgr_to_image(overlay(), header))
            if tf_prefix is not None and estimates:
                self._publish_tf(tf_conversions.estimates_to_tf(estimates, header, tf_prefix),
                                 header)
        return True

    def _publish_tf(self, msg, header):
        """Publish a frame's TFMessage without the child frames sent at its stamp already."""
        stamp = (header.stamp.sec, header.stamp.nanosec, header.frame_id)
        sent = self._tf_sent[1] if self._tf_sent[0] == stamp else frozenset()
        msg.transforms = [t for t in msg.transforms if t.child_frame_id not in sent]
        self._tf_sent = (stamp, sent | {t.child_frame_id for t in msg.transforms})
        if msg.transforms:
            self.tf.publish(msg)

    def _marker_array(self, estimator, header, estimates):
        array = MarkerArray(markers=[marker_conv.delete_all_marker(header)])
        for e, marker_id in zip(estimates, marker_ids(estimates)):
            array.markers.append(marker_conv.model_marker(
                self.marker_points(estimator, e.class_id), e.R, e.t, header, marker_id,
                e.class_id))
            array.markers.append(marker_conv.text_marker(
                marker_conv.estimate_label(e), e.t, header, marker_id, e.class_id))
        return array

    def publish_info(self, stamp, names, min_score, method, location, version):
        """Publish the latched ``label_info`` and ``detection_info`` (also while inactive).

        Args:
            stamp: builtin_interfaces/Time of the publication.
            names: sequence of str, the class table (class id i -> names[i]).
            min_score: float, LabelInfo.threshold.
            method: str, VisionInfo.method.
            location: str, VisionInfo.database_location (the checkpoint directory).
            version: int, VisionInfo.database_version (bumped when the class table changes).

        """
        header = Header(stamp=stamp)
        with self.lock:
            if self._closed:
                return
            self.label_info.publish(det.class_names_to_label_info(names, min_score, header))
            self.detection_info.publish(det.vision_info(method, location, version, header))
