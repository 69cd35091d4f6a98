# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Depth back-projection and segment preparation for inference (SPEC section 5).

Camera frame is OpenCV's: x right, y down, z forward, metres. Pixel ``(u, v)`` is column
``u``, row ``v``; integer pixel coordinates are pixel centres, so a point ``(x, y, z)``
projects to ``u = fx x / z + cx``, ``v = fy y / z + cy``.

Depth encodings: integer images (uint16, e.g. millimetres) need ``depth_scale`` in metres
per unit (0.001 for millimetres); floating images are metres already. Invalid depth (0,
NaN, +-inf, negative) becomes 0 after :func:`depth_to_metres`, as in BOP's depth PNGs.

Pipeline: :func:`prepare_segment` = :func:`erode_mask` (the mask's border, where the depth
often shows the background) -> :func:`backproject` -> :func:`clean_segment` (radius filter
around the segment median, statistical outlier removal, then the small connected
components: :mod:`cloudaae_ros.geometry.point_components`) -> minimum point count ->
:func:`resample` to ``n`` points. Rejections raise :class:`SegmentRejected`.
"""

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cloudaae_ros.geometry.point_components import large_components_mask

DEPTH_RANGE = (0.1, 5.0)  # metres: the default valid depth (near, far)
REASONS = frozenset({'size_mismatch', 'empty_mask', 'no_valid_depth', 'too_few_points',
                     'non_finite', 'degenerate', 'estimation_failed', 'search_error'})
MIN_POINTS_FLOOR = 10  # points: principal axes, Kabsch and the search need a spread cloud
MIN_SPREAD = 0.001  # metres: a segment thinner than this about its second axis is a line
ERODE_AUTO = -1  # SegmentConfig.erode_px: chosen by the estimator's refinement
DEFAULT_ERODE_PX = 1  # pixels: what prepare_segment alone makes of ERODE_AUTO
COMPONENT_AUTO = -1.0  # SegmentConfig.min_component: chosen by the estimator's refinement
DEFAULT_MIN_COMPONENT = 0.1  # what clean_segment alone makes of COMPONENT_AUTO


class SegmentRejected(ValueError):
    """A segment that cannot be turned into a network input.

    Attributes:
        reason: machine-readable reason, one of :data:`REASONS`.
        count: number of points (or mask pixels) left at the stage that rejected it.

    """

    def __init__(self, reason, count, message):
        """Create the exception.

        Args:
            reason: str, one of :data:`REASONS`.
            count: int, points or pixels left when rejected.
            message: str, human-readable explanation.

        """
        assert reason in REASONS, reason
        super().__init__(f'{reason}: {message}')
        self.reason = reason
        self.count = int(count)


def _check_range(depth_range):
    try:
        near, far = (float(v) for v in depth_range)
    except (TypeError, ValueError):
        raise ValueError(f'depth_range must be a pair (near, far) of metres, got {depth_range!r}')
    if not (np.isfinite(near) and np.isfinite(far) and 0 <= near < far):
        raise ValueError(f'depth_range must satisfy 0 <= near < far (finite), got {depth_range}')
    return near, far


@dataclass(frozen=True)
class SegmentConfig:
    """Parameters of segment preparation.

    Attributes:
        min_points: minimum number of cleaned points, else ``too_few_points``; at least
            :data:`MIN_POINTS_FLOOR` (10), fewer give no usable principal axes or fit.
        depth_range: (near, far) metres; depth outside is invalid.
        max_radius: metres; points farther than this from the segment centre are dropped
            (choose about the object diameter).
        centre: 'median' (robust, default) or 'mean' (the paper's reference).
        outlier_k: neighbours used by statistical outlier removal (0 disables it).
        outlier_std_ratio: a point is an outlier if its mean neighbour distance exceeds
            mean + ratio * std over the segment.
        n: number of points after resampling (256 in the paper).
        max_points: segments with more valid points are subsampled uniformly to this many
            before cleaning (bounds the cost of cleaning, ICP and scoring; 0 = never).
        erode_px: the mask's outer ring of this many pixels is left out (0 = none); when
            the eroded mask leaves too few points, or only a line, the whole mask is used.
            :data:`ERODE_AUTO` (-1, the default) lets the estimator choose by its refinement
            (``inference.frame_estimation.ERODE_BY_REFINEMENT``: 1 px for the network's pose
            and the paper's ICP, 0 for the hypotheses search); :func:`prepare_segment` alone
            reads it as :data:`DEFAULT_ERODE_PX`. On the real YCB-V frames 3.4 % of the
            label pixels where the object's surface is rendered at its true pose have depth
            more than 1 cm off it, a third of the outermost pixel ring
            (``benchmarks/domain_gap.py``); a segmenter's masks err at the border too.
        component_voxel: metres; after outlier removal the points are linked into connected
            components on a grid of voxels of this edge (touching voxels linked: points
            closer than the edge always are; :mod:`cloudaae_ros.geometry.point_components`).
        min_component: components with fewer points than this fraction of the largest
            one's are dropped (0 = none: a background patch the mask bleeds onto, 1 to
            20 cm behind the object, is such a component; an object cut in two by an
            occluder keeps both halves). :data:`COMPONENT_AUTO` (-1, the default) lets the
            estimator choose by its refinement
            (``inference.frame_estimation.COMPONENT_BY_REFINEMENT``); :func:`clean_segment`
            alone reads it as :data:`DEFAULT_MIN_COMPONENT`.

    """

    min_points: int = 50
    depth_range: tuple = DEPTH_RANGE
    max_radius: float = 0.3
    centre: str = 'median'
    outlier_k: int = 16
    outlier_std_ratio: float = 2.0
    n: int = 256
    max_points: int = 2048
    erode_px: int = -1  # ERODE_AUTO
    component_voxel: float = 0.015
    min_component: float = -1.0  # COMPONENT_AUTO

    def __post_init__(self):
        """Validate the fields."""
        for name in ('min_points', 'outlier_k', 'n', 'max_points', 'erode_px'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f'SegmentConfig.{name} must be an int, got {value!r}')
        if self.min_points < MIN_POINTS_FLOOR:
            raise ValueError(f'SegmentConfig.min_points must be >= {MIN_POINTS_FLOOR}, got '
                             f'{self.min_points}')
        if self.n < 1 or self.outlier_k < 0 or self.max_points < 0:
            raise ValueError('SegmentConfig needs n >= 1, outlier_k >= 0, max_points >= 0')
        if self.erode_px < ERODE_AUTO:
            raise ValueError(f'SegmentConfig.erode_px must be >= 0, or {ERODE_AUTO} (auto), '
                             f'got {self.erode_px}')
        _check_range(self.depth_range)
        if not (np.isfinite(self.component_voxel) and self.component_voxel > 0):
            raise ValueError('SegmentConfig.component_voxel must be > 0, got '
                             f'{self.component_voxel}')
        if not (self.min_component == COMPONENT_AUTO or 0 <= self.min_component <= 1):
            raise ValueError(f'SegmentConfig.min_component must be in [0, 1], or '
                             f'{COMPONENT_AUTO} (auto), got {self.min_component}')
        if not (np.isfinite(self.max_radius) and self.max_radius > 0):
            raise ValueError(f'SegmentConfig.max_radius must be > 0, got {self.max_radius}')
        if not (np.isfinite(self.outlier_std_ratio) and self.outlier_std_ratio > 0):
            raise ValueError('SegmentConfig.outlier_std_ratio must be > 0, got '
                             f'{self.outlier_std_ratio}')
        if self.centre not in ('median', 'mean'):
            raise ValueError(f"SegmentConfig.centre must be 'median' or 'mean', got "
                             f'{self.centre!r}')


class PreparedSegment(NamedTuple):
    """Result of :func:`prepare_segment`.

    Attributes:
        points: (n, 3) float32, metres, camera frame, resampled network input.
        cleaned: (M, 3) float32, metres, all points that survived cleaning.
        counts: dict of point counts per stage ('mask', 'eroded', 'valid', 'radius',
            'outlier', 'component'); 'eroded' is the mask's pixel count after
            :func:`erode_mask` (the mask's own when the erosion would leave too few points).

    """

    points: np.ndarray
    cleaned: np.ndarray
    counts: dict


def depth_to_metres(depth, depth_scale=None):
    """Convert a depth image to float32 metres, invalid pixels set to 0.

    Args:
        depth: (H, W) uint16/integer (needs ``depth_scale``) or float (metres) array.
        depth_scale: float, metres per unit of ``depth`` (0.001 for millimetres). Required
            for integer images; for float images it multiplies the values if given.

    Returns:
        (H, W) float32, metres; 0 where the input is 0, NaN, +-inf or negative.

    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f'depth must have shape (H, W), got {depth.shape}')
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None:
            raise ValueError(f'depth_scale (metres per unit) is required for {depth.dtype} depth')
    elif not np.issubdtype(depth.dtype, np.floating):
        raise TypeError(f'depth must be an integer or float array, got dtype {depth.dtype}')
    out = depth.astype(np.float64)
    if depth_scale is not None:
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ValueError(f'depth_scale must be a positive number, got {depth_scale}')
        out = out * float(depth_scale)
    out[~np.isfinite(out) | (out < 0)] = 0.0
    return out.astype(np.float32)


def check_intrinsics(K):
    """Validate a pinhole intrinsics matrix.

    Args:
        K: (3, 3) float, ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.

    Returns:
        (3, 3) float64 copy of ``K``.

    """
    K = np.asarray(K)
    if K.shape != (3, 3):
        raise ValueError(f'K must have shape (3, 3), got {K.shape}')
    if not np.issubdtype(K.dtype, np.number):
        raise TypeError(f'K must be numeric, got dtype {K.dtype}')
    K = K.astype(np.float64)
    if not np.all(np.isfinite(K)):
        raise ValueError('K must be finite')
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f'K needs positive fx and fy, got fx={K[0, 0]}, fy={K[1, 1]}')
    if not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f'K last row must be [0, 0, 1], got {K[2].tolist()}')
    return K


