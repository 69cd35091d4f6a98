# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Hidden point removal (Katz, Tal and Basri 2007), exact, per sample and batched.

A point ``p`` (camera frame, camera at the origin) is visible when its spherical flip
``p + 2 (R - |p|) p / |p|`` with ``R = max|p| * 10**gamma`` is a vertex of the convex hull
of the flipped set plus the origin.

The batched path is exact too. It uses one fact of convex hulls: for sets ``A`` and ``S``,
every vertex of ``hull(A u S)`` that lies in ``A`` is a vertex of ``hull(A)``, and
``hull(A u S) = hull(vertices(hull(A)) u S)``. So the occluded visibility of an object needs
a hull of only the object's visible points plus the occluders, not of every model point.
"""

from concurrent.futures import ThreadPoolExecutor
import os
import threading

import numpy as np
from scipy.spatial import ConvexHull, QhullError

REFERENCE_GAMMA = 0.8 * np.pi
_POOL = None
_POOL_LOCK = threading.Lock()


def _check_points(points, name='points', ndim=2):
    points = np.asarray(points)
    if points.ndim != ndim or points.shape[-1] != 3:
        shape = '(N, 3)' if ndim == 2 else '(B, N, 3)'
        raise ValueError(f'{name} must have shape {shape}, got {points.shape}')
    if points.shape[-2] == 0:
        raise ValueError(f'{name} is empty')
    return points


def flip_radius(points, gamma=REFERENCE_GAMMA):
    """Return the HPR flip radius ``max|p| * 10**gamma``.

    Args:
        points: (N, 3) or (B, N, 3) float, metres, camera frame.
        gamma: flip exponent (reference 0.8 pi).

    Returns:
        float, or (B,) float64 for a batch, metres.

    """
    norms = np.linalg.norm(np.asarray(points, dtype=np.float64), axis=-1)  # (..., N)
    return norms.max(axis=-1) * 10.0 ** gamma


def spherical_flip(points, radius):
    """Flip points about a sphere centred at the camera.

    Args:
        points: (N, 3) float, metres, no point at the origin.
        radius: flip radius, metres.

    Returns:
        (N, 3) float64 flipped points, metres.

    """
    p = np.asarray(points, dtype=np.float64)
    norms = np.linalg.norm(p, axis=-1, keepdims=True)  # (N, 1)
    if np.any(norms <= 0):
        raise ValueError('HPR is undefined for a point at the camera origin')
    return p + 2.0 * (radius - norms) * p / norms


def _hull_vertex_mask(flipped):
    """Return (N,) bool: which rows of ``flipped`` are hull vertices (with the origin)."""
    n = len(flipped)
    mask = np.zeros(n, dtype=bool)
    if n < 4:
        mask[:] = True
        return mask
    try:
        hull = ConvexHull(np.vstack([flipped, np.zeros((1, 3))]))
    except QhullError:
        mask[:] = True  # degenerate (coplanar) set: every point is on the boundary
        return mask
    v = hull.vertices
    mask[v[v < n]] = True
    return mask


def hpr_open3d(points, gamma=REFERENCE_GAMMA):
    """Visible points of one cloud with Open3D's ``hidden_point_removal`` (baseline).

    Same arguments and result as :func:`hpr_naive` (the tests check they agree).
    """
    import open3d as o3d
    points = _check_points(points)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    _mesh, idx = cloud.hidden_point_removal([0.0, 0.0, 0.0], float(flip_radius(points, gamma)))
    mask = np.zeros(len(points), dtype=bool)
    mask[np.asarray(idx, dtype=np.int64)] = True
    return mask


def _pool():
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1),
                                       thread_name_prefix='hpr')
        return _POOL


def _visible_pair(obj, occ, gamma):
    """Clean and occluded visibility of one object; see :func:`hpr_with_occluders`."""
    r_clean = flip_radius(obj, gamma)
    f_obj = spherical_flip(obj, r_clean)
    vis_clean = _hull_vertex_mask(f_obj)
    both = np.vstack([obj, occ])
    r_occ = flip_radius(both, gamma)
    if r_occ != r_clean:  # an occluder point is the farthest: the flip differs, go in full
        vis_occ = _hull_vertex_mask(spherical_flip(both, r_occ))
        return vis_clean, vis_occ[:len(obj)], vis_occ[len(obj):]
    cand = np.flatnonzero(vis_clean)
    sub = _hull_vertex_mask(np.vstack([f_obj[cand], spherical_flip(occ, r_clean)]))
    vis_obj = np.zeros(len(obj), dtype=bool)
    vis_obj[cand[sub[:len(cand)]]] = True
    return vis_clean, vis_obj, sub[len(cand):]


def hpr_with_occluders(objects, occluders, gamma=REFERENCE_GAMMA, parallel=True):
    """Batched exact HPR of objects alone and of objects plus occluders.

    Args:
        objects: (B, N, 3) float, metres, camera frame: posed model points.
        occluders: (B, S, 3) float, metres, camera frame (S may be 0).
        gamma: flip exponent.
        parallel: run samples on a thread pool (Qhull releases the GIL).

    Returns:
        vis_clean: (B, N) bool, HPR of each object alone.
        vis_occ: (B, N) bool, object points visible in HPR of object plus occluders.
        vis_occluder: (B, S) bool, occluder points visible in the same HPR.

    """
    objects = _check_points(objects, 'objects', ndim=3)
    occluders = np.asarray(occluders, dtype=np.float64)
    if occluders.ndim != 3 or occluders.shape[0] != objects.shape[0] \
            or occluders.shape[2] != 3:
        raise ValueError(f'occluders must have shape (B, S, 3) with B={objects.shape[0]}, '
                         f'got {occluders.shape}')
    objects = objects.astype(np.float64, copy=False)
    b, n, s = objects.shape[0], objects.shape[1], occluders.shape[1]
    args = [(objects[i], occluders[i], gamma) for i in range(b)]
    if parallel and b > 1:
        results = list(_pool().map(lambda a: _visible_pair(*a), args))
    else:
        results = [_visible_pair(*a) for a in args]
    vis_clean = np.zeros((b, n), dtype=bool)
    vis_occ = np.zeros((b, n), dtype=bool)
    vis_s = np.zeros((b, s), dtype=bool)
    for i, (c, o, so) in enumerate(results):
        vis_clean[i], vis_occ[i], vis_s[i] = c, o, so
    return vis_clean, vis_occ, vis_s
