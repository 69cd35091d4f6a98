# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests of the pose_estimator and scene_player nodes.

The first tests check message handling in-process (no peer on the wire; a small estimator
double stands in for inference). The ``ros`` tests run the real nodes as separate processes
over Fast DDS with the real Estimator: the bundled checkpoint when it exists, otherwise a
random-init checkpoint written here (structure only; pose accuracy is asserted only with the
bundled, trained model). Each module run uses its own ROS_DOMAIN_ID and a Fast DDS profile
with a large shared-memory segment, so 640x480 images cross best-effort QoS intact.
"""

import dataclasses
import json
import os
from pathlib import Path
import random
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray, PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import Header, String  # noqa: E402

import node_driver  # noqa: E402
from node_driver import BUNDLED  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from cloudaae_ros.data.bop_dataset import BopDataset, obj_id_to_class_id  # noqa: E402
from cloudaae_ros.evaluation.overlay import class_bgr, depth_colormap  # noqa: E402
from cloudaae_ros.inference.estimator import (EstimatorConfig, FrameResult,  # noqa: E402
                                              PoseEstimate)
from cloudaae_ros.evaluation.metrics import adds  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table, load_object_models  # noqa: E402
from cloudaae_ros.resources import data_path, default_checkpoint  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import (parse_label_map,  # noqa: E402
                                                  PoseEstimatorNode, PoseEstimatorParams,
                                                  StartupError)

REPO = Path(__file__).resolve().parents[1]
#: the bundled model counts as trained (accuracy asserted) from this many training steps
TRAINED_MIN_STEP = 10000
TRAINED = BUNDLED and json.loads((default_checkpoint() / 'config.json').read_text()).get(
    'step', 0) >= TRAINED_MIN_STEP
TABLE = default_class_table()
#: class name -> (model points (N, 3) metres, diameter metres)
MODELS = {m.name: (m.points, m.diameter) for m in load_object_models(TABLE)}
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cloudaae_test" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


# -- pure helpers ---------------------------------------------------------------------------
def test_parse_label_map():
    assert parse_label_map(['1:mug', ' 7 : banana ']) == {1: 'mug', 7: 'banana'}
    for bad in (['mug'], ['0:mug'], ['x:mug'], ['3:']):
        with pytest.raises(ParameterError, match="must be 'L:class_name'"):
            parse_label_map(bad)
    with pytest.raises(ParameterError, match='maps label 2 twice'):
        parse_label_map(['2:mug', '2:bowl'])


def test_yaml_matches_the_defaults():
    """config/pose_estimator.yaml states the defaults, whose one home is the dataclasses."""
    import yaml
    values = yaml.safe_load((REPO / 'config' / 'pose_estimator.yaml').read_text())
    values = values['/**']['ros__parameters']
    defaults = PoseEstimatorParams()
    assert values and set(values) <= {f.name for f in dataclasses.fields(defaults)}
    for name, value in values.items():
        assert value == getattr(defaults, name), name


def test_params_validation():
    p = PoseEstimatorParams(min_segment_points=20, depth_max=2.0)
    cfg = p.estimator_config()
    assert cfg.segment.min_points == 20 and cfg.segment.depth_range == (0.1, 2.0)
    with pytest.raises(ParameterError, match='depth_min < depth_max'):
        PoseEstimatorParams(depth_min=3.0, depth_max=2.0)
    with pytest.raises(ParameterError, match="'device'"):
        PoseEstimatorParams(device='tpu')
    with pytest.raises(ParameterError, match="'icp_iterations' = 0 is out of range"):
        PoseEstimatorParams(icp_iterations=0)
    # a segment of fewer points cannot give principal axes or a fit: the range has a floor
    with pytest.raises(ParameterError, match=r"'min_segment_points' = 9 is out of range "
                       r'\[10, '):
        PoseEstimatorParams(min_segment_points=9)
    assert PoseEstimatorParams(min_segment_points=10).estimator_config().segment.min_points \
        == 10
    # the mask erosion: by refinement (-1) unless set; boxes, cut from the depth, not eroded
    assert PoseEstimatorParams().estimator_config().segment.erode_px == -1
    assert PoseEstimatorParams(segment_erode_px=2).estimator_config().segment.erode_px == 2
    assert PoseEstimatorParams(segmentation_input='boxes').estimator_config() \
        .segment.erode_px == 0
    assert PoseEstimatorParams(segmentation_input='boxes', segment_erode_px=1) \
        .estimator_config().segment.erode_px == 1
    with pytest.raises(ParameterError, match="'segment_erode_px' = 21 is out of range"):
        PoseEstimatorParams(segment_erode_px=21)
    # the small components: by refinement (-1) unless set, to a fraction in [0, 1]
    assert PoseEstimatorParams().estimator_config().segment.min_component == -1.0
    assert PoseEstimatorParams(segment_min_component=0.5).estimator_config() \
        .segment.min_component == 0.5
    with pytest.raises(ParameterError, match=r"'segment_min_component' = -0.5 must be -1 "
                       r'\(by refinement\) or in \[0, 1\]'):
        PoseEstimatorParams(segment_min_component=-0.5)
    with pytest.raises(ParameterError, match="'segment_min_component' = 1.5 is out of range"):
        PoseEstimatorParams(segment_min_component=1.5)
    with pytest.raises(ParameterError, match="'sync_max_latency' = 0.0 is out of range"):
        PoseEstimatorParams(sync_max_latency=0.0)
    cfg = PoseEstimatorParams(refinement='icp', icp_iterations=5, num_hypotheses=32,
                              depth_tolerance=0.02).estimator_config()
    assert cfg.refinement == 'icp' and cfg.icp.iterations == 5
    assert cfg.hypotheses.num_hypotheses == 32 and cfg.hypotheses.depth_tolerance == 0.02
    assert PoseEstimatorParams().estimator_config() == EstimatorConfig(device='auto')
    with pytest.raises(ParameterError, match="'refinement'.*none, icp, hypotheses"):
        PoseEstimatorParams(refinement='fast')
    assert PoseEstimatorParams().input_qos == 'auto' and PoseEstimatorParams().publish_overlay
    for mode in ('sensor_data', 'reliable'):
        assert PoseEstimatorParams(input_qos=mode).input_qos == mode
    with pytest.raises(ParameterError, match="'input_qos'.*auto, sensor_data, reliable"):
        PoseEstimatorParams(input_qos='best_effort')
    with pytest.raises(ParameterError, match="'publish_overlay'"):
        PoseEstimatorParams(publish_overlay='yes')


class _EstimatorDouble:
    """Answers every segment with its mask centroid at 1 m (message-handling tests only)."""

    def __init__(self, config):
        self.config = config
        self.class_table = TABLE
        self.device = 'cpu'
        self.calls = 0

    def model_points(self, class_id):
        return np.zeros((10, 3), np.float32)

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        self.calls += 1
        est = [PoseEstimate(c, TABLE.names[c], np.eye(3), np.array([0.0, 0.0, 1.0]), 1.0,
                            1.0, 0.0, np.eye(3), np.zeros(3), i)
               for i, (c, _) in enumerate(segments)]
        return FrameResult(est, [], {'total': 0.0})


def _frame_msgs(frame_id='cam', size=(6, 8), encoding='16UC1', stamp=(5, 0)):
    header = Header(stamp=Time(sec=stamp[0], nanosec=stamp[1]), frame_id=frame_id)
    h, w = size
    depth = conv.depth_to_image(np.full((h, w), 1.0, np.float32), header, encoding)
    K = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    info = conv.matrix_to_camera_info(K, w, h, header)
    labels = np.zeros((h, w), np.int32)
    labels[1:4, 1:4] = 2
    return depth, info, conv.labels_to_image(labels, header, '16UC1')


def test_node_message_handling_in_process():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    node = PoseEstimatorNode(_EstimatorDouble, context=ctx)
    try:
        depth, info, mask = _frame_msgs()
        result = node.process(depth, info, mask)
        assert [e.class_id for e in result.estimates] == [1]
        bad_depth, _, _ = _frame_msgs()
        bad_depth.encoding = 'rgb8'
        assert node.process(bad_depth, info, mask) is None
        _, _, big_mask = _frame_msgs(size=(7, 8))
        assert node.process(depth, info, big_mask) is None
        _, other_info, _ = _frame_msgs(frame_id='other')
        assert node.process(depth, other_info, mask) is None
        zero_info = CameraInfo(header=info.header, width=8, height=6)
        assert node.process(depth, zero_info, mask) is None
        assert dict(node.stats.bad) == {'depth_encoding': 1, 'size_mismatch': 1,
                                        'frame_id_mismatch': 1, 'camera_info_intrinsics': 1}
        status = node.diagnostics()
        values = {kv.key: kv.value for kv in status.values}
        assert values['bad_depth_encoding'] == '1' and values['frames_processed'] == '1'
        assert status.level == b'\x01'  # WARN: bad input since the last report
        assert node.diagnostics().level == b'\x00'
        # the mailbox keeps only the newest frame
        node._stop = True
        with node._cv:
            node._cv.notify()
        node._worker.join(timeout=5)
        node._offer((depth, info, mask))
        node._offer((depth, info, mask))
        assert node.stats.counts['frames_dropped'] == 1
        # run-time parameter changes are validated
        res = node._on_set_parameters([Parameter('icp_iterations', value=500)])
        assert not res.successful and 'out of range' in res.reason
        res = node._on_set_parameters([Parameter('checkpoint', value='/x')])
        assert not res.successful and 'read-only' in res.reason
        res = node._on_set_parameters([Parameter('label_map', value=['1:nothing'])])
        assert not res.successful and "unknown class 'nothing'" in res.reason
        res = node._on_set_parameters([Parameter('label_map', value=['2:mug'])])
        assert res.successful
        node.process(depth, info, mask)
        assert node.process(depth, info, mask).estimates[0].name == 'mug'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_node_overlay_and_input_qos_in_process():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    node = PoseEstimatorNode(_EstimatorDouble, context=ctx)
    try:
        assert '/overlay' in {p.topic_name for p in node.publishers}  # from start-up
        depth, info, mask = _frame_msgs(size=(60, 320))
        frame = (*conv.image_to_depth(depth), conv.camera_info_to_matrix(info))
        drawn = []
        draw = node.overlay_image
        node.overlay_image = lambda *a: drawn.append(1) or draw(*a)
        result = node.process(depth, info, mask)
        assert not drawn  # no subscriber: the overlay costs nothing
        image = node.overlay_image(result, *frame)
        # the double puts every model point at (0, 0, 1 m): the principal point (160, 30)
        assert tuple(image[30, 160]) == class_bgr(result.estimates[0].class_id)
        plain = depth_colormap(frame[0], frame[1])
        assert np.any(image != plain)
        empty = node.overlay_image(FrameResult([], [], {}), *frame)
        np.testing.assert_array_equal(empty, plain)
        # input QoS: auto starts best effort (no publisher yet); a fixed mode is applied
        assert {r for _, r in node._inputs.values()} == {'best_effort'}
        assert node._on_set_parameters([Parameter('input_qos', value='reliable')]).successful
        node.follow_publishers()
        assert all(sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   and sub.qos_profile.depth == 5 for sub in node.subscriptions)
        values = {kv.key: kv.value for kv in node.diagnostics().values}
        assert values['input_qos_depth'] == values['input_qos_mask'] == 'reliable'
        assert not node._on_set_parameters([Parameter('input_qos', value='fast')]).successful
        # a failing graph query keeps the subscriptions as they are (a timer must not raise)
        assert node._on_set_parameters([Parameter('input_qos', value='auto')]).successful
        node.get_publishers_info_by_topic = lambda *a: (_ for _ in ()).throw(
            RuntimeError('rcl context invalid'))
        node.follow_publishers()
        assert {r for _, r in node._inputs.values()} == {'reliable'}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_node_startup_error_on_bad_label_map():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    try:
        with pytest.raises(StartupError, match="label_map.*unknown class 'nope'"):
            PoseEstimatorNode(_EstimatorDouble, context=ctx, parameter_overrides=[
                Parameter('label_map', Parameter.Type.STRING_ARRAY, ['1:nope'])])
        with pytest.raises(StartupError, match='icp_max_distance'):
            PoseEstimatorNode(_EstimatorDouble, context=ctx, parameter_overrides=[
                Parameter('icp_max_distance', value=2.0)])
    finally:
        rclpy.try_shutdown(context=ctx)


# -- over DDS, separate processes --------------------------------------------------------------
def _write_random_checkpoint(directory):
    import torch
    from cloudaae_ros.model.checkpoint import save_checkpoint
    from cloudaae_ros.model.network import CloudAAE, NetworkConfig
    from cloudaae_ros.training.config import portable_table
    torch.manual_seed(0)
    cfg = NetworkConfig(num_classes=len(TABLE), n_points=256, n_target=256, k=8,
                        edge_channels=(16, 16, 16, 32), latent_size=32, decoder_hidden=(32,),
                        head_hidden=(32,))
    config = {'network': cfg.to_dict(), 'classes': portable_table(TABLE)}
    save_checkpoint(directory, CloudAAE(cfg), config)
    return str(directory)


@pytest.fixture(scope='module')
def ros_env(tmp_path_factory):
    """Environment for the node processes and this process: own domain, large SHM."""
    tmp = tmp_path_factory.mktemp('ros_nodes')
    profile = tmp / 'fastdds.xml'
    profile.write_text(FASTDDS_PROFILE)
    extra = {'ROS_DOMAIN_ID': str(random.randint(100, 200)),
             'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile), 'PYTHONUNBUFFERED': '1',
             'OMP_NUM_THREADS': '1', 'RCUTILS_COLORIZED_OUTPUT': '0'}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in extra.items():
            mp.setenv(k, v)
        ckpt = str(default_checkpoint()) if BUNDLED else _write_random_checkpoint(tmp / 'ckpt')
        yield {'env': dict(os.environ), 'tmp': tmp, 'checkpoint': ckpt}


def _start(module, ros_env, log_name, *ros_args):
    log = open(ros_env['tmp'] / log_name, 'w')
    proc = subprocess.Popen([sys.executable, '-m', module, '--ros-args', *ros_args],
                            env=ros_env['env'], cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    proc.log_path = ros_env['tmp'] / log_name
    log.close()
    return proc


def _stop(proc):
    node_driver.stop_process(proc)
    return proc.log_path.read_text()


class Listener:
    """A test node recording every output of the estimator, spun on a thread."""

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node('test_listener', context=self.ctx)
        self.lock = threading.Lock()
        self.poses, self.gt, self.labels, self.per_class, self.markers = {}, {}, {}, {}, {}
        self.diagnostics = []
        sub = self.node.create_subscription
        sub(PoseArray, 'poses', self._keyed(self.poses), 50)
        sub(PoseArray, 'ground_truth/poses', self._keyed(self.gt), 50)
        sub(MarkerArray, 'markers', self._on_markers, 50)
        sub(String, 'ground_truth/labels', self._on_labels, 50)
        sub(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        for name in TABLE.names:
            sub(PoseStamped, f'pose/{name}', self._on_class(name), 50)
        self.pubs = {k: self.node.create_publisher(t, k, 10) for k, t in (
            ('depth', Image), ('camera_info', CameraInfo), ('mask', Image))}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    @staticmethod
    def key(header):
        return (header.stamp.sec, header.stamp.nanosec)

    def _keyed(self, store):
        def callback(msg):
            with self.lock:
                store[self.key(msg.header)] = msg
        return callback

    def _on_markers(self, msg):
        if msg.markers:
            with self.lock:
                self.markers[self.key(msg.markers[0].header)] = msg

    def _on_labels(self, msg):
        data = json.loads(msg.data)
        with self.lock:
            self.labels[tuple(data['stamp'])] = data

    def _on_class(self, name):
        def callback(msg):
            with self.lock:
                self.per_class.setdefault((self.key(msg.header), name), []).append(msg)
        return callback

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name.startswith('pose_estimator'):
                with self.lock:
                    self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def wait(self, predicate, timeout):
        return node_driver.wait_locked(self.lock, predicate, timeout, period=0.05)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def estimator(ros_env):
    """The real pose_estimator process (bundled or random-init checkpoint, CPU)."""
    proc = _start('cloudaae_ros.ros.pose_estimator_node', ros_env, 'pose_estimator.log',
                  '--params-file', str(REPO / 'config' / 'pose_estimator.yaml'),
                  '-p', f'checkpoint:={ros_env["checkpoint"]}', '-p', 'device:=cpu',
                  '-p', 'diagnostics_period:=0.5', '-p', 'min_segment_points:=20')
    yield proc
    log = _stop(proc)
    assert 'Traceback' not in log, log


@pytest.fixture(scope='module')
def listener(ros_env, estimator):
    """The recording test node (in this process, on the module's domain)."""
    lst = Listener()
    assert lst.wait(lambda: lst.diagnostics, 30), 'pose_estimator did not come up: ' + \
        estimator.log_path.read_text()
    yield lst
    lst.close()


def _answered(lst):
    """Stamps answered on poses with their ground truth known."""
    return [k for k in lst.poses if k in lst.labels and k in lst.gt]


@pytest.mark.ros
@pytest.mark.parametrize('encoding', ['16UC1', '32FC1'])
def test_scene_player_to_estimator(ros_env, estimator, listener, encoding):
    frame_id = f'test_cam_{encoding.lower()}'
    player = _start('cloudaae_ros.ros.scene_player_node', ros_env, f'player_{encoding}.log',
                    '--params-file', str(REPO / 'config' / 'scene_player.yaml'),
                    '-p', f'depth_encoding:={encoding}', '-p', f'frame_id:={frame_id}',
                    '-p', 'rate_hz:=3.0')
    dataset = BopDataset(data_path('demo_scenes'))
    all_classes = {TABLE.names[obj_id_to_class_id(g.obj_id)] for s in dataset.scene_ids()
                   for i in dataset.image_ids(s) for g in dataset.load_frame(s, i).gts}
    lst = listener

    def mine():
        return [k for k in _answered(lst) if lst.poses[k].header.frame_id == frame_id]

    def covered():
        seen = {name for k in mine() for name in lst.labels[k]['classes']
                if (k, name) in lst.per_class}
        return seen >= all_classes
    try:
        ok = lst.wait(covered, 40)
    finally:
        log = _stop(player)
    assert 'Traceback' not in log, log
    correct = []
    with lst.lock:
        stamps = mine()
        assert ok, f'answered {len(stamps)} frames; estimator log:\n' + \
            estimator.log_path.read_text()[-3000:]
        for k in stamps:
            poses, gt, labels = lst.poses[k], lst.gt[k], lst.labels[k]
            assert poses.header.frame_id == gt.header.frame_id == labels['frame_id']
            assert len(poses.poses) == len(gt.poses) == len(labels['classes'])
            for name in set(labels['classes']):
                for msg in lst.per_class.get((k, name), []):
                    assert msg.header.frame_id == frame_id and Listener.key(msg.header) == k
            if k in lst.markers:
                markers = lst.markers[k].markers
                assert markers[0].action == Marker.DELETEALL
                assert len(markers) == 1 + 2 * len(gt.poses)
            if BUNDLED:
                for name, gt_pose in zip(labels['classes'], gt.poses):
                    errors = [_pose_error(name, m, gt_pose)
                              for m in lst.per_class.get((k, name), [])]
                    if errors:
                        (trans, surface), diameter = min(errors), MODELS[name][1]
                        assert trans < 0.10, (name, trans)  # on the object
                        correct.append(surface < 0.1 * diameter)
        if TRAINED:  # ADD-S: the surface in place (ADD would also need what depth cannot see)
            assert np.mean(correct) >= 0.8, f'ADD-S accuracy {np.mean(correct):.2f}'


def _pose_error(name, est_msg, gt_pose):
    """Translation error (m) and ADD-S error (m) of an estimate against ground truth."""
    R, t = conv.msg_to_pose(est_msg)
    R_gt, t_gt = conv.msg_to_pose(gt_pose)
    points = MODELS[name][0]
    return float(np.linalg.norm(t - t_gt)), float(adds(R, t, R_gt, t_gt, points))


def _publish_frame(lst, depth, info, mask):
    for key, msg in (('camera_info', info), ('mask', mask), ('depth', depth)):
        lst.pubs[key].publish(msg)


@pytest.mark.ros
def test_malformed_messages_survived(ros_env, estimator, listener):
    lst = listener
    assert lst.wait(lambda: all(p.get_subscription_count() > 0 for p in lst.pubs.values()),
                    10)
    time.sleep(0.5)
    frame = BopDataset(data_path('demo_scenes')).load_frame(1, 0)
    now = lst.node.get_clock().now().to_msg()

    def msgs(offset, frame_id='cam_malformed'):
        # every other pixel (K halved): 320x240 images stay small on any DDS transport
        header = Header(stamp=Time(sec=now.sec + offset, nanosec=now.nanosec),
                        frame_id=frame_id)
        return list(conv.frame_to_messages(frame, header, step=2))
    bad_encoding = msgs(1)
    bad_encoding[0].encoding = 'rgb8'
    small_mask = msgs(2)
    small_mask[2] = conv.labels_to_image(np.zeros((10, 10), np.int32), small_mask[2].header)
    zero_k = msgs(3)
    zero_k[1].k, zero_k[1].p = [0.0] * 9, [0.0] * 12  # uncalibrated (REP 104)
    truncated = msgs(4)
    truncated[0].data = bytes(truncated[0].data)[:1000]
    for bad in (bad_encoding, small_mask, zero_k, truncated):
        _publish_frame(lst, *bad)
        time.sleep(0.3)
    good = msgs(5)
    key = Listener.key(good[0].header)
    for _ in range(3):  # best-effort input: resend until answered
        _publish_frame(lst, *good)
        if lst.wait(lambda: key in lst.poses, 10):
            break
    assert estimator.poll() is None, estimator.log_path.read_text()
    with lst.lock:
        assert key in lst.poses, estimator.log_path.read_text()[-3000:]
        assert len(lst.poses[key].poses) == len(frame.gts)
        assert lst.poses[key].header.frame_id == 'cam_malformed'
        assert not any(Listener.key(b[0].header) in lst.poses
                       for b in (bad_encoding, small_mask, zero_k, truncated))

    def counted():
        last = lst.diagnostics[-1] if lst.diagnostics else {}
        return all(int(last.get(f'bad_{k}', 0)) >= 1 for k in (
            'depth_encoding', 'depth_truncated', 'size_mismatch', 'camera_info_intrinsics'))
    assert lst.wait(counted, 5), lst.diagnostics[-1]
    log = estimator.log_path.read_text()
    assert "unsupported depth encoding 'rgb8'" in log
    assert 'camera_info K is all zeros' in log and 'must agree' in log


@pytest.mark.ros
def test_runtime_parameter_changes(ros_env, estimator, listener):
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(listener.node, 'pose_estimator')
    assert client.wait_for_services(timeout_sec=10)

    def set_params(params):
        future = client.set_parameters(params)
        assert listener.wait(future.done, 10)
        return future.result().results
    bad = set_params([Parameter('icp_iterations', value=1000)])
    assert not bad[0].successful and 'out of range' in bad[0].reason
    ro = set_params([Parameter('checkpoint', value='/elsewhere')])
    assert not ro[0].successful
    good = set_params([Parameter('sync_slop', value=0.02)])
    assert good[0].successful


@pytest.mark.ros
def test_bad_start_up_exits_with_one_clear_line(ros_env, tmp_path):
    estimator = 'cloudaae_ros.ros.pose_estimator_node'
    player = 'cloudaae_ros.ros.scene_player_node'
    cases = [
        (estimator, ['-p', 'icp_iterations:=1000'], 'icp_iterations'),
        (estimator, ['-p', 'refinement:=fast'], 'refinement'),
        (estimator, ['-p', 'depth_min:=6.0'], 'depth_min < depth_max'),
        (estimator, ['-p', f'checkpoint:={tmp_path / "missing"}'], 'cannot load checkpoint'),
        (player, ['-p', 'depth_encoding:=rgb8'], 'depth_encoding'),
        (player, ['-p', f'dataset:={tmp_path / "none"}'], 'BOP dataset root not found'),
    ]
    procs = [(subprocess.Popen([sys.executable, '-m', module, '--ros-args', *args],
                               env=ros_env['env'], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True), expected)
             for module, args, expected in cases]
    for proc, expected in procs:
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 1, out
        assert expected in out and 'cannot start' in out, out
        assert 'Traceback' not in out, out
