# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Starting translations and poses of the ``hypotheses`` search, from a segment's points.

:func:`surface_translations` puts a posed model's near side on the segment (the model
behind the surface the camera sees), :func:`centre_estimate` keeps the network's centroid
unless it is more than a diameter off the segment, and :func:`segment_start` poses an
object the network does not know from the segment's principal axes.
"""

import numpy as np

from cloudaae_ros.geometry.rotation_sets import align_principal_axes, principal_axes


def surface_translations(R, model_points, segment, front=0.3):
    """Translations that put the model's near side onto the segment's centroid.

    For each rotation the model points nearest to the camera (the ``front`` fraction
    along the viewing ray through the segment's centroid) stand for the surface the
    camera sees; the translation moves their centroid onto the segment's centroid, so
    the model lies behind the observed surface, not in front of it.

    Args:
        R: (H, 3, 3) rotations, object to camera.
        model_points: (V, 3) float, metres, object frame.
        segment: (P, 3) float, metres, camera frame.
        front: fraction of the model points taken as its near side.

    Returns:
        (H, 3) float64 translations, metres.

    """
    R = np.asarray(R, np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f'R must have shape (H, 3, 3), got {R.shape}')
    if not 0.0 < front <= 1.0:
        raise ValueError(f'front must be in (0, 1], got {front}')
    seg_c = _check_centroid(_points('segment', segment).mean(0))  # (3,)
    ray = seg_c / np.linalg.norm(seg_c)
    posed = np.einsum('hij,vj->hvi', R, _points('model_points', model_points))  # (H, V, 3)
    depth = posed @ ray  # (H, V)
    near = depth <= np.quantile(depth, front, axis=1, keepdims=True)
    surface = (posed * near[..., None]).sum(1) / near.sum(1, keepdims=True)  # (H, 3)
    return seg_c - surface


def centre_estimate(R_net, t_net, centroid, segment, diameter):
    """Where the model's centroid goes, metres, camera frame.

    Args:
        R_net: (3, 3) network rotation.
        t_net: (3,) network translation, metres.
        centroid: (3,) model centroid, metres, object frame.
        segment: (P, 3) observed points, metres, camera frame.
        diameter: model diameter, metres.

    Returns:
        (3,) float64: the network's centroid position, or, when that is more than a
        diameter from the segment's centroid, that centroid pushed back along the viewing
        ray by a quarter of the diameter.

    """
    R_net, t_net, centroid = (np.asarray(a, np.float64) for a in (R_net, t_net, centroid))
    if R_net.shape != (3, 3) or t_net.shape != (3,) or centroid.shape != (3,):
        raise ValueError('R_net, t_net and centroid must have shapes (3, 3), (3,) and (3,), '
                         f'got {R_net.shape}, {t_net.shape} and {centroid.shape}')
    if not diameter > 0:
        raise ValueError(f'diameter must be > 0 metres, got {diameter}')
    centre = t_net + R_net @ centroid
    seg_c = _check_centroid(_points('segment', segment).mean(0))  # (3,)
    if np.linalg.norm(centre - seg_c) <= diameter:
        return centre
    return seg_c + 0.25 * diameter * seg_c / np.linalg.norm(seg_c)


def segment_start(cm, segment):
    """A starting pose from the segment alone (an object the network does not pose).

    Args:
        cm: the class's constants (``HypothesisSearch.class_model``: ``axes`` (3, 3)
            principal axes, ``diameter`` metres, ``centroid`` (3,) metres, object frame).
        segment: (P, 3) float, metres, camera frame, P >= 3.

    Returns:
        (R (3, 3) float64: the model's principal axes on the segment's, t (3,) float64
        metres: the model's centroid a quarter diameter behind the segment's centroid
        along the viewing ray).

    """
    pts = _points('segment', segment)
    if len(pts) < 3:
        raise ValueError(f'segment must have at least 3 points, got {len(pts)}')
    seg_c, seg_axes = principal_axes(pts)
    _check_centroid(seg_c)
    R = align_principal_axes(cm.axes, seg_axes)[0]
    centre = seg_c + 0.25 * cm.diameter * seg_c / np.linalg.norm(seg_c)
    return R, centre - R @ cm.centroid


def _points(name, points):
    """(N, 3) float64 copy of ``points``, N >= 1, or ValueError naming ``name``."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f'{name} must have shape (N, 3) with N >= 1, got {pts.shape}')
    return pts


def _check_centroid(centroid):
    """Return the segment's centroid (3,) metres, or ValueError at the camera's origin."""
    if not np.linalg.norm(centroid) > 1e-9:
        raise ValueError('the segment\'s centroid is at the camera origin: no viewing ray')
    return centroid
