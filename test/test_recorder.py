# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``record``: the estimator's outputs over DDS -> a rosbag2, read back unchanged.

A publisher node stands in for the estimator (poses, detections, the latched label_info, a
``pose/<class>`` topic, /tf, and a topic that is not an output); the recorder, started
after the latched message was sent, records every output message, none of the other topic,
with vision_msgs definitions whose type hashes are upstream Jazzy's.
"""

import os
import random
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('vision_msgs.msg')
pytest.importorskip('tf2_msgs.msg')

from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TransformStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402
from vision_msgs.msg import (Detection3D, Detection3DArray, LabelInfo,  # noqa: E402
                             VisionClass)

from cloudaae_ros import cli  # noqa: E402
from cloudaae_ros.data.bop_bags import bag_topics, read_bag  # noqa: E402
from cloudaae_ros.ros import recorder  # noqa: E402
from cloudaae_ros.ros.publishing import LATCHED  # noqa: E402
from cloudaae_ros.ros.tf_conversions import TF_QOS  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DETECTION3D_ARRAY_RIHS01 = \
    'RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018'


class FakeEstimator(Node):
    """Publishes one message of each output on demand."""

    def __init__(self, **kwargs):
        super().__init__('pose_estimator', **kwargs)
        self.pubs = {
            'poses': self.create_publisher(PoseArray, 'poses', 10),
            'detections': self.create_publisher(Detection3DArray, 'detections', 10),
            'pose/mug': self.create_publisher(PoseStamped, 'pose/mug', 10),
            '/tf': self.create_publisher(TFMessage, '/tf', TF_QOS),
            'chatter': self.create_publisher(String, 'chatter', 10)}
        self.label_info = self.create_publisher(LabelInfo, 'label_info', LATCHED)
        self.label_info.publish(LabelInfo(class_map=[VisionClass(class_id=3,
                                                                 class_name='mug')]))

    def messages(self, k):
        pose = Pose()
        pose.position.x = 0.1 * k
        poses = PoseArray(poses=[pose])
        poses.header.stamp.sec = k
        det = Detection3DArray(header=poses.header, detections=[Detection3D(id=str(k))])
        tf = TFMessage(transforms=[TransformStamped(header=poses.header,
                                                    child_frame_id=f'mug_{k}')])
        return {'poses': poses, 'detections': det, '/tf': tf, 'chatter': String(data='x'),
                'pose/mug': PoseStamped(header=poses.header, pose=pose)}

    def publish(self, k):
        sent = self.messages(k)
        for name, msg in sent.items():
            self.pubs[name].publish(msg)
        return sent


def test_recorded_outputs_come_back_unchanged(tmp_path):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    path = tmp_path / 'outputs'
    try:
        fake = FakeEstimator(context=ctx, namespace='robot')
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(fake)
        for _ in range(5):
            executor.spin_once(timeout_sec=0.05)  # the latched message is out before
        recording = recorder.Recording(path)
        node = recorder.RecorderNode(recording, context=ctx, namespace='robot')
        executor.add_node(node)
        deadline = time.monotonic() + 20
        while len(node._subs) < 6 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert sorted(node._subs) == ['/robot/detections', '/robot/label_info',
                                      '/robot/pose/mug', '/robot/poses', '/tf']
        time.sleep(1.0)  # the subscriptions match
        for _ in range(10):
            executor.spin_once(timeout_sec=0.05)
        sent = [fake.publish(k) for k in range(3)]
        end = time.monotonic() + 3
        while time.monotonic() < end and sum(recording.counts.values()) < 13:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        recording.close()
    finally:
        rclpy.try_shutdown(context=ctx)
    topics = bag_topics(path)
    assert {t: n for t, (_, n) in topics.items()} == {
        '/robot/poses': 3, '/robot/detections': 3, '/robot/pose/mug': 3, '/tf': 3,
        '/robot/label_info': 1}
    got = {}
    for m in read_bag(path):
        got.setdefault(m.topic, []).append(m.data)
    for name, topic, cls in (('poses', '/robot/poses', PoseArray),
                             ('detections', '/robot/detections', Detection3DArray),
                             ('pose/mug', '/robot/pose/mug', PoseStamped),
                             ('/tf', '/tf', TFMessage)):
        assert [deserialize_message(d, cls) for d in got[topic]] == [s[name] for s in sent]
    label = deserialize_message(got['/robot/label_info'][0], LabelInfo)
    assert label.class_map[0].class_name == 'mug'
    from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        digests = {c.topic: c.digest for c in reader.connections}
    assert digests['/robot/detections'] == DETECTION3D_ARRAY_RIHS01


def test_unknown_types_are_refused(tmp_path):
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    recorder.ensure_type(store, 'vision_msgs/msg/Detection3DArray')
    assert 'vision_msgs/msg/ObjectHypothesisWithPose' in store.fielddefs
    with pytest.raises(ValueError, match='no definition of nowhere_msgs/msg/Thing'):
        recorder.ensure_type(store, 'nowhere_msgs/msg/Thing')
    with pytest.raises(ValueError, match='exists already'):
        recorder.Recording(tmp_path)


def test_cli(tmp_path, capsys):
    assert cli.main(['record', '--output', str(tmp_path / 'x'), '--duration', '0']) == 2
    assert '--duration must be > 0' in capsys.readouterr().err
    assert cli.main(['record', '--output', str(tmp_path / 'x'), '--only']) == 2
    assert '--only needs at least one --topic' in capsys.readouterr().err
    domain = random.randint(201, 230)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    proc = None
    try:
        fake = FakeEstimator(context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(fake)
        env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
               'PYTHONPATH': os.pathsep.join([REPO, os.environ.get('PYTHONPATH', '')])}
        out = tmp_path / 'cli'
        proc = subprocess.Popen([sys.executable, '-m', 'cloudaae_ros', 'record', '--output',
                                 str(out), '--duration', '8', '--only', '--topic', 'poses'],
                                cwd=REPO, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 120.0
        k = 0
        while time.monotonic() < end and proc.poll() is None:  # until it stops recording
            fake.publish(k)
            k += 1
            executor.spin_once(timeout_sec=0.2)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 0, stderr
        assert 'recorded /poses (' in stdout and f'wrote {out}' in stdout
        assert set(bag_topics(out)) == {'/poses'} and bag_topics(out)['/poses'][1] >= 3
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        rclpy.try_shutdown(context=ctx)
