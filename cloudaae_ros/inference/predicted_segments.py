# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Segments of tracked objects taken from a depth frame around their predicted poses.

A track needs a mask only to start: afterwards its predicted pose says where to look.
:func:`predicted_depth` renders a posed model's visible surface as a depth map (the model
points facing the camera, by a coarse z-buffer, projected, the nearest per pixel; each
empty pixel then takes its nearest neighbour's depth, which closes the gaps between points
and grows the silhouette by ``dilation_px``); :func:`predicted_segments` keeps, for each
track, the measured pixels inside its grown silhouette whose depth lies within
``depth_band`` of its predicted surface, minus the pixels that this frame's masks claim;
a pixel in the silhouettes of several tracks goes to the one whose predicted depth is
nearest the measured depth. A track whose segment has fewer than ``min_pixels`` pixels (the
object left, is hidden, or the prediction is off the surface) gets None.
"""

from dataclasses import dataclass, replace

import cv2
import numpy as np


@dataclass(frozen=True)
class PredictedSegmentConfig:
    """How a tracked object's segment is cut from the depth frame.

    Attributes:
        dilation_px: pixels the predicted silhouette is grown by (the motion and error
            of the prediction it absorbs, at the image).
        depth_band: metres; a measured pixel belongs to the object when its depth is
            within this of the predicted surface.
        min_pixels: fewer pixels: no segment.
        verify_dilation_px: ``dilation_px`` of the second cut, around the refined pose,
            that the pose is refined again on and verified against (the first cut's wide
            margins take in the support beside the object, e.g. the table under a marker).
        verify_band: ``depth_band`` of that second cut, metres.
        support_distance: metres; when most of the ring around the silhouette is one plane
            (the table the object stands or lies on), the pixels within this of the plane,
            or behind it, are the support, not the object (0 = keep them).
        support_ring_px: width of that ring, pixels.

    """

    dilation_px: int = 4
    depth_band: float = 0.02
    min_pixels: int = 50
    verify_dilation_px: int = 1
    verify_band: float = 0.01
    support_distance: float = 0.005
    support_ring_px: int = 12

    def tight(self):
        """Return the config of the second cut (``verify_dilation_px``, ``verify_band``)."""
        return replace(self, dilation_px=self.verify_dilation_px, depth_band=self.verify_band)

    def __post_init__(self):
        """Validate ranges."""
        for name in ('dilation_px', 'min_pixels', 'verify_dilation_px', 'support_ring_px'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f'PredictedSegmentConfig.{name} must be an int, got {value!r}')
            low = 1 if name == 'min_pixels' else 0
            if value < low:
                raise ValueError(f'PredictedSegmentConfig.{name} must be >= {low}, got {value}')
        for name in ('depth_band', 'verify_band'):
            if not getattr(self, name) > 0:
                raise ValueError(f'PredictedSegmentConfig.{name} must be > 0 metres, got '
                                 f'{getattr(self, name)}')
        if not self.support_distance >= 0:
            raise ValueError('PredictedSegmentConfig.support_distance must be >= 0 metres, got '
                             f'{self.support_distance}')


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_CELL_PX = 4  # the back faces are found on a z-buffer of this many pixels per cell
_FRONT_TOLERANCE = 0.01  # metres behind the nearest depth of its cell a point still shows


def _front_points(u, v, z, shape):
    """(P,) bool: the points on the surface facing the camera (a coarse z-buffer).

    Args:
        u: (P,) int pixel columns in the crop.
        v: (P,) int pixel rows in the crop.
        z: (P,) float32 depths, metres.
        shape: (h, w) of the crop.

    """
    cells = (shape[0] // _CELL_PX + 1, shape[1] // _CELL_PX + 1)
    cu, cv = u // _CELL_PX, v // _CELL_PX
    near = np.full(cells, np.inf, np.float32)
    np.minimum.at(near, (cv, cu), z)
    near = cv2.erode(near, _CROSS, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    return z <= near[cv, cu] + _FRONT_TOLERANCE


def predicted_depth(points, R, t, K, shape, dilation_px=4):
    """Render the visible surface of a posed model as a depth map (nearest point per pixel).

    Args:
        points: (P, 3) float model points, metres, object frame.
        R: (3, 3) float rotation, object to camera; t: (3,) float metres.
        K: (3, 3) float intrinsics, pixels.
        shape: (H, W) of the image.
        dilation_px: int >= 0, the silhouette is grown by this many pixels.

    Returns:
        (box, depth): box (4,) int (x0, y0, x1, y1) of the rendered crop, pixels (x1, y1
        exclusive; empty when the model is behind the camera or outside the image), and
        depth (y1 - y0, x1 - x0) float32 metres of the crop, 0 outside the silhouette.

    """
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f'points must be (P, 3) with P >= 1, got {points.shape}')
    height, width = (int(s) for s in shape)
    posed = points @ np.asarray(R, np.float64).T + np.asarray(t, np.float64).reshape(3)
    posed = posed[posed[:, 2] > 1e-3]  # (P', 3) in front of the camera
    empty = (np.zeros(4, int), np.zeros((0, 0), np.float32))
    if len(posed) == 0:
        return empty
    K = np.asarray(K, np.float64)
    u = np.round(K[0, 0] * posed[:, 0] / posed[:, 2] + K[0, 1] * posed[:, 1] / posed[:, 2]
                 + K[0, 2]).astype(np.int64)  # (P',)
    v = np.round(K[1, 1] * posed[:, 1] / posed[:, 2] + K[1, 2]).astype(np.int64)  # (P',)
    r = int(dilation_px) + 2  # 2 more: closes the gaps between points
    x0, y0 = max(int(u.min()) - r, 0), max(int(v.min()) - r, 0)
    x1, y1 = min(int(u.max()) + r + 1, width), min(int(v.max()) + r + 1, height)
    if x0 >= x1 or y0 >= y1:
        return empty
    inside = (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
    u, v, z = u[inside] - x0, v[inside] - y0, posed[inside, 2].astype(np.float32)
    front = _front_points(u, v, z, (y1 - y0, x1 - x0))
    buf = np.full((y1 - y0, x1 - x0), np.inf, np.float32)
    np.minimum.at(buf, (v[front], u[front]), z[front])
    for _ in range(r):  # grow into the empty pixels only: each takes its nearest depth
        empty = ~np.isfinite(buf)
        if not empty.any():
            break
        buf[empty] = cv2.erode(buf, _CROSS, borderType=cv2.BORDER_CONSTANT,
                               borderValue=np.inf)[empty]
    buf[~np.isfinite(buf)] = 0.0
    return np.array([x0, y0, x1, y1]), buf


def predicted_segments(depth, K, predictions, claimed=None, config=PredictedSegmentConfig()):
    """Cut each tracked object's segment from a depth frame around its predicted pose.

    Args:
        depth: (H, W) float32 metres, 0 where invalid.
        K: (3, 3) float intrinsics, pixels.
        predictions: list of (points (P, 3) metres object frame, R (3, 3), t (3,) metres).
        claimed: (H, W) bool pixels no track may take (this frame's masks), or None.
        config: PredictedSegmentConfig.

    Returns:
        list (one per prediction) of (H, W) bool masks, or None where the segment has
        fewer than ``config.min_pixels`` pixels.

    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f'depth must be (H, W) metres, got shape {depth.shape}')
    if claimed is not None and np.shape(claimed) != depth.shape:
        raise ValueError(f'claimed must be (H, W) = {depth.shape}, got {np.shape(claimed)}')
    height, width = depth.shape
    best = np.full(depth.shape, np.inf, np.float32)  # |measured - predicted| of the owner
    owner = np.full(depth.shape, -1, np.int32)
    free = (depth > 0) if claimed is None else (depth > 0) & ~np.asarray(claimed, bool)
    for k, (points, R, t) in enumerate(predictions):
        (x0, y0, x1, y1), pred = predicted_depth(points, R, t, K, (height, width),
                                                 config.dilation_px)
        if pred.size == 0:
            continue
        gap = np.abs(depth[y0:y1, x0:x1] - pred)  # (h, w) metres
        take = (pred > 0) & free[y0:y1, x0:x1] & (gap <= config.depth_band) & \
            (gap < best[y0:y1, x0:x1])
        if config.support_distance > 0:
            take &= ~_on_support(depth, K, (x0, y0, x1, y1), pred, config, free)
        best[y0:y1, x0:x1][take] = gap[take]
        owner[y0:y1, x0:x1][take] = k
    out = []
    for k in range(len(predictions)):
        mask = owner == k
        out.append(mask if int(mask.sum()) >= config.min_pixels else None)
    return out


