# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose estimator node: depth + camera info + label image in, 6D object poses out.

A managed (lifecycle) node, ``rclpy.lifecycle``: *configure* validates the parameters and
loads the model (a bad parameter or checkpoint fails the transition with one logged line;
the node stays unconfigured and alive, and a corrected parameter can be set before the next
try), *activate* creates the input subscriptions and starts estimating, *deactivate* removes
them and returns once the frame in flight (and the one waiting) is answered, *cleanup*
frees the model and the publishers, *shutdown* does what is left of both. ``autostart``
(default true) walks it to active at start-up, so ``ros2 run`` behaves as a plain node (a
refused configure is then one ``cannot start:`` line and exit status 1).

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
- ``detections_2d`` (vision_msgs/Detection2DArray), instead of ``mask`` when
  ``segmentation_input`` is 'boxes': axis-aligned boxes, matched by stamp as the mask, each
  cut to its object's depth (:mod:`cloudaae_ros.inference.box_segments`); class by the
  best hypothesis's ``class_id`` (a class name, or a label as the mask's).
- ``color`` (sensor_msgs/Image, rgb8/bgr8/rgba8/bgra8; optional, ``use_color``): the
  colour image registered to the depth image (same size and intrinsics). Kept a while
  (``sync_max_latency``) and taken by the frame (or late mask) of its stamp, within
  ``sync_slop``, when the frame is estimated (waiting at most ``color_wait`` for one on
  its way while the colour stream is live). Colour then
  settles the poses depth cannot tell apart (symmetry twins, near ties:
  :mod:`cloudaae_ros.inference.colour_check`), and the overlay is drawn on it. Another
  encoding, size or frame_id is refused (``bad_color_<problem>``, one throttled warning per kind)
  and the frame is posed on depth alone.

Objects: the network's classes plus mesh-only objects from ``objects_dir`` (a BOP models
folder) and ``objects`` ('name:path:unit' entries, their symmetries in
``object_symmetries``), posed from their meshes without training; ``network_off`` poses
network classes from their meshes too. A change of these
parameters on a running node is checked at once (every new mesh is read; a bad one refuses
the change with the reason and the node keeps its objects) and applied by the worker before
the next frame (one 'objects posed:' line; the tracker restarts, ids continue).

Each message is checked in its callback before it is kept (size limit ``max_pixels`` first,
then encoding, ``step`` and data length for images, K for camera_info); depth and
camera_info are then matched by stamp (within ``sync_slop``), and the pair with its mask
(:mod:`cloudaae_ros.ros.depth_frames`; each topic's messages wait ``sync_max_latency``
seconds of stamp time for their partners, so a late mask still finds its depth; older or
unmatched ones are dropped and counted) and cross-checked (one frame_id, one image size).
While the tracker has tracks (``tracking``, ``tracking_depth_only``) a depth frame does not
wait for its mask: it is answered at once from the tracks (held at most
``tracking_mask_wait`` when the recent masks came that soon after their depth images), and
a mask that comes after it was answered corrects the tracks as of its stamp without being
published (a late mask), so published stamps never go back; while that depth frame is
still the newest answered, its masked result is published again under its stamp (the
worker takes a late mask before a newer frame). Without tracks a depth frame
waits for its mask. Only then does the frame go to a single-slot mailbox read by a worker
thread (a late mask to a second single slot), so callbacks never block, a bad message
never displaces a good frame, and a frame that is overwritten before the worker takes it
is dropped (counted), never queued. The tracker's scheduled full searches run on a thread
of their own (``tracking_defer_research``). Nothing grows without bound.

Bad input never raises out of a callback: it is counted by kind (``bad_<kind>`` in
/diagnostics, see :data:`BAD_KINDS`) and logged as a warning, throttled per kind.

Publications (every frame output copies the depth image's stamp and frame_id; frame
outputs are published only while active, see :mod:`cloudaae_ros.ros.publishing`):

- ``detections`` (vision_msgs/Detection3DArray): one Detection3D per estimate (class name,
  verification score, pose with its 6x6 covariance, the model's box at the pose, id = the
  track id, or empty without tracking); an empty array for a frame without estimate
  (:mod:`cloudaae_ros.ros.detection_conversions`).
- ``detection_info`` (vision_msgs/VisionInfo) and ``label_info`` (vision_msgs/LabelInfo:
  class id -> name, threshold = ``min_score``), latched (reliable, transient local, depth
  1): published when configured and again when the class table, ``min_score`` or
  ``refinement`` changes (database_version counts class-table changes).
