# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Label images to per-object segments (masks) for the estimator; frame-level depth check."""

from collections import Counter
import math

import cv2
import numpy as np

from cloudaae_ros.data.bop_dataset import obj_id_to_class_id


def labels_to_segments(labels, num_classes, label_ids=None, split_instances=False,
                       min_pixels=1, max_segments=None):
    """Turn a label image into estimator segments.

    Args:
        labels: (H, W) int labels, values <= 0 are background.
        num_classes: int, classes of the model.
        label_ids: dict label -> class id, or None (label L is class L - 1).
        split_instances: one segment per 8-connected component of each label.
        min_pixels: components smaller than this (pixels) are skipped (split_instances).
        max_segments: int, keep at most this many segments (the first in label order);
            None = no limit.

    Returns:
        (segments, skipped): list of (class_id, (H, W) bool mask) in label order (then
        component order), and a Counter of skipped labels/components by reason
        ('unknown_label', 'small_component', 'too_many_segments'). No mask is built for
        a segment beyond ``max_segments``.

    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f'labels must be a (H, W) image, got shape {labels.shape}')
    segments, skipped = [], Counter()
    limit = float('inf') if max_segments is None else int(max_segments)
    for label in np.unique(labels):
        label = int(label)
        if label <= 0:
            continue
        if label_ids is not None:
            class_id = label_ids.get(label)
        else:
            class_id = obj_id_to_class_id(label)  # the label image holds BOP obj_ids
            class_id = class_id if class_id < num_classes else None
        if class_id is None:
            skipped['unknown_label'] += 1
            continue
        if len(segments) >= limit and not split_instances:
            skipped['too_many_segments'] += 1
            continue
        mask = labels == label
        if not split_instances:
            segments.append((class_id, mask))
            continue
        parts, too_small, beyond = _components(mask, min_pixels, limit - len(segments))
        skipped.update({k: n for k, n in (('small_component', too_small),
                                          ('too_many_segments', beyond)) if n})
        segments.extend((class_id, part) for part in parts)
    return segments, skipped


def _components(mask, min_pixels, room):
    """Split a mask into its 8-connected components, filtered by area before any mask is built.

    Args:
        mask: (H, W) bool.
        min_pixels: int, components with fewer pixels are skipped.
        room: int or inf, at most this many components are kept (the first in label order).

    Returns:
        (list of (H, W) bool masks, number too small, number beyond ``room``). Only the kept
        components' masks are built, each from its bounding box, so a speckled mask of
        many tiny components costs one labelling pass.

    """
    count, comp, stats, _c = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA]  # (count - 1,) pixels per component
    big = np.flatnonzero(area >= min_pixels) + 1  # component labels, in label order
    kept = big[:int(min(room, len(big)))] if room > 0 else big[:0]
    parts = []
    for c in kept:
        x, y, w, h = stats[c, :4]
        part = np.zeros(mask.shape, bool)
        part[y:y + h, x:x + w] = comp[y:y + h, x:x + w] == c
        parts.append(part)
    return parts, int(count - 1 - len(big)), int(len(big) - len(kept))


def any_depth_in_range(depth, depth_scale, depth_min, depth_max):
    """Return True if some depth pixel lies in [depth_min, depth_max] metres.

    Compares in the image's own units: no metre copy of an integer image is made.

    Args:
        depth: (H, W) integer depth (times ``depth_scale`` metres) or float metres; NaN
            and infinity are never in range.
        depth_scale: float > 0, metres per unit of an integer ``depth``; None for float.
        depth_min: float, metres.
        depth_max: float, metres.

    Returns:
        bool.

    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f'depth must be a (H, W) image, got shape {depth.shape}')
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None or not depth_scale > 0:
            raise ValueError(f'depth_scale must be > 0 for {depth.dtype} depth, got '
                             f'{depth_scale!r}')
        info = np.iinfo(depth.dtype)
        lo = max(math.ceil(depth_min / depth_scale - 1e-9), info.min)  # units
        hi = min(math.floor(depth_max / depth_scale + 1e-9), info.max)
        return lo <= hi and bool(np.any((depth >= lo) & (depth <= hi)))
    if not np.issubdtype(depth.dtype, np.floating):
        raise TypeError(f'depth must be an integer or float image, got {depth.dtype}')
    if depth_scale is not None:
        raise ValueError('depth_scale must be None for float (metre) depth')
    with np.errstate(invalid='ignore'):
        return bool(np.any((depth >= depth_min) & (depth <= depth_max)))  # NaN: False
