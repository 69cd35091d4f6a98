# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""RViz markers of estimates: model points at the pose, a label, the frame's DELETEALL.

Beside :mod:`cloudaae_ros.ros.conversions` (arrays <-> messages) and
:mod:`cloudaae_ros.ros.detection_conversions` (vision_msgs): the markers the pose
estimator publishes on ``markers``. One points tuple per model (:func:`points_to_msgs`)
serves every marker of that model; the marker's pose places it.
"""

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from cloudaae_ros.data.object_models import subsample_evenly
from cloudaae_ros.evaluation.overlay import class_rgb
from cloudaae_ros.ros.conversions import pose_to_msg


def class_color(class_id, alpha=1.0):
    """Return a std_msgs/ColorRGBA for a class id (the overlay's palette, cycled)."""
    r, g, b = class_rgb(class_id)
    return ColorRGBA(r=r, g=g, b=b, a=float(alpha))


def points_to_msgs(points, max_points=500):
    """Convert model points to the ``points`` of a marker, once per model (then reused).

    Args:
        points: (N, 3) float model points, metres, object frame.
        max_points: int, evenly subsample to at most this many points (0 = all).

    Returns:
        tuple of geometry_msgs/Point (immutable, so markers can share it).

    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (N, 3), got {pts.shape}')
    return tuple(Point(x=x, y=y, z=z) for x, y, z in subsample_evenly(pts, max_points).tolist())


def model_marker(points, R, t, header, marker_id, class_id=0, ns='models', max_points=500,
                 size=0.004):
    """Build a POINTS marker showing an object model at a pose.

    The points stay in the object frame and the marker's pose places them, so one points
    tuple per model (:func:`points_to_msgs`) serves every estimate of every frame.

    Args:
        points: (N, 3) float model points, metres, object frame; or the tuple of
            geometry_msgs/Point from :func:`points_to_msgs` (shared, not copied).
        R: (3, 3) float rotation object -> header frame.
        t: (3,) float translation, metres.
        header: std_msgs/Header (stamp and frame_id of the pose).
        marker_id: int, unique within ``ns`` for this frame.
        class_id: int, picks the colour.
        ns: str, marker namespace.
        max_points: int, evenly subsample an array of points to at most this many.
        size: float, point size, metres.

    Returns:
        visualization_msgs/Marker (points in the object frame, placed by ``pose``).

    """
    if not isinstance(points, tuple):
        points = points_to_msgs(points, max_points)
    marker = _added_marker(Marker.POINTS, header, ns, marker_id, class_id)
    marker.pose = pose_to_msg(R, t)
    marker.scale.x = marker.scale.y = float(size)
    marker.points = points
    return marker


def estimate_label(estimate):
    """Return the label of an estimate: 'class #track_id score' ('class score' untracked).

    Args:
        estimate: inference.estimator.PoseEstimate (``name``, ``score``, ``track_id``).

    Returns:
        str, e.g. 'mug #3 0.87'.

    """
    track = f' #{estimate.track_id}' if estimate.track_id >= 0 else ''
    return f'{estimate.name}{track} {estimate.score:.2f}'


def text_marker(text, t, header, marker_id, class_id=0, ns='labels', height=0.02,
                offset=(0.0, -0.05, 0.0)):
    """Build a TEXT_VIEW_FACING marker near a position.

    Args:
        text: str to show (e.g. 'mug 0.87').
        t: (3,) float position of the object, metres, header frame.
        header: std_msgs/Header.
        marker_id: int, unique within ``ns`` for this frame.
        class_id: int, picks the colour.
        ns: str, marker namespace.
        height: float, text height, metres.
        offset: (3,) float, metres added to ``t`` (default: 5 cm up in an optical frame).

    Returns:
        visualization_msgs/Marker.

    """
    pos = np.asarray(t, dtype=np.float64).reshape(3) + np.asarray(offset, dtype=np.float64)
    marker = _added_marker(Marker.TEXT_VIEW_FACING, header, ns, marker_id, class_id)
    marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (
        float(v) for v in pos)
    marker.pose.orientation.w = 1.0
    marker.scale.z = float(height)
    marker.text = str(text)
    return marker


def _added_marker(kind, header, ns, marker_id, class_id):
    """An ADD marker of ``kind`` with its header, namespace, id and class colour set."""
    marker = Marker()
    marker.header = header
    marker.ns = ns
    marker.id = int(marker_id)
    marker.type = kind
    marker.action = Marker.ADD
    marker.color = class_color(class_id)
    return marker


def delete_all_marker(header):
    """Build a DELETEALL marker (clears the previous frame's markers in RViz)."""
    marker = Marker()
    marker.header = header
    marker.action = Marker.DELETEALL
    return marker