- ``poses`` (geometry_msgs/PoseArray): one pose per accepted segment, in label order
  (published for every processed frame, empty when nothing was found).
- ``pose/<class_name>`` (geometry_msgs/PoseStamped): one message per estimate of that class;
  a publisher per class of the class table is created when configured (subscribers discover
  it before the first estimate); a mesh-only object added later gets its publisher when the
  change is accepted, and loses it when the object is removed.
- ``markers`` (visualization_msgs/MarkerArray): the model points at each pose plus a text
  label 'class #id score' (when ``publish_markers``).
- ``overlay`` (sensor_msgs/Image, ``bgr8``, sensor-data QoS): the frame's colour image
  (or, without one, the depth image as a colour map) with each estimate's model points
  projected in its class colour and 'class score' beside them; the plain image for a
  frame without estimate. Drawn only while it has a
  subscriber (and ``publish_overlay``); the publisher exists from configure.
- ``/tf`` (tf2_msgs/TFMessage, a TransformBroadcaster's QoS; when ``publish_tf``): one
  transform per estimate of a frame with estimates, parent the depth image's frame_id,
  child ``<tf_prefix><class>_<id>`` (track id, or the index without tracking), the depth
  image's stamp (:mod:`cloudaae_ros.ros.tf_conversions`).
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, once per ``diagnostics_period``):
  frames received/processed/dropped, per-stage latency, messages dropped unmatched by the
  synchroniser, rejected segments by reason (``too_many_segments`` counts those beyond
  ``max_segments``), bad messages by kind, the last bad-input warning and the reliability
  each input subscription has now (``input_qos_<topic>``); estimates below ``min_score``
  count as ``rejected_low_score``; the tracker's depth-only updates, coasts, drops, late
  masks, mask waits and deferred searches (``TRACKING_COUNTERS`` of
  :mod:`cloudaae_ros.ros.diagnostics`); the colour input: frames with and without a
  colour image, images refused, unmatched and held, and what colour decided per estimate
  (``COLOR_COUNTERS``: ``color_replaced`` counts the poses colour changed). Published from
  configure to cleanup.

Estimates scoring below ``min_score`` are dropped from every frame output.

