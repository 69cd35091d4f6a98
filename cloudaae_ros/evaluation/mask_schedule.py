# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Which masks an evaluation gives the estimator, and masks made worse as a network's are.

The ground-truth masks of a BOP set are better than a deployed segmenter's, which comes
slower than the camera, late, and wrong at the edges. :class:`MaskSchedule` says which
images of a scene get masks (``every``-th image, the first included; the others are
depth-only frames), drops each mask with probability ``drop``, and with ``noise`` spoils
each mask as a segmentation network's are (:func:`perturb_mask`). Every ground-truth
instance is still scored: an instance without an estimate is a miss.
"""

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class MaskNoise:
    """A segmentation network's mask errors, drawn per mask.

    Attributes:
        boundary_px: the boundary moves in or out by up to this many pixels.
        ragged_px: blobs up to this radius are bitten out of or added along the edge.
        ragged_blobs: how many such blobs per mask.
        bleed_fraction: share of masks that bleed a blob of the background beside them ...
        bleed_area: ... of up to this fraction of the mask's area.
        missing: share of masks missing altogether.

    """

    boundary_px: int = 4
    ragged_px: int = 3
    ragged_blobs: int = 12
    bleed_fraction: float = 0.1
    bleed_area: float = 0.2
    missing: float = 0.05

    def __post_init__(self):
        """Validate ranges."""
        for name in ('boundary_px', 'ragged_px', 'ragged_blobs'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f'MaskNoise.{name} must be an int >= 0, got {value!r}')
        for name in ('bleed_fraction', 'bleed_area', 'missing'):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f'MaskNoise.{name} must be in [0, 1], got '
                                 f'{getattr(self, name)}')


def _disk(radius):
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def perturb_mask(mask, rng, noise=MaskNoise()):
    """Spoil one mask as a segmentation network would (see :class:`MaskNoise`).

    Args:
        mask: (H, W) bool mask.
        rng: numpy.random.Generator.
        noise: MaskNoise.

    Returns:
        (H, W) bool mask, or None when the draw says this mask is missing.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    mask = np.asarray(mask, bool)
    if mask.ndim != 2:
        raise ValueError(f'mask must be (H, W), got shape {mask.shape}')
    if rng.random() < noise.missing:
        return None
    out = mask.astype(np.uint8)
    shift = int(rng.integers(-noise.boundary_px, noise.boundary_px + 1))
    if shift > 0:
        out = cv2.dilate(out, _disk(shift))
    elif shift < 0:
        out = cv2.erode(out, _disk(-shift))
    edge = np.argwhere(cv2.morphologyEx(out, cv2.MORPH_GRADIENT, _disk(1)) > 0)  # (E, 2)
    if len(edge) and noise.ragged_px:
        for y, x in edge[rng.integers(0, len(edge), noise.ragged_blobs)]:
            cv2.circle(out, (int(x), int(y)), int(rng.integers(1, noise.ragged_px + 1)),
                       int(rng.random() < 0.5), -1)
    if len(edge) and rng.random() < noise.bleed_fraction:
        y, x = edge[rng.integers(0, len(edge))]
        radius = np.sqrt(noise.bleed_area * rng.random() * mask.sum() / np.pi)
        cv2.circle(out, (int(x), int(y)), max(int(radius), 1), 1, -1)  # mostly background
    return out.astype(bool)


@dataclass(frozen=True)
class MaskSchedule:
    """Which images get masks, which masks are dropped, and how they are spoilt.

    Attributes:
        every: int >= 1, masks on every ``every``-th image of a scene (the first included).
        drop: probability in [0, 1) that a mask is dropped.
        noise: MaskNoise, or None for the ground-truth masks as they are.
        seed: int, seed of the draws (drops, noise and box jitter).
        boxes: ``evaluation.box_schedule.BoxSchedule``, or None: each mask given is
            replaced by the one cut from its (jittered) box, as a box detector's.

    """

    every: int = 1
    drop: float = 0.0
    noise: MaskNoise = None
    seed: int = 0
    boxes: object = None

    def __post_init__(self):
        """Validate ranges."""
        if isinstance(self.every, bool) or not isinstance(self.every, (int, np.integer)) or \
                self.every < 1:
            raise ValueError(f'MaskSchedule.every must be an int >= 1, got {self.every!r}')
        if not 0 <= self.drop < 1:
            raise ValueError(f'MaskSchedule.drop must be in [0, 1), got {self.drop}')
        if self.noise is not None and not isinstance(self.noise, MaskNoise):
            raise TypeError(f'MaskSchedule.noise must be a MaskNoise or None, got '
                            f'{type(self.noise).__name__}')
        if self.boxes is not None and not callable(getattr(self.boxes, 'masks', None)):
            raise TypeError(f'MaskSchedule.boxes must be a BoxSchedule or None, got '
                            f'{type(self.boxes).__name__}')

    @property
    def trivial(self):
        """True when every image gets every ground-truth mask unchanged."""
        return self.every == 1 and self.drop == 0 and self.noise is None and \
            self.boxes is None

    def segments(self, masks, position, rng, depth=None, K=None, diameters=None):
        """The masks given for one image.

        Args:
            masks: list of (class_id, (H, W) bool mask), the image's ground truth.
            position: int, the image's position in its scene (0 = first).
            rng: numpy.random.Generator of the draws.
            depth, K, diameters: with ``boxes`` only: the image's (H, W) float32 depth,
                metres, its (3, 3) intrinsics, pixels, and each mask's object diameter,
                metres (or None).

        Returns:
            (segments, rows): segments is a list of (class_id, mask), or None for a
            depth-only image; rows lists each segment's position in ``masks``.

        """
        if position % self.every:
            return None, []
        segments, rows = [], []
        for i, (class_id, mask) in enumerate(masks):
            if self.drop and rng.random() < self.drop:
                continue
            if self.noise is not None:
                mask = perturb_mask(mask, rng, self.noise)
                if mask is None or not mask.any():
                    continue
            segments.append((class_id, mask))
            rows.append(i)
        if self.boxes is not None and segments:
            if depth is None or K is None or diameters is None:
                raise ValueError('MaskSchedule.boxes needs the depth, K and diameters')
            cut = self.boxes.masks([m for _, m in segments], depth, K,
                                   [diameters[i] for i in rows], rng)
            kept = [k for k, m in enumerate(cut) if m.any()]
            segments = [(segments[k][0], cut[k]) for k in kept]
            rows = [rows[k] for k in kept]
        return segments, rows
