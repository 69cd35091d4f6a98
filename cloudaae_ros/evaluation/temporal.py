# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Temporal stability of pose estimates over a sequence, measured against the ground truth.

For one object instance seen in frames ``0 .. T-1`` (consecutive camera frames), each pair
``(k, k+1)`` where both frames have an estimate carries frame k's estimate to frame k+1 by
the ground truth's motion and compares it with frame k+1's estimate. With 4x4 model-to-camera
poses (``x_cam = R @ x_model + t``, metres, bop_toolkit argument order ``R_est, t_est, R_gt,
t_gt``)::

    M         = T_gt(k+1) @ inv(T_gt(k))        # the object's motion in the camera frame
    predicted = M @ T_est(k)
    rotation change    = angle(R_est(k+1) @ predicted_R^T), degrees, in [0, 180]
    translation change = |t_est(k+1) - predicted_t|, metres (the jitter)

An estimate that is wrong by the same object-frame transform in every frame
(``T_est = T_gt @ O``) changes by 0: a consistent pose is steady, right or wrong. The
measure is raw: a switch between symmetry twins (a can turned about its axis, a box by a
half-turn) counts as a change, since a grasp defined in the object frame turns with it.

Summaries (:class:`TemporalSummary`): share of pairs whose rotation change exceeds 90 degrees
(flips) and 20 degrees, median rotation change, median and RMS translation jitter (mm).
:func:`summarize_tracks` pools pairs over instances and per BOP ``obj_id``. No ROS imports.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

import numpy as np

FLIP_DEG = 90.0  # a rotation change above this is a flip
LARGE_DEG = 20.0  # the second reported rotation-change threshold


class PairChanges(NamedTuple):
    """Motion-compensated changes of the valid consecutive pairs of one track.

    Attributes:
        first: (P,) int64 index (into the track's arrays) of each pair's first frame k.
        rotation_deg: (P,) float64 rotation change, degrees, in [0, 180].
        translation_m: (P,) float64 translation change, metres, >= 0.

    """

    first: np.ndarray
    rotation_deg: np.ndarray
    translation_m: np.ndarray