def _check_mask(mask, shape):
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ and not np.issubdtype(mask.dtype, np.integer):
        raise TypeError(f'mask must be bool or integer (non-zero = inside), got {mask.dtype}')
    if mask.shape != tuple(shape):
        raise ValueError(f'mask shape {mask.shape} does not match depth shape {tuple(shape)}')
    return mask.astype(bool)


def erode_mask(mask, radius):
    """Leave out a mask's outer ring of ``radius`` pixels.

    The structuring element is OpenCV's ``MORPH_ELLIPSE`` of size 2 radius + 1 (for radius
    1 the 4-neighbour cross). Beyond the image border the mask continues as at the border,
    so a segment cut by the image edge keeps its pixels there.

    Args:
        mask: (H, W) bool or integer (non-zero = inside).
        radius: int >= 0, pixels (0 returns the mask as bool).

    Returns:
        (H, W) bool, the eroded mask.

    """
    if isinstance(radius, bool) or not isinstance(radius, (int, np.integer)) or radius < 0:
        raise ValueError(f'radius must be an int >= 0, got {radius!r}')
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f'mask must have shape (H, W), got {mask.shape}')
    inside = _check_mask(mask, mask.shape)
    if radius == 0 or not inside.any():
        return inside
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.erode(inside.astype(np.uint8), disc, borderType=cv2.BORDER_REPLICATE) > 0


