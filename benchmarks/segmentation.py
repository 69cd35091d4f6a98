# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Speckled-mask benchmark of ``labels_to_segments(split_instances=True)``.

A 640 x 480 label image with one label on every other pixel of every other row (76,800
one-pixel components) and five real objects: the per-frame time of the area-filtered split
against the old split (one full-image comparison per component), in the same process.
Run: ``python -m benchmarks.segmentation``.
"""

import time

import cv2
import numpy as np

from cloudaae_ros.inference.segmentation import labels_to_segments


def split_per_component(labels, min_pixels):
    """The old split: a full-image comparison for every component of every label."""
    kept = 0
    for label in np.unique(labels):
        if label <= 0:
            continue
        count, comp = cv2.connectedComponents((labels == label).astype(np.uint8),
                                              connectivity=8)
        kept += sum(np.count_nonzero(comp == c) >= min_pixels for c in range(1, count))
    return kept


def main():
    """Print ms per frame of both splits and their ratio."""
    labels = np.zeros((480, 640), np.int32)
    labels[::2, ::2] = 3  # speckle: 76,800 one-pixel components
    for k in range(5):
        labels[100 + 60 * k:140 + 60 * k, 100:200] = 5 + k  # five objects
    runs = 5
    t0 = time.perf_counter()
    for _ in range(runs):
        segments, skipped = labels_to_segments(labels, 21, split_instances=True,
                                               min_pixels=50, max_segments=32)
    new_ms = (time.perf_counter() - t0) / runs * 1000
    t0 = time.perf_counter()
    old_kept = split_per_component(labels, 50)
    old_ms = (time.perf_counter() - t0) * 1000
    assert old_kept == len(segments) == 5, (old_kept, len(segments))
    print(f'speckled 640x480 mask, {skipped["small_component"]} components skipped: '
          f'split_ms={new_ms:.1f} per_component_ms={old_ms:.0f} '
          f'speedup={old_ms / new_ms:.0f}')


if __name__ == '__main__':
    main()
