# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Inference stage: poses from depth segments.

Label image -> segments, back-projection, the batched network pass, refinement (the
paper's ICP, or rotation hypotheses with batched coarse ICP and verification against the
depth frame), the confidence score, and tracking across a stream (with depth-only updates
from segments cut around the predicted poses).
"""

from cloudaae_ros.inference.segmentation import (  # noqa: F401
    labels_to_segments, any_depth_in_range)

from cloudaae_ros.inference.verification import (  # noqa: F401
    FrameTensors, visible_surface, consistency, verify)

from cloudaae_ros.inference.starting_poses import (  # noqa: F401
    centre_estimate, segment_start, surface_translations)

from cloudaae_ros.inference.hypotheses import HypothesisConfig, HypothesisSearch  # noqa: F401

from cloudaae_ros.inference.estimator import (  # noqa: F401
    EstimatorConfig, PoseEstimate, FrameResult, Estimator, REFINEMENTS)

from cloudaae_ros.inference.covariance import (  # noqa: F401
    CovarianceConfig, pose_covariance)

from cloudaae_ros.inference.segment_search import SearchError, SearchFailure  # noqa: F401

from cloudaae_ros.inference.predicted_segments import (  # noqa: F401
    PredictedSegmentConfig, predicted_depth, predicted_segments)

from cloudaae_ros.inference.tracker import (  # noqa: F401
    DeferredSearch, Track, Tracker, TrackerConfig, TrackingResult)

from cloudaae_ros.inference.box_segments import (  # noqa: F401
    BoxSegmentConfig, box_to_mask, boxes_to_masks, centre_size_to_box)

from cloudaae_ros.inference.colour_check import (  # noqa: F401
    ColourChoice, ColourConfig, ColourImage, ColourModel, candidate_poses, choose_pose,
    colour_scores, rerank_pose, segment_colours, twin_poses)

from cloudaae_ros.inference.class_colours import (  # noqa: F401
    class_colour_model, rerank_by_colour)
