# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The tf2_msgs interfaces (built by ``make setup`` where the distribution lacks them).

* TFMessage's type hash equals upstream Jazzy's (the value a ROS 2 Jazzy build of
  ros2/geometry2 generates); TF2Error's equals the one the rosbags package computes from its
  Jazzy definitions (an independent RIHS01 implementation, which gives upstream's TFMessage
  hash too); a wrong field, type or order changes them;
* every interface has Jazzy's fields, types, order and constants;
* a TFMessage with two transforms crosses DDS between two participants unchanged, with the
  broadcaster's QoS (:data:`cloudaae_ros.ros.tf_conversions.TF_QOS`).
"""

import json
from pathlib import Path
import random
import time

import pytest

pytest.importorskip('rclpy')
pytest.importorskip('tf2_msgs.msg')

UPSTREAM_HASHES = {
    # ros2/geometry2 (Jazzy) tf2_msgs/msg/TFMessage, from the generated description
    'TFMessage': 'e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087',
    # rosbags 0.11 ROS2_JAZZY store: typestore.hash_rihs01('tf2_msgs/msg/TF2Error')
    'TF2Error': 'db2485e7d6a0ec75bf087e058ee45df682acc3a621ca7780503d10aac141809a',
}

JAZZY_FIELDS = {
    ('msg', 'TFMessage'): {'transforms': 'sequence<geometry_msgs/TransformStamped>'},
    ('msg', 'TF2Error'): {'error': 'uint8', 'error_string': 'string'},
    ('srv', 'FrameGraph_Request'): {},
    ('srv', 'FrameGraph_Response'): {'frame_yaml': 'string'},
    ('action', 'LookupTransform_Goal'): {
        'target_frame': 'string', 'source_frame': 'string',
        'source_time': 'builtin_interfaces/Time', 'timeout': 'builtin_interfaces/Duration',
        'target_time': 'builtin_interfaces/Time', 'fixed_frame': 'string',
        'advanced': 'boolean'},
    ('action', 'LookupTransform_Result'): {'transform': 'geometry_msgs/TransformStamped',
                                           'error': 'tf2_msgs/TF2Error'},
    ('action', 'LookupTransform_Feedback'): {},
}

TF2_ERROR_CONSTANTS = {'NO_ERROR': 0, 'LOOKUP_ERROR': 1, 'CONNECTIVITY_ERROR': 2,
                       'EXTRAPOLATION_ERROR': 3, 'INVALID_ARGUMENT_ERROR': 4,
                       'TIMEOUT_ERROR': 5, 'TRANSFORM_ERROR': 6}


def _share():
    """The tf2_msgs share folder of the prefix its Python package was imported from."""
    import tf2_msgs
    # <prefix>/lib/pythonX.Y/{site,dist}-packages/tf2_msgs/__init__.py
    return Path(tf2_msgs.__file__).resolve().parents[4] / 'share' / 'tf2_msgs'


def _type_hash(kind, name):
    data = json.loads((_share() / kind / f'{name}.json').read_text())
    top = data['type_hashes'][0]
    assert top['type_name'] == f'tf2_msgs/{kind}/{name}'
    return top['hash_string']


def test_the_package_has_jazzys_interfaces():
    found = {kind: sorted(p.stem for p in (_share() / kind).glob(f'*.{ext}'))
             for kind, ext in (('msg', 'msg'), ('srv', 'srv'), ('action', 'action'))}
    assert found == {'msg': ['TF2Error', 'TFMessage'], 'srv': ['FrameGraph'],
                     'action': ['LookupTransform']}


@pytest.mark.parametrize('name', sorted(UPSTREAM_HASHES))
def test_type_hash_equals_upstream_jazzy(name):
    assert _type_hash('msg', name) == 'RIHS01_' + UPSTREAM_HASHES[name]


def test_service_and_action_hashes_are_written_and_distinct():
    hashes = [_type_hash('srv', 'FrameGraph'), _type_hash('action', 'LookupTransform'),
              *(_type_hash('msg', n) for n in UPSTREAM_HASHES)]
    assert all(h.startswith('RIHS01_') and len(h) == 7 + 64 for h in hashes)
    assert len(set(hashes)) == len(hashes)


@pytest.mark.parametrize('kind,name', sorted(JAZZY_FIELDS))
def test_fields_types_and_order_are_jazzys(kind, name):
    import importlib
    module = importlib.import_module(f'tf2_msgs.{kind}')
    outer, _, inner = name.partition('_')
    cls = getattr(getattr(module, outer), inner) if inner else getattr(module, outer)
    fields = cls.get_fields_and_field_types()
    assert list(fields.items()) == list(JAZZY_FIELDS[(kind, name)].items())
    cls()


def test_tf2_error_constants():
    from tf2_msgs.msg import TF2Error
    assert {k: getattr(TF2Error, k) for k in TF2_ERROR_CONSTANTS} == TF2_ERROR_CONSTANTS


def _transforms():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
    msg = TFMessage()
    for k in range(2):
        tr = TransformStamped()
        tr.header.stamp.sec, tr.header.stamp.nanosec = 1700 + k, 123456789
        tr.header.frame_id = 'camera_depth_optical_frame'
        tr.child_frame_id = f'cloudaae/obj_{k}'
        tr.transform.translation.x, tr.transform.translation.z = 0.1 * k, 0.9
        tr.transform.rotation.x, tr.transform.rotation.w = 0.6, 0.8
        msg.transforms.append(tr)
    return msg


def test_tf_message_crosses_dds_unchanged():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from tf2_msgs.msg import TFMessage

    from cloudaae_ros.ros.tf_conversions import TF_QOS, TF_TOPIC

    domain = random.randint(201, 230)
    contexts = [rclpy.Context(), rclpy.Context()]  # two DDS participants
    for ctx in contexts:
        rclpy.init(context=ctx, domain_id=domain)
    try:
        pub_node = rclpy.create_node('tf_pub', context=contexts[0])
        sub_node = rclpy.create_node('tf_sub', context=contexts[1])
        pub = pub_node.create_publisher(TFMessage, TF_TOPIC, TF_QOS)
        got = []
        sub_node.create_subscription(TFMessage, TF_TOPIC, got.append, TF_QOS)
        executors = [SingleThreadedExecutor(context=c) for c in contexts]
        executors[0].add_node(pub_node)
        executors[1].add_node(sub_node)
        sent = _transforms()
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            pub.publish(sent)
            for ex in executors:
                ex.spin_once(timeout_sec=0.05)
        assert got and got[0] == sent
        assert got[0].transforms[1].child_frame_id == 'cloudaae/obj_1'
    finally:
        for ctx in contexts:
            ctx.try_shutdown()