Parameters: see :class:`PoseEstimatorParams` and ``config/pose_estimator.yaml``.
"""

import os
import threading

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from cloudaae_ros.evaluation.overlay import draw_overlay, OverlayPose
from cloudaae_ros.inference.estimator import Estimator
from cloudaae_ros.model.checkpoint import CheckpointError
from cloudaae_ros.resources import config_path
from cloudaae_ros.ros import marker_conversions as marker_conv
from cloudaae_ros.ros import object_params, parameters
from cloudaae_ros.ros.depth_frames import FrameMatcher
from cloudaae_ros.ros.diagnostics import diagnostic_array, PipelineStats
from cloudaae_ros.ros.input_checks import BAD_KINDS  # noqa: F401 - re-exported
from cloudaae_ros.ros.input_qos import use_node_transport
from cloudaae_ros.ros.node_frames import FrameProcessing
from cloudaae_ros.ros.node_help import usage
from cloudaae_ros.ros.node_inputs import FrameInputs, INPUTS  # noqa: F401 - re-exported
from cloudaae_ros.ros.node_parameters import ParameterChanges
from cloudaae_ros.ros.node_tracking import FrameTracking
from cloudaae_ros.ros.parameters import ParameterError
from cloudaae_ros.ros.pose_estimator_params import (parse_label_map,  # noqa: F401 - re-exported
                                                    PoseEstimatorParams)
from cloudaae_ros.ros.publishing import PoseOutputs
from cloudaae_ros.ros.runtime import run_node
from cloudaae_ros.ros.sync import StampBuffer

#: seconds between looks at the input topics' publishers (``input_qos`` auto)
QOS_CHECK_PERIOD = 0.5
#: seconds between 'waiting for the frame in flight' lines while deactivating or shutting down
SHUTDOWN_LOG_PERIOD = 5.0
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class StartupError(RuntimeError):
    """The node cannot start (bad parameter, checkpoint or label map); the message says why."""


class PoseEstimatorNode(FrameInputs, FrameProcessing, ParameterChanges, LifecycleNode):
    """Estimate the 6D poses of segmented objects (see the module docstring).

    The input side (:class:`~cloudaae_ros.ros.node_inputs.FrameInputs`), one frame
    (:class:`~cloudaae_ros.ros.node_frames.FrameProcessing`) and the run-time parameter
    changes (:class:`~cloudaae_ros.ros.node_parameters.ParameterChanges`) are mixins in
    their own modules; the lifecycle and the outputs are here.
    """

    def __init__(self, estimator_factory=Estimator, **kwargs):
        """Declare the parameters; with ``autostart``, configure and activate at once.

        Args:
            estimator_factory: callable EstimatorConfig -> Estimator (tests may pass a
                double for pure message-handling checks).
            **kwargs: passed to rclpy.lifecycle.LifecycleNode (e.g. parameter_overrides).

        Raises:
            StartupError: with ``autostart``, configure was refused: a bad parameter, a
                missing or bad checkpoint, a bad mesh of ``objects_dir`` / ``objects``, a
                ``network_off`` or label map naming an unknown class.

        """
        super().__init__('pose_estimator', **kwargs)
        self._refused = {}  # name -> ParameterError of an override rclpy refused
        parameters.declare_values(self, PoseEstimatorParams, self._refused)
        self._factory = estimator_factory
        self.params = self._applied = None  # PoseEstimatorParams while configured
        self.estimator = None  # loaded by configure, freed by cleanup
        self.outputs = None  # PoseOutputs while configured
        self.pub_class = {}
        self._bop_ids, self._label_ids = {}, None
        self._kind_loggers = {}
        self.stats = PipelineStats()
        self._tracking = FrameTracking(self.get_logger(), self.stats)
        self.sync = FrameMatcher(0.01)  # replaced by configure
        self.colors = StampBuffer(0.01)  # the colour images by stamp; replaced by configure
        self._inputs = {}  # key -> (subscription, 'reliable' | 'best_effort')
        self._hinted = False
        self._node_timers = {}  # 'diagnostics' (configured), 'qos' (active) -> Timer
        self._diag_lock = threading.Lock()
        self._closed = False  # destroy_node() began: nothing is published any more
        self._cv = threading.Condition()
        self._empty_slots()
        self._busy, self._stop, self._worker = False, False, None
        self._info_version = 0  # VisionInfo.database_version: class-table changes
        self._configure_error = None
        self._starting = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.get_parameter('autostart').value:
            self._autostart()

    @property
    def tracker(self):
        """The node's Tracker, or None (frame by frame)."""
        return self._tracking.tracker

    def _autostart(self):
        """Configure and activate now; raise StartupError when configure is refused."""
        self._starting = True
        try:
            configured = self.trigger_configure()
        finally:
            self._starting = False
        if configured != SUCCESS:
            raise StartupError(self._configure_error or 'configure failed')
        if self.trigger_activate() != SUCCESS:
            raise StartupError('activate failed')

    # -- lifecycle ----------------------------------------------------------------------
    def on_configure(self, state):
        """Validate the parameters, load the model, create the publishers and the worker."""
        try:
            self._configure()
        except Exception as exc:  # noqa: BLE001 - a refused configure leaves the node alive
            if not isinstance(exc, StartupError):
                exc = f'{type(exc).__name__}: {exc}'
            self._release()
            self._configure_error = str(exc)
            if not self._starting:  # autostart reports it as 'cannot start: ...'
                self.get_logger().error(f'configure failed: {exc}')
            return FAILURE
        return SUCCESS

    def on_activate(self, state):
        """Start publishing and create the input subscriptions."""
        self.outputs.set_enabled(True)
        self.follow_publishers()
        self._node_timers['qos'] = self.create_timer(QOS_CHECK_PERIOD, self.follow_publishers)
        self.get_logger().info('active: estimating')
        return SUCCESS

    def on_deactivate(self, state):
        """Remove the subscriptions, answer the frames taken already, stop publishing."""
        self._stop_inputs()
        self._wait_idle()
        self.outputs.set_enabled(False)
        self.get_logger().info('inactive')
        return SUCCESS

    def on_cleanup(self, state):
        """Free the model, the publishers and the worker."""
        self._release()
        return SUCCESS

    def on_shutdown(self, state):
        """Stop whatever runs (subscriptions, frame in flight) and free everything."""
        self._stop_inputs()
        self._wait_idle()
        self._release()
        return SUCCESS

    def on_error(self, state):
        """A transition raised: free everything and go back to unconfigured."""
        self._stop_inputs()
        self._release()
        return SUCCESS

    def _configure(self):
        """Build everything a configured node holds (see :meth:`on_configure`).

        Raises:
            StartupError: a refused parameter, checkpoint, mesh or label map.

        """
        if self._refused:
            raise StartupError(str(next(iter(self._refused.values()))))
        values = {f.name: self._parameter_value(f.name)
                  for f in parameters.parameter_fields(PoseEstimatorParams)}
        try:
            params = parameters.from_values(PoseEstimatorParams, values)
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        try:
            self.estimator = self._factory(params.estimator_config())
        except (FileNotFoundError, CheckpointError) as exc:
            raise StartupError(f'cannot load checkpoint: {exc}') from None
        try:
            objects, self._bop_ids = object_params.wanted_objects(self.estimator, params)
            if objects:
                self.estimator.set_objects(objects)
            self._label_ids = self._labels(params)
        except (ParameterError, FileNotFoundError) as exc:
            raise StartupError(str(exc)) from None
        self.params = self._applied = params
        self._tracking.rebuild(self.estimator, params)
        self.sync = FrameMatcher(params.sync_slop, max_age_sec=params.sync_max_latency)
        self.colors = StampBuffer(params.sync_slop, max_age_sec=params.sync_max_latency)
        self.outputs = PoseOutputs(self, self.estimator.class_table.names)
        self.pub_poses, self.pub_markers = self.outputs.poses, self.outputs.markers
        self.pub_overlay, self.pub_class = self.outputs.overlay, self.outputs.pose_class
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._node_timers['diagnostics'] = self.create_timer(
            params.diagnostics_period, self.publish_diagnostics)
        self._stop = False
        self._worker = threading.Thread(target=self._run, name='pose_estimator_worker',
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'ready: checkpoint {getattr(self.estimator, "checkpoint_dir", "?")}, device '
            f'{self.estimator.device}, {len(self.estimator.class_table)} classes')
        if objects or params.network_off:
            self._log_objects(params)
        self.publish_info()

    def _parameter_value(self, name):
        """Return a declared parameter's value (None: an empty string array, unset)."""
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def _stop_inputs(self):
        """Destroy the input subscriptions and the QoS timer (no new frame arrives)."""
        timer = self._node_timers.pop('qos', None)
        if timer is not None:
            self.destroy_timer(timer)
        for sub, _ in self._inputs.values():
            self.destroy_subscription(sub)
        self._inputs = {}

    def _wait_idle(self):
        """Return once the worker has answered the frame in flight and those waiting."""
        with self._cv:
            while self._worker is not None and self._worker.is_alive() and (
                    self._busy or self._mailbox is not None or self._late is not None):
                if not self._cv.wait(timeout=SHUTDOWN_LOG_PERIOD):
                    self.get_logger().info('waiting for the frame in flight')
            self._empty_slots()  # no worker: nothing will take them

    def _join_worker(self):
        """Stop the worker thread and wait for it (the frame in flight ends first)."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        worker = self._worker
        if worker is not None and worker is not threading.current_thread():
            while worker.is_alive():
                worker.join(timeout=SHUTDOWN_LOG_PERIOD)
                if worker.is_alive():
                    self.get_logger().info('shutting down: waiting for the frame in flight')

    def _release(self, forget=True):
        """Free what configure built: worker, publishers, timers, tracker and the model.

        ``forget`` False (destroy_node) keeps the closed estimator and the parameters
        readable.
        """
        self._join_worker()
        self._empty_slots()
        self.colors.clear()
        if forget:
            self._worker = None
        if self.outputs is not None:
            self.outputs.close()
            self.outputs, self.pub_class = None, {}
        timer = self._node_timers.pop('diagnostics', None)
        if timer is not None:
            self.destroy_timer(timer)
        with self._diag_lock:
            pub, self.pub_diag = getattr(self, 'pub_diag', None), None
        if pub is not None:
            self.destroy_publisher(pub)
        self._tracking.release()
        close = getattr(self.estimator, 'close', None)
        if close is not None:
            close()
        if forget:
            self.estimator = self.params = self._applied = None

    # -- output -------------------------------------------------------------------------
    def publish(self, header, result, markers=True, overlay=None, tf_prefix=None):
        """Publish the outputs of one frame with the input header (only while active).

        Args:
            header: std_msgs/Header of the depth image (stamp and frame_id are copied).
            result: FrameResult of the estimator or TrackingResult of the tracker.
            markers: also publish the MarkerArray.
            overlay: (depth, depth_scale, K, color) of the frame to draw the overlay on
                while the overlay topic has a subscriber (see :meth:`overlay_image`), or
                None.
            tf_prefix: str, also broadcast the estimates on ``/tf`` with this child frame
                prefix, or None for no ``/tf``. A depth image without frame_id (no parent
                frame) gives no transforms and a throttled warning.

        """
        outputs = self.outputs
        if outputs is None:
            return
        try:
            outputs.publish_frame(self.estimator, header, result.estimates, markers,
                                  None if overlay is None else
                                  lambda: self.overlay_image(result, *overlay), tf_prefix)
        except ValueError as exc:
            self._throttled('tf').warning(f'no /tf for this frame: {exc}',
                                          throttle_duration_sec=5.0)

    def publish_info(self):
        """Publish the latched ``label_info`` and ``detection_info`` of the model now."""
        outputs, estimator, params = self.outputs, self.estimator, self.params
        if outputs is None or estimator is None or params is None:
            return
        outputs.publish_info(self.get_clock().now().to_msg(), estimator.class_table.names,
                             params.min_score, f'cloudaae_ros {params.refinement}',
                             getattr(estimator, 'checkpoint_dir', params.checkpoint),
                             self._info_version)

    def overlay_image(self, result, depth, depth_scale, K, color=None):
        """Draw one frame's estimates on its colour image, or on its depth colour map.

        Args:
            result: FrameResult of the estimator.
            depth: (H, W) uint16 (times ``depth_scale`` metres) or float32 metres.
            depth_scale: metres per unit, or None for float metres.
            K: (3, 3) float intrinsics, pixels.
            color: (H, W, 3) uint8 RGB image registered to ``depth``, or None.

        Returns:
            (H, W, 3) uint8 BGR image (the plain image when nothing was estimated).

        """
        poses = [OverlayPose(e.class_id, self.estimator.model_points(e.class_id), e.R, e.t,
                             marker_conv.estimate_label(e)) for e in result.estimates]
        return draw_overlay(depth, K, poses, depth_scale, color=color)

    def diagnostics(self):
        """Return the DiagnosticStatus of the pipeline (counters, latencies, input QoS)."""
        extra = {f'input_qos_{k}': r for k, (_, r) in self._inputs.items()}
        extra.update(color_images_unmatched=self.colors.dropped,
                     color_images_held=len(self.colors))
        return self.stats.status(f'{self.get_name()}: pipeline', self.sync, extra,
                                 str(getattr(self.estimator, 'device', 'none')))

    def publish_diagnostics(self):
        """Publish :meth:`diagnostics` on /diagnostics (while configured)."""
        with self._diag_lock:
            if not self._closed and self.pub_diag is not None:
                self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(),
                                                       [self.diagnostics()]))

    def destroy_node(self):
        """Stop the worker, close the estimator, then destroy the node (once).

        From here on nothing is published: a frame in flight is finished by the worker but
        its outputs are discarded. The worker is joined without a deadline (a frame always
        ends; the wait is logged every :data:`SHUTDOWN_LOG_PERIOD` seconds), so the
        estimator is never closed under a running frame and no publisher is destroyed
        while the worker may still use it.
        """
        with self._diag_lock:
            if self._closed:
                return None
            self._closed = True  # publish_diagnostics() stops publishing
        if self.outputs is not None:
            self.outputs.set_enabled(False)  # a publish in progress ends first
        self._stop_inputs()
        self._release(forget=False)
        return super().destroy_node()


def main(args=None):
    """Run the pose estimator node until shut down; exit code 1 if it cannot start.

    With no Fast DDS profile set, the process first takes the node's own transport
    (:func:`cloudaae_ros.ros.input_qos.use_node_transport`).
    """
    use_node_transport(os.environ)
    return run_node('pose_estimator', PoseEstimatorNode, startup_errors=(StartupError,),
                    args=args, usage=usage('pose_estimator', __doc__, PoseEstimatorParams,
                                           config_path('pose_estimator.yaml'),
                                           'cloudaae_ros.ros.pose_estimator_node'))


if __name__ == '__main__':
    raise SystemExit(main())