@dataclass(frozen=True)
class TemporalSummary:
    """Temporal measures over a set of pairs (NaN for the statistics when there are none).

    Attributes:
        pairs: int, number of valid consecutive pairs.
        flips: float, share of pairs with rotation change > ``flip_deg``, percent 0..100.
        over_large: float, share of pairs with rotation change > ``large_deg``, percent.
        median_rotation_deg: float, median rotation change, degrees.
        median_translation_mm: float, median translation change, millimetres.
        rms_translation_mm: float, root mean square translation change, millimetres.
        flip_deg: float, the flip threshold used, degrees.
        large_deg: float, the second threshold used, degrees.

    """

    pairs: int
    flips: float
    over_large: float
    median_rotation_deg: float
    median_translation_mm: float
    rms_translation_mm: float
    flip_deg: float = FLIP_DEG
    large_deg: float = LARGE_DEG

    def as_dict(self):
        """Return the fields as a JSON-ready dict (NaN becomes None)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in self.__dict__.items()}


@dataclass(frozen=True, eq=False)
class InstanceTrack:
    """One object instance over a sequence of frames, in time (``im_id``) order.

    Attributes:
        obj_id: int, BOP object id.
        scene_id: int, BOP scene id.
        im_ids: (T,) int64 strictly increasing image ids.
        R_est: (T, 3, 3) float64 estimated rotations (anything where ``valid`` is False).
        t_est: (T, 3) float64 estimated translations, metres.
        R_gt: (T, 3, 3) float64 ground-truth rotations.
        t_gt: (T, 3) float64 ground-truth translations, metres.
        valid: (T,) bool, frame has an estimate.

    """

    obj_id: int
    scene_id: int
    im_ids: np.ndarray
    R_est: np.ndarray
    t_est: np.ndarray
    R_gt: np.ndarray
    t_gt: np.ndarray
    valid: np.ndarray


def _as_stack(value, shape, name):
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_:
        raise TypeError(f'{name} must be a numeric array, got dtype {arr.dtype}')
    if arr.ndim != len(shape) + 1 or arr.shape[1:] != shape:
        raise ValueError(f'{name} must have shape (T, {", ".join(map(str, shape))}), '
                         f'got {arr.shape}')
    return arr.astype(np.float64)


def _check_inputs(R_est, t_est, R_gt, t_gt, valid, im_ids):
    R_est, R_gt = _as_stack(R_est, (3, 3), 'R_est'), _as_stack(R_gt, (3, 3), 'R_gt')
    t_est, t_gt = _as_stack(t_est, (3,), 't_est'), _as_stack(t_gt, (3,), 't_gt')
    T = len(R_gt)
    if not len(R_est) == len(t_est) == len(t_gt) == T:
        raise ValueError(f'R_est, t_est, R_gt, t_gt must have the same length T, got '
                         f'{len(R_est)}, {len(t_est)}, {T}, {len(t_gt)}')
    valid = np.ones(T, dtype=bool) if valid is None else np.asarray(valid)
    if valid.dtype != np.bool_ or valid.shape != (T,):
        raise ValueError(f'valid must be a (T,) = ({T},) bool array, got {valid.dtype} '
                         f'{valid.shape}')
    if not (np.all(np.isfinite(R_gt)) and np.all(np.isfinite(t_gt))):
        raise ValueError('R_gt and t_gt must be finite')
    if not (np.all(np.isfinite(R_est[valid])) and np.all(np.isfinite(t_est[valid]))):
        raise ValueError('R_est and t_est must be finite where valid')
    if im_ids is not None:
        im_ids = np.asarray(im_ids)
        if not np.issubdtype(im_ids.dtype, np.integer) or im_ids.shape != (T,):
            raise ValueError(f'im_ids must be a (T,) = ({T},) int array, got {im_ids.dtype} '
                             f'{im_ids.shape}')
        if np.any(np.diff(im_ids) <= 0):
            raise ValueError('im_ids must be strictly increasing (time order)')
    return R_est, t_est, R_gt, t_gt, valid, im_ids


def rotation_angle_deg(R):
    """Rotation angle of each matrix, degrees, accurate near 0 and 180.

    Args:
        R: (..., 3, 3) float rotation matrices.

    Returns:
        (...,) float64 angles, degrees, in [0, 180].

    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f'R must have shape (..., 3, 3), got {R.shape}')
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0  # (...,)
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], axis=-1)  # (..., 3)
    sin = np.linalg.norm(skew, axis=-1) / 2.0  # (...,)
    return np.degrees(np.arctan2(sin, cos))