def backproject(depth, K, mask, depth_scale=None, depth_range=DEPTH_RANGE):
    """Back-project the valid masked depth pixels to 3-D points.

    Args:
        depth: (H, W) uint16 (with ``depth_scale``) or float metres.
        K: (3, 3) float, pinhole intrinsics, pixels.
        mask: (H, W) bool or integer (non-zero = inside the segment).
        depth_scale: float, metres per depth unit (see :func:`depth_to_metres`).
        depth_range: (near, far) metres; depth outside ``[near, far]`` is invalid.

    Returns:
        (M, 3) float32, metres, camera frame, in row-major pixel order.

    """
    depth = np.asarray(depth)
    depth_to_metres(depth[:1, :1], depth_scale)  # validate shape, dtype and scale only
    K = check_intrinsics(K)
    mask = _check_mask(mask, depth.shape)
    near, far = _check_range(depth_range)
    v, u = np.nonzero(mask)  # row-major order; only the segment's pixels are decoded
    z = depth_to_metres(depth[v, u][None, :], depth_scale)[0]  # (P,)
    keep = (z > 0) & (z >= near) & (z <= far)
    v, u = v[keep], u[keep]
    zz = z[keep].astype(np.float64)  # (M,)
    x = (u - K[0, 2] - K[0, 1] * (v - K[1, 2]) / K[1, 1]) * zz / K[0, 0]
    y = (v - K[1, 2]) * zz / K[1, 1]
    return np.stack([x, y, zz], axis=1).astype(np.float32)  # (M, 3)


