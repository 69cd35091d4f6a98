# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object frames on ``/tf``: estimates -> tf2_msgs/TFMessage, and the broadcaster's publisher.

One ``geometry_msgs/TransformStamped`` per published estimate: ``header`` is the depth
image's (its stamp and frame_id, the parent frame), ``child_frame_id`` is
``<tf_prefix><class name>_<id>`` and the transform is the pose (object frame -> depth frame,
``x_parent = R @ x_object + t``, metres). The id is the track id with tracking, so a child
frame keeps its name across a tracked sequence; without tracking it is the estimate's index
in the published list (the order of ``detections``), which names no object across frames.
An untracked estimate beside tracked ones takes the smallest id not taken in its frame, so
every child frame of a message is different.

No tf2_ros is needed: the publisher is the one ``tf2_ros.TransformBroadcaster`` creates
(topic ``/tf``, QoS keep last 100, reliable, volatile: rclpy's ``QoSProfile(depth=100)``).
"""

from geometry_msgs.msg import Transform, TransformStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from cloudaae_ros.ros import conversions as conv

#: the topic of the dynamic transforms (absolute: not moved by the node's namespace)
TF_TOPIC = '/tf'
#: the QoS of tf2_ros.TransformBroadcaster's publisher (its default, QoSProfile(depth=100))
TF_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)


def check_tf_prefix(prefix):
    """Check a child frame prefix (the ``tf_prefix`` parameter) and return it.

    Args:
        prefix: str, put before every child frame id ('' = none), e.g. 'cloudaae/'.

    Returns:
        str, the prefix.

    Raises:
        TypeError: not a str.
        ValueError: it starts with '/' (tf2 refuses frame ids that do) or holds whitespace.

    """
    if not isinstance(prefix, str):
        raise TypeError(f'tf_prefix must be a str, got {type(prefix).__name__}')
    if prefix.startswith('/'):
        raise ValueError(f"tf_prefix must not start with '/' (tf2 frame ids do not), got "
                         f'{prefix!r}')
    if any(c.isspace() for c in prefix):
        raise ValueError(f'tf_prefix must not contain whitespace, got {prefix!r}')
    return prefix


def child_frame_ids(estimates, tf_prefix=''):
    """Return the child frame id of each estimate of one frame, all different.

    Args:
        estimates: sequence of PoseEstimate (``name``: class name; ``track_id``: int, -1
            without tracking), in published order.
        tf_prefix: str, see :func:`check_tf_prefix`.

    Returns:
        list of str, ``<tf_prefix><name>_<id>`` with id the track id, or for an untracked
        estimate its index in ``estimates`` (the smallest id not taken by a track when
        tracked and untracked estimates are mixed).

    Raises:
        TypeError, ValueError: a bad ``tf_prefix``.

    """
    check_tf_prefix(tf_prefix)
    taken = {int(e.track_id) for e in estimates if e.track_id >= 0}
    names, free = [], 0
    for e in estimates:
        if e.track_id >= 0:
            ident = int(e.track_id)
        else:
            while free in taken:
                free += 1
            ident = free
            taken.add(free)
        names.append(f'{tf_prefix}{e.name}_{ident}')
    return names


def estimate_to_transform(estimate, header, child_frame_id):
    """Convert one estimate to a TransformStamped.

    Args:
        estimate: PoseEstimate, ``R`` (3, 3) object -> camera, ``t`` (3,) metres.
        header: std_msgs/Header of the depth image (parent frame and stamp, copied).
        child_frame_id: str, the object's frame.

    Returns:
        geometry_msgs/TransformStamped.

    Raises:
        ValueError: R or t of the wrong shape or not finite, or an empty child frame id.

    """
    if not child_frame_id:
        raise ValueError('child_frame_id must not be empty')
    pose = conv.pose_to_msg(estimate.R, estimate.t)
    transform = Transform()
    transform.translation.x = pose.position.x
    transform.translation.y = pose.position.y
    transform.translation.z = pose.position.z
    transform.rotation = pose.orientation
    return TransformStamped(header=header, child_frame_id=child_frame_id, transform=transform)


def estimates_to_tf(estimates, header, tf_prefix=''):
    """Convert one frame's published estimates to a TFMessage.

    Args:
        estimates: sequence of PoseEstimate, in published order (already gated by
            ``min_score``).
        header: std_msgs/Header of the depth image; every transform's parent frame
            (``frame_id``) and stamp.
        tf_prefix: str, put before every child frame id.

    Returns:
        tf2_msgs/TFMessage, one transform per estimate (none for an empty list).

    Raises:
        ValueError: an empty ``header.frame_id`` (tf2 needs a parent), a bad ``tf_prefix``
            or a pose that is not finite.

    """
    if not header.frame_id:
        raise ValueError('the depth image has an empty frame_id: a transform needs a parent '
                         'frame')
    names = child_frame_ids(estimates, tf_prefix)
    return TFMessage(transforms=[estimate_to_transform(e, header, name)
                                 for e, name in zip(estimates, names)])


def create_tf_publisher(node):
    """Create the ``/tf`` publisher of a node, as tf2_ros.TransformBroadcaster does.

    Args:
        node: rclpy Node (or LifecycleNode).

    Returns:
        rclpy Publisher of tf2_msgs/TFMessage on :data:`TF_TOPIC` with :data:`TF_QOS`.

    """
    return node.create_publisher(TFMessage, TF_TOPIC, TF_QOS)
