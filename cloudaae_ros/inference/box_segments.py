# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Segments from 2D boxes: a detector's box and the depth image -> the object's mask.

Most ROS detectors publish boxes (vision_msgs/Detection2D), not label images. Inside a box
the object shares the pixels with the table it stands on and with its neighbours. The
object's pixels are found from the depth image alone (:func:`box_to_mask`; the pieces are
in :mod:`cloudaae_ros.geometry.depth_regions`):

1. **Support plane.** The plane that most of a ring of pixels around the box lies on (the
   table, or a wall behind), fitted by a deterministic RANSAC and refined by least squares,
   is removed from the box together with everything behind it. A plane on which most of the
   box's centre lies is the object's own face, not its support, and is not used.
2. **Regions.** The remaining pixels are split where the depth jumps between neighbouring
   pixels (more than ``depth_step`` + ``depth_step_ratio`` * z) and along concave creases
   (``crease_bend``: where an object meets the table or a neighbour it leans on; the
   edges of one object are convex), so touching objects fall apart.
3. **The object's region.** The region with the most weight near the box's centre (a
   Gaussian of ``centre_sigma`` times the box's size) is the object's: a detector centres
   its box on the object, neighbours intrude from the edges. The crease pixels beside it
   that are depth-connected to it are added back.
4. **Its size.** With the object's diameter known, pixels farther than ``diameter_margin``
   diameters from the region's centre-weighted median point are dropped (a neighbour
   joined at the same depth).

Several boxes of one image (:func:`boxes_to_masks`) give disjoint masks: the box whose
object region scores highest is cut first, and each later box is cut again without the
pixels earlier masks hold (an object lying across another's box is that box's neighbour,
not its object).

