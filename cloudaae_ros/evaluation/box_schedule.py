# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Boxes instead of masks: a detector's boxes made from the ground truth, then segments.

A user with a box detector (YOLO, RT-DETR) and no segmenter gives the estimator boxes.
:class:`BoxSchedule` plays that detector on a BOP set: each instance's box is the bounding
box of its ground-truth visible mask (:func:`mask_to_box`), moved at random as a detector's
boxes are (:func:`jitter_box`: each side in or out by up to half of ``jitter`` times the
box's size, so the width and height grow or shrink by up to ``jitter`` of their size and the
centre moves by up to half of that), and the segment is cut from the depth image by
:func:`cloudaae_ros.inference.box_segments.boxes_to_masks`, which knows nothing of the
ground-truth mask. :class:`cloudaae_ros.evaluation.mask_schedule.MaskSchedule` takes a
BoxSchedule as its ``boxes``.
"""

from dataclasses import dataclass, field

import numpy as np

from cloudaae_ros.inference.box_segments import BoxSegmentConfig, boxes_to_masks


def mask_to_box(mask):
    """Return the bounding box of a mask.

    Args:
        mask: (H, W) bool, not empty.

    Returns:
        (4,) float64 ``(x0, y0, x1, y1)`` pixels, pixel-grid corners: the box holds
        columns x0 .. x1 - 1 and rows y0 .. y1 - 1.

    Raises:
        ValueError: not 2-D, or empty.

    """
    mask = np.asarray(mask, bool)
    if mask.ndim != 2:
        raise ValueError(f'mask must be (H, W), got shape {mask.shape}')
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    if not len(rows):
        raise ValueError('mask is empty: it has no box')
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], dtype=np.float64)


def jitter_box(box, fraction, rng):
    """Move each side of a box in or out at random.

    Args:
        box: (4,) float ``(x0, y0, x1, y1)`` pixels, x1 > x0, y1 > y0.
        fraction: float in [0, 1): each side moves by a uniform draw in
            [-fraction / 2, fraction / 2] times the box's width (x0, x1) or height (y0, y1),
            outwards for positive draws.
        rng: numpy.random.Generator (four draws per box).

    Returns:
        (4,) float64 box, pixels (not clipped to the image).

    Raises:
        ValueError: a bad box or fraction.
        TypeError: ``rng`` is not a Generator.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    if not (isinstance(fraction, (int, float, np.number)) and 0 <= fraction < 1):
        raise ValueError(f'box jitter must be in [0, 1), got {fraction!r}')
    box = np.asarray(box, dtype=np.float64).reshape(-1)
    if box.shape != (4,) or not np.all(np.isfinite(box)) or box[2] <= box[0] or \
            box[3] <= box[1]:
        raise ValueError(f'box must be (x0, y0, x1, y1) with x1 > x0 and y1 > y0, got {box}')
    size = np.array([box[2] - box[0], box[3] - box[1]] * 2)
    outward = np.array([-1.0, -1.0, 1.0, 1.0])
    return box + outward * size * rng.uniform(-fraction / 2, fraction / 2, 4)


@dataclass(frozen=True)
class BoxSchedule:
    """Segments from jittered ground-truth boxes (see the module docstring).

    Attributes:
        jitter: float in [0, 1), see :func:`jitter_box`.
        config: inference.box_segments.BoxSegmentConfig of the cut.

    """

    jitter: float = 0.0
    config: BoxSegmentConfig = field(default_factory=BoxSegmentConfig)

    def __post_init__(self):
        """Validate the fields."""
        if isinstance(self.jitter, bool) or not isinstance(self.jitter, (int, float)) or \
                not 0 <= self.jitter < 1:
            raise ValueError(f'BoxSchedule.jitter must be in [0, 1), got {self.jitter!r}')
        if not isinstance(self.config, BoxSegmentConfig):
            raise TypeError(f'BoxSchedule.config must be a BoxSegmentConfig, got '
                            f'{type(self.config).__name__}')

    def masks(self, masks, depth, K, diameters, rng):
        """Replace ground-truth masks by the masks cut from their jittered boxes.

        Args:
            masks: list of (H, W) bool ground-truth masks of one image.
            depth: (H, W) float32 depth, metres, 0 = invalid.
            K: (3, 3) float intrinsics, pixels.
            diameters: list of float (metres) or None, one per mask.
            rng: numpy.random.Generator of the jitter.

        Returns:
            list of (H, W) bool masks, one per input mask, disjoint (an empty mask for an
            empty input or where the cut finds too few pixels).

        """
        if len(diameters) != len(masks):
            raise ValueError(f'{len(masks)} masks but {len(diameters)} diameters')
        boxes, where = [], []
        for i, mask in enumerate(masks):
            if np.any(mask):
                boxes.append(jitter_box(mask_to_box(mask), self.jitter, rng))
                where.append(i)
        cut = boxes_to_masks(depth, K, boxes, [diameters[i] for i in where], self.config)
        out = [np.zeros(np.shape(m), bool) for m in masks]
        for i, mask in zip(where, cut):
            out[i] = mask
        return out
