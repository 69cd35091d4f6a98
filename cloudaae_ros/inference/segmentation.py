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
        count, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        for c in range(1, count):
            part = comp == c
            if np.count_nonzero(part) < min_pixels:
                skipped['small_component'] += 1
            elif len(segments) >= limit:
                skipped['too_many_segments'] += 1
            else:
                segments.append((class_id, part))
    return segments, skipped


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