def motion_compensated_changes(R_est, t_est, R_gt, t_gt, valid=None, im_ids=None, max_gap=1):
    """Rotation and translation change between consecutive estimates, net of true motion.

    Args:
        R_est: (T, 3, 3) float estimated rotations (ignored where not ``valid``).
        t_est: (T, 3) float estimated translations, metres.
        R_gt: (T, 3, 3) float ground-truth rotations.
        t_gt: (T, 3) float ground-truth translations, metres.
        valid: (T,) bool, frame has an estimate (default: all).
        im_ids: (T,) int strictly increasing image ids, or None (entries are consecutive).
        max_gap: int >= 1; with ``im_ids``, a pair is entries k, k+1 whose ids differ by at
            most this (1: only truly consecutive frames).

    Returns:
        :class:`PairChanges` of the pairs (k, k+1) where both frames are valid.

    Raises:
        TypeError: a non-numeric array.
        ValueError: wrong shapes or lengths, non-finite values, bad ``valid``, ``im_ids``
            not increasing, ``max_gap`` < 1.

    """
    R_est, t_est, R_gt, t_gt, valid, im_ids = _check_inputs(R_est, t_est, R_gt, t_gt, valid,
                                                            im_ids)
    if isinstance(max_gap, bool) or not isinstance(max_gap, (int, np.integer)) or max_gap < 1:
        raise ValueError(f'max_gap must be an int >= 1, got {max_gap!r}')
    ok = valid[:-1] & valid[1:]  # (T-1,)
    if im_ids is not None:
        ok &= np.diff(im_ids) <= max_gap
    k = np.flatnonzero(ok)  # (P,)
    R_m = R_gt[k + 1] @ np.swapaxes(R_gt[k], -1, -2)  # (P, 3, 3) true motion
    R_pred = R_m @ R_est[k]  # (P, 3, 3)
    rot = rotation_angle_deg(R_est[k + 1] @ np.swapaxes(R_pred, -1, -2))  # (P,)
    off0 = t_est[k] - t_gt[k]  # (P, 3) estimate minus truth, frame k
    off1 = t_est[k + 1] - t_gt[k + 1]
    trans = np.linalg.norm(off1 - np.einsum('pij,pj->pi', R_m, off0), axis=-1)  # (P,)
    return PairChanges(k.astype(np.int64), rot, trans)


def _concat(changes):
    if isinstance(changes, PairChanges):
        changes = [changes]
    changes = list(changes)
    for c in changes:
        if not isinstance(c, PairChanges):
            raise TypeError(f'changes must be PairChanges or an iterable of them, got '
                            f'{type(c).__name__}')
    rot = np.concatenate([c.rotation_deg for c in changes] or [np.zeros(0)])
    trans = np.concatenate([c.translation_m for c in changes] or [np.zeros(0)])
    return rot, trans


def summarize_changes(changes, flip_deg=FLIP_DEG, large_deg=LARGE_DEG):
    """Pool the pairs of one or many tracks into a :class:`TemporalSummary`.

    Args:
        changes: a :class:`PairChanges` or an iterable of them (pairs are pooled).
        flip_deg: float in (0, 180), rotation change above which a pair is a flip.
        large_deg: float in (0, 180), the second threshold, degrees.

    Returns:
        :class:`TemporalSummary` (percentages and statistics NaN when there are no pairs).

    """
    for name, value in (('flip_deg', flip_deg), ('large_deg', large_deg)):
        if not 0.0 < float(value) < 180.0:
            raise ValueError(f'{name} must lie in (0, 180) degrees, got {value!r}')
    rot, trans = _concat(changes)  # (P,) degrees, (P,) metres
    if len(rot) == 0:
        nan = float('nan')
        return TemporalSummary(0, nan, nan, nan, nan, nan, float(flip_deg), float(large_deg))
    return TemporalSummary(int(len(rot)), float(100.0 * np.mean(rot > flip_deg)),
                           float(100.0 * np.mean(rot > large_deg)), float(np.median(rot)),
                           float(1000.0 * np.median(trans)),
                           float(1000.0 * np.sqrt(np.mean(trans ** 2))),
                           float(flip_deg), float(large_deg))


def track_changes(track, max_gap=1):
    """Return :func:`motion_compensated_changes` of an :class:`InstanceTrack`."""
    if not isinstance(track, InstanceTrack):
        raise TypeError(f'track must be an InstanceTrack, got {type(track).__name__}')
    return motion_compensated_changes(track.R_est, track.t_est, track.R_gt, track.t_gt,
                                      track.valid, track.im_ids, max_gap)


