# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Poses to geometry_msgs/Pose and back (re-exported by :mod:`cloudaae_ros.ros.conversions`).

Poses map object points into the message's frame: ``x_frame = R @ x_object + t``, ``t`` in
metres; quaternions are ``(x, y, z, w)``.
"""

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped

from cloudaae_ros.geometry.rotations import matrix_to_quaternion, quaternion_to_matrix


def pose_to_msg(R, t):
    """Convert a rotation and translation to a geometry_msgs/Pose.

    Args:
        R: (3, 3) float rotation matrix (object -> frame).
        t: (3,) float translation, metres.

    Returns:
        geometry_msgs/Pose, orientation (x, y, z, w) with w >= 0.

    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f'pose needs R (3, 3) and t (3,), got {R.shape} and {t.shape}')
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError('pose R and t must be finite')
    q = matrix_to_quaternion(R)
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in t)
    (msg.orientation.x, msg.orientation.y, msg.orientation.z,
     msg.orientation.w) = (float(v) for v in q)
    return msg


def msg_to_pose(msg):
    """Convert a geometry_msgs/Pose (or PoseStamped) to a rotation and translation.

    Args:
        msg: geometry_msgs/Pose or PoseStamped.

    Returns:
        (R, t): (3, 3) float64 rotation and (3,) float64 translation, metres.

    Raises:
        ValueError: the quaternion is zero or not finite.

    """
    if isinstance(msg, PoseStamped):
        msg = msg.pose
    o, p = msg.orientation, msg.position
    R = quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w], dtype=np.float64))
    return R, np.array([p.x, p.y, p.z], dtype=np.float64)
