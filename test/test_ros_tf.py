# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object frames on /tf from the pose_estimator node: parameters, and over Fast DDS.

The parameter test checks ``publish_tf`` / ``tf_prefix`` (descriptors, refused prefixes).
The ``ros`` test plays consecutive frames of ``data/demo_sequence`` through a pose_estimator
process (tracking on, ``tf_prefix`` set) and checks that ``/tf`` carries one transform per
published object (the ``detections`` of the same stamp) with the depth image's stamp and
frame_id as parent, and that the child frame names stay the same over the tracked sequence.
"""

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from tf2_msgs.msg import TFMessage  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.ros import parameters  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_params import PoseEstimatorParams  # noqa: E402
from cloudaae_ros.ros.tf_conversions import TF_QOS, TF_TOPIC  # noqa: E402

#: frames played through the node (consecutive, 30 Hz camera motion)
FRAMES = 6
PREFIX = 'cam_objects/'


def test_tf_parameters_have_descriptors_and_refuse_bad_prefixes():
    fields = {f.name: f for f in parameters.parameter_fields(PoseEstimatorParams)}
    assert fields['publish_tf'].default is True and fields['tf_prefix'].default == ''
    for name in ('publish_tf', 'tf_prefix'):
        desc = parameters.descriptor(fields[name])
        assert desc.description and not desc.read_only, name
    assert PoseEstimatorParams(tf_prefix='robot1/').tf_prefix == 'robot1/'
    with pytest.raises(ParameterError, match=r"'tf_prefix'.*must not start with '/'"):
        PoseEstimatorParams(tf_prefix='/robot1/')
    with pytest.raises(ParameterError, match=r"'tf_prefix'.*must not contain whitespace"):
        PoseEstimatorParams(tf_prefix='robot 1/')


class TfDriver(node_driver.DetectionDriver):
    """A DetectionDriver that also records ``/tf``.

    Attributes:
        tf: dict stamp ns -> list of geometry_msgs/TransformStamped of the messages whose
            first transform has that stamp.

    """

    def __init__(self, name='tf_driver'):
        """Create the driver and subscribe to ``/tf`` with the broadcaster's QoS."""
        super().__init__(name)
        self.tf = {}
        self.node.create_subscription(TFMessage, TF_TOPIC, self._on_tf, TF_QOS)

    def _on_tf(self, msg):
        if msg.transforms:
            with self.lock:
                self.tf.setdefault(node_driver.stamp_ns(msg.transforms[0].header),
                                   []).extend(msg.transforms)


@pytest.fixture(scope='module')
def tf_node(tmp_path_factory):
    """A pose_estimator process with ``tf_prefix`` set, on a private domain."""
    with node_driver.pose_estimator_process(
            tmp_path_factory.mktemp('tf'), TfDriver,
            node_driver.NODE_ARGS + ('-p', f'tf_prefix:={PREFIX}')) as run:
        assert run['driver'].wait_for_estimator(), run['log'].read_text()
        yield run


def _play(driver, frame, stamp, timeout=60.0):
    """Send one frame stamped ``stamp`` ns; return (detections, transforms) of its answer."""
    assert driver.send_until(frame, 'detections', timeout, stamp) is not None, \
        'no detections for the frame'
    assert driver.wait(lambda: stamp in driver.tf, 10.0), 'no /tf for the frame'
    with driver.lock:
        return driver.detections[stamp], list(driver.tf[stamp])


@pytest.mark.ros
@needs_model
def test_tf_carries_every_object_with_stable_names_over_dds(tf_node):
    driver = tf_node['driver']
    frames = node_driver.sequence_frames()
    base = 2000 * 10**9
    names = []
    for k in range(FRAMES):
        stamp = base + k * 10**9 // 30
        detections, transforms = _play(driver, frames[k], stamp)
        assert len(transforms) == len(detections.detections) == frames[k][3], k
        for tf, det in zip(transforms, detections.detections):
            assert node_driver.stamp_ns(tf.header) == stamp
            assert tf.header.frame_id == 'sequence_cam'
            pose = det.results[0].pose.pose
            assert np.allclose([tf.transform.translation.x, tf.transform.translation.y,
                                tf.transform.translation.z],
                               [pose.position.x, pose.position.y, pose.position.z])
            cls = det.results[0].hypothesis.class_id
            assert tf.child_frame_id.startswith(f'{PREFIX}{cls}_')
            if det.id:  # tracked: the id is the track id
                assert tf.child_frame_id == f'{PREFIX}{cls}_{det.id}'
        names.append(sorted(tf.child_frame_id for tf in transforms))
        assert len(set(names[-1])) == len(names[-1])  # every child frame differs
    assert len(names[0]) == 5
    for k, frame_names in enumerate(names):
        assert frame_names == names[0], f'frame {k}: {frame_names} != {names[0]}'
