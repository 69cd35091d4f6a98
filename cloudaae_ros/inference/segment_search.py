# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The search run so that one segment's failure never loses the others; alternatives.

:func:`search_isolated` runs the batched hypothesis search over a frame's segments and,
if it raises, over each segment alone, rejecting only those that fail;
:func:`attempt` wraps one segment's step the same way; :func:`alternative_poses` picks
the search's poses that verify as well as the best but are another pose (for the
covariance).

Which failures are the segment's. An exception that a segment's own data can cause
(:data:`SEGMENT_ERRORS`: ``ValueError``, which includes ``SegmentRejected`` and numpy's
``LinAlgError``; ``LookupError``, e.g. an index past a short segment; ``ArithmeticError``;
torch's ``LinAlgError``, an ill-conditioned fit) rejects that segment as
``estimation_failed``. Any other exception is not about the segment but about the machine
(:func:`is_search_error`): ``RuntimeError`` and so ``torch.OutOfMemoryError``, device
mismatches, CUDA and accelerator errors and ``NotImplementedError`` (a kernel missing for
the device); ``TypeError`` (e.g. ``.numpy()`` of a CUDA tensor); ``MemoryError``,
``OSError``, ``AttributeError``. Such a segment is rejected as ``search_error``
(:class:`SearchFailure`, the exception kept as ``cause``); the first error of each
exception type is logged per :class:`ErrorLog` (the estimator keeps one) with its stage,
message and traceback (logger ``cloudaae_ros.inference.segment_search``; later ones are
only counted); and when every segment of a call fails with the same exception type,
:func:`raise_if_all_failed` raises :class:`SearchError` from it.
"""

import logging
import threading

import numpy as np
import torch

from cloudaae_ros.geometry.backprojection import SegmentRejected
from cloudaae_ros.geometry.rotations import geodesic_angle
from cloudaae_ros.inference.results import PoseEstimate

LOGGER = logging.getLogger(__name__)
SEARCH_ERROR = 'search_error'
SEGMENT_ERRORS = (ValueError, LookupError, ArithmeticError, torch.linalg.LinAlgError)


def is_search_error(exc):
    """True if ``exc`` is not about the segment (torch, CUDA, memory; see the module)."""
    return isinstance(exc, Exception) and not isinstance(exc, SEGMENT_ERRORS)


class SearchFailure(SegmentRejected):
    """A segment rejected for a failure that is not its own (reason ``search_error``).

    Attributes:
        reason: ``'search_error'``.
        count: points of the segment.
        stage: the step that failed ('search', 'ICP', ...).
        cause: the exception.

    """

    def __init__(self, count, stage, cause):
        """Record ``cause`` of ``stage`` on a segment of ``count`` points."""
        super().__init__(SEARCH_ERROR, count, f'{stage} failed: {type(cause).__name__}: {cause}')
        self.stage, self.cause = stage, cause


class SearchError(RuntimeError):
    """Every segment of a call failed with the same search error (``__cause__`` holds it)."""


class ErrorLog:
    """Log the first search error of each exception type; thread-safe."""

    def __init__(self, logger=LOGGER):
        """Log to ``logger`` (a logging.Logger)."""
        self.logger = logger
        self._seen = set()
        self._lock = threading.Lock()

    def report(self, stage, exc):
        """Log ``exc`` raised by ``stage`` at WARNING with its traceback, if its type is new.

        Returns:
            True when it was logged.

        """
        key = type(exc)
        with self._lock:
            if key in self._seen:
                return False
            self._seen.add(key)
        self.logger.warning('%s failed, not because of the segment: %s: %s (logged once '
                            'per exception type; the segments count as %s)', stage,
                            type(exc).__name__, exc, SEARCH_ERROR, exc_info=exc)
        return True


_DEFAULT_LOG = ErrorLog()


def rejection(exc, stage, count, errors=None):
    """Return the SegmentRejected of a segment whose ``stage`` raised ``exc``.

    Args:
        exc: the exception.
        stage: str naming the step.
        count: points of the segment.
        errors: ErrorLog that logs a search error (None: the module's).

    Returns:
        SearchFailure (logged) for a search error, else SegmentRejected
        ('estimation_failed').

    """
    if is_search_error(exc):
        (errors or _DEFAULT_LOG).report(stage, exc)
        return SearchFailure(count, stage, exc)
    return SegmentRejected('estimation_failed', count,
                           f'{stage} failed: {type(exc).__name__}: {exc}')


def raise_if_all_failed(failed, total):
    """Raise SearchError when all ``total`` segments failed with one kind of search error.

    Args:
        failed: dict position -> SegmentRejected of the failed segments.
        total: segments of the call.

    Raises:
        SearchError: from the first segment's cause, naming its type and message.

    """
    causes = [f.cause for f in failed.values() if isinstance(f, SearchFailure)]
    if total < 1 or len(causes) != total or len({type(c) for c in causes}) != 1:
        return
    first = causes[0]
    raise SearchError(f'every segment ({total}) failed with {type(first).__name__}: {first} '
                      f'(not a fault of the segments: torch, the device or memory)') from first


def _subset(frame, rows):
    """Return the frame tensors restricted to the masks of ``rows``, or None."""
    return None if frame is None else frame.subset(rows)


def search_isolated(search, observed, R, t, frame, R_out, t_out, failed, good, alternatives_of,
                    errors=None):
    """Search the segments ``good`` at once; on an error, one segment at a time.

    Args:
        search: HypothesisSearch; observed: list of (class_id, (M, 3) metres) segments.
        R: (S, 3, 3) and t: (S, 3) metres, the starting (network) poses.
        frame: verification.FrameTensors (one mask per segment) or None.
        R_out, t_out: (S, 3, 3), (S, 3) arrays written in place.
        failed: dict position -> SegmentRejected, added to in place.
        good: positions to search.
        alternatives_of: callable(class_id, R (K, 3, 3), t (K, 3), score (K,)) -> list.
        errors: ErrorLog of the search errors (None: the module's).

    Writes the best poses into ``R_out`` (S, 3, 3) and ``t_out`` (S, 3) in place and adds
    the segments that fail alone to ``failed`` (dict position -> SegmentRejected,
    a SearchFailure for a search error). A search error of the batched search is logged even
    when every segment then succeeds alone.

    Returns:
        dict position -> list of (R, t) alternatives (see :meth:`finish_poses`).

    """
    with torch.no_grad():
        try:
            groups = [(good, search.search_candidates(
                [observed[i] for i in good], R[good], t[good], _subset(frame, good)))]
        except Exception as exc:  # noqa: BLE001 (one bad segment must not lose the frame)
            if is_search_error(exc):
                (errors or _DEFAULT_LOG).report('batched search', exc)
            groups = []
            for i in good:
                res = attempt(lambda: search.search_candidates(
                    [observed[i]], R[[i]], t[[i]], _subset(frame, [i])), 'search',
                    errors, len(observed[i][1]))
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


def attempt(fn, stage, errors=None, count=0):
    """Return fn() or, if it raises or returns a non-finite pose, a SegmentRejected.

    Args:
        fn: callable of the segment's step.
        stage: str naming the step (in the rejection's message).
        errors: ErrorLog of the search errors (None: the module's).
        count: points of the segment (the rejection's ``count``).

    Returns:
        fn's result; or :func:`rejection` of its exception (a SearchFailure for a search
        error, else 'estimation_failed'); or SegmentRejected('non_finite').

    """
    try:
        out = fn()
    except Exception as exc:  # noqa: BLE001 (isolate one segment's failure; classified)
        return rejection(exc, stage, count, errors)
    if isinstance(out, PoseEstimate) and not (np.all(np.isfinite(out.R))
                                              and np.all(np.isfinite(out.t))):
        return SegmentRejected('non_finite', count, f'{stage} returned a non-finite pose')
    return out
