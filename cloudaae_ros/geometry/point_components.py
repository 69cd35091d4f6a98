# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Connected components of a point set (Euclidean clustering, as PCL's cluster extraction).

Two points are linked when they are closer than a radius; a component is a maximal set of
points joined by links. A segment's background patch (a mask that bleeds onto the table or
the wall behind the object, 1 to 20 cm farther) is a component of its own, and so is a
clump of mixed pixels that survives outlier removal; an object cut in two by an occluder in
front of it is two large components, both kept.
"""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def _check(points, radius):
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (M, 3), got {pts.shape}')
    if not np.issubdtype(pts.dtype, np.floating):
        raise TypeError(f'points must be a float array, got dtype {pts.dtype}')
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f'radius must be > 0, got {radius}')
    return pts.astype(np.float64)


def component_labels(points, radius):
    """Label each point with its connected component.

    Args:
        points: (M, 3) float32/float64, metres.
        radius: float > 0, metres: points closer than this (or at it) are linked.

    Returns:
        (k, labels): int number of components, (M,) int64 labels in ``0 .. k - 1``.

    """
    pts = _check(points, radius)
    n = len(pts)
    if n == 0:
        return 0, np.zeros(0, dtype=np.int64)
    pairs = cKDTree(pts).query_pairs(radius, output_type='ndarray')  # (L, 2)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    k, labels = connected_components(graph, directed=False)
    return int(k), labels.astype(np.int64)


def large_components_mask(points, radius, min_fraction):
    """Keep the points of the components at least ``min_fraction`` the size of the largest.

    Args:
        points: (M, 3) float32/float64, metres.
        radius: float > 0, metres, the link distance (see :func:`component_labels`).
        min_fraction: float in [0, 1]: a component with fewer points than this times the
            largest component's is dropped (0 keeps every point, 1 only the largest
            component and its equals).

    Returns:
        (M,) bool, True for the points kept.

    """
    if not 0 <= min_fraction <= 1:
        raise ValueError(f'min_fraction must be in [0, 1], got {min_fraction}')
    k, labels = component_labels(points, radius)
    if k <= 1 or min_fraction == 0:
        return np.ones(len(labels), dtype=bool)
    sizes = np.bincount(labels)  # (k,) points per component
    return sizes[labels] >= min_fraction * sizes.max()
