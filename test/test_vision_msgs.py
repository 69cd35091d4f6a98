# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The vision_msgs interfaces (built by ``make setup`` where the distribution lacks them).

* the type hashes the build wrote (``share/vision_msgs/msg/*.json``) equal those of an
  upstream ROS 2 Jazzy build of ros-perception/vision_msgs 4.1 (values read from the C code
  such a build generated, ``*__get_type_hash``); a wrong field, type or order changes them;
* every message has Jazzy's fields, types and order (this also covers the two arrays whose
  upstream hash was not at hand);
* a ``Detection3DArray`` with every field set, and the latched ``LabelInfo`` and
  ``VisionInfo``, cross DDS between two participants unchanged.
"""

import json
from pathlib import Path
import random
import time

import pytest

# Upstream Jazzy (vision_msgs 4.1) RIHS01 hashes, from the generated ``*__description.c``.
UPSTREAM_HASHES = {
    'BoundingBox3D': 'bbb73a65c163d7f9bb29009c7bde9f7faa576bd2d23299c4511d19230dab4698',
    'Classification': 'f74db28d0eaef3afb78f48bf2161cd709a1383a0309d3454383b25be11345143',
    'Detection2DArray': '214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968',
    'Detection3D': 'ddd703be132ab0b69d33121f1bb034132bfbb3b0ac5f9fb1516005ba1c8a265b',
    'Detection3DArray': '793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018',
    'LabelInfo': '3d37df4015cdf660cc851c51897f2acd957e1ca6205ba0a99aebffb9406b0783',
    'ObjectHypothesis': '51da43cec11c01957a64d1e05a24acd18aae7745ec30b74348ad5f6d634f7f90',
    'ObjectHypothesisWithPose':
        '41c12344c0396c48b81df12467c192d99b2a0eb1463c5c37194e4223251c80bc',
    'VisionClass': '1e4a11f0fed50b5623cb8ff26ca0e37952a48a9c074d16f804b44e9164c2037a',
    'VisionInfo': '95d3116a17484ad91c9a2686e1d54890bbfc3ff6c6a2de137738c4950d45d284',
}

# Jazzy's definitions (vision_msgs 4.1.1), field: type as rosidl_generator_py names them.
JAZZY_FIELDS = {
    'BoundingBox2D': {'center': 'vision_msgs/Pose2D', 'size_x': 'double', 'size_y': 'double'},
    'BoundingBox2DArray': {'header': 'std_msgs/Header',
                           'boxes': 'sequence<vision_msgs/BoundingBox2D>'},
    'BoundingBox3D': {'center': 'geometry_msgs/Pose', 'size': 'geometry_msgs/Vector3'},
    'BoundingBox3DArray': {'header': 'std_msgs/Header',
                           'boxes': 'sequence<vision_msgs/BoundingBox3D>'},
    'Classification': {'header': 'std_msgs/Header',
                       'results': 'sequence<vision_msgs/ObjectHypothesis>'},
    'Detection2D': {'header': 'std_msgs/Header',
                    'results': 'sequence<vision_msgs/ObjectHypothesisWithPose>',
                    'bbox': 'vision_msgs/BoundingBox2D', 'id': 'string'},
    'Detection2DArray': {'header': 'std_msgs/Header',
                         'detections': 'sequence<vision_msgs/Detection2D>'},
    'Detection3D': {'header': 'std_msgs/Header',
                    'results': 'sequence<vision_msgs/ObjectHypothesisWithPose>',
                    'bbox': 'vision_msgs/BoundingBox3D', 'id': 'string'},
    'Detection3DArray': {'header': 'std_msgs/Header',
                         'detections': 'sequence<vision_msgs/Detection3D>'},
    'LabelInfo': {'header': 'std_msgs/Header', 'class_map': 'sequence<vision_msgs/VisionClass>',
                  'threshold': 'float'},
    'ObjectHypothesis': {'class_id': 'string', 'score': 'double'},
    'ObjectHypothesisWithPose': {'hypothesis': 'vision_msgs/ObjectHypothesis',
                                 'pose': 'geometry_msgs/PoseWithCovariance'},
    'Point2D': {'x': 'double', 'y': 'double'},
    'Pose2D': {'position': 'vision_msgs/Point2D', 'theta': 'double'},
    'VisionClass': {'class_id': 'uint16', 'class_name': 'string'},
    'VisionInfo': {'header': 'std_msgs/Header', 'method': 'string',
                   'database_location': 'string', 'database_version': 'int32'},
}


def _share():
    """The vision_msgs share folder of the prefix its Python package was imported from."""
    import vision_msgs
    # <prefix>/lib/pythonX.Y/{site,dist}-packages/vision_msgs/__init__.py
    return Path(vision_msgs.__file__).resolve().parents[4] / 'share' / 'vision_msgs'


def _type_hash(name):
    data = json.loads((_share() / 'msg' / f'{name}.json').read_text())
    top = data['type_hashes'][0]
    assert top['type_name'] == f'vision_msgs/msg/{name}'
    return top['hash_string']


def test_the_package_has_every_jazzy_message_and_no_other():
    msgs = sorted(p.stem for p in (_share() / 'msg').glob('*.msg'))
    assert msgs == sorted(JAZZY_FIELDS)


@pytest.mark.parametrize('name', sorted(UPSTREAM_HASHES))
def test_type_hash_equals_upstream_jazzy(name):
    assert _type_hash(name) == 'RIHS01_' + UPSTREAM_HASHES[name]


def test_every_type_hash_is_written_and_distinct():
    hashes = {name: _type_hash(name) for name in JAZZY_FIELDS}
    assert all(h.startswith('RIHS01_') and len(h) == 7 + 64 for h in hashes.values())
    assert len(set(hashes.values())) == len(hashes)


@pytest.mark.parametrize('name', sorted(JAZZY_FIELDS))
def test_fields_types_and_order_are_jazzys(name):
    import vision_msgs.msg
    cls = getattr(vision_msgs.msg, name)
    fields = cls.get_fields_and_field_types()
    assert list(fields.items()) == list(JAZZY_FIELDS[name].items())
    cls()  # constructs with defaults


def _detections():
    from geometry_msgs.msg import Point, Pose, PoseWithCovariance, Quaternion, Vector3
    from vision_msgs.msg import (BoundingBox3D, Detection3D, Detection3DArray,
                                 ObjectHypothesis, ObjectHypothesisWithPose)
    msg = Detection3DArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 567890
    msg.header.frame_id = 'camera_depth_optical_frame'
    for k in range(2):
        det = Detection3D()
        det.header = msg.header
        det.id = f'track-{7 + k}'
        hyp = ObjectHypothesisWithPose(
            hypothesis=ObjectHypothesis(class_id=f'class_{k}', score=0.25 + 0.5 * k),
            pose=PoseWithCovariance(
                pose=Pose(position=Point(x=0.1 + k, y=-0.2, z=0.9),
                          orientation=Quaternion(x=0.5, y=-0.5, z=0.5, w=0.5)),
                covariance=[0.001 * (i + 1) + k for i in range(36)]))
        det.results = [hyp]
        det.bbox = BoundingBox3D(center=hyp.pose.pose, size=Vector3(x=0.1, y=0.2, z=0.3 + k))
        msg.detections.append(det)
    return msg


def _latched_pair():
    from vision_msgs.msg import LabelInfo, VisionClass, VisionInfo
    label = LabelInfo(class_map=[VisionClass(class_id=i, class_name=f'obj_{i}')
                                 for i in (1, 2, 65535)], threshold=0.375)  # float32-exact
    label.header.frame_id = 'camera'
    info = VisionInfo(method='cloudaae', database_location='/label_info', database_version=3)
    info.header.stamp.sec = 42
    return label, info


def test_detections_and_latched_info_cross_dds_unchanged():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from vision_msgs.msg import Detection3DArray, LabelInfo, VisionInfo

    domain = random.randint(201, 230)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    contexts = [rclpy.Context(), rclpy.Context()]  # two DDS participants
    for ctx in contexts:
        rclpy.init(context=ctx, domain_id=domain)
    try:
        pub_node = rclpy.create_node('vision_pub', context=contexts[0])
        sub_node = rclpy.create_node('vision_sub', context=contexts[1])
        label, info = _latched_pair()
        pub_node.create_publisher(LabelInfo, 'label_info', latched).publish(label)
        pub_node.create_publisher(VisionInfo, 'detection_info', latched).publish(info)
        det_pub = pub_node.create_publisher(Detection3DArray, 'detections', 10)
        got = {}
        for cls, topic, qos in ((Detection3DArray, 'detections', 10),
                                (LabelInfo, 'label_info', latched),
                                (VisionInfo, 'detection_info', latched)):
            sub_node.create_subscription(
                cls, topic, lambda m, topic=topic: got.setdefault(topic, m), qos)
        executors = [SingleThreadedExecutor(context=c) for c in contexts]
        executors[0].add_node(pub_node)
        executors[1].add_node(sub_node)
        sent = _detections()
        deadline = time.monotonic() + 20.0
        while len(got) < 3 and time.monotonic() < deadline:
            det_pub.publish(sent)
            for ex in executors:
                ex.spin_once(timeout_sec=0.05)
        assert set(got) == {'detections', 'label_info', 'detection_info'}, got.keys()
        assert got['detections'] == sent
        assert got['label_info'] == label and got['detection_info'] == info
        d = got['detections'].detections[1]
        assert (d.id, d.results[0].hypothesis.class_id) == ('track-8', 'class_1')
        assert d.results[0].pose.covariance[35] == pytest.approx(1.036)
        assert d.bbox.size.z == pytest.approx(1.3)
    finally:
        for ctx in contexts:
            ctx.try_shutdown()
