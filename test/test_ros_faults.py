# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Deployment faults of the pose_estimator node (issue 20): late masks, shutdown, markers.

- The ``ros`` test runs the real node as a separate process over Fast DDS (own
  ROS_DOMAIN_ID, bundled large-image profile) and sends depth and camera_info at 30 Hz with a
  mask for every tenth frame, first with its depth, then 250 ms after it (a slow
  segmentation network): the late masks must be answered about as often as the on-time
  ones. The counts are printed (``pytest -s``).
- The in-process tests build the node with a stand-in estimator: shutdown while a frame is
  in flight, and the marker points cached per class.
"""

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
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from cloudaae_ros.data.object_models import (default_class_table,  # noqa: E402
                                             subsample_evenly)
from cloudaae_ros.inference.estimator import FrameResult, PoseEstimate  # noqa: E402
from cloudaae_ros.resources import use_large_image_transport  # noqa: E402

from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros import marker_conversions as marker_conv  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import PoseEstimatorNode  # noqa: E402

import node_driver  # noqa: E402
from node_driver import BUNDLED  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TABLE = default_class_table()
#: depth / camera_info rate (Hz), a mask for every MASK_EVERY-th frame, masks per condition
RATE_HZ, MASK_EVERY, MASKS = 30.0, 10, 24
#: mask latency (s) of the late condition; the issue's measured case
LATE_S = 0.25


# -- over DDS: the node in its own process ---------------------------------------------------
@pytest.fixture(scope='module')
def dds(tmp_path_factory):
    """The pose_estimator process (refinement none: the synchroniser is tested) and a Driver."""
    tmp = tmp_path_factory.mktemp('faults')
    extra = {'ROS_DOMAIN_ID': str(random.randint(100, 200)), 'PYTHONUNBUFFERED': '1',
             'OMP_NUM_THREADS': '1', 'RCUTILS_COLORIZED_OUTPUT': '0'}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in extra.items():
            mp.setenv(k, v)
        mp.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
        use_large_image_transport(os.environ)
        log_path = tmp / 'pose_estimator.log'
        with open(log_path, 'w') as log:
            proc = subprocess.Popen(
                [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args',
                 '-p', 'device:=cpu', '-p', 'diagnostics_period:=0.5',
                 '-p', 'refinement:=none', '-p', 'publish_markers:=false',
                 '-p', 'publish_overlay:=false', '-p', 'min_segment_points:=20'],
                env=dict(os.environ), cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        driver = node_driver.Driver('faults_driver')
        try:
            assert driver.wait_for_estimator(60), log_path.read_text()
            time.sleep(0.5)
            yield {'proc': proc, 'driver': driver, 'log': log_path}
        finally:
            driver.close()
            node_driver.stop_process(proc)
            assert 'Traceback' not in log_path.read_text()


def _send_stream(driver, frames, mask_latency, masks):
    """Publish depth + camera_info at RATE_HZ and every MASK_EVERY-th frame's mask
    ``mask_latency`` s after its depth (0: just before it, as a camera driver would).

    Returns:
        list of int stamps (ns) of the frames that had a mask.

    """
    period, stamps, pending = 1.0 / RATE_HZ, [], []  # pending: (due monotonic s, stamp, mask)
    start = next_t = time.monotonic()
    i = 0
    while len(stamps) < masks or pending:
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            _, stamp, mask = pending.pop(0)
            mask.header.stamp.sec, mask.header.stamp.nanosec = divmod(stamp, 10**9)
            driver.pubs['mask'].publish(mask)
        if now >= next_t and len(stamps) < masks:
            depth, info, mask = frames[i % len(frames)][:3]
            stamp = driver.now_ns()
            for msg in (depth, info, mask):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            if i % MASK_EVERY == 0:
                stamps.append(stamp)
                if mask_latency <= 0:
                    driver.pubs['mask'].publish(mask)
                else:
                    pending.append((now + mask_latency, stamp, mask))
            driver.pubs['camera_info'].publish(info)
            driver.pubs['depth'].publish(depth)
            i += 1
            next_t = start + i * period
        time.sleep(0.002)
    return stamps


@pytest.mark.ros
@pytest.mark.skipif(not BUNDLED, reason='needs the bundled model models/ycbv_default')
def test_late_masks_are_answered_like_on_time_masks(dds):
    driver = dds['driver']
    frames = node_driver.demo_frames(frame_id='faults_cam', step=4)  # 160x120: light on DDS
    answered = {}
    for name, latency in (('on_time', 0.0), ('late', LATE_S)):
        stamps = _send_stream(driver, frames, latency, MASKS)
        driver.wait(lambda: stamps[-1] in driver.answers, 3.0)
        with driver.lock:
            answered[name] = sum(s in driver.answers for s in stamps)
    print(f'\nmasks answered of {MASKS}: on time {answered["on_time"]}, '
          f'{1000 * LATE_S:.0f} ms late {answered["late"]}')
    assert dds['proc'].poll() is None, dds['log'].read_text()
    assert answered['on_time'] >= 0.5 * MASKS, (answered, dds['log'].read_text()[-3000:])
    assert answered['late'] >= 0.9 * answered['on_time'], answered


# -- in process, with a stand-in estimator ----------------------------------------------------
class _Estimator:
    """Poses each segment at (0, 0, 1 m), rotated 90 degrees about z; records K per frame."""

    def __init__(self, config):
        self.config = config
        self.class_table = TABLE
        self.device = 'cpu'
        self.Ks = []
        self.points = {}

    def model_points(self, class_id):
        """(N, 3) float32 metres: a small class-dependent cloud (the same array each call)."""
        if class_id not in self.points:
            rng = np.random.default_rng(class_id)
            self.points[class_id] = rng.uniform(-0.05, 0.05, (800, 3)).astype(np.float32)
        return self.points[class_id]

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        self.Ks.append(np.array(K))
        R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
        est = [PoseEstimate(c, TABLE.names[c], R, np.array([0.01 * i, 0.0, 1.0]), 0.9, 0.9,
                            0.0, np.eye(3), np.zeros(3), i) for i, (c, _) in enumerate(segments)]
        return FrameResult(est, [], {'total': 0.0})


def _msgs(size=(12, 16), labels=(2, 5)):
    """(depth, camera_info, mask) of a flat scene 1 m away with one square per label."""
    header = Header(stamp=Time(sec=7, nanosec=0), frame_id='cam')
    h, w = size
    mask = np.zeros((h, w), np.int32)
    for i, label in enumerate(labels):
        mask[1:6, 1 + 7 * i:6 + 7 * i] = label
    K = np.array([[100.0, 0, w / 2], [0, 100.0, h / 2], [0, 0, 1]])
    return (conv.depth_to_image(np.full((h, w), 1.0, np.float32), header, '16UC1'),
            conv.matrix_to_camera_info(K, w, h, header),
            conv.labels_to_image(mask, header, '16UC1'))


@pytest.fixture
def make_node():
    """Build in-process nodes on a fresh context (each destroyed at the end if still alive)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    nodes = []

    def make(factory=_Estimator, **params):
        node = PoseEstimatorNode(factory, context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in {'min_segment_points': 10, **params}.items()])
        nodes.append(node)
        return node
    yield make
    for node in nodes:
        if not getattr(node, '_closed', False):
            node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_rectified_camera_info_gives_p_and_distorted_k_warns(make_node, capfd):
    node = make_node()
    depth, info, mask = _msgs()
    P = np.array([[80.0, 0, 7.0, 0], [0, 82.0, 5.5, 0], [0, 0, 1, 0]])
    info.p, info.d = P.reshape(12).tolist(), [0.1, 0.0, 0.0, 0.0, 0.0]
    node.process(depth, info, mask)
    np.testing.assert_array_equal(node.estimator.Ks[-1], P[:, :3])  # rectified: P
    assert 'does not undistort' not in capfd.readouterr().err
    assert node._on_set_parameters([Parameter('camera_matrix', value='K')]).successful
    node.process(depth, info, mask)
    np.testing.assert_array_equal(node.estimator.Ks[-1], conv.camera_info_to_matrix(info, 'K'))
    err = capfd.readouterr().err
    assert 'camera_info has distortion D = [0.1, 0.0, 0.0, 0.0, 0.0]' in err
    assert 'does not undistort' in err and node.stats.counts['frames_processed'] == 2
    assert not node._on_set_parameters([Parameter('camera_matrix', value='R')]).successful


