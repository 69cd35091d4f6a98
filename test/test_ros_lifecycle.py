# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose_estimator as a managed (lifecycle) node.

In process: deactivation while a frame is in flight returns only after that frame is
answered, and an inactive node publishes nothing. Over DDS (``ros``): a pose_estimator
process started with ``autostart false`` is walked through its lifecycle services from the
test's node: a bad parameter fails configure with one line and the node stays alive and
unconfigured; once fixed, configure -> activate -> deactivate -> activate -> deactivate ->
cleanup -> shutdown, frames answered only while active and the topics gone after cleanup.
"""

from pathlib import Path
import random
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('lifecycle_msgs.msg')

from builtin_interfaces.msg import Time  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table  # noqa: E402
from cloudaae_ros.inference.estimator import FrameResult, PoseEstimate  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import PoseEstimatorNode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TABLE = default_class_table()
NODE = 'pose_estimator'


class _SlowEstimator:
    """Takes 0.5 s per frame and records when it starts and ends."""

    def __init__(self, config):
        self.config = config
        self.class_table = TABLE
        self.device = 'cpu'
        self.events = []
        self.started = threading.Event()

    def model_points(self, class_id):
        return np.zeros((4, 3), np.float32)

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        self.events.append('frame_start')
        self.started.set()
        time.sleep(0.5)
        self.events.append('frame_end')
        return FrameResult([PoseEstimate(c, TABLE.names[c], np.eye(3), np.array([0, 0, 1.0]),
                                         1.0, 1.0, 0.0, np.eye(3), np.zeros(3), i)
                            for i, (c, _) in enumerate(segments)], [], {'total': 0.5})

    def close(self):
        self.events.append('close')


def _msgs():
    header = Header(stamp=Time(sec=3), frame_id='cam')
    depth = conv.depth_to_image(np.full((8, 8), 1.0, np.float32), header, '16UC1')
    info = conv.matrix_to_camera_info(np.array([[50.0, 0, 4], [0, 50.0, 4], [0, 0, 1]]), 8, 8,
                                      header)
    labels = np.zeros((8, 8), np.int32)
    labels[2:7, 2:7] = 1
    return depth, info, conv.labels_to_image(labels, header, '16UC1')


def test_deactivate_answers_the_frame_in_flight_then_publishes_nothing(monkeypatch):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    node = PoseEstimatorNode(_SlowEstimator, context=ctx, parameter_overrides=[
        Parameter('min_segment_points', value=10)])
    try:
        published = []
        monkeypatch.setattr(node.outputs.poses, 'publish',
                            lambda msg: published.append(list(node.estimator.events)))
        node._offer(_msgs())
        assert node.estimator.started.wait(5)
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        # the frame in flight was answered before deactivate returned
        assert published == [['frame_start', 'frame_end']] and not list(node.subscriptions)
        assert node.process(*_msgs()) is not None and len(published) == 1  # inactive: silent
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert {s.topic_name for s in node.subscriptions} >= {'/depth', '/mask'}
        node.process(*_msgs())
        assert len(published) == 2
        estimator = node.estimator
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert estimator.events[-1] == 'close' and node.estimator is None
        kept = ('/rosout', '/parameter', f'/{NODE}/transition')
        assert all(p.topic_name.startswith(kept) for p in node.publishers)
        assert node.process(*_msgs()) is None  # unconfigured: nothing to estimate with
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_unconfigured_node_refuses_configure_then_accepts_a_fixed_parameter(capfd):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    node = PoseEstimatorNode(_SlowEstimator, context=ctx, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('icp_iterations', value=0),
        Parameter('label_map', value=['1:nope'])])
    try:
        assert node.estimator is None and not list(node.subscriptions)
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        err = capfd.readouterr().err
        assert err.count('configure failed') == 1 and "'icp_iterations'" in err, err
        assert node.set_parameters([Parameter('icp_iterations', value=5)])[0].successful
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert "unknown class 'nope'" in capfd.readouterr().err
        assert node.estimator is None  # the refused configure freed what it had loaded
        node.set_parameters([Parameter('label_map', value=['1:' + TABLE.names[0]])])
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.params.icp_iterations == 5 and not list(node.subscriptions)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- over DDS, a separate process -------------------------------------------------------------
def _answered(driver, frame, stamp, timeout):
    driver.send(frame, stamp)
    return driver.wait(lambda: stamp in driver.answers, timeout)


def _play(driver, frame, stamp):
    """Send a frame to an active node (resent if lost); return True when answered."""
    return driver.send_until(frame, 'answers', 30.0, stamp) is not None


@pytest.mark.ros
@needs_model
def test_lifecycle_transitions_over_services(tmp_path):
    args = ('-p', 'device:=cpu', '-p', 'autostart:=false', '-p', 'depth_min:=6.0',
            '-p', 'min_segment_points:=20', '-p', 'publish_overlay:=false',
            '-p', 'refinement:=icp')
    with node_driver.pose_estimator_process(
            tmp_path, lambda: node_driver.DetectionDriver('lifecycle_driver'), args) as run:
        _walk(run['driver'], run['proc'], run['log'])
    assert run['proc'].returncode == 0, run['log'].read_text()


def _walk(driver, proc, log_path):
    frame = node_driver.sequence_frames()[0]
    assert driver.get_state(NODE) == 'unconfigured'
    # depth_min 6.0 >= depth_max 5.0: configure fails, one line, the process lives on
    assert driver.change_state(NODE, Transition.TRANSITION_CONFIGURE) is False
    assert driver.get_state(NODE) == 'unconfigured' and proc.poll() is None
    lines = [line for line in log_path.read_text().splitlines() if 'configure failed' in line]
    assert len(lines) == 1 and 'depth_min < depth_max' in lines[0], lines
    (fixed,) = driver.set_parameters(NODE, depth_min=0.1)
    assert fixed.successful, fixed.reason
    assert driver.change_state(NODE, Transition.TRANSITION_CONFIGURE) is True
    assert driver.get_state(NODE) == 'inactive'
    stamp = 500 * 10**9
    assert not _answered(driver, frame, stamp, 2.0)  # inactive: no subscription, no answer
    for k in range(2):  # activate -> answered; deactivate -> not
        assert driver.change_state(NODE, Transition.TRANSITION_ACTIVATE) is True
        assert driver.get_state(NODE) == 'active'
        assert driver.wait(lambda: all(p.get_subscription_count() > 0
                                       for p in driver.pubs.values()), 10.0)
        stamp += 10**9
        assert _play(driver, frame, stamp), log_path.read_text()
        assert driver.change_state(NODE, Transition.TRANSITION_DEACTIVATE) is True
        assert driver.get_state(NODE) == 'inactive'
        stamp += 10**9
        assert not _answered(driver, frame, stamp, 2.0)
    assert driver.node.count_subscribers('/depth') == 0
    assert driver.change_state(NODE, Transition.TRANSITION_CLEANUP) is True
    assert driver.get_state(NODE) == 'unconfigured'
    assert driver.wait(lambda: driver.node.count_publishers('/poses') == 0
                       and driver.node.count_publishers('/detections') == 0, 5.0)
    assert driver.change_state(NODE, Transition.TRANSITION_UNCONFIGURED_SHUTDOWN) is True
    assert driver.get_state(NODE) == 'finalized' and proc.poll() is None
