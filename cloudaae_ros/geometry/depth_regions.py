# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Regions of a depth image: support planes, concave creases, depth-connected regions.

The pieces :mod:`cloudaae_ros.inference.box_segments` cuts a detector's box with. Depth is
metres (0 = invalid), the camera frame OpenCV's (x right, y down, z forward) and pixel
``(u, v)`` back-projects to ``((u - cx) z / fx, (v - cy) z / fy, z)``.
"""

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

#: plane hypotheses tried by :func:`support_plane`
PLANE_HYPOTHESES = 96
#: about this many ring (and centre) points score each hypothesis
SCORED_POINTS = 1000


def pixel_points(metres, K, rows, cols):
    """Back-project pixels.

    Args:
        metres: (H, W) float depth, metres.
        K: (3, 3) float64 intrinsics, pixels.
        rows, cols: (N,) int pixel rows and columns.

    Returns:
        (N, 3) float64 camera-frame points, metres.

    """
    z = metres[rows, cols].astype(np.float64)
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def _plane_hypotheses(points):
    """(P, 4) planes (unit normal, offset) through deterministic triples of ``points``."""
    n = len(points)
    idx = np.arange(PLANE_HYPOTHESES)
    # three well-spread indices per hypothesis, from incommensurate strides (no rng needed)
    triples = np.stack([(idx * 7919) % n, (idx * 104729 + n // 3) % n,
                        (idx * 1299709 + 2 * n // 3) % n], axis=1)
    a, b, c = points[triples[:, 0]], points[triples[:, 1]], points[triples[:, 2]]
    normal = np.cross(b - a, c - a)  # (P, 3)
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-9
    normal = normal[ok] / norm[ok, None]
    return np.concatenate([normal, -(normal * a[ok]).sum(1, keepdims=True)], axis=1)


def support_plane(ring, centre, distance, min_fraction):
    """Fit the plane an object stands on (or in front of) to the points around it.

    A deterministic RANSAC (:data:`PLANE_HYPOTHESES` planes through triples of ring points)
    keeps the plane holding the largest share of the ring within ``distance``, skipping
    planes that hold most of ``centre`` (the object's own face), and refines it by least
    squares on its inliers.

    Args:
        ring: (N, 3) float64 points around the object, metres.
        centre: (M, 3) float64 points of the object's middle, metres (may be empty).
        distance: float > 0, inlier distance, metres.
        min_fraction: float in (0, 1], the share of the ring the plane must hold.

    Returns:
        (4,) float64 plane ``(n, d)``: unit normal pointing away from the camera, so a
        point p lies ``p @ n + d`` metres behind the plane; None when no plane qualifies.

    """
    if len(ring) < 3:
        return None
    planes = _plane_hypotheses(ring)  # (P, 4)
    if not len(planes):
        return None
    sample = ring[::max(1, len(ring) // SCORED_POINTS)]  # (<= 2 SCORED_POINTS, 3)
    centre = centre[::max(1, len(centre) // SCORED_POINTS)]
    ring_in = np.abs(sample @ planes[:, :3].T + planes[:, 3]) <= distance  # (n, P)
    centre_in = (np.abs(centre @ planes[:, :3].T + planes[:, 3]) <= distance).mean(0) \
        if len(centre) else np.zeros(len(planes))
    score = np.where(centre_in > 0.5, -1, ring_in.mean(0))  # the object's own face: not support
    best = int(np.argmax(score))
    if score[best] < min_fraction:
        return None
    inliers = ring[np.abs(ring @ planes[best, :3] + planes[best, 3]) <= distance]
    if len(inliers) < 3:
        return None
    mean = inliers.mean(0)
    normal = np.linalg.svd(inliers - mean, full_matrices=False)[2][2]  # least squares
    if normal @ mean < 0:
        normal = -normal
    return np.append(normal, -normal @ mean)


def _shifted(a, dy, dx, fill):
    """(h, w) view of ``a`` padded by one pixel and shifted by (dy, dx) in {-1, 0, 1}."""
    h, w = a.shape
    pad = np.full((h + 2, w + 2), fill, a.dtype)
    pad[1:-1, 1:-1] = a
    return pad[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]


def depth_regions(z, ok, step, step_ratio):
    """Label the depth-connected regions of an image (8-neighbours).

    Two neighbouring pixels of ``ok`` are connected when their depths differ by at most
    ``step + step_ratio * min(z_a, z_b)``.

    Args:
        z: (h, w) float depth, metres.
        ok: (h, w) bool, the pixels to label.
        step: float >= 0, metres.
        step_ratio: float >= 0, the part of the threshold that grows with depth.

    Returns:
        (h, w) int64 labels 0 .. R - 1, -1 outside ``ok``.

    """
    z = np.asarray(z, np.float64)
    n = int(ok.sum())
    index = np.full(z.shape, -1, np.int64)
    index[ok] = np.arange(n)
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        b, zb = _shifted(index, dy, dx, -1), _shifted(z, dy, dx, 0.0)
        link = (index >= 0) & (b >= 0) & \
            (np.abs(z - zb) <= step + step_ratio * np.minimum(z, zb))
        rows.append(index[link])
        cols.append(b[link])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n, n))
    out = np.full(z.shape, -1, np.int64)
    out[ok] = connected_components(graph, directed=False)[1]
    return out


def grow_region(keep, z, allowed, step, step_ratio, iterations):
    """Grow a region into ``allowed`` pixels depth-connected to it, a pixel ring at a time.

    Args:
        keep: (h, w) bool, the region.
        z: (h, w) float depth, metres.
        allowed: (h, w) bool, pixels the region may take.
        step, step_ratio: the depth-step threshold of :func:`depth_regions`.
        iterations: int >= 0, rings grown at most.

    Returns:
        (h, w) bool, the grown region.

    """
    z = np.asarray(z, np.float64)
    h, w = z.shape
    offsets = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    links = []  # (h, w) bool per offset: allowed here, depth-connected to that neighbour
    for dy, dx in offsets:
        nz = _shifted(z, dy, dx, 0.0)
        links.append(allowed & (np.abs(z - nz) <= step + step_ratio * np.minimum(z, nz)))
    keep = keep.copy()
    pad = np.zeros((h + 2, w + 2), bool)
    for _ in range(iterations):
        pad[1:-1, 1:-1] = keep
        add = np.zeros((h, w), bool)
        for (dy, dx), link in zip(offsets, links):
            add |= pad[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx] & link
        add &= ~keep
        if not add.any():
            break
        keep |= add
    return keep


def concave_pixels(metres, K, valid, bend, smooth_px, span_px, origin=(0, 0)):
    """Mark the pixels on concave creases: where two surfaces meet in a valley.

    An object meets the table and its neighbours in a concave crease (seen from the camera,
    the surface turns towards the viewer on both sides), while the edges of one object are
    mostly convex. With normals ``n`` (pointing to the camera, from the depth smoothed by a
    Gaussian over ``smooth_px``) and points ``p`` ``span_px`` pixels on either side of a
    pixel, ``(n_b - n_a) . (p_b - p_a) / |p_b - p_a|`` is about minus the sine of a valley's
    bend; below ``-bend`` along its row or its column, the pixel is on a crease.

    Args:
        metres: (h, w) float depth, metres (an image or a crop of one).
        K: (3, 3) float64 intrinsics of the full image, pixels.
        valid: (h, w) bool, pixels with valid depth.
        bend: float >= 0, the threshold (0: no crease anywhere).
        smooth_px, span_px: int >= 1, pixels.
        origin: (x0, y0), the crop's top-left pixel in the full image.

    Returns:
        (h, w) bool, True on concave creases (never outside ``valid``, nor within
        ``smooth_px + span_px`` of the image's edge).

    """
    H, W = metres.shape
    s = int(span_px)
    if not bend or min(H, W) <= 2 * (s + int(smooth_px)):
        return np.zeros((H, W), bool)
    k = 2 * int(smooth_px) + 1
    weight = cv2.GaussianBlur(valid.astype(np.float32), (k, k), 0)
    z = cv2.GaussianBlur(np.where(valid, metres, 0).astype(np.float32), (k, k), 0)
    z = np.where(weight > 0.5, z / np.maximum(weight, 1e-6), 0).astype(np.float64)  # (H, W)
    u = np.arange(W)[None, :] + origin[0] - K[0, 2]
    v = np.arange(H)[:, None] + origin[1] - K[1, 2]
    P = np.stack([u * z / K[0, 0], v * z / K[1, 1], z], axis=-1)  # (H, W, 3)
    n = np.cross(np.gradient(P, axis=1), np.gradient(P, axis=0))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    n *= -np.sign(n[..., 2:3] + 1e-12)  # towards the camera (n_z < 0)
    least = np.zeros((H, W))
    for a, b, c in (((slice(None), slice(0, -2 * s)), (slice(None), slice(2 * s, None)),
                     (slice(None), slice(s, -s))),
                    ((slice(0, -2 * s), slice(None)), (slice(2 * s, None), slice(None)),
                     (slice(s, -s), slice(None)))):
        d = P[b] - P[a]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
        least[c] = np.minimum(least[c], ((n[b] - n[a]) * d).sum(-1))
    edge = int(smooth_px) + s  # the blur's mirrored border would make folds there
    least[:edge], least[-edge:], least[:, :edge], least[:, -edge:] = 0, 0, 0, 0
    return valid & (weight > 0.5) & (least < -bend)