class _SlowEstimator(_Estimator):
    """Takes ``seconds`` per frame; records when frames and close() start and end."""

    seconds = 1.2

    def __init__(self, config):
        super().__init__(config)
        self.started, self.events = threading.Event(), []

    def estimate_frame(self, *args, **kwargs):
        self.events.append('frame_start')
        self.started.set()
        time.sleep(self.seconds)
        result = super().estimate_frame(*args, **kwargs)
        self.events.append('frame_end')
        return result

    def close(self):
        self.events.append('close')


def test_destroy_node_waits_for_the_frame_in_flight_and_publishes_nothing(
        make_node, monkeypatch, capfd):
    import cloudaae_ros.ros.pose_estimator_node as node_module
    monkeypatch.setattr(node_module, 'SHUTDOWN_LOG_PERIOD', 0.3)
    node = make_node(_SlowEstimator)
    published, destroying = [], threading.Event()
    for pub in (node.pub_poses, node.pub_markers, node.pub_diag, *node.pub_class.values()):
        def record(msg, _publish=pub.publish, _topic=pub.topic_name):
            published.append((_topic, destroying.is_set()))
            _publish(msg)
        monkeypatch.setattr(pub, 'publish', record)
    node._offer(_msgs())
    assert node.estimator.started.wait(5)
    destroying.set()
    node.destroy_node()  # the frame is in flight: it must end before the estimator closes
    assert node.estimator.events == ['frame_start', 'frame_end', 'close']
    assert not node._worker.is_alive()
    assert not [p for p in published if p[1]], published  # nothing after destroy began
    assert 'waiting for the frame in flight' in capfd.readouterr().err
    assert node.stats.counts['frames_processed'] == 1 and not node.stats.bad
    before = len(published)
    node.publish_diagnostics()  # a late timer tick or a second destroy: no-op, no raise
    node.destroy_node()
    assert node.estimator.events.count('close') == 1 and len(published) == before


