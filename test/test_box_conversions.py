# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""vision_msgs/Detection2DArray -> boxes (:mod:`cloudaae_ros.ros.box_conversions`)."""

import numpy as np
import pytest

pytest.importorskip('rclpy')
pytest.importorskip('vision_msgs.msg')

from vision_msgs.msg import (Detection2D, Detection2DArray, ObjectHypothesis,  # noqa: E402
                             ObjectHypothesisWithPose)

from cloudaae_ros.ros.box_conversions import (detection_to_box,  # noqa: E402
                                              detections_to_boxes)


def _detection(cx, cy, w, h, results=(), theta=0.0):
    d = Detection2D()
    d.bbox.center.position.x, d.bbox.center.position.y = cx, cy
    d.bbox.center.theta = theta
    d.bbox.size_x, d.bbox.size_y = w, h
    d.results = [ObjectHypothesisWithPose(hypothesis=ObjectHypothesis(class_id=c, score=s))
                 for c, s in results]
    return d


def test_boxes_and_their_best_class():
    msg = Detection2DArray(detections=[
        _detection(100.0, 80.0, 40.0, 20.0, [('mug', 0.4), ('bowl', 0.9), ('can', 0.1)]),
        _detection(10.0, 10.0, 4.0, 6.0, [('3', 0.5)]),
        _detection(5.0, 5.0, 2.0, 2.0)])
    boxes = detections_to_boxes(msg)
    assert [k for k, _ in boxes] == ['bowl', '3', '']
    np.testing.assert_allclose(boxes[0][1], [80, 70, 120, 90])
    np.testing.assert_allclose(boxes[1][1], [8, 7, 12, 13])
    assert detections_to_boxes(Detection2DArray()) == []


def test_refusals_name_the_detection():
    with pytest.raises(ValueError, match='rotated 2D boxes are not supported'):
        detection_to_box(_detection(1.0, 1.0, 2.0, 2.0, theta=0.3))
    bad = Detection2DArray(detections=[_detection(1.0, 1.0, 2.0, 2.0),
                                       _detection(float('nan'), 1.0, 2.0, 2.0)])
    with pytest.raises(ValueError, match='detection 1: box centre and size must be finite'):
        detections_to_boxes(bad)
    with pytest.raises(ValueError, match='box size must be >= 0'):
        detection_to_box(_detection(1.0, 1.0, -2.0, 2.0))
