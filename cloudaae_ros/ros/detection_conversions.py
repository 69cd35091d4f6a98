# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The vision_msgs family: estimates to Detection3DArray, the class table to LabelInfo.

The sibling of :mod:`cloudaae_ros.ros.conversions` (images, camera info, poses, markers):
the house rule is one message <-> array module per message family, and this is the one for
``vision_msgs``. Poses map object points into the message's frame,
``x_frame = R @ x_object + t``, ``t`` in metres, as there.

A detection's covariance is the estimate's (6, 6) pose covariance in the ROS order (x, y,
z, rotation about x, y, z; m^2 and rad^2) written row-major. An estimate without one (an
estimator with ``covariance`` off, or a test double) gets :func:`unknown_covariance`: a
diagonal of :data:`UNKNOWN_TRANSLATION_VARIANCE` (1 m^2) and
:data:`UNKNOWN_ROTATION_VARIANCE` (pi^2 / 3 rad^2, the variance of an angle uniform over a
turn), i.e. "nothing known" at the scale of a table-top scene.

A detection's ``id`` names the same object from message to message, as vision_msgs asks:
the estimate's track id with tracking, and empty without it (an index in the frame would
name a different object from frame to frame; vision_msgs allows an empty id).
"""

import numpy as np
from geometry_msgs.msg import PoseWithCovariance, Vector3
from vision_msgs.msg import (BoundingBox3D, Detection3D, Detection3DArray, LabelInfo,
                             ObjectHypothesis, ObjectHypothesisWithPose, VisionClass,
                             VisionInfo)

from cloudaae_ros.ros.conversions import msg_to_pose, pose_to_msg

#: variance of each translation axis of an estimate without covariance, m^2
UNKNOWN_TRANSLATION_VARIANCE = 1.0
#: variance of each rotation axis of an estimate without covariance, rad^2 (uniform angle)
UNKNOWN_ROTATION_VARIANCE = float(np.pi ** 2 / 3)


def unknown_covariance():
    """Return the covariance given to an estimate that has none.

    Returns:
        (6, 6) float64 diagonal, m^2 (x, y, z) and rad^2 (rotations).

    """
    return np.diag([UNKNOWN_TRANSLATION_VARIANCE] * 3 + [UNKNOWN_ROTATION_VARIANCE] * 3)


def covariance_to_list(covariance):
    """Flatten a pose covariance for geometry_msgs/PoseWithCovariance.

    Args:
        covariance: (6, 6) float, ROS order, m^2 / rad^2, or None (see
            :func:`unknown_covariance`).

    Returns:
        list of 36 float, row-major.

    Raises:
        ValueError: not (6, 6) or not finite.

    """
    if covariance is None:
        covariance = unknown_covariance()
    cov = np.asarray(covariance, dtype=np.float64)
    if cov.shape != (6, 6):
        raise ValueError(f'covariance must be (6, 6), got shape {cov.shape}')
    if not np.all(np.isfinite(cov)):
        raise ValueError('covariance must be finite')
    return cov.ravel().tolist()


def points_to_box(points):
    """Return the axis-aligned box of model points in the object frame.

    Args:
        points: (N, 3) float, metres, object frame, N >= 1.

    Returns:
        (centre, size): (3,) float64 box centre and (3,) float64 extents, metres.

    Raises:
        ValueError: not (N, 3) with N >= 1, or not finite.

    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f'points must be (N, 3) with N >= 1, got shape {pts.shape}')
    if not np.all(np.isfinite(pts)):
        raise ValueError('points must be finite')
    lo, hi = pts.min(axis=0), pts.max(axis=0)  # (3,), (3,)
    return (lo + hi) / 2.0, hi - lo


def box_to_msg(centre, size, R, t):
    """Build the BoundingBox3D of an object-frame box at a pose.

    Args:
        centre: (3,) float, box centre in the object frame, metres.
        size: (3,) float, extents along the object axes, metres.
        R: (3, 3) float rotation, object to message frame.
        t: (3,) float translation, metres.

    Returns:
        vision_msgs/BoundingBox3D: centre ``R @ centre + t`` with the pose's rotation.

    """
    R = np.asarray(R, dtype=np.float64)
    position = R @ np.asarray(centre, dtype=np.float64) + np.asarray(t, dtype=np.float64)
    pose = pose_to_msg(R, position)
    sx, sy, sz = (float(v) for v in size)
    return BoundingBox3D(center=pose, size=Vector3(x=sx, y=sy, z=sz))