def project(points, K):
    """Project camera-frame points to pixel coordinates.

    Args:
        points: (M, 3) float, metres, camera frame, z > 0.
        K: (3, 3) float, pinhole intrinsics, pixels.

    Returns:
        (M, 2) float64 pixel coordinates (u, v).

    """
    K = check_intrinsics(K)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (M, 3), got {pts.shape}')
    if not np.all(pts[:, 2] > 0):
        raise ValueError('points must have z > 0 (in front of the camera) to be projected')
    uvw = pts @ K.T  # (M, 3)
    return uvw[:, :2] / uvw[:, 2:3]


def _check_points(points):
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (M, 3), got {pts.shape}')
    if not np.issubdtype(pts.dtype, np.floating):
        raise TypeError(f'points must be a float array, got dtype {pts.dtype}')
    return pts


def statistical_outlier_mask(points, k, std_ratio):
    """Inlier mask of statistical outlier removal (as Open3D's), with a k-d tree.

    Args:
        points: (M, 3) float, metres.
        k: int, neighbours per point (clipped to M - 1).
        std_ratio: float > 0.

    Returns:
        (M,) bool, True for inliers: mean k-neighbour distance <= mean + ratio * std.

    """
    pts = _check_points(points).astype(np.float64)
    k = min(int(k), len(pts) - 1)
    if k < 1:
        return np.ones(len(pts), dtype=bool)
    dists, _ = cKDTree(pts).query(pts, k=k + 1)  # (M, k + 1), column 0 is the point itself
    mean_d = dists[:, 1:].mean(axis=1)  # (M,)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def clean_segment(points, config):
    """Drop far points, statistical outliers and small components from a segment.

    Args:
        points: (M, 3) float, metres, camera frame.
        config: :class:`SegmentConfig` (uses max_radius, centre, outlier_k,
            outlier_std_ratio, component_voxel, min_component).

    Returns:
        (cleaned, counts): (M', 3) array of the input dtype, metres, and a dict with
        'input', 'radius', 'outlier' and 'component' point counts after each step.

    """
    if not isinstance(config, SegmentConfig):
        raise TypeError(f'config must be a SegmentConfig, got {type(config).__name__}')
    pts = _check_points(points)
    counts = {'input': len(pts)}
    if len(pts):
        centre = (np.median if config.centre == 'median' else np.mean)(pts, axis=0)  # (3,)
        pts = pts[np.linalg.norm(pts - centre, axis=1) <= config.max_radius]
    counts['radius'] = len(pts)
    if config.outlier_k > 0 and len(pts):
        pts = pts[statistical_outlier_mask(pts, config.outlier_k, config.outlier_std_ratio)]
    counts['outlier'] = len(pts)
    fraction = (DEFAULT_MIN_COMPONENT if config.min_component == COMPONENT_AUTO
                else config.min_component)
    if fraction > 0 and len(pts) > 1:
        pts = pts[large_components_mask(pts, config.component_voxel, fraction)]
    counts['component'] = len(pts)
    return pts, counts


