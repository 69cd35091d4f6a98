# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Geometry faults of issue 20: degenerate Kabsch, large-object grids, thin-object ICP bias."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.geometry.batched_icp import (
    coarse_icp, grid_voxel, GridStack, kabsch_batched, MAX_GRID_CELLS, NearestPointGrid)
from cloudaae_ros.geometry.icp import kabsch, refine_pose
from cloudaae_ros.geometry.rotations import (
    axis_angle_to_matrix, geodesic_angle, random_rotations)
from reference_ops import grid_nearest_naive


def _collinear(rng, n=12, length=0.2):
    """(n, 3) float64 points on a random line through (0.1, -0.05, 0.8), metres."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return np.array([0.1, -0.05, 0.8]) + rng.uniform(-length / 2, length / 2, (n, 1)) * direction


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
@pytest.mark.parametrize('n', [3, 5, 40])
def test_kabsch_collinear_points_give_a_translation_only_step(rng, dtype, n):
    src = _collinear(rng, n).astype(dtype)
    shift = np.array([0.001, 0.0, 0.0], dtype=dtype)
    R, t = kabsch(src, src + shift)
    assert geodesic_angle(np.asarray(R, np.float64), np.eye(3)) < 1e-6
    np.testing.assert_allclose(t, shift, atol=1e-6)


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_kabsch_batched_collinear_items_give_translation_only_steps(rng, dtype):
    """Collinear, coincident and general items in one batch: each gets its own rule."""
    line = _collinear(rng, 40)
    general = rng.normal(0, 0.05, (40, 3)) + np.array([0, 0, 0.8])
    coincident = np.broadcast_to(line[:1], (40, 3))
    src = np.stack([line, general, coincident, line])
    shift = np.array([[0.001, 0, 0], [0, 0.002, 0], [0, 0, -0.001], [0.0005, 0.0005, 0]])
    R_true = random_rotations(1, rng)[0]
    dst = src + shift[:, None]
    dst[1] = (general - general.mean(0)) @ R_true.T + general.mean(0) + shift[1]
    w = np.ones((4, 40))
    w[3, 20:] = 0.0  # partial weights, still collinear
    R, t = kabsch_batched(*(torch.as_tensor(a, dtype=dtype) for a in (src, dst, w)))
    R, t = R.double().numpy(), t.double().numpy()
    for b in (0, 2, 3):
        assert geodesic_angle(R[b], np.eye(3)) < 1e-5, b
        np.testing.assert_allclose(t[b], shift[b], atol=2e-5 if dtype == torch.float32 else 1e-9)
    np.testing.assert_allclose(R[1], R_true, atol=1e-4 if dtype == torch.float32 else 1e-9)


def test_kabsch_batched_agrees_with_kabsch_on_degenerate_items(rng):
    src = np.stack([_collinear(rng, 30), rng.normal(size=(30, 3))])
    dst = src + rng.normal(0, 0.001, (2, 30, 3))
    w = torch.ones(2, 30, dtype=torch.float64)
    R, t = kabsch_batched(torch.from_numpy(src), torch.from_numpy(dst), w)
    for b in range(2):
        Rb, tb = kabsch(src[b], dst[b])
        np.testing.assert_allclose(R[b].numpy(), Rb, atol=1e-9)
        np.testing.assert_allclose(t[b].numpy(), tb, atol=1e-9)


def _box(edge, n, rng):
    """(n, 3) float64 points on the faces of a cube of edge ``edge`` metres."""
    pts = rng.uniform(-edge / 2, edge / 2, (n, 3))
    pts[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-edge / 2, edge / 2], n)
    return pts


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_large_object_grid_is_bounded_and_exact_to_its_voxel_centres(rng, dtype):
    """0.7 m box, the search's margin: 19.7 M voxels at 4 mm before, x > 0.38 m past 2^24."""
    pts = _box(0.7, 2048, rng)
    grid = NearestPointGrid(pts, 0.004, 0.19)
    assert np.prod(grid.dims) <= MAX_GRID_CELLS and grid.voxel > 0.004
    queries = np.concatenate([
        pts[rng.integers(0, len(pts), 300)] + rng.normal(0, 0.01, (300, 3)),  # near surface
        rng.uniform([0.38, -0.54, -0.54], 0.54, (200, 3)),  # the old flat index > 2^24
        rng.uniform(-0.7, 0.7, (40, 3)), [[0.7, 0.7, 0.7]]]).astype(dtype)  # some outside
    local = torch.from_numpy(queries).reshape(1, 1, -1, 3)
    idx = GridStack.of([grid]).lookup(local).reshape(-1).numpy()
    np.testing.assert_array_equal(
        idx, grid_nearest_naive(pts, grid.origin, grid.voxel, grid.dims, queries))
    d_grid = np.linalg.norm(pts[idx] - queries, axis=1)
    d_exact = cKDTree(pts).query(queries)[0]
    inside = np.all(np.abs(queries) < 0.54, axis=1)
    assert np.all(d_grid >= d_exact - 1e-6)
    assert np.all(d_grid[inside] <= d_exact[inside] + grid.voxel * 3 ** 0.5 + 1e-6)


