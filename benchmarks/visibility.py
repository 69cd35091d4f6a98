# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Diagnostic: the synthesis's self-occlusion (HPR) against the mesh's, per class.

Training clouds keep the model points that hidden point removal (HPR, ``hpr_gamma`` of the
recipe) calls visible from the camera. A depth camera sees the mesh's surface. For poses
drawn from the training poses of each class, the model points are posed and compared with
a ray-cast noiseless depth image of the mesh at the same pose (YCB-V camera): a point is
seen when its pixel's depth is within ``--tolerance`` of its own, or, where its pixel
misses the mesh (a point on the silhouette rounded off it), a pixel of its 3x3
neighbourhood's is; points outside the image are left out. Printed per class: the share of
HPR-visible points the mesh hides (what training shows that a camera cannot see), the
share of seen points HPR drops, and the mean counts. HPR's ``hpr_gamma`` is the bundled
model's (its ``config.json``).
Accuracy, not speed: no baseline. Last line: ``hidden_pct=... dropped_pct=...`` (means
over the classes).
"""

import argparse
import json
import sys

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.common import result_line
from cloudaae_ros.data.object_models import default_class_table, load_object_models, \
    stack_model_points
from cloudaae_ros.data.scene_rendering import load_meshes, render_frame, RenderConfig
from cloudaae_ros.geometry.hpr import hpr_with_occluders
from cloudaae_ros.resources import data_path, default_checkpoint


def seen_points(points, depth, K, tolerance):
    """Which points a depth image shows, and which are inside it.

    Args:
        points: (N, 3) float64, metres, camera frame, z > 0.
        depth: (H, W) float32 z-depth, metres, 0 = nothing.
        K: (3, 3) float camera matrix, px.
        tolerance: metres.

    Returns:
        (seen (N,) bool: the pixel's depth within ``tolerance`` of the point's, or where
        the pixel has none, a 3x3 neighbour's; inside (N,) bool: the pixel is in the image).

    """
    h, w = depth.shape
    u = np.round(points[:, 0] / points[:, 2] * K[0, 0] + K[0, 2]).astype(np.int64)
    v = np.round(points[:, 1] / points[:, 2] * K[1, 1] + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    padded = np.pad(depth, 1)
    gap = {}  # (du, dv) -> (N,) metres from the point to that pixel's depth, inf off the mesh
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            d = np.zeros(len(points))
            d[inside] = padded[v[inside] + 1 + dv, u[inside] + 1 + du]
            gap[du, dv] = np.where(d > 0, np.abs(points[:, 2] - d), np.inf)
    near = np.min(np.stack(list(gap.values())), axis=0)  # (N,) metres
    own = gap[0, 0]
    seen = inside & np.where(np.isfinite(own), own <= tolerance, near <= tolerance)
    return seen, inside


def main(argv=None):
    """Print the per-class table and the result line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--poses', type=int, default=20, help='training poses per class')
    p.add_argument('--tolerance', type=float, default=0.003, help='metres')
    p.add_argument('--seed', type=int, default=0)
    args = p.parse_args(argv)
    if args.poses < 1 or not args.tolerance > 0:
        p.error(f'--poses must be >= 1 and --tolerance > 0, got {args.poses} and '
                f'{args.tolerance}')
    table = default_class_table()
    points = stack_model_points(load_object_models(table)).astype(np.float64)  # (C, N, 3)
    meshes = load_meshes(table)
    poses = np.load(data_path('ycbv', 'train_poses.npz'))
    config = RenderConfig(table=False, mask_jitter_px=0)
    K = np.asarray(config.K, np.float64).reshape(3, 3)
    gamma = json.loads((default_checkpoint() / 'config.json').read_text())['synthesis'][
        'hpr_gamma']
    rng = np.random.default_rng(args.seed)
    print(f'{"class":24s} hidden % dropped %  HPR-visible  seen  (per pose, of '
          f'{points.shape[1]} points)')
    rows = []
    for c, info in enumerate(table.classes):
        own = np.flatnonzero(poses['class_id'] == c)
        pick = rng.choice(own, min(args.poses, len(own)), replace=False)
        hidden = dropped = visible = seen = 0
        for i in pick:
            R = Rotation.from_rotvec(poses['axis_angle'][i]).as_matrix()
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, poses['translation'][i]
            posed = points[c] @ R.T + T[:3, 3]  # (N, 3)
            depth = render_frame([meshes[c]], [T], K, config, rng)['depth_clean_m']
            vis = hpr_with_occluders(posed[None], np.zeros((1, 0, 3)), gamma, False)[0][0]
            true, inside = seen_points(posed, depth, K, args.tolerance)
            vis &= inside
            hidden, dropped = hidden + (vis & ~true).sum(), dropped + (true & ~vis).sum()
            visible, seen = visible + vis.sum(), seen + true.sum()
        rows.append((100.0 * hidden / visible, 100.0 * dropped / seen))
        print(f'{info.name:24s} {rows[-1][0]:8.1f} {rows[-1][1]:9.1f} '
              f'{visible / len(pick):12.0f} {seen / len(pick):5.0f}')
    mean = np.mean(rows, axis=0)  # (2,)
    print(result_line(hidden_pct=float(mean[0]), dropped_pct=float(mean[1]),
                      poses=args.poses, tolerance=args.tolerance))
    return 0


if __name__ == '__main__':
    sys.exit(main())
