# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose_estimator node with ``segmentation_input`` 'boxes' (detections_2d), in process.

The node (real Estimator, bundled model, frame by frame) gets a data/real_video frame's
depth image and camera_info with a vision_msgs/Detection2DArray of the boxes of the
frame's ground-truth masks instead of the label image, and must pose every object near
its ground truth; a rotated box is a bad input (counted, the frame refused); the node
subscribes to ``detections_2d`` instead of ``mask``.
"""

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from std_msgs.msg import Header  # noqa: E402
from vision_msgs.msg import (Detection2D, Detection2DArray,  # noqa: E402
                             ObjectHypothesisWithPose)

from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.bop_dataset import BopDataset  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table  # noqa: E402
from cloudaae_ros.evaluation.box_schedule import mask_to_box  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros.node_inputs import BOX_BAD_KIND, input_topics  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_params import PoseEstimatorParams  # noqa: E402
from cloudaae_ros.resources import data_path  # noqa: E402

TABLE = default_class_table()


def test_segmentation_input_parameter_and_topics():
    assert PoseEstimatorParams().segmentation_input == 'mask'
    with pytest.raises(ParameterError, match="'segmentation_input' = 'labels' is not one of"):
        PoseEstimatorParams(segmentation_input='labels')
    assert [t for _, t, _ in input_topics('mask')] == ['depth', 'camera_info', 'mask']
    assert input_topics('boxes')[2][:2] == ('mask', 'detections_2d')
    assert input_topics('boxes')[2][2] is Detection2DArray


def _detections(frame, header, label=False):
    """The Detection2DArray of a frame's ground-truth mask boxes (class names or labels)."""
    msg = Detection2DArray(header=header)
    for g in frame.gts:
        x0, y0, x1, y1 = mask_to_box(g.mask_visib)
        det = Detection2D(header=header)
        det.bbox.center.position.x, det.bbox.center.position.y = (x0 + x1) / 2, (y0 + y1) / 2
        det.bbox.size_x, det.bbox.size_y = x1 - x0, y1 - y0
        hyp = ObjectHypothesisWithPose()
        hyp.hypothesis.class_id = str(g.obj_id) if label else TABLE.names[g.obj_id - 1]
        hyp.hypothesis.score = 0.9
        det.results.append(hyp)
        msg.detections.append(det)
    return msg


@needs_model
def test_boxes_from_ground_truth_masks_give_poses(make_node):
    frame = next(iter(BopDataset(data_path('real_video'), 'test').frames()))
    node = make_node(segmentation_input='boxes', tracking=False)
    assert node._inputs['mask'][0].topic_name.endswith('/detections_2d')
    header = Header(frame_id='real_cam')
    header.stamp.sec = 5
    depth, info, _ = conv.frame_to_messages(frame, header)
    for label in (False, True):  # class names, then BOP obj_ids as labels (L -> class L - 1)
        result = node.process(depth, info, _detections(frame, header, label))
        assert result is not None
        assert len(result.estimates) == len(frame.gts), result.rejected
        truth = {TABLE.names[g.obj_id - 1]: g for g in frame.gts}
        for e in result.estimates:
            g = truth[e.name]
            assert np.linalg.norm(e.t - g.t) < 0.02, (e.name, e.t, g.t)
    # a rotated box: a bad input, the frame refused
    rotated = _detections(frame, header)
    rotated.detections[0].bbox.center.theta = 0.3
    assert node.process(depth, info, rotated) is None
    assert node.stats.bad[BOX_BAD_KIND] == 1
    assert 'detection 0: rotated 2D boxes are not supported' in node.stats.last_bad
