# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""What the estimator returns: one object's pose, one frame's result, a prepared frame."""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PoseEstimate:
    """One object's pose.

    Attributes:
        class_id: class index.
        name: class name.
        R: (3, 3) float64 rotation, object to camera.
        t: (3,) float64 translation, metres, camera frame.
        score: confidence in [0, 1] (see module docstring).
        fitness: ICP fitness (fraction of observed points matched), 0 without ICP.
        inlier_rmse: ICP inlier RMSE, metres, 0 without ICP.
        R_network: (3, 3) rotation before ICP.
        t_network: (3,) translation before ICP, metres.
        segment_index: index of the input segment this estimate answers.
        track_id: the tracker's stable id of the object (-1 without tracking).
        covariance: (6, 6) float64 pose covariance, ROS order (x, y, z, rotation about x,
            y, z), m^2 and rad^2, camera frame, rotation on the left; None if not computed
            (``inference.covariance``).
        colour: what a colour image decided (``colour_check.ColourChoice.reason``:
            'colour' when it replaced the depth choice, 'kept', 'flat', 'few_points',
            'single'), or '' without colour (no image, or a class without colour).

    """

    class_id: int
    name: str
    R: np.ndarray
    t: np.ndarray
    score: float
    fitness: float
    inlier_rmse: float
    R_network: np.ndarray
    t_network: np.ndarray
    segment_index: int = 0
    track_id: int = -1
    covariance: np.ndarray = None
    colour: str = ''


@dataclass(frozen=True)
class FrameResult:
    """Estimates of one frame, rejected segments and per-stage timings (seconds)."""

    estimates: list
    rejected: list
    timings: dict


@dataclass(frozen=True)
class PreparedFrame:
    """A frame's segments after back-projection and cleaning.

    Attributes:
        segments: list of (class_id, sampled (n, 3) float32, cleaned (M, 3) float32),
            metres, camera frame, of the usable segments.
        index: list of int, each usable segment's position in the input list.
        masks: list of (H, W) bool masks of the usable segments.
        rejected: list of (input position, SegmentRejected).
        tensors: verification.FrameTensors (one mask per usable segment) or None.
        seconds: float, time spent.

    """

    segments: list
    index: list
    masks: list
    rejected: list
    tensors: object
    seconds: float