def test_grid_stack_mixes_voxels_and_does_not_copy_tables(ycbv_points, rng):
    big, small = NearestPointGrid(_box(0.7, 2048, rng), 0.004, 0.19), \
        NearestPointGrid(ycbv_points[1], 0.004, 0.03)
    assert big.voxel > small.voxel == 0.004
    stack = GridStack.of([big, small, big])
    assert len(stack.tables) == 2
    assert np.shares_memory(stack.tables[0].numpy(), big.table)
    assert np.shares_memory(stack.tables[1].numpy(), small.table)
    local = torch.from_numpy(rng.normal(0, 0.1, (3, 2, 50, 3)))
    idx = stack.lookup(local)
    for s, g in enumerate([big, small, big]):
        torch.testing.assert_close(idx[s], GridStack.of([g]).lookup(local[s:s + 1])[0])


@pytest.mark.parametrize('max_cells', [1, 1000, 2 ** 20])
def test_grid_voxel_fits_the_cap_and_keeps_a_fine_voxel(rng, max_cells):
    for extent in rng.uniform(0, 1.5, (20, 3)):
        voxel, dims = grid_voxel(extent, 0.004, max_cells)
        assert voxel >= 0.004 and np.all(dims >= 1) and np.prod(dims) <= max_cells
        assert np.all(dims == np.maximum(np.ceil(extent / voxel), 1))
        if voxel > 0.004:  # coarsened: the smallest voxel that fits, within 2 %
            assert np.prod(np.maximum(np.ceil(extent / (voxel / 1.02)), 1)) > max_cells


@pytest.mark.parametrize('kwargs, match', [
    ({'max_cells': 0}, 'max_cells must be an int >= 1'),
    ({'max_cells': 2.5}, 'max_cells must be an int >= 1'),
    ({'voxel': -1.0}, 'voxel must be > 0'),
])
def test_grid_validation(ycbv_points, kwargs, match):
    with pytest.raises(ValueError, match=match):
        NearestPointGrid(ycbv_points[1], **kwargs)
    with pytest.raises(ValueError, match='points must be finite'):
        NearestPointGrid(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match='non-empty list of NearestPointGrid'):
        GridStack.of([])


def _rod_scene(rng):
    """A 20 cm rod model (object frame), its pose, and the rod seen 1 mm off that pose."""
    model = np.linspace(-0.1, 0.1, 2001)[:, None] * np.array([1.0, 0.0, 0.0])  # (2001, 3)
    R0, t0 = random_rotations(1, rng)[0], np.array([0.02, -0.01, 0.7])
    shift = R0 @ np.array([0.0, 0.001, 0.0])  # 1 mm across the rod, camera frame
    observed = model[rng.choice(2001, 150, replace=False)] @ R0.T + t0 + shift
    return model, R0, t0, shift, observed


def test_icp_on_a_rod_keeps_the_rotation_and_finds_the_shift(rng):
    model, R0, t0, shift, observed = _rod_scene(rng)
    res = refine_pose(model, observed, R0, t0)
    assert geodesic_angle(res.R, R0) < 1e-6
    np.testing.assert_allclose(res.t, t0 + shift, atol=1e-4)


def test_coarse_icp_on_a_rod_keeps_the_rotations_and_finds_the_shift(rng):
    model, R0, t0, shift, observed = _rod_scene(rng)
    R_start = np.stack([R0, R0 @ axis_angle_to_matrix(np.array([0.3, 0.0, 0.0]))])  # turns
    R, t, _d = coarse_icp(torch.from_numpy(observed[None]), torch.ones(1, 150, dtype=torch.bool),
                          torch.from_numpy(model[None]), torch.from_numpy(R_start[None]),
                          torch.from_numpy(np.stack([t0, t0])[None]), [0.01] * 4)
    for h in range(2):  # about the rod's own axis: no information, so no change
        assert geodesic_angle(R[0, h].numpy(), R_start[h]) < 1e-6
        np.testing.assert_allclose(t[0, h].numpy(), t0 + shift, atol=1e-4)