def test_markers_reuse_class_points_and_show_the_model_at_the_pose(make_node, monkeypatch):
    node = make_node()
    built = []
    to_msgs = marker_conv.points_to_msgs
    monkeypatch.setattr(marker_conv, 'points_to_msgs', lambda *a, **k: built.append(1) or to_msgs(
        *a, **k))
    arrays = []
    monkeypatch.setattr(node.pub_markers, 'publish', arrays.append)
    depth, info, mask = _msgs(labels=(2, 5))
    results = [node.process(depth, info, mask) for _ in range(3)]
    assert len(arrays) == 3 and len(built) == 2  # one build per class, not per estimate
    for array, result in zip(arrays, results):
        models = [m for m in array.markers if m.ns == 'models']
        assert len(models) == len(result.estimates) == 2
        for marker, e in zip(models, result.estimates):
            R, t = conv.msg_to_pose(marker.pose)
            drawn = np.array([[p.x, p.y, p.z] for p in marker.points]) @ R.T + t
            model = node.estimator.model_points(e.class_id).astype(np.float64)
            expected = subsample_evenly(model, 500) @ e.R.T + e.t
            np.testing.assert_allclose(drawn, expected, atol=1e-9)
            assert marker.header.stamp == depth.header.stamp
    for a, b in zip(arrays[0].markers[1::2], arrays[2].markers[1::2]):
        assert a.points is b.points  # the same Point objects in every frame
