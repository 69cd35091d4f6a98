# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose estimator node: depth + camera info + label image in, 6D object poses out.

Subscriptions (relative names; remap them to your camera), keep-last 5, with the
reliability of their publishers (``input_qos`` ``auto``, see :mod:`cloudaae_ros.ros.input_qos`;
or fixed ``sensor_data`` / ``reliable``):

- ``depth`` (sensor_msgs/Image): '16UC1' millimetres or '32FC1' metres (REP 118).
- ``camera_info`` (sensor_msgs/CameraInfo): intrinsics of the depth image, P[:3, :3] (a
  rectified image, REP 104; K when P is zero) or K (``camera_matrix``).
- ``mask`` (sensor_msgs/Image, mono8/8UC1/mono16/16UC1/32SC1): label image, 0 =
  background; label L is network class L - 1 unless ``label_map`` says otherwise; an
  ``objects_dir`` object answers to its BOP obj_id above the network's labels (see
  :mod:`cloudaae_ros.ros.object_params`).

Objects: the network's classes plus mesh-only objects from ``objects_dir`` (a BOP models
folder) and ``objects`` ('name:path:unit' entries), posed from their meshes without
training; ``network_off`` poses network classes from their meshes too. A change of these
parameters on a running node is checked at once (every new mesh is read; a bad one refuses
the change with the reason and the node keeps its objects) and applied by the worker before
the next frame (one 'objects posed:' line; the tracker restarts, ids continue).

Each message is checked in its callback before it is kept (size limit ``max_pixels`` first,
then encoding, ``step`` and data length for images, K for camera_info); the three are then
matched by stamp (within ``sync_slop``; each topic's messages wait ``sync_max_latency``
seconds of stamp time for their partners, so a late mask still finds its depth; older or
unmatched ones are dropped and counted) and cross-checked (one frame_id, one image size).
Only then does the frame go to a single-slot mailbox read by a worker thread, so callbacks
never block, a bad message never displaces a good frame, and a frame that is overwritten
before the worker takes it is dropped (counted), never queued. Nothing grows without bound.

Bad input never raises out of a callback: it is counted by kind (``bad_<kind>`` in
/diagnostics, see :data:`BAD_KINDS`) and logged as a warning, throttled per kind.

Publications (every header copies the depth image's stamp and frame_id):

- ``poses`` (geometry_msgs/PoseArray): one pose per accepted segment, in label order
  (published for every processed frame, empty when nothing was found).
- ``pose/<class_name>`` (geometry_msgs/PoseStamped): one message per estimate of that class;
  a publisher per class of the class table is created at start-up (subscribers discover
  it before the first estimate); a mesh-only object added later gets its publisher when the
  change is accepted, and loses it when the object is removed.
- ``markers`` (visualization_msgs/MarkerArray): the model points at each pose plus a text
  label 'class score' (when ``publish_markers``).
- ``overlay`` (sensor_msgs/Image, ``bgr8``, sensor-data QoS): the depth image as a colour
  map with each estimate's model points projected in its class colour and 'class score'
  beside them; the plain colour map for a frame without estimate. Drawn only while it has a
  subscriber (and ``publish_overlay``); the publisher exists from start-up.
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, once per ``diagnostics_period``):
  frames received/processed/dropped, per-stage latency, messages dropped unmatched by the
  synchroniser, rejected segments by reason (``too_many_segments`` counts those beyond
  ``max_segments``), bad messages by kind, the last bad-input warning and the reliability
  each input subscription has now (``input_qos_<topic>``).