Boxes are ``(x0, y0, x1, y1)`` pixels, x right and y down, corners of the pixel grid (a
pixel ``(u, v)`` with centre ``(u + 0.5, v + 0.5)`` in these coordinates is inside when
``x0 <= u + 0.5 < x1``); vision_msgs' centre and size convert with
:func:`centre_size_to_box`.
"""

from collections import Counter
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from cloudaae_ros.geometry.backprojection import (_check_range, check_intrinsics, DEPTH_RANGE,
                                                  depth_to_metres, ERODE_AUTO)
from cloudaae_ros.geometry.depth_regions import (concave_pixels, depth_regions, grow_region,
                                                 pixel_points, support_plane)


@dataclass(frozen=True)
class BoxSegmentConfig:
    """How a box becomes a mask (see the module docstring).

    Attributes:
        depth_range: (near, far) metres; other depth is invalid.
        depth_step: metres; neighbouring pixels whose depths differ by more than
            ``depth_step + depth_step_ratio * z`` are not connected.
        depth_step_ratio: the part of that threshold that grows with depth z.
        support_distance: metres; box pixels within this of the support plane, or behind
            it, are the support's.
        support_ring_px: width of the ring around the box the plane is fitted to, pixels
            (at least this, or ``support_ring_fraction`` of the box's larger side).
        support_ring_fraction: see ``support_ring_px``.
        support_min_fraction: the plane must hold this share of the ring's valid pixels.
        centre_sigma: sigma of the centre weight, a fraction of the box's width / height.
        diameter_margin: pixels beyond this many diameters of the region's centre are
            dropped (when the diameter is known).
        min_pixels: a mask with fewer pixels is empty.
        crease_bend: pixels on concave creases bending more than this (about the sine of
            the bend) split regions; 0 = no crease cut.
        crease_smooth_px: the depth is smoothed over this many pixels for the normals.
        crease_span_px: normals this many pixels apart are compared.

    """

    depth_range: tuple = DEPTH_RANGE
    depth_step: float = 0.01
    depth_step_ratio: float = 0.01
    support_distance: float = 0.01
    support_ring_px: int = 8
    support_ring_fraction: float = 0.15
    support_min_fraction: float = 0.3
    centre_sigma: float = 0.25
    diameter_margin: float = 1.0
    min_pixels: int = 30
    crease_bend: float = 0.3
    crease_smooth_px: int = 6
    crease_span_px: int = 5

    def __post_init__(self):
        """Validate the fields."""
        _check_range(self.depth_range)
        for name in ('depth_step', 'depth_step_ratio', 'support_distance',
                     'support_ring_fraction', 'centre_sigma', 'diameter_margin', 'crease_bend'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and
                    value >= 0):
                raise ValueError(f'BoxSegmentConfig.{name} must be a finite number >= 0, got '
                                 f'{value!r}')
        for name in ('support_ring_px', 'min_pixels', 'crease_smooth_px', 'crease_span_px'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f'BoxSegmentConfig.{name} must be an int >= 0, got {value!r}')
        if not 0 < self.support_min_fraction <= 1:
            raise ValueError('BoxSegmentConfig.support_min_fraction must be in (0, 1], got '
                             f'{self.support_min_fraction}')
        if self.centre_sigma == 0 or self.diameter_margin == 0:
            raise ValueError('BoxSegmentConfig.centre_sigma and diameter_margin must be > 0')
        if self.crease_smooth_px < 1 or self.crease_span_px < 1:
            raise ValueError('BoxSegmentConfig.crease_smooth_px and crease_span_px must be >= 1')


def box_segment_config(segment):
    """The SegmentConfig for segments cut from boxes: ERODE_AUTO is no erosion.

    A box's cut is the depth image's own region, so its border needs no erosion; an
    explicit ``erode_px`` is kept.
    """
    return replace(segment, erode_px=0) if segment.erode_px == ERODE_AUTO else segment


def centre_size_to_box(cx, cy, width, height):
    """Convert a vision_msgs BoundingBox2D (centre and size, pixels) to ``(x0, y0, x1, y1)``.

    Args:
        cx, cy: float, the box centre, pixels (vision_msgs: ``center.position``).
        width, height: float >= 0, the box's size, pixels (``size_x``, ``size_y``).

    Returns:
        (4,) float64 array ``(x0, y0, x1, y1)``, pixels.

    Raises:
        ValueError: a value that is not finite, or a negative size.

    """
    values = np.array([cx, cy, width, height], dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError(f'box centre and size must be finite, got {values.tolist()}')
    if width < 0 or height < 0:
        raise ValueError(f'box size must be >= 0, got {width} x {height}')
    return np.array([cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2])


def check_box(box):
    """Validate a box and return it as a (4,) float64 array ``(x0, y0, x1, y1)``, pixels.

    Raises:
        ValueError: not four finite numbers, or x1 <= x0 or y1 <= y0.

    """
    try:
        box = np.asarray(box, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f'box must be four numbers (x0, y0, x1, y1), got {box!r}')
    if box.shape != (4,) or not np.all(np.isfinite(box)):
        raise ValueError(f'box must be four finite numbers (x0, y0, x1, y1), got {box.tolist()}')
    if box[2] <= box[0] or box[3] <= box[1]:
        raise ValueError(f'box needs x1 > x0 and y1 > y0, got {box.tolist()}')
    return box


def _pixel_bounds(box, shape):
    """Integer (x0, y0, x1, y1) of the pixels whose centres are inside ``box``, clipped."""
    x0, y0 = (int(np.clip(np.ceil(v - 0.5), 0, n)) for v, n in zip(box[:2], shape[::-1]))
    x1, y1 = (int(np.clip(np.ceil(v - 0.5), 0, n)) for v, n in zip(box[2:], shape[::-1]))
    return x0, y0, x1, y1


def _centre_weights(shape, box, x0, y0, sigma):
    """(h, w) Gaussian weights of a crop at (x0, y0) about the box's centre."""
    h, w = shape
    u = np.arange(x0, x0 + w) + 0.5
    v = np.arange(y0, y0 + h) + 0.5
    cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    su, sv = sigma * (box[2] - box[0]), sigma * (box[3] - box[1])
    return np.exp(-0.5 * ((v[:, None] - cv) / sv) ** 2 - 0.5 * ((u[None, :] - cu) / su) ** 2)


def _weighted_median(values, weights):
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return values[order][min(np.searchsorted(cum, cum[-1] / 2), len(values) - 1)]


def _check_diameter(diameter):
    if diameter is None:
        return None
    if isinstance(diameter, bool) or not isinstance(diameter, (int, float, np.number)) or \
            not (np.isfinite(diameter) and diameter > 0):
        raise ValueError(f'diameter must be None or a finite number > 0 (metres), got '
                         f'{diameter!r}')
    return float(diameter)


def box_to_mask(depth, K, box, diameter=None, config=BoxSegmentConfig(), depth_scale=None):
    """Cut one object's mask out of its box (see the module docstring).

    Args:
        depth: (H, W) uint16 (with ``depth_scale``) or float metres, 0 = invalid.
        K: (3, 3) float, pinhole intrinsics, pixels.
        box: (x0, y0, x1, y1) pixels (see the module docstring); clipped to the image.
        diameter: float, the object's diameter, metres, or None (unknown: no size bound).
        config: BoxSegmentConfig.
        depth_scale: float, metres per unit of an integer ``depth``.

    Returns:
        (H, W) bool mask, inside the box; all False when the box holds fewer than
        ``config.min_pixels`` object pixels (or lies outside the image).

    Raises:
        ValueError: a bad box, K, depth or diameter.
        TypeError: a depth of another dtype, or a config that is not a BoxSegmentConfig.

    """
    if not isinstance(config, BoxSegmentConfig):
        raise TypeError(f'config must be a BoxSegmentConfig, got {type(config).__name__}')
    metres = depth_to_metres(depth, depth_scale)  # (H, W) float32
    return _masks(metres, check_intrinsics(K), [check_box(box)], [_check_diameter(diameter)],
                  config)[0]


class _Cut(NamedTuple):
    """One box's candidate regions (crop coordinates).

    Attributes:
        bounds: (x0, y0, x1, y1) pixel bounds of the crop.
        ok: (h, w) bool, valid pixels off the support (and not taken).
        labels: (h, w) int64 regions (-1: none, a crease or off ``ok``).
        weights: (h, w) float64 centre weights.
        order: int64 region labels by decreasing score.
        score: (R,) float64 each region's weight over the box's total weight.

    """

    bounds: tuple
    ok: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    order: np.ndarray
    score: np.ndarray


def _cut(metres, valid, crease, K, box, config, taken=None):
    """Split one box into candidate regions (a :class:`_Cut`), or None for no pixel.

    ``crease``: (H, W) bool concave creases; ``taken``: None or (H, W) bool, pixels other
    boxes' masks hold (not candidates).
    """
    x0, y0, x1, y1 = _pixel_bounds(box, metres.shape)
    if x1 <= x0 or y1 <= y0:
        return None
    ok = valid[y0:y1, x0:x1].copy()
    plane = _support(metres, valid, K, box, (x0, y0, x1, y1), ok, config)
    if taken is not None:
        ok &= ~taken[y0:y1, x0:x1]
    if plane is not None:
        rows, cols = np.nonzero(ok)
        on = pixel_points(metres, K, rows + y0, cols + x0) @ plane[:3] + plane[3] >= \
            -config.support_distance
        ok[rows[on], cols[on]] = False
    if ok.sum() < max(config.min_pixels, 1):
        return None
    labels = depth_regions(metres[y0:y1, x0:x1], ok & ~crease[y0:y1, x0:x1],
                           config.depth_step, config.depth_step_ratio)
    weights = _centre_weights((y1 - y0, x1 - x0), box, x0, y0, config.centre_sigma)
    inside = labels >= 0
    if not inside.any():
        return None
    score = np.bincount(labels[inside], weights=weights[inside]) / weights.sum()
    return _Cut((x0, y0, x1, y1), ok, labels, weights, np.argsort(-score, kind='stable'),
                score)


def _finish(metres, K, cut, label, crease, diameter, config):
    """The mask of a chosen region: the creases beside it added, its size bounded."""
    out = np.zeros(metres.shape, bool)
    x0, y0, x1, y1 = cut.bounds
    keep = grow_region(cut.labels == label, metres[y0:y1, x0:x1], cut.ok & crease[y0:y1, x0:x1],
                       config.depth_step, config.depth_step_ratio, 2 * config.crease_span_px + 1)
    if diameter is not None:
        rows, cols = np.nonzero(keep)
        pts = pixel_points(metres, K, rows + y0, cols + x0)  # (M, 3)
        w = cut.weights[rows, cols]
        centre = np.array([_weighted_median(pts[:, k], w) for k in range(3)])
        far_away = np.linalg.norm(pts - centre, axis=1) > config.diameter_margin * diameter
        keep[rows[far_away], cols[far_away]] = False
    if keep.sum() >= max(config.min_pixels, 1):
        out[y0:y1, x0:x1] = keep
    return out


def _creases(metres, valid, K, boxes, config):
    """(H, W) bool concave creases, computed over the boxes' pixels only (and a margin)."""
    out = np.zeros(metres.shape, bool)
    bounds = [_pixel_bounds(b, metres.shape) for b in boxes]
    bounds = [b for b in bounds if b[2] > b[0] and b[3] > b[1]]
    if not bounds or not config.crease_bend:
        return out
    pad = 2 * (config.crease_smooth_px + config.crease_span_px)
    H, W = metres.shape
    x0, y0 = max(min(b[0] for b in bounds) - pad, 0), max(min(b[1] for b in bounds) - pad, 0)
    x1, y1 = min(max(b[2] for b in bounds) + pad, W), min(max(b[3] for b in bounds) + pad, H)
    out[y0:y1, x0:x1] = concave_pixels(metres[y0:y1, x0:x1], K, valid[y0:y1, x0:x1],
                                       config.crease_bend, config.crease_smooth_px,
                                       config.crease_span_px, (x0, y0))
    return out


def _masks(metres, K, boxes, diameters, config):
    """The masks of checked boxes (see :func:`boxes_to_masks`)."""
    near, far = config.depth_range
    valid = (metres >= near) & (metres <= far) & (metres > 0)  # (H, W)
    crease = _creases(metres, valid, K, boxes, config)
    cuts = [_cut(metres, valid, crease, K, b, config) for b in boxes]
    best = [c.score[c.order[0]] if c is not None else -1.0 for c in cuts]
    masks = [np.zeros(metres.shape, bool) for _ in boxes]
    taken = np.zeros(metres.shape, bool)
    for k in np.argsort(-np.asarray(best), kind='stable'):  # the surest box first
        cut = cuts[k]
        if cut is None:
            continue
        x0, y0, x1, y1 = cut.bounds
        if taken[y0:y1, x0:x1].any():  # another box's object is in this one: cut again
            cut = _cut(metres, valid, crease, K, boxes[k], config, taken)
            if cut is None:
                continue
        masks[k] = _finish(metres, K, cut, int(cut.order[0]), crease, diameters[k], config)
        taken |= masks[k]
    return masks


def _support(metres, valid, K, box, bounds, ok, config):
    """The support plane of a box (:func:`support_plane`) from its ring and centre."""
    x0, y0, x1, y1 = bounds
    H, W = metres.shape
    pad = max(config.support_ring_px,
              int(round(config.support_ring_fraction * max(x1 - x0, y1 - y0))))
    X0, Y0, X1, Y1 = max(x0 - pad, 0), max(y0 - pad, 0), min(x1 + pad, W), min(y1 + pad, H)
    ring = valid[Y0:Y1, X0:X1].copy()
    ring[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0] = False
    rows, cols = np.nonzero(ring)
    ring_pts = pixel_points(metres, K, rows + Y0, cols + X0)
    h, w = y1 - y0, x1 - x0
    centre = np.zeros_like(ok)
    centre[int(0.35 * h):max(int(0.65 * h), int(0.35 * h) + 1),
           int(0.35 * w):max(int(0.65 * w), int(0.35 * w) + 1)] = True
    rows, cols = np.nonzero(centre & ok)
    return support_plane(ring_pts, pixel_points(metres, K, rows + y0, cols + x0),
                         config.support_distance, config.support_min_fraction)


def boxes_to_masks(depth, K, boxes, diameters=None, config=BoxSegmentConfig(),
                   depth_scale=None):
    """Cut the masks of several boxes of one image, disjoint.

    Args:
        depth: (H, W) uint16 (with ``depth_scale``) or float metres, 0 = invalid.
        K: (3, 3) float, pinhole intrinsics, pixels.
        boxes: sequence of (x0, y0, x1, y1) pixels.
        diameters: None, or a sequence (one per box) of float metres or None.
        config: BoxSegmentConfig.
        depth_scale: float, metres per unit of an integer ``depth``.

    Returns:
        list of (H, W) bool masks, one per box, no pixel in two (the surest box is cut
        first, see the module docstring); an empty mask where a box finds too few pixels.

    Raises:
        ValueError: a bad box, K, depth or diameter, or not one diameter per box.
        TypeError: a depth of another dtype, or a config that is not a BoxSegmentConfig.

    """
    if not isinstance(config, BoxSegmentConfig):
        raise TypeError(f'config must be a BoxSegmentConfig, got {type(config).__name__}')
    boxes = [check_box(b) for b in boxes]
    diameters = [None] * len(boxes) if diameters is None else list(diameters)
    if len(diameters) != len(boxes):
        raise ValueError(f'{len(boxes)} boxes but {len(diameters)} diameters')
    diameters = [_check_diameter(d) for d in diameters]
    metres = depth_to_metres(depth, depth_scale)
    K = check_intrinsics(K)
    return _masks(metres, K, boxes, diameters, config)


def box_class(key, class_names, label_ids=None):
    """Resolve a detector's class to a class id, as the mask's labels are resolved.

    Args:
        key: str (vision_msgs ``hypothesis.class_id``): a class name of ``class_names``,
            or an integer label mapped as a label image's (``label_ids``, or label L ->
            class L - 1 without).
        class_names: sequence of str, the class table in class id order.
        label_ids: dict label -> class id (the node's label map), or None.

    Returns:
        int class id, or None when the key names no class.

    """
    names = list(class_names)
    key = str(key).strip()
    if key in names:
        return names.index(key)
    try:
        label = int(key)
    except ValueError:
        return None
    if label_ids is not None:
        return label_ids.get(label)
    return label - 1 if 1 <= label <= len(names) else None


def boxes_to_segments(depth, K, detections, class_names, diameter=None, label_ids=None,
                      config=BoxSegmentConfig(), depth_scale=None, max_segments=None):
    """Turn a frame's box detections into estimator segments (the masks' counterpart).

    Args:
        depth: (H, W) uint16 (with ``depth_scale``) or float metres, 0 = invalid.
        K: (3, 3) float, pinhole intrinsics, pixels.
        detections: sequence of (class key, (x0, y0, x1, y1) pixels), see :func:`box_class`
            and :func:`centre_size_to_box`.
        class_names: sequence of str, the class table.
        diameter: callable class id -> metres (the object's size bound), or None.
        label_ids: dict label -> class id, or None (see :func:`box_class`).
        config: BoxSegmentConfig.
        depth_scale: float, metres per unit of an integer ``depth``.
        max_segments: int, keep at most this many boxes (the first), or None.

    Returns:
        (segments, skipped): list of (class_id, (H, W) bool mask) in detection order, and a
        Counter of skipped detections by reason ('unknown_label', 'empty_box': too few
        object pixels in it, 'too_many_segments').

    Raises:
        ValueError: a malformed box, K or depth.

    """
    skipped = Counter()
    kept = []
    for key, box in detections:
        class_id = box_class(key, class_names, label_ids)
        if class_id is None:
            skipped['unknown_label'] += 1
        elif max_segments is not None and len(kept) >= max_segments:
            skipped['too_many_segments'] += 1
        else:
            kept.append((class_id, check_box(box)))
    sizes = [None if diameter is None else diameter(c) for c, _ in kept]
    masks = boxes_to_masks(depth, K, [b for _, b in kept], sizes, config, depth_scale)
    segments = []
    for (class_id, _), mask in zip(kept, masks):
        if mask.any():
            segments.append((class_id, mask))
        else:
            skipped['empty_box'] += 1
    return segments, skipped