def resample(points, n, rng):
    """Sample exactly ``n`` points.

    Without replacement when M >= n; otherwise every point once plus ``n - M`` drawn with
    replacement. The output order is shuffled.

    Args:
        points: (M, 3) float, metres, M > 0.
        n: int > 0.
        rng: numpy.random.Generator.

    Returns:
        (n, 3) array of the input dtype, metres.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    pts = _check_points(points)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f'n must be a positive int, got {n!r}')
    if len(pts) == 0:
        raise ValueError('cannot resample an empty point set')
    if len(pts) >= n:
        idx = rng.choice(len(pts), size=n, replace=False)
    else:
        extra = rng.choice(len(pts), size=n - len(pts), replace=True)
        idx = rng.permutation(np.concatenate([np.arange(len(pts)), extra]))
    return pts[idx]


def check_spread(points, min_spread=MIN_SPREAD):
    """Reject a segment whose points are not finite or lie on a line.

    Args:
        points: (M, 3) float, metres, M >= 1.
        min_spread: metres; the standard deviation about the second principal axis must
            reach this (a line of points gives no rotation to fit).

    Raises:
        SegmentRejected: reason 'non_finite' or 'degenerate'.

    """
    pts = np.asarray(points, dtype=np.float64)
    if not np.all(np.isfinite(pts)):
        raise SegmentRejected('non_finite', int(np.count_nonzero(~np.isfinite(pts).all(1))),
                              'the segment has NaN or infinite points')
    sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) / np.sqrt(len(pts))  # (3,)
    if len(sv) < 2 or sv[1] < min_spread:
        spread = sv[1] if len(sv) > 1 else 0.0
        raise SegmentRejected('degenerate', len(pts),
                              f'the points lie on a line (spread {spread * 1000:.2f} mm about '
                              f'the second axis, need {min_spread * 1000:.1f} mm)')


def prepare_segment(depth, K, mask, config, rng, depth_scale=None):
    """Turn one instance mask into a network input (back-project, clean, resample).

    Args:
        depth: (H, W) uint16 (with ``depth_scale``) or float metres.
        K: (3, 3) float, pinhole intrinsics, pixels.
        mask: (H, W) bool or integer instance mask.
        config: :class:`SegmentConfig`.
        rng: numpy.random.Generator (resampling).
        depth_scale: float, metres per depth unit, for integer depth.

    Returns:
        :class:`PreparedSegment` with points (config.n, 3) float32 metres, cleaned
        (M, 3) float32 metres and the per-stage counts.

    Raises:
        SegmentRejected: reason 'size_mismatch', 'empty_mask', 'no_valid_depth',
            'too_few_points', 'non_finite' (NaN or infinite points, e.g. from bad
            intrinsics) or 'degenerate' (all points on a line: see :func:`check_spread`).

    """
    if not isinstance(config, SegmentConfig):
        raise TypeError(f'config must be a SegmentConfig, got {type(config).__name__}')
    shape_d, shape_m = np.shape(depth), np.shape(mask)
    if shape_d != shape_m:
        raise SegmentRejected('size_mismatch', 0,
                              f'mask shape {shape_m} does not match depth shape {shape_d}')
    n_mask = int(np.count_nonzero(mask))
    if n_mask == 0:
        raise SegmentRejected('empty_mask', 0, 'the mask selects no pixel')
    radius = DEFAULT_ERODE_PX if config.erode_px == ERODE_AUTO else config.erode_px
    if radius > 0:
        try:
            return _prepared(depth, K, erode_mask(mask, radius), n_mask, config, rng,
                             depth_scale)
        except SegmentRejected as exc:
            if exc.reason not in _WHOLE_MASK_REASONS:
                raise
    return _prepared(depth, K, mask, n_mask, config, rng, depth_scale)


#: an eroded mask rejected for these reasons is tried again whole
_WHOLE_MASK_REASONS = ('no_valid_depth', 'too_few_points', 'degenerate')


def _prepared(depth, K, mask, n_mask, config, rng, depth_scale):
    """Prepare the (H, W) ``mask`` used (eroded or not) of a mask of ``n_mask`` pixels."""
    pts = backproject(depth, K, mask, depth_scale, config.depth_range)
    counts = {'mask': n_mask, 'eroded': int(np.count_nonzero(mask)), 'valid': len(pts)}
    if len(pts) == 0:
        raise SegmentRejected('no_valid_depth', 0, f'none of the {counts["eroded"]} mask '
                              f'pixels has valid depth in {tuple(config.depth_range)} m')
    if 0 < config.max_points < len(pts):
        pts = pts[np.sort(rng.choice(len(pts), config.max_points, replace=False))]
    cleaned, steps = clean_segment(pts, config)
    counts.update(radius=steps['radius'], outlier=steps['outlier'],
                  component=steps['component'])
    if len(cleaned) < config.min_points:
        raise SegmentRejected('too_few_points', len(cleaned),
                              f'{len(cleaned)} points after cleaning (counts {counts}), '
                              f'need at least {config.min_points}')
    check_spread(cleaned)
    return PreparedSegment(resample(cleaned, config.n, rng), cleaned, counts)
