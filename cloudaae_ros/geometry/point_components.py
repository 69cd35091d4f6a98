# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Connected components of a point set, on a voxel grid (Euclidean clustering, fast).

Points fall into cubic voxels of a given size; two occupied voxels that touch (their integer
indices differ by at most 1 on every axis: the 26-neighbourhood) are linked, and a component
is a maximal set of points whose voxels are joined by links. So two points closer than the
voxel size are always in one component, and two points more than 2 sqrt(3) voxel sizes apart
are linked only through others. A pair search within a radius gives nearly the same
components but costs 20-90 ms on a dense 2048-point segment; the grid costs 1-3 ms.

A segment's background patch (a mask that bleeds onto the table or the wall behind the
object, 1 to 20 cm farther) is a component of its own, and so is a clump of stray points
that survives outlier removal; an object cut in two by an occluder in front of it is two
large components, both kept.
"""

import itertools

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

#: the grid's bound per axis (its cell count, a product of three, must fit an int64)
MAX_CELLS_PER_AXIS = 1_000_000

#: the 13 voxel offsets that, with their negatives, make the 26-neighbourhood
_FORWARD = np.array([o for o in itertools.product((-1, 0, 1), repeat=3) if o > (0, 0, 0)])


def _check(points, voxel):
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (M, 3), got {pts.shape}')
    if not np.issubdtype(pts.dtype, np.floating):
        raise TypeError(f'points must be a float array, got dtype {pts.dtype}')
    if not np.all(np.isfinite(pts)):
        raise ValueError('points must be finite')
    if isinstance(voxel, bool) or not isinstance(voxel, (int, float, np.integer, np.floating)):
        raise TypeError(f'voxel must be a number, got {voxel!r}')
    if not (np.isfinite(voxel) and voxel > 0):
        raise ValueError(f'voxel must be > 0, got {voxel}')
    pts = pts.astype(np.float64)
    if len(pts) and np.any((pts.max(axis=0) - pts.min(axis=0)) / voxel > MAX_CELLS_PER_AXIS):
        raise ValueError(f'points span more than {MAX_CELLS_PER_AXIS} voxels of {voxel} m on '
                         'an axis')
    return pts


def component_labels(points, voxel):
    """Label each point with its connected component (see the module notes).

    Args:
        points: (M, 3) float32/float64, metres, finite.
        voxel: float > 0, metres, the voxel edge.

    Returns:
        (k, labels): int number of components, (M,) int64 labels in ``0 .. k - 1``.

    """
    pts = _check(points, voxel)
    if len(pts) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    cells = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)  # (M, 3) >= 0
    dims = cells.max(axis=0) + 3  # (3,): room for the -1 / +1 offsets after the shift
    keys = np.ravel_multi_index((cells + 1).T, dims)  # (M,)
    occupied, point_voxel = np.unique(keys, return_inverse=True)  # (V,), (M,)
    coords = np.stack(np.unravel_index(occupied, dims), axis=1)  # (V, 3)
    src, dst = [], []
    for offset in _FORWARD:
        neighbour = np.ravel_multi_index((coords + offset).T, dims)  # (V,)
        at = np.minimum(np.searchsorted(occupied, neighbour), len(occupied) - 1)
        hit = occupied[at] == neighbour
        src.append(np.nonzero(hit)[0])
        dst.append(at[hit])
    src, dst = np.concatenate(src), np.concatenate(dst)
    n = len(occupied)
    graph = coo_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n, n))
    k, voxel_labels = connected_components(graph, directed=False)
    return int(k), voxel_labels[point_voxel.reshape(-1)].astype(np.int64)


def large_components_mask(points, voxel, min_fraction):
    """Keep the points of the components at least ``min_fraction`` the size of the largest.

    Args:
        points: (M, 3) float32/float64, metres, finite.
        voxel: float > 0, metres, the voxel edge (see :func:`component_labels`).
        min_fraction: float in [0, 1]: a component with fewer points than this times the
            largest component's is dropped (0 keeps every point, 1 only the largest
            component and its equals).

    Returns:
        (M,) bool, True for the points kept.

    """
    if isinstance(min_fraction, bool) or not isinstance(
            min_fraction, (int, float, np.integer, np.floating)):
        raise TypeError(f'min_fraction must be a number, got {min_fraction!r}')
    if not 0 <= min_fraction <= 1:
        raise ValueError(f'min_fraction must be in [0, 1], got {min_fraction}')
    k, labels = component_labels(points, voxel)
    if k <= 1 or min_fraction == 0:
        return np.ones(len(labels), dtype=bool)
    sizes = np.bincount(labels)  # (k,) points per component
    return sizes[labels] >= min_fraction * sizes.max()