def summarize_tracks(tracks, flip_deg=FLIP_DEG, large_deg=LARGE_DEG, max_gap=1):
    """Temporal measures per BOP object and pooled over every instance's pairs.

    Args:
        tracks: iterable of :class:`InstanceTrack`.
        flip_deg: flip threshold, degrees.
        large_deg: second threshold, degrees.
        max_gap: largest ``im_id`` step that still makes a pair.

    Returns:
        (per_object, pooled): dict obj_id -> :class:`TemporalSummary` (sorted by obj_id),
        and the :class:`TemporalSummary` of all pairs of all tracks.

    """
    groups = {}
    for track in tracks:
        groups.setdefault(int(track.obj_id), []).append(track_changes(track, max_gap))
    per_object = {obj_id: summarize_changes(groups[obj_id], flip_deg, large_deg)
                  for obj_id in sorted(groups)}
    pooled = summarize_changes([c for g in groups.values() for c in g], flip_deg, large_deg)
    return per_object, pooled


def tracks_from_records(records):
    """Group per-frame records into one :class:`InstanceTrack` per (scene_id, obj_id).

    Args:
        records: iterable of objects with ``scene_id``, ``im_id``, ``obj_id``, ``R_est``
            ((3, 3) or None when no estimate), ``t_est`` ((3,) metres or None), ``R_gt``,
            ``t_gt`` (metres), e.g. ``dataset_evaluation.EvalRecord``.

    Returns:
        list of :class:`InstanceTrack` sorted by (scene_id, obj_id), frames in im_id order.

    Raises:
        ValueError: an object appears twice in one image (the instance identity across
            frames is then unknown).

    """
    groups = {}
    for r in records:
        key = (int(r.scene_id), int(r.obj_id))
        frames = groups.setdefault(key, {})
        if int(r.im_id) in frames:
            raise ValueError(f'obj_id {key[1]} appears twice in scene {key[0]} image '
                             f'{int(r.im_id)}: instances cannot be told apart across frames')
        frames[int(r.im_id)] = r
    tracks = []
    for (scene_id, obj_id), frames in sorted(groups.items()):
        recs = [frames[i] for i in sorted(frames)]
        valid = np.array([r.R_est is not None for r in recs], dtype=bool)
        eye = np.eye(3)
        tracks.append(InstanceTrack(
            obj_id, scene_id, np.array(sorted(frames), dtype=np.int64),
            np.array([r.R_est if r.R_est is not None else eye for r in recs], np.float64),
            np.array([np.reshape(r.t_est, 3) if r.t_est is not None else np.zeros(3)
                      for r in recs], np.float64),
            np.array([r.R_gt for r in recs], np.float64),
            np.array([np.reshape(r.t_gt, 3) for r in recs], np.float64), valid))
    return tracks


def format_summaries(per_object, pooled, names=None):
    """Render :func:`summarize_tracks` output as fixed-width text (one line per object).

    Args:
        per_object: dict obj_id -> :class:`TemporalSummary`.
        pooled: :class:`TemporalSummary` of all pairs.
        names: dict obj_id -> display name; None = ``obj_XXXXXX``.

    Returns:
        str with columns object, pairs, flips (%), > large_deg (%), median rotation change
        (deg), median and RMS translation jitter (mm).

    """
    head = f'{"object":22s} {"pairs":>6s} {"flip%":>6s} {f">{pooled.large_deg:g}%":>6s} ' \
           f'{"med deg":>8s} {"med mm":>7s} {"rms mm":>7s}'
    lines = [head, '-' * len(head)]
    named = [((names or {}).get(k, f'obj_{k:06d}'), s) for k, s in per_object.items()]
    for i, (name, s) in enumerate(named + [('all', pooled)]):
        if i == len(named):
            lines.append('-' * len(head))
        lines.append(f'{name:22s} {s.pairs:6d} {s.flips:6.1f} {s.over_large:6.1f} '
                     f'{s.median_rotation_deg:8.2f} {s.median_translation_mm:7.2f} '
                     f'{s.rms_translation_mm:7.2f}')
    lines.append(f'consecutive pairs, estimate carried by the ground-truth motion; flip% = '
                 f'share of pairs with rotation change > {pooled.flip_deg:g} deg')
    return '\n'.join(lines)