def estimate_to_detection(estimate, header, box, detection_id):
    """Build the Detection3D of one estimate.

    Args:
        estimate: PoseEstimate (name, score, R (3, 3), t (3,) metres, covariance (6, 6) or
            None).
        header: std_msgs/Header of the input frame (stamp and frame_id copied).
        box: (centre, size) of the class's model, (3,) and (3,) metres, object frame (see
            :func:`points_to_box`).
        detection_id: str, the object's id across messages (see :func:`detection_id`).

    Returns:
        vision_msgs/Detection3D with one result.

    """
    pose = pose_to_msg(estimate.R, estimate.t)
    hypothesis = ObjectHypothesisWithPose(
        hypothesis=ObjectHypothesis(class_id=str(estimate.name), score=float(estimate.score)),
        pose=PoseWithCovariance(pose=pose,
                                covariance=covariance_to_list(estimate.covariance)))
    return Detection3D(header=header, results=[hypothesis],
                       bbox=box_to_msg(box[0], box[1], estimate.R, estimate.t),
                       id=str(detection_id))


def detection_id(estimate):
    """Return an estimate's detection id: its track id, or '' without one (see module doc).

    Args:
        estimate: PoseEstimate (``track_id``: int, -1 without tracking).

    Returns:
        str, e.g. '3', or ''.

    """
    return str(estimate.track_id) if estimate.track_id >= 0 else ''


def estimates_to_detections(estimates, header, boxes):
    """Build the Detection3DArray of one frame (empty when there is no estimate).

    Args:
        estimates: list of PoseEstimate.
        header: std_msgs/Header of the input frame.
        boxes: callable class_id -> (centre, size) (see :func:`points_to_box`).

    Returns:
        vision_msgs/Detection3DArray.

    """
    return Detection3DArray(header=header, detections=[
        estimate_to_detection(e, header, boxes(e.class_id), detection_id(e))
        for e in estimates])


def detection_to_arrays(detection):
    """Read back one Detection3D (tests and consumers written in Python).

    Returns:
        dict: class_id str, score float, R (3, 3) float64, t (3,) float64 metres,
        covariance (6, 6) float64, box_centre (3,) float64 metres (message frame),
        box_size (3,) float64 metres, id str.

    Raises:
        ValueError: the detection has no result.

    """
    if not detection.results:
        raise ValueError('detection has no result')
    result = detection.results[0]
    R, t = msg_to_pose(result.pose.pose)
    c, s = detection.bbox.center.position, detection.bbox.size
    return {'class_id': result.hypothesis.class_id, 'score': float(result.hypothesis.score),
            'R': R, 't': t, 'covariance': np.asarray(result.pose.covariance,
                                                     np.float64).reshape(6, 6),
            'box_centre': np.array([c.x, c.y, c.z]), 'box_size': np.array([s.x, s.y, s.z]),
            'id': detection.id}


def class_names_to_label_info(names, threshold, header):
    """Build the LabelInfo of a class table.

    Args:
        names: sequence of str, class id i -> names[i].
        threshold: float, the score below which estimates are dropped (``min_score``).
        header: std_msgs/Header (stamp of the publication).

    Returns:
        vision_msgs/LabelInfo: class_map VisionClass(class_id=i, class_name=names[i]).

    Raises:
        ValueError: more classes than a uint16 id can name.

    """
    if len(names) > 65536:
        raise ValueError(f'{len(names)} classes: a VisionClass id is a uint16')
    return LabelInfo(header=header, threshold=float(threshold), class_map=[
        VisionClass(class_id=i, class_name=str(n)) for i, n in enumerate(names)])


def vision_info(method, database_location, database_version, header):
    """Build the VisionInfo of the node (what estimates and from which model).

    Args:
        method: str, e.g. 'cloudaae_ros hypotheses'.
        database_location: str, the checkpoint directory.
        database_version: int, bumped each time the class table changes.
        header: std_msgs/Header (stamp of the publication).

    Returns:
        vision_msgs/VisionInfo.

    """
    return VisionInfo(header=header, method=str(method),
                      database_location=str(database_location),
                      database_version=int(database_version))
