# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object frames for /tf (:mod:`cloudaae_ros.ros.tf_conversions`).

Child frame names (track ids, indices, the prefix, refusals), the transform of each estimate
against its pose (the quaternion turns the model points as R does), and the publisher the
node creates: /tf with the broadcaster's QoS, received over DDS by a subscriber with
tf2_ros's listener QoS.
"""

import random
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytest.importorskip('tf2_msgs.msg')

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from cloudaae_ros.geometry.rotations import (axis_angle_to_matrix,  # noqa: E402
                                             quaternion_to_matrix)
from cloudaae_ros.inference.results import PoseEstimate  # noqa: E402
from cloudaae_ros.ros import tf_conversions as tfc  # noqa: E402


def _estimate(name='003_cracker_box', track_id=-1, t=(0.1, -0.05, 0.9), axis=(0.3, -0.2, 0.5)):
    R = axis_angle_to_matrix(np.array(axis))
    return PoseEstimate(2, name, R, np.array(t, dtype=np.float64), 0.8, 1.0, 0.0, R,
                        np.zeros(3), 0, track_id)


def _header(frame_id='camera_depth_optical_frame'):
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = 1234, 567890
    return header


def test_child_frames_use_track_ids_or_indices():
    tracked = [_estimate('a', 7), _estimate('b', 3), _estimate('a', 12)]
    assert tfc.child_frame_ids(tracked, 'cloudaae/') == ['cloudaae/a_7', 'cloudaae/b_3',
                                                         'cloudaae/a_12']
    untracked = [_estimate('a'), _estimate('b'), _estimate('a')]
    assert tfc.child_frame_ids(untracked) == ['a_0', 'b_1', 'a_2']
    mixed = [_estimate('a', 0), _estimate('a'), _estimate('a', 2), _estimate('a')]
    names = tfc.child_frame_ids(mixed)
    assert names == ['a_0', 'a_1', 'a_2', 'a_3'] and len(set(names)) == 4
    assert tfc.child_frame_ids([]) == []


def test_prefix_refusals():
    with pytest.raises(ValueError, match="must not start with '/'"):
        tfc.check_tf_prefix('/cloudaae/')
    with pytest.raises(ValueError, match='whitespace'):
        tfc.check_tf_prefix('my objects/')
    with pytest.raises(TypeError, match='must be a str'):
        tfc.child_frame_ids([_estimate()], None)
    assert tfc.check_tf_prefix('') == ''


def test_transforms_carry_the_poses_and_the_depth_header():
    estimates = [_estimate('a', 4, t=(0.2, 0.1, 1.1), axis=(2.0, 0.5, -1.0)),
                 _estimate('b', 9, t=(-0.3, 0.0, 0.7), axis=(0.0, 3.0, 0.1))]
    header = _header()
    msg = tfc.estimates_to_tf(estimates, header, 'p_')
    assert [tr.child_frame_id for tr in msg.transforms] == ['p_a_4', 'p_b_9']
    pts = np.random.default_rng(0).normal(size=(20, 3))
    for tr, e in zip(msg.transforms, estimates):
        assert tr.header == header  # parent = the depth frame, stamp of the depth image
        q = tr.transform.rotation
        R = quaternion_to_matrix(np.array([q.x, q.y, q.z, q.w]))
        np.testing.assert_allclose(pts @ R.T, pts @ e.R.T, atol=1e-12)
        v = tr.transform.translation
        np.testing.assert_allclose([v.x, v.y, v.z], e.t, atol=0)
    assert tfc.estimates_to_tf([], header).transforms == []


def test_refusals_name_the_problem():
    with pytest.raises(ValueError, match='empty frame_id'):
        tfc.estimates_to_tf([_estimate()], _header(''))
    with pytest.raises(ValueError, match='finite'):
        tfc.estimates_to_tf([_estimate(t=(0.0, np.nan, 1.0))], _header())
    with pytest.raises(ValueError, match='child_frame_id must not be empty'):
        tfc.estimate_to_transform(_estimate(), _header(), '')


def test_broadcaster_qos():
    qos = tfc.TF_QOS
    assert (qos.depth, qos.history, qos.reliability, qos.durability) == (
        100, HistoryPolicy.KEEP_LAST, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert tfc.TF_TOPIC == '/tf'


@pytest.mark.ros
def test_the_publisher_reaches_a_tf_listener_over_dds():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from tf2_msgs.msg import TFMessage

    domain = random.randint(201, 230)
    contexts = [rclpy.Context(), rclpy.Context()]
    for ctx in contexts:
        rclpy.init(context=ctx, domain_id=domain)
    try:
        # a namespaced node: /tf is absolute, the listener finds it all the same
        pub_node = rclpy.create_node('estimator', namespace='robot', context=contexts[0])
        sub_node = rclpy.create_node('listener', context=contexts[1])
        pub = tfc.create_tf_publisher(pub_node)
        assert pub.topic_name == '/tf'
        got = []
        # tf2_ros.TransformListener's QoS: keep last 100, reliable, volatile
        sub_node.create_subscription(TFMessage, 'tf', got.append, QoSProfile(depth=100))
        executors = [SingleThreadedExecutor(context=c) for c in contexts]
        executors[0].add_node(pub_node)
        executors[1].add_node(sub_node)
        sent = tfc.estimates_to_tf([_estimate('a', 1), _estimate('b', 2)], _header(), 'x/')
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            pub.publish(sent)
            for ex in executors:
                ex.spin_once(timeout_sec=0.05)
        assert got and got[0] == sent
    finally:
        for ctx in contexts:
            ctx.try_shutdown()
