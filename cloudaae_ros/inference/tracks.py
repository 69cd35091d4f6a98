# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""What the tracker keeps and returns: its knobs, one track's state, one frame's result.

See :mod:`cloudaae_ros.inference.tracker` for what they mean.
"""

from collections import deque
import copy
from dataclasses import dataclass, field

import numpy as np

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix
from cloudaae_ros.inference.predicted_segments import PredictedSegmentConfig


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker knobs (see the module docstring).

    Attributes:
        gate_distance: metres, largest distance of a segment's centroid from a track's
            predicted centroid.
        confirm_hits: hits before a track is confirmed.
        max_misses: consecutive frames without its object before a track is dropped.
        max_age: seconds without a hit before a track is dropped.
        reset_gap: seconds; a longer gap between frames, or a stamp going back, resets.
        min_score: the cheap path's verification score must reach this.
        score_drop: and must not fall more than this below the median of the track's
            recent scores.
        research_period: frames between full searches of a track (0 = only on failure).
        twin_margin: candidates scoring within this of the best are alike (twins).
        switch_votes: consecutive full searches a different pose must win to replace the
            track's pose.
        switch_margin: a different pose that beats the track's by more than this (a
            clearly better fit, not a twin) replaces it on one search.
        history: scores kept per track.
        max_tracks: most tracks kept at once (the longest unseen are dropped first).
        velocity: predict with the track's constant velocity (False: its last pose).
        max_angular_speed: rad/s; a faster apparent turn between two estimates (a jump, not
            motion) gives no velocity.
        max_speed: m/s; likewise for the translation.
        birth_hypotheses: fixed rotations of the search that starts a track (0 = as the
            estimator's search): a new track can pay for a wider search.
        birth_survivors: survivors of that search.
        track_icp_iterations: iterations of the paper's ICP on the cheap path (its start
            is already aligned by the search's ICP stages; 0 = none).
        depth_only: a live track without a segment in a frame (a depth-only frame, or a
            mask frame that misses it) takes its segment from the depth image around its
            predicted pose (``inference.predicted_segments``) and the cheap path; the pose
            is reported only when it verifies (as above).
        max_unmasked: seconds; a track whose depth-only updates fail is kept, unreported,
            for at most this long after its last verified pose, then dropped.
        max_mask_delay: seconds; a late mask (:meth:`Tracker.correct`) older than this
            behind the newest frame is ignored.
        segment_dilation_px, segment_depth_band, segment_min_pixels,
        segment_verify_dilation_px, segment_verify_band, segment_support_distance: the
            depth-only segments' PredictedSegmentConfig (:attr:`segment`; pixels, metres).
        defer_research: the scheduled full searches of tracked objects leave
            :meth:`Tracker.update` (see :meth:`Tracker.take_deferred`): a frame's cost does
            not depend on which tracks are due.
        colour_decay, colour_threshold: with a colour image, each track's colour evidence
            about its symmetry twins (``inference.twin_evidence.EvidenceConfig``,
            :attr:`evidence`).

    """

    gate_distance: float = 0.1
    confirm_hits: int = 2
    max_misses: int = 5
    max_age: float = 1.0
    reset_gap: float = 2.0
    min_score: float = 0.3
    score_drop: float = 0.15
    research_period: int = 20
    twin_margin: float = 0.05
    switch_votes: int = 2
    switch_margin: float = 0.15
    history: int = 8
    max_tracks: int = 64
    velocity: bool = True
    max_angular_speed: float = 3.0
    max_speed: float = 2.0
    birth_hypotheses: int = 256
    birth_survivors: int = 64
    track_icp_iterations: int = 3
    depth_only: bool = True
    max_unmasked: float = 0.5
    max_mask_delay: float = 1.0
    segment_dilation_px: int = 4
    segment_depth_band: float = 0.02
    segment_min_pixels: int = 50
    segment_verify_dilation_px: int = 1
    segment_verify_band: float = 0.01
    segment_support_distance: float = 0.005
    defer_research: bool = False
    colour_decay: float = 0.7
    colour_threshold: float = 0.06

    def __post_init__(self):
        """Validate ranges."""
        for name in ('confirm_hits', 'max_misses', 'research_period', 'switch_votes',
                     'history', 'max_tracks', 'birth_hypotheses', 'birth_survivors',
                     'track_icp_iterations'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f'TrackerConfig.{name} must be an int, got {value!r}')
        for name in ('confirm_hits', 'switch_votes', 'history', 'max_tracks'):
            if getattr(self, name) < 1:
                raise ValueError(f'TrackerConfig.{name} must be >= 1, got {getattr(self, name)}')
        for name in ('max_misses', 'research_period', 'birth_hypotheses', 'birth_survivors',
                     'track_icp_iterations'):
            if getattr(self, name) < 0:
                raise ValueError(f'TrackerConfig.{name} must be >= 0, got {getattr(self, name)}')
        for name in ('depth_only', 'defer_research'):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f'TrackerConfig.{name} must be a bool, got '
                                f'{getattr(self, name)!r}')
        for group, prefix in (('segment', 'segment_*'), ('evidence', 'colour_*')):
            try:
                getattr(self, group)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f'TrackerConfig.{prefix}: {exc}') from None
        for name in ('gate_distance', 'max_age', 'reset_gap', 'max_angular_speed', 'max_speed',
                     'max_unmasked', 'max_mask_delay'):
            if not getattr(self, name) > 0:
                raise ValueError(f'TrackerConfig.{name} must be > 0, got {getattr(self, name)}')
        for name in ('min_score', 'score_drop', 'twin_margin', 'switch_margin'):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f'TrackerConfig.{name} must be in [0, 1], got '
                                 f'{getattr(self, name)}')

    @property
    def evidence(self):
        """The EvidenceConfig of the ``colour_*`` fields."""
        from cloudaae_ros.inference.twin_evidence import EvidenceConfig
        return EvidenceConfig(self.colour_decay, self.colour_threshold)

    @property
    def segment(self):
        """The PredictedSegmentConfig of the ``segment_*`` fields."""
        return PredictedSegmentConfig(self.segment_dilation_px, self.segment_depth_band,
                                      self.segment_min_pixels,
                                      self.segment_verify_dilation_px,
                                      self.segment_verify_band,
                                      self.segment_support_distance)


