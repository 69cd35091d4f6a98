# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The search run so that one segment's failure never loses the others; alternatives.

:func:`search_isolated` runs the batched hypothesis search over a frame's segments and,
if it raises, over each segment alone, rejecting only those that fail;
:func:`attempt` wraps one segment's step the same way; :func:`alternative_poses` picks
the search's poses that verify as well as the best but are another pose (for the
covariance).
"""

import numpy as np
import torch

from cloudaae_ros.geometry.backprojection import SegmentRejected
from cloudaae_ros.geometry.rotations import geodesic_angle
from cloudaae_ros.inference.results import PoseEstimate


def _subset(frame, rows):
    """Return the frame tensors restricted to the masks of ``rows``, or None."""
    return None if frame is None else frame.subset(rows)


def search_isolated(search, observed, R, t, frame, R_out, t_out, failed, good, alternatives_of):
    """Search the segments ``good`` at once; on an error, one segment at a time.

    Args:
        search: HypothesisSearch; observed: list of (class_id, (M, 3) metres) segments.
        R: (S, 3, 3) and t: (S, 3) metres, the starting (network) poses.
        frame: verification.FrameTensors (one mask per segment) or None.
        R_out, t_out: (S, 3, 3), (S, 3) arrays written in place.
        failed: dict position -> SegmentRejected, added to in place.
        good: positions to search.
        alternatives_of: callable(class_id, R (K, 3, 3), t (K, 3), score (K,)) -> list.

    Writes the best poses into ``R_out`` (S, 3, 3) and ``t_out`` (S, 3) in place and adds
    the segments that fail alone to ``failed`` (dict position -> SegmentRejected).

    Returns:
        dict position -> list of (R, t) alternatives (see :meth:`finish_poses`).

    """
    with torch.no_grad():
        try:
            groups = [(good, search.search_candidates(
                [observed[i] for i in good], R[good], t[good], _subset(frame, good)))]
        except Exception:  # noqa: BLE001 (one bad segment must not lose the frame)
            groups = []
            for i in good:
                res = attempt(lambda: search.search_candidates(
                    [observed[i]], R[[i]], t[[i]], _subset(frame, [i])), 'search')
                if isinstance(res, SegmentRejected):
                    failed[i] = res
                else:
                    groups.append(([i], res))
    alternatives = {}
    for rows, (R_c, t_c, score) in groups:  # (S, K, 3, 3), (S, K, 3), (S, K)
        for k, i in enumerate(rows):
            if np.all(np.isfinite(R_c[k, 0])) and np.all(np.isfinite(t_c[k, 0])):
                R_out[i], t_out[i] = R_c[k, 0], t_c[k, 0]
                alternatives[i] = alternatives_of(observed[i][0], R_c[k], t_c[k], score[k])
            else:
                failed[i] = SegmentRejected('non_finite', len(observed[i][1]),
                                            'the search returned a non-finite pose')
    return alternatives


def alternative_poses(twins, R, t, score, margin, same_pose):
    """Candidates near the best's score but neither its pose nor a listed twin of it.

    Args:
        twins: inference.symmetry.SymmetryTwins of the class.
        R: (K, 3, 3) float candidate rotations, best first; t: (K, 3) metres.
        score: (K,) float scores, best first.
        margin: a candidate within this of the best score is an alternative ...
        same_pose: radians; ... unless its nearest twin is this near the best.

    Returns:
        list of (R (3, 3), t (3,)) alternatives.

    """
    out = []
    for R_k, t_k, s_k in zip(R[1:], t[1:], score[1:]):
        if s_k < score[0] - margin or not np.all(np.isfinite(R_k)):
            continue
        near = R_k if twins.trivial else twins.nearest(R_k, t_k, R[0])[0]
        if geodesic_angle(near, R[0]) > same_pose:
            out.append((R_k, t_k))
    return out


def attempt(fn, stage):
    """Return fn() or, if it raises or returns a non-finite pose, a SegmentRejected."""
    try:
        out = fn()
    except Exception as exc:  # noqa: BLE001 (isolate one segment's failure)
        return SegmentRejected('estimation_failed', 0,
                               f'{stage} failed: {type(exc).__name__}: {exc}')
    if isinstance(out, PoseEstimate) and not (np.all(np.isfinite(out.R))
                                              and np.all(np.isfinite(out.t))):
        return SegmentRejected('non_finite', 0, f'{stage} returned a non-finite pose')
    return out
