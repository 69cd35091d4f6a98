# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The demo's pitcher (issue 28 item 5): right by ADD in every image of scene 0, depth alone.

Lying on its side with the handle toward the camera, the pitcher's body fits any spin about
its axis; only the handle (about 10 % of the segment) tells. The coarse search's
point-to-point steps could not turn a spin of 10-30 degrees home, and its last stage ranked
near ties by a noisy subsampled score: every image came out mirrored (ADD 44-76 % of the
diameter, ADD-S 4-6 %).
"""

import pytest

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.evaluation.metrics import add
from cloudaae_ros.resources import data_path

PITCHER = 11  # BOP obj_id of 019_pitcher_base


@pytest.mark.slow
@pytest.mark.parametrize('im_id', [0, 1, 2])
def test_demo_pitcher_is_right_by_add(estimator, im_id):
    dataset = BopDataset(data_path('demo_scenes'), 'test')
    frame = dataset.load_frame(0, im_id)
    prepared = estimator.prepare_frame(frame.depth_raw, frame.K, frame_segments(frame),
                                       frame.depth_scale)
    result = estimator.estimate_segments(prepared.segments, prepared.tensors)
    [est] = [e for e in result.estimates
             if frame.gts[prepared.index[e.segment_index]].obj_id == PITCHER]
    gt = frame.gts[prepared.index[est.segment_index]]
    diameter = dataset.models_info[PITCHER]['diameter_m']
    error = add(est.R, est.t, gt.R, gt.t, dataset.model_points(PITCHER)) / diameter
    assert error < 0.1, (im_id, error, est.score)
    assert est.score > 0.75