@dataclass
class Track:
    """One tracked object (mutable state of the tracker).

    Attributes:
        track_id: stable int id, unique while the tracker lives (resets included).
        class_id: class index.
        R: (3, 3) float64 rotation; t: (3,) float64 translation, metres, at ``stamp``.
        score: last verification score.
        stamp: seconds of the last hit.
        centre: (3,) float64, metres, centroid of the last observed segment.
        hits, misses: counts (misses are consecutive).
        confirmed: True after ``confirm_hits`` hits.
        scores: deque of recent scores.
        velocity: (angular (3,) rad/s, linear (3,) m/s) or None.
        since_search: frames since the last full search.
        votes: consecutive searches a different pose won.
        box: (4,) int mask bounding box (x0, y0, x1, y1) of the last hit, pixels.
        poses: deque of (stamp, R (3, 3), t (3,) metres) of the recent hits, oldest first
            (a late mask corrects the track as of its own stamp).
        evidence: inference.twin_evidence.TwinEvidence of its colour (None until a colour
            image is seen).

    """

    track_id: int
    class_id: int
    R: np.ndarray
    t: np.ndarray
    score: float
    stamp: float
    centre: np.ndarray
    box: np.ndarray
    hits: int = 1
    misses: int = 0
    confirmed: bool = False
    scores: deque = field(default_factory=deque)
    velocity: tuple = None
    since_search: int = 0
    votes: int = 0
    poses: deque = field(default_factory=lambda: deque(maxlen=64))
    evidence: object = None

    def predict(self, stamp, use_velocity=True):
        """Return the (R (3, 3), t (3,) metres) expected at ``stamp`` seconds."""
        if not use_velocity or self.velocity is None:
            return self.R, self.t
        dt = stamp - self.stamp
        w, v = self.velocity
        return axis_angle_to_matrix(w * dt) @ self.R, self.t + v * dt


