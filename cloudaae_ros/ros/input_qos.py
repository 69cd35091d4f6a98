# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Input QoS that matches the publishers, as ``ros2 topic echo`` and ``ros2 bag`` do.

A reliable subscription cannot match a best-effort publisher, and a best-effort one takes
a reliable publisher's samples without repair: a large image of which one fragment is lost
is lost whole. So the pose estimator's inputs follow their publishers: ``input_qos``
``auto`` subscribes reliable when every publisher found on the topic is reliable and best
effort as soon as one is not (or before any is found), and :class:`InputQos` re-creates the
subscription when a publisher with another reliability appears. ``sensor_data`` and
``reliable`` fix the choice. History stays keep-last with a small depth: the node's
mailbox keeps only the newest frame anyway.

Transport: with no Fast DDS profile set, the node process gives itself
``config/fastdds_pose_estimator.xml`` (:func:`use_node_transport`): it receives on UDP with
4 MB socket buffers instead of through the publisher's 512 KB default shared-memory
segment, which loses a 640x480 image's fragments.
"""

import os
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from cloudaae_ros.resources import config_path

#: values of the ``input_qos`` parameter
INPUT_QOS_CHOICES = ('auto', 'sensor_data', 'reliable')
#: keep-last depth of every input subscription (that of rclpy's sensor-data profile)
INPUT_DEPTH = 5
#: images larger than Fast DDS's default 512 KiB shared-memory segment
LARGE_IMAGE_BYTES = 512 * 1024
#: the bundled Fast DDS profile with a 16 MiB shared-memory segment, for every process
PROFILE_NAME = 'fastdds_large_images.xml'
#: the Fast DDS profile the node gives itself when none is set (receives on UDP)
NODE_PROFILE = 'fastdds_pose_estimator.xml'


def input_profile(reliability):
    """Return the QoS profile of an input subscription.

    Args:
        reliability: 'reliable' or 'best_effort'.

    Returns:
        rclpy.qos.QoSProfile: keep last :data:`INPUT_DEPTH`, volatile, that reliability.

    """
    if reliability not in ('reliable', 'best_effort'):
        raise ValueError(f"reliability must be 'reliable' or 'best_effort', got {reliability!r}")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                      durability=DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                      else ReliabilityPolicy.BEST_EFFORT)


def publishers_reliability(endpoints):
    """Return the reliability a subscription needs to take every publisher's messages.

    Args:
        endpoints: iterable of rclpy TopicEndpointInfo (``node.get_publishers_info_by_topic``).

    Returns:
        'reliable' when there are publishers and all are reliable, 'best_effort' when one is
        not, None when there is no publisher.

    """
    kinds = {e.qos_profile.reliability for e in endpoints}
    if not kinds:
        return None
    return 'reliable' if kinds == {ReliabilityPolicy.RELIABLE} else 'best_effort'


def wanted_reliability(mode, endpoints, current):
    """Return the reliability an input subscription should have now.

    Args:
        mode: one of :data:`INPUT_QOS_CHOICES`.
        endpoints: the topic's publishers (TopicEndpointInfo), read only in 'auto'.
        current: the subscription's reliability now, or None before it exists.

    Returns:
        'reliable' or 'best_effort' ('auto' with no publisher keeps ``current``, best effort
        at first).

    """
    if mode not in INPUT_QOS_CHOICES:
        raise ValueError(f'input_qos must be one of {", ".join(INPUT_QOS_CHOICES)}, got '
                         f'{mode!r}')
    if mode == 'sensor_data':
        return 'best_effort'
    if mode == 'reliable':
        return 'reliable'
    return publishers_reliability(endpoints) or current or 'best_effort'


def _profile_set(environ):
    """Return the Fast DDS profile file named in ``environ``, or ''."""
    return environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') or \
        environ.get('FASTDDS_DEFAULT_PROFILES_FILE') or ''


def _on_fast_dds(environ):
    return 'fastrtps' in environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def use_node_transport(environ=os.environ):
    """Give this process the node's own Fast DDS transport unless a profile is set.

    Call before ``rclpy.init``: Fast DDS reads the profile at the process's first
    participant. See ``config/fastdds_pose_estimator.xml``: the node receives on UDP with
    large socket buffers, so a publisher's small default shared-memory segment no longer
    loses image fragments, and sends through a large shared-memory segment.

    Args:
        environ: mutable mapping of environment variables (``os.environ``).

    Returns:
        True when the node's profile was set; False when the user's profile (or another
        RMW than Fast DDS) is kept.

    """
    if _profile_set(environ) or not _on_fast_dds(environ):
        return False
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(config_path(NODE_PROFILE))
    return True


def profile_hint(environ=os.environ):
    """Return the one-time hint for large images on Fast DDS without a user profile.

    Args:
        environ: mapping of environment variables.

    Returns:
        str naming the bundled large-image profile, or None (another RMW, or the user set
        a profile).

    """
    profile = _profile_set(environ)
    if not _on_fast_dds(environ) or (profile and Path(profile).name != NODE_PROFILE):
        return None
    return ('large images on Fast DDS with no profile exported: this node receives them on '
            'UDP (see config/' + NODE_PROFILE + '). For shared memory end to end, export '
            'FASTRTPS_DEFAULT_PROFILES_FILE=' + str(config_path(PROFILE_NAME)) + ' (the '
            'bundled large-image profile) in the camera process and this node.')
