# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Inference stage: poses from depth segments.

Label image -> segments, back-projection, the batched network pass, refinement and the
confidence score.
"""

from cloudaae_ros.inference.segmentation import (  # noqa: F401
    labels_to_segments, any_depth_in_range)

from cloudaae_ros.inference.estimator import (  # noqa: F401
    EstimatorConfig, PoseEstimate, FrameResult, Estimator)