@dataclass(frozen=True)
class TrackingResult:
    """One frame's tracked estimates.

    Attributes:
        estimates: list of PoseEstimate with ``track_id`` set, in segment order.
        rejected: list of (segment position, SegmentRejected).
        reset: True when this frame reset the tracks (stamp jump or gap).
        timings: dict of seconds: ``prepare``, ``tracked``, ``search``, ``total``.
        searched: number of segments that went through the full search.
        tracked: number that only took the cheap path.
        depth_only: tracks that took a depth-only update (no segment of theirs).
        depth_only_verified: of those, the ones whose pose verified (and is reported, with
            ``segment_index`` -1).
        coasting: live tracks not reported this frame (their update failed).
        dropped: tracks dropped this frame (misses, or coasting past ``max_unmasked``).
        late: True for a late mask (:meth:`Tracker.correct`): the estimates are as of its
            stamp, for the record, not to publish.

    """

    estimates: list
    rejected: list
    reset: bool
    timings: dict
    searched: int
    tracked: int
    depth_only: int = 0
    depth_only_verified: int = 0
    coasting: int = 0
    dropped: int = 0
    late: bool = False


@dataclass(frozen=True)
class DeferredSearch:
    """Full searches that an update left out (``defer_research``), to run elsewhere.

    Attributes:
        segments: list of (class_id, sampled (n, 3), cleaned (M, 3)) metres, the segments.
        tensors: verification.FrameTensors of those segments (or None).
        track_ids: list of int, each segment's track.
        cheap: list of PoseEstimate, each track's pose in that frame (its cheap path).
        stamp: float seconds of the frame.
        color: colour_check.ColourImage of the frame, or None.

    """

    segments: list
    tensors: object
    track_ids: list
    cheap: list
    stamp: float
    color: object = None


def past_view(track, stamp):
    """A copy of ``track`` as it was at ``stamp`` (its recorded pose nearest in time).

    Args:
        track: Track.
        stamp: float seconds.

    Returns:
        Track (a copy: pose, stamp and centre then, no velocity, a copy of the colour
        evidence), or None when the track has no recorded pose.

    """
    if not track.poses:
        return None
    then, R, t = min(track.poses, key=lambda p: abs(p[0] - stamp))
    view = copy.copy(track)
    view.R, view.t, view.stamp = np.array(R), np.array(t), float(then)
    view.centre = np.asarray(track.centre) + (np.asarray(t) - np.asarray(track.t))
    view.velocity, view.scores = None, deque(track.scores, maxlen=track.scores.maxlen)
    view.evidence = copy.deepcopy(track.evidence)
    return view


def carry_correction(track, view, R, t):
    """Carry a correction found at a past stamp to the track's current pose, in place.

    The correction is the decided pose (``R``, ``t``) against the track's pose then
    (``view``), in the object frame; the track's motion since then is kept:
    ``T_now <- T_now T_then^-1 T_decided``.

    Args:
        track: the live Track (changed in place).
        view: the Track as it was then (:func:`past_view`).
        R: (3, 3) float decided rotation then.
        t: (3,) float decided translation then, metres.

    """
    motion = np.asarray(track.R) @ np.asarray(view.R).T  # (3, 3) camera frame, then -> now
    track.R = motion @ np.asarray(R, np.float64)
    track.t = motion @ (np.asarray(t, np.float64) - view.t) + np.asarray(track.t)
    track.velocity = None


def mask_box(mask):
    """(4,) int bounding box (x0, y0, x1, y1) of a (H, W) bool mask, pixels."""
    ys = np.flatnonzero(mask.any(axis=1))
    xs = np.flatnonzero(mask.any(axis=0))
    return np.array([xs[0], ys[0], xs[-1] + 1, ys[-1] + 1])


def box_iou(a, b):
    """Intersection over union of two (4,) boxes."""
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0