Parameters: see :class:`PoseEstimatorParams` and ``config/pose_estimator.yaml``.
"""

from collections import Counter
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from visualization_msgs.msg import MarkerArray

from cloudaae_ros.evaluation.overlay import draw_overlay, OverlayPose
from cloudaae_ros.inference.estimator import Estimator
from cloudaae_ros.inference.tracker import Tracker
from cloudaae_ros.model.checkpoint import CheckpointError
from cloudaae_ros.ros import conversions as conv
from cloudaae_ros.ros import object_params, parameters
from cloudaae_ros.ros.diagnostics import diagnostic_array, PipelineStats
from cloudaae_ros.ros.input_qos import (input_profile, LARGE_IMAGE_BYTES, profile_hint,
                                        use_node_transport, wanted_reliability)
from cloudaae_ros.ros.parameters import ParameterError
from cloudaae_ros.ros.runtime import run_node
from cloudaae_ros.ros.pose_estimator_params import (parse_label_map,  # noqa: F401 - re-exported
                                                    PoseEstimatorParams)
from cloudaae_ros.inference.segmentation import any_depth_in_range, labels_to_segments
from cloudaae_ros.ros.sync import StampSynchronizer

#: ``bad_<kind>`` counters of /diagnostics: '<topic>_<problem>' for a message that cannot be
#: decoded (topic depth, mask or camera_info; problem one of conversions.PROBLEMS), then
#: frame-level problems and internal failures (a frame or callback that raised).
BAD_KINDS = tuple(f'{topic}_{problem}' for topic in ('depth', 'mask')
                  for problem in conv.PROBLEMS if problem != 'intrinsics') + (
    'camera_info_intrinsics', 'frame_id_mismatch', 'size_mismatch', 'depth_no_valid',
    'estimator_error', 'callback_error')
#: input topic -> message type
INPUTS = (('depth', Image), ('camera_info', CameraInfo), ('mask', Image))
#: seconds between looks at the input topics' publishers (``input_qos`` auto)
QOS_CHECK_PERIOD = 0.5
#: seconds between 'waiting for the frame in flight' lines while shutting down
SHUTDOWN_LOG_PERIOD = 5.0


class StartupError(RuntimeError):
    """The node cannot start (bad parameter, checkpoint or label map); the message says why."""


class PoseEstimatorNode(Node):
    """Estimate the 6D poses of segmented objects (see the module docstring)."""

    def __init__(self, estimator_factory=Estimator, **kwargs):
        """Declare parameters, load the estimator, create the topics and the worker thread.

        Args:
            estimator_factory: callable EstimatorConfig -> Estimator (tests may pass a
                double for pure message-handling checks).
            **kwargs: passed to rclpy.node.Node (e.g. parameter_overrides).

        Raises:
            StartupError: a parameter is refused, the checkpoint is missing or bad, a mesh
                of ``objects_dir`` / ``objects`` is bad, ``network_off`` names an unknown
                class, or the label map names an unknown class.

        """
        super().__init__('pose_estimator', **kwargs)
        try:
            self.params = parameters.declare(self, PoseEstimatorParams)
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        self._factory = estimator_factory
        try:
            self.estimator = estimator_factory(self.params.estimator_config())
        except (FileNotFoundError, CheckpointError) as exc:
            raise StartupError(f'cannot load checkpoint: {exc}') from None
        self._bop_ids = {}  # objects_dir object name -> BOP obj_id
        try:
            objects, self._bop_ids = self._wanted_objects(self.params)
            if objects:
                self.estimator.set_objects(objects)
            self._label_ids = self._resolve_labels(self.params)
        except (ParameterError, FileNotFoundError) as exc:
            raise StartupError(str(exc)) from None
        self._applied = self.params
        self._kind_loggers = {}
        self._marker_cache = {}  # class id -> tuple of Point, object frame (see publish)
        self.stats = PipelineStats()
        self.tracker = None  # Tracker, or None: frame by frame (see _set_tracker)
        self._tracking_off = None  # why tracking is off, once logged
        self._track_stamp = None  # seconds, stamp of the tracker's last frame
        self._set_tracker(self.params)
        self.sync = StampSynchronizer(self.params.sync_slop,
                                      max_age_sec=self.params.sync_max_latency)
        self.pub_poses = self.create_publisher(PoseArray, 'poses', 10)
        self.pub_markers = self.create_publisher(MarkerArray, 'markers', 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # every class's publisher now: one created on demand loses its first messages to
        # discovery
        self.pub_class = {name: self.create_publisher(PoseStamped, f'pose/{name}', 10)
                          for name in self.estimator.class_table.names}
        self._publish_lock = threading.Lock()  # held while publishing and to set _closed
        self._closed = False  # destroy_node() began: nothing is published any more
        self.pub_overlay = self.create_publisher(Image, 'overlay', qos_profile_sensor_data)
        self._inputs = {}  # key -> (subscription, 'reliable' | 'best_effort')
        self._hinted = False
        self.follow_publishers()
        self.create_timer(QOS_CHECK_PERIOD, self.follow_publishers)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(self.params.diagnostics_period, self.publish_diagnostics)
        self._cv = threading.Condition()
        self._mailbox = None
        self._stop = False
        self._worker = threading.Thread(target=self._run, name='pose_estimator_worker',
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'ready: checkpoint {getattr(self.estimator, "checkpoint_dir", "?")}, device '
            f'{self.estimator.device}, {len(self.estimator.class_table)} classes')
        if objects or self.params.network_off:
            self._log_objects(self.params)

    # -- parameters ---------------------------------------------------------------------
    def _network_names(self):
        """Return the network's class names (class ids 0 .. network_classes - 1)."""
        table = self.estimator.class_table
        return table.names[:getattr(self.estimator, 'network_classes', len(table))]

    def _wanted_objects(self, params, check=True):
        """Return the mesh-only objects ``params`` ask for, checked.

        Args:
            params: PoseEstimatorParams.
            check: read every mesh not posed yet (as the estimator will).

        Returns:
            (objects, bop_ids): tuple of MeshObject, dict name -> BOP obj_id.

        Raises:
            ParameterError: a bad folder, entry or mesh, a network_off name that is not a
                network class, or an estimator that cannot pose mesh-only objects.

        """
        objects, bop_ids = object_params.mesh_objects(params.objects_dir, params.objects)
        network = self._network_names()
        object_params.check_network_off(params.network_off, network, objects)
        if objects and not hasattr(self.estimator, 'set_objects'):
            raise ParameterError(f"parameters 'objects_dir' / 'objects': "
                                 f'{type(self.estimator).__name__} cannot pose mesh-only '
                                 'objects')
        if check:
            object_params.check_objects(objects, network,
                                        getattr(self.estimator, 'mesh_objects', ()), bop_ids)
        return objects, bop_ids

    def _resolve_labels(self, params, objects=None, bop_ids=None):
        """Return label -> class id for ``params`` (None: label L is class L - 1).

        ``objects`` / ``bop_ids``: the mesh-only objects to resolve against (default: the
        estimator's now).
        """
        names = list(self.estimator.class_table.names) if objects is None else \
            list(self._network_names()) + [o.name for o in objects]
        network = getattr(self.estimator, 'network_classes', len(self.estimator.class_table))
        return object_params.resolve_labels(parse_label_map(params.label_map), names, network,
                                            self._bop_ids if bop_ids is None else bop_ids)

    def _on_set_parameters(self, params):
        try:
            new = parameters.apply(self.params, params)
            objects, bop_ids = self._wanted_objects(new)
            self._resolve_labels(new, objects, bop_ids)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._add_publishers(o.name for o in objects)  # discovered before their first pose
        self.params = new
        self.sync.slop_sec = new.sync_slop
        self.sync.max_age_sec = new.sync_max_latency
        return SetParametersResult(successful=True)

    def _apply_params(self, params):
        """Bring the estimator, objects, tracker and labels in line with ``params`` (worker)."""
        old, self._applied = self._applied, params  # once, even if it fails: no reload loop
        before = self.estimator
        changed = params.estimator_config() != getattr(self.estimator, 'config', None)
        if changed:
            reconfigure = getattr(self.estimator, 'reconfigure', None)
            self.estimator = reconfigure(params.estimator_config()) if reconfigure \
                else self._factory(params.estimator_config())
            self._marker_cache = {}  # another estimator may hold other models
        objects_changed = self._apply_objects(params)
        if changed or objects_changed or (params.tracking, params.tracker_config()) != (
                old.tracking, old.tracker_config()):
            self._set_tracker(params)
        try:
            self._label_ids = self._resolve_labels(params)
        except ParameterError as exc:  # the objects could not change: labels stay as they are
            self.get_logger().error(f'label_map not applied: {exc}')
        if objects_changed or self.estimator is not before or (
                params.network_off, params.label_map) != (old.network_off, old.label_map):
            self._log_objects(params)

    def _apply_objects(self, params):
        """Give the estimator the mesh-only objects of ``params`` (worker thread).

        Returns:
            True if the objects changed (class ids of mesh-only objects may have moved).

        """
        try:
            objects, bop_ids = self._wanted_objects(params, check=False)
        except ParameterError as exc:  # the folder changed since the parameter was accepted
            self.get_logger().error(f'objects not changed: {exc}')
            return False
        if objects == tuple(getattr(self.estimator, 'mesh_objects', ())):
            self._bop_ids = bop_ids
            return False
        try:
            self.estimator.set_objects(objects)  # checks every mesh before changing anything
        except (FileNotFoundError, ValueError) as exc:
            self.get_logger().error(f'objects not changed: {exc}')
            return False
        self._bop_ids = bop_ids
        self._marker_cache = {}  # class ids of mesh-only objects may have moved
        self._sync_publishers()
        return True

    def _log_objects(self, params):
        """Log the one line listing the objects posed now."""
        table = self.estimator.class_table
        labels = self._label_ids if self._label_ids is not None else {
            label: label - 1 for label in range(1, len(table) + 1)}
        self.get_logger().info(object_params.describe(
            table.names, getattr(self.estimator, 'network_classes', len(table)),
            params.network_off, labels))

    def _add_publishers(self, names):
        """Create the ``pose/<name>`` publishers that do not exist yet."""
        with self._publish_lock:
            if self._closed:
                return
            for name in names:
                if name not in self.pub_class:
                    self.pub_class[name] = self.create_publisher(PoseStamped, f'pose/{name}',
                                                                 10)

    def _sync_publishers(self):
        """One ``pose/<name>`` publisher per class of the class table, none for others."""
        names = set(self.estimator.class_table.names)
        self._add_publishers(sorted(names))
        with self._publish_lock:
            if self._closed:
                return
            for name in sorted(set(self.pub_class) - names):
                self.destroy_publisher(self.pub_class.pop(name))

    def _set_tracker(self, params):
        """(Re)build the tracker for ``params`` and the estimator, or none (frame by frame).

        Tracking needs refinement 'hypotheses' (and an estimator with its steps); otherwise
        frames are estimated one by one and the reason is logged once. A rebuilt tracker
        starts without tracks, and its ids continue after the old one's (never reused).
        """
        old, self.tracker, self._track_stamp = self.tracker, None, None
        refinement = getattr(getattr(self.estimator, 'config', None), 'refinement', None)
        if not params.tracking:
            why = 'tracking false'
        elif refinement != 'hypotheses':
            why = f'refinement {refinement}; tracking applies only with refinement hypotheses'
        elif not all(hasattr(self.estimator, a) for a in ('prepare_frame', 'search')):
            why = f'{type(self.estimator).__name__} has no tracking steps'
        else:
            why = None
            self.tracker = Tracker(self.estimator, params.tracker_config(),
                                   first_id=1 if old is None else old.next_id)
        if why is not None and why != self._tracking_off and params.tracking:
            self.get_logger().info(f'tracking off, every frame estimated on its own: {why}')
        elif old is not None and self.tracker is not None:
            self.get_logger().info('tracks reset: tracking or estimator parameters changed')
        self._tracking_off = why
        self.stats.tracking_mode = 'on' if why is None else f'off ({why})'

    # -- input --------------------------------------------------------------------------
    def follow_publishers(self):
        """Give each input subscription the reliability ``input_qos`` asks for now.

        In ``auto`` mode the topic's publishers decide (reliable when all are reliable);
        a subscription whose reliability must change is destroyed and created again. Runs
        at start-up and every :data:`QOS_CHECK_PERIOD` seconds (a graph poll).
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

    def check_message(self, key, msg):
        """Check one message on its own, without decoding its pixels.

        Args:
            key: 'depth', 'camera_info' or 'mask'.
            msg: the message.

        Returns:
            True if it may be kept; False after counting and logging the problem.

        """
        try:
            if key == 'camera_info':
                conv.camera_info_to_matrix(msg, self.params.camera_matrix)
            else:
                conv.check_image(msg, conv.DEPTH_ENCODINGS if key == 'depth'
                                 else conv.LABEL_ENCODINGS, 'depth' if key == 'depth'
                                 else 'label', self.params.max_pixels)
                self._hint_large_image(msg)
        except conv.MessageError as exc:
            self._bad(f'{key}_{exc.problem}', str(exc))
            return False
        return True

    def check_frame(self, depth_msg, info_msg, mask_msg):
        """Cross-check a matched triple by its fields (one frame_id, one image size).

        Returns:
            True if it agrees; False after counting and logging the problem (kinds
            'frame_id_mismatch', 'size_mismatch').

        """
        frames = {depth_msg.header.frame_id, info_msg.header.frame_id,
                  mask_msg.header.frame_id}
        if len(frames) != 1:
            self._bad('frame_id_mismatch', f'depth {depth_msg.header.frame_id!r}, camera_info '
                      f'{info_msg.header.frame_id!r} and mask {mask_msg.header.frame_id!r} '
                      'must share one frame_id')
            return False
        sizes = [(int(m.width), int(m.height)) for m in (depth_msg, mask_msg, info_msg)]
        if len(set(sizes)) != 1:
            (dw, dh), (mw, mh), (iw, ih) = sizes
            self._bad('size_mismatch', f'depth {dw}x{dh}, mask {mw}x{mh} and camera_info '
                      f'{iw}x{ih} (width x height) must agree')
            return False
        return True

    def receive(self, key, msg):
        """Handle one incoming message (the subscription callbacks call this).

        The message is checked on its own, matched by stamp with the other two topics,
        and a matched triple that agrees goes to the worker's mailbox.

        Args:
            key: 'depth', 'camera_info' or 'mask'.
            msg: the message.

        """
        with self.stats.lock:
            self.stats.received[key] += 1
        if not self.check_message(key, msg):
            return
        frame = self.sync.add(key, msg)
        if frame is not None and self.check_frame(*frame):
            self._offer(frame)

    def _offer(self, frame):
        """Put a matched (depth, camera_info, mask) triple in the mailbox, newest wins."""
        with self._cv:
            with self.stats.lock:
                self.stats.counts['frames_received'] += 1
                if self._mailbox is not None:
                    self.stats.counts['frames_dropped'] += 1
            self._mailbox = frame
            self._cv.notify()

    def _run(self):
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._stop or self._mailbox is not None)
                if self._stop:
                    return
                frame, self._mailbox = self._mailbox, None
            try:
                self.process(*frame)
            except Exception as exc:  # noqa: BLE001 - the worker must survive any frame
                self._bad('estimator_error', f'frame failed: {type(exc).__name__}: {exc}')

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
        """Decode and cross-check one matched triple.

        Args:
            depth_msg: sensor_msgs/Image, depth.
            info_msg: sensor_msgs/CameraInfo.
            mask_msg: sensor_msgs/Image, labels.

        Returns:
            (depth, depth_scale, K, labels): (H, W) uint16 or float32 metres depth, metres
            per unit (or None), (3, 3) K pixels, (H, W) int32 labels; or None after counting
            and logging the problem (a kind of :data:`BAD_KINDS`).

        """
        if not self.check_frame(depth_msg, info_msg, mask_msg):
            return None
        max_pixels = self.params.max_pixels
        try:
            depth, scale = conv.image_to_depth(depth_msg, max_pixels)
        except conv.MessageError as exc:
            self._bad(f'depth_{exc.problem}', str(exc))
            return None
        try:
            K, source = conv.camera_info_to_intrinsics(info_msg, self.params.camera_matrix)
        except conv.MessageError as exc:
            self._bad(f'camera_info_{exc.problem}', str(exc))
            return None
        if source == 'K' and conv.camera_info_is_distorted(info_msg):
            self._throttled('distorted').warning(
                f'camera_info has distortion D = {list(info_msg.d)} and its K is used (P is '
                f'{"all zero" if self.params.camera_matrix == "P" else "not asked for"}): the '
                'node does not undistort, so poses are biased towards the image border; feed '
                'a rectified depth image (camera_matrix P) or one without distortion',
                throttle_duration_sec=30.0)
        try:
            labels = conv.image_to_labels(mask_msg, max_pixels)
        except conv.MessageError as exc:
            self._bad(f'mask_{exc.problem}', str(exc))
            return None
        return depth, scale, K, labels

    def _no_valid_depth(self, depth, scale, params):
        """Return True (after counting 'depth_no_valid') if no depth pixel is in range.

        The range is compared in the image's own units (no metre copy of the image).
        """
        if any_depth_in_range(depth, scale, params.depth_min, params.depth_max):
            return False
        self._bad('depth_no_valid', f'no depth pixel in [{params.depth_min}, '
                  f'{params.depth_max}] m (all zero, NaN, infinite or out of range)')
        return True

    def process(self, depth_msg, info_msg, mask_msg):
        """Estimate and publish the poses of one matched frame (worker thread).

        Args:
            depth_msg: sensor_msgs/Image, depth.
            info_msg: sensor_msgs/CameraInfo.
            mask_msg: sensor_msgs/Image, labels.

        Returns:
            the estimator's FrameResult, or None when the frame was refused.

        """
        t0 = time.perf_counter()
        params = self.params
        if params is not self._applied:
            self._apply_params(params)
        parsed = self.parse(depth_msg, info_msg, mask_msg)
        if parsed is None:
            return None
        depth, scale, K, labels = parsed
        estimator = self.estimator
        if self._no_valid_depth(depth, scale, params):
            segments, skipped = [], Counter()
        else:
            segments, skipped = labels_to_segments(
                labels, len(estimator.class_table), self._label_ids, params.split_instances,
                params.min_segment_points, params.max_segments)
        if skipped['too_many_segments']:
            self._throttled('too_many_segments').warning(
                f'{skipped["too_many_segments"]} segment(s) beyond max_segments = '
                f'{params.max_segments} rejected (too_many_segments)',
                throttle_duration_sec=5.0)
        t1 = time.perf_counter()
        result = self._estimate(depth, scale, K, segments, depth_msg.header.stamp)
        t2 = time.perf_counter()
        self.publish(depth_msg.header, result, params.publish_markers,
                     (depth, scale, K) if params.publish_overlay else None)
        t3 = time.perf_counter()
        with self.stats.lock:
            self.stats.counts['frames_processed'] += 1
            self.stats.counts['segments'] += len(segments)
            self.stats.counts['estimates'] += len(result.estimates)
            for reason, n in skipped.items():
                self.stats.rejected[reason] += n
            for _, exc in result.rejected:
                self.stats.rejected[getattr(exc, 'reason', 'rejected')] += 1
        timings = {'parse': t1 - t0, **result.timings, 'estimate': t2 - t1, 'publish': t3 - t2,
                   'frame': t3 - t0}
        self.stats.add_latency(timings)
        return result

    def _estimate(self, depth, scale, K, segments, stamp):
        """Estimate one frame: through the tracker when tracking, else frame by frame.

        Args:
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
            result = self.estimator.estimate_frame(depth, K, segments, depth_scale=scale)
            t = result.timings
            self.stats.add_estimation(len(result.estimates), search_seconds=t.get(
                'total', 0.0) - t.get('backprojection', 0.0))
            return result
        seconds = stamp.sec + 1e-9 * stamp.nanosec
        known = {tr.track_id for tr in tracker.tracks}
        result = tracker.update(depth, K, segments, seconds, depth_scale=scale)
        if result.reset:
            self._log_reset(seconds)
        self._track_stamp = seconds
        cheap = sum(e.track_id in known for e in result.estimates)  # matched old tracks
        self.stats.add_estimation(
            result.searched, result.tracked, cheap, result.timings['search'],
            result.timings['tracked'], len(tracker.tracks), result.reset)
        return result

    def _log_reset(self, stamp):
        """Log why the tracker reset its tracks at ``stamp`` seconds (one line per reset)."""
        last = self._track_stamp
        if last is None:
            return
        if stamp < last:
            why = f'stamp went back {last - stamp:.1f} s (bag looped?)'
        else:
            why = f'gap of {stamp - last:.1f} s (tracking_reset_gap ' \
                f'{self.tracker.config.reset_gap:g} s)'
        self.get_logger().info(f'tracks reset: {why}')

    # -- output -------------------------------------------------------------------------
    def _class_publisher(self, name):
        pub = self.pub_class.get(name)
        if pub is None:  # a class outside the start-up table (estimator swapped at run time)
            pub = self.create_publisher(PoseStamped, f'pose/{name}', 10)
            self.pub_class[name] = pub
        return pub

    def publish(self, header, result, markers=True, overlay=None):
        """Publish the poses (markers, overlay) of one frame with the input header.

        Args:
            header: std_msgs/Header of the depth image (stamp and frame_id are copied).
            result: FrameResult of the estimator or TrackingResult of the tracker.
            markers: also publish the MarkerArray (marker ids: the track ids when tracking,
                else the estimate's position).
            overlay: (depth, depth_scale, K) of the frame to draw the overlay on while the
                overlay topic has a subscriber (see :meth:`overlay_image`), or None.

        """
        with self._publish_lock:
            if not self._closed:  # shutting down: the publishers are (about to be) destroyed
                self._publish(header, result, markers, overlay)

    def _publish(self, header, result, markers, overlay):
        """Publish one frame (see :meth:`publish`; call under the publish lock)."""
        poses = [conv.pose_to_msg(e.R, e.t) for e in result.estimates]
        self.pub_poses.publish(PoseArray(header=header, poses=poses))
        for estimate, pose in zip(result.estimates, poses):
            self._class_publisher(estimate.name).publish(PoseStamped(header=header, pose=pose))
        if markers:
            array = MarkerArray(markers=[conv.delete_all_marker(header)])
            for i, e in enumerate(result.estimates):
                # the track id names the object across frames (ns models and labels each)
                marker_id = e.track_id if e.track_id >= 0 else i
                array.markers.append(conv.model_marker(
                    self._marker_points(e.class_id), e.R, e.t, header, marker_id, e.class_id))
                array.markers.append(conv.text_marker(conv.estimate_label(e), e.t, header,
                                                      marker_id, e.class_id))
            self.pub_markers.publish(array)
        if overlay is not None and self.pub_overlay.get_subscription_count() > 0:
            image = self.overlay_image(result, *overlay)
            self.pub_overlay.publish(conv.bgr_to_image(image, header))

    def _marker_points(self, class_id):
        """Return the cached marker points of a class (object frame, built once per class)."""
        points = self._marker_cache.get(class_id)
        if points is None:
            points = self._marker_cache[class_id] = conv.points_to_msgs(
                self.estimator.model_points(class_id))
        return points

    def overlay_image(self, result, depth, depth_scale, K):
        """Draw one frame's estimates on its depth colour map.

        Args:
            result: FrameResult of the estimator.
            depth: (H, W) uint16 (times ``depth_scale`` metres) or float32 metres.
            depth_scale: metres per unit, or None for float metres.
            K: (3, 3) float intrinsics, pixels.

        Returns:
            (H, W, 3) uint8 BGR image (the plain colour map when nothing was estimated).

        """
        poses = [OverlayPose(e.class_id, self.estimator.model_points(e.class_id), e.R, e.t,
                             conv.estimate_label(e)) for e in result.estimates]
        return draw_overlay(depth, K, poses, depth_scale)

    def diagnostics(self):
        """Return the DiagnosticStatus of the pipeline (counters, latencies, input QoS)."""
        extra = {f'input_qos_{k}': r for k, (_, r) in self._inputs.items()}
        return self.stats.status(f'{self.get_name()}: pipeline', self.sync, extra,
                                 str(self.estimator.device))

    def publish_diagnostics(self):
        """Publish :meth:`diagnostics` on /diagnostics."""
        with self._publish_lock:
            if not self._closed:
                self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(),
                                                       [self.diagnostics()]))

    def destroy_node(self):
        """Stop the worker, close the estimator, then destroy the node (once).

        From here on nothing is published: a frame in flight is finished by the worker but
        its poses are discarded. The worker is joined without a deadline (a frame always
        ends; the wait is logged every :data:`SHUTDOWN_LOG_PERIOD` seconds), so the
        estimator is never closed under a running frame and no publisher is destroyed
        while the worker may still use it.
        """
        with self._publish_lock:  # a publish in progress ends first
            if self._closed:
                return None
            self._closed = True  # publish() and publish_diagnostics() stop publishing
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._worker is not threading.current_thread():
            while self._worker.is_alive():
                self._worker.join(timeout=SHUTDOWN_LOG_PERIOD)
                if self._worker.is_alive():
                    self.get_logger().info('shutting down: waiting for the frame in flight')
        close = getattr(self.estimator, 'close', None)
        if close is not None:
            close()
        return super().destroy_node()


def main(args=None):
    """Run the pose estimator node until shut down; exit code 1 if it cannot start.

    With no Fast DDS profile set, the process first takes the node's own transport
    (:func:`cloudaae_ros.ros.input_qos.use_node_transport`).
    """
    use_node_transport(os.environ)
    return run_node('pose_estimator', PoseEstimatorNode, startup_errors=(StartupError,),
                    args=args)


if __name__ == '__main__':
    raise SystemExit(main())