def _backproject(depth, K, x0, y0, rows, cols):
    """(N, 3) camera-frame metres of the pixels (rows, cols) of a crop at (x0, y0)."""
    z = depth[rows + y0, cols + x0].astype(np.float64)
    x = (cols + x0 - K[0, 2]) * z / K[0, 0]
    y = (rows + y0 - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def _on_support(depth, K, box, pred, config, free=None):
    """(h, w) bool: the crop's pixels on the plane most of the ring around it lies on.

    The ring leaves out the pixels that are not free (this frame's masks claim them) and
    those nearer than the nearest predicted depth within the ring's width by more than
    ``depth_band``: an object in front of this one is no support (with it the ring was
    rarely one plane, and a ghost kept the table at its foot), while the table in front
    of an object lies at about the depth of the object's foot.

    Args:
        depth: (H, W) float32 metres; K: (3, 3); box: (x0, y0, x1, y1) of the crop.
        pred: (h, w) float32 metres, the predicted depth in the crop, 0 off the silhouette.
        config: PredictedSegmentConfig (depth_band, support_distance, support_ring_px).
        free: (H, W) bool, valid pixels no mask claims, or None (every valid pixel).

    Returns:
        (h, w) bool, all False when the ring is not mostly one plane.

    """
    K = np.asarray(K, np.float64)
    silhouette = pred > 0
    x0, y0, x1, y1 = box
    pad = config.support_ring_px
    X0, Y0 = max(x0 - pad, 0), max(y0 - pad, 0)
    X1, Y1 = min(x1 + pad, depth.shape[1]), min(y1 + pad, depth.shape[0])
    grown = np.zeros((Y1 - Y0, X1 - X0), bool)
    grown[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0] = silhouette
    crop = depth[Y0:Y1, X0:X1]
    ring = cv2.dilate(grown.astype(np.uint8), _disk(pad)).astype(bool) & ~grown & (
        crop > 0 if free is None else free[Y0:Y1, X0:X1])
    none = np.zeros(silhouette.shape, bool)
    if np.count_nonzero(ring) < 30:
        return none  # too few before the depth test below: no need to erode
    near = np.full(grown.shape, np.inf, np.float32)  # predicted depth, +inf off the object
    near[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0][silhouette] = pred[silhouette]
    # the nearest predicted depth within the ring's width (the ring's own disk)
    near = cv2.erode(near, _disk(pad), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    ring &= crop >= near - config.depth_band  # not an object in front of this one
    rows, cols = np.nonzero(ring)
    if len(rows) < 30:
        return none
    points = _backproject(depth, K, X0, Y0, rows, cols)  # (N, 3)
    keep = np.ones(len(points), bool)
    for tolerance in (0.02, 0.01, config.support_distance):  # trimmed least squares
        centre = points[keep].mean(0)
        normal = np.linalg.svd(points[keep] - centre, full_matrices=False)[2][2]  # (3,)
        keep = np.abs((points - centre) @ normal) <= tolerance
        if keep.sum() < 0.6 * len(points):
            return none
    if normal @ centre < 0:
        normal = -normal  # pointing away from the camera: > 0 is behind the plane
    rows, cols = np.nonzero(silhouette)
    height = (_backproject(depth, K, x0, y0, rows, cols) - centre) @ normal  # (M,) metres
    out = none.copy()
    out[rows, cols] = height >= -config.support_distance
    return out


def _disk(radius):
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
