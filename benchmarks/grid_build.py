# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: nearest-point grid of a large (0.7 m) object: build time, memory, accuracy.

A synthetic 0.7 m box (2048 points on its faces, as many as a bundled YCB-V model) gets
the grid the ``hypotheses`` search would build for it (voxel 4 mm, margin = first coarse
radius + 2 voxels). Times the build and measures its peak memory (tracemalloc), the
lookup's excess distance over the exact nearest point (cKDTree) for points within 2 cm of
the surface, and ``GridStack.of`` for six segments. ``--old`` also builds the grid as the
code before issue 20 did (one float32-indexed table at the asked voxel, all centres at
once; about 12 s and 1.2 GB). Last line: ``build_s=... peak_mb=... cells=... voxel_mm=...
stack_ms=... [old_build_s=... old_peak_mb=... build_speedup=... memory_ratio=...]``.
"""

import sys
import time
import tracemalloc

import numpy as np
from scipy.spatial import cKDTree
import torch

from benchmarks.common import machine, parser, result_line, timed
from cloudaae_ros.data.object_models import model_diameter
from cloudaae_ros.geometry.batched_icp import GridStack, nearest_model_points, NearestPointGrid
from cloudaae_ros.inference.hypotheses import HypothesisConfig


def box_points(edge, n, rng):
    """(n, 3) float32 points on the faces of a cube of edge ``edge`` metres."""
    pts = rng.uniform(-edge / 2, edge / 2, (n, 3))
    pts[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-edge / 2, edge / 2], n)
    return pts.astype(np.float32)


def old_grid_table(points, voxel, margin):
    """The grid build before issue 20: every voxel centre at the asked voxel, at once."""
    pts = np.asarray(points, dtype=np.float64)
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    dims = np.maximum(np.ceil((hi - lo) / voxel).astype(np.int64), 1)
    axes = [lo[k] + (np.arange(dims[k]) + 0.5) * voxel for k in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 3)
    return cKDTree(pts).query(centres)[1].astype(np.int64)


def measured(fn):
    """(seconds, peak MiB of Python/numpy allocations, result) of one call."""
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
    tracemalloc.stop()
    return seconds, peak, out


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__.splitlines()[0])
    p.add_argument('--edge', type=float, default=0.7, help='box edge, metres')
    p.add_argument('--old', action='store_true', help='also build the grid the old way')
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    cfg = HypothesisConfig()
    pts = box_points(args.edge, 2048, rng)
    margin = cfg.first_radius(model_diameter(pts)) + 2 * cfg.voxel
    build_s, peak_mb, grid = measured(lambda: NearestPointGrid(pts, cfg.voxel, margin))
    build_s = min(build_s, timed(lambda: NearestPointGrid(pts, cfg.voxel, margin), 2, 0))
    cells = int(np.prod(grid.dims))
    near = pts[rng.integers(0, len(pts), 20000)] + rng.normal(0, 0.01, (20000, 3))
    local = torch.from_numpy(near.astype(np.float32)).reshape(1, 1, -1, 3)
    model = torch.from_numpy(pts)[None]
    _m, d_grid = nearest_model_points(local, model, GridStack.of([grid]))
    d_exact = cKDTree(pts).query(near.astype(np.float32))[0]
    excess = d_grid.numpy().ravel() - d_exact
    grids = [grid] + [NearestPointGrid(box_points(0.1, 2048, rng), cfg.voxel, 0.038)
                      for _ in range(5)]
    stack_ms = timed(lambda: GridStack.of(grids), 20) * 1e3
    print(machine())
    print(f'{args.edge} m box, margin {margin * 1e3:.0f} mm: {cells} cells at voxel '
          f'{grid.voxel * 1e3:.2f} mm, built in {build_s:.3f} s, peak {peak_mb:.1f} MiB')
    print(f'lookup excess over the exact nearest distance (within 2 cm of the surface): '
          f'mean {excess.mean() * 1e3:.2f} mm, max {excess.max() * 1e3:.2f} mm '
          f'(bound voxel*sqrt(3) = {grid.voxel * 3 ** 0.5 * 1e3:.2f} mm)')
    print(f'GridStack.of, 6 segments: {stack_ms:.3f} ms')
    values = dict(build_s=build_s, peak_mb=peak_mb, cells=cells, voxel_mm=grid.voxel * 1e3,
                  stack_ms=stack_ms)
    if args.old:
        old_s, old_mb, table = measured(lambda: old_grid_table(pts, cfg.voxel, margin))
        print(f'old build: {len(table)} cells in {old_s:.2f} s, peak {old_mb:.0f} MiB')
        values.update(old_build_s=old_s, old_peak_mb=old_mb, build_speedup=old_s / build_s,
                      memory_ratio=old_mb / peak_mb)
    print(result_line(**values))
    return 0


if __name__ == '__main__':
    sys.exit(main())
