# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros synthesize``: write synthetic segments as PLY or a PNG preview."""

import argparse
from pathlib import Path

import numpy as np

from cloudaae_ros.resources import config_path, data_path


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros synthesize',
                                description='Synthesise training segments to look at.')
    p.add_argument('--class', dest='class_name', required=True, help='class name, e.g. '
                   'mustard_bottle')
    p.add_argument('--count', type=int, default=8, help='segments (default 8)')
    p.add_argument('--output', required=True, help='.ply (points, coloured per segment) or '
                   '.png (preview grid)')
    p.add_argument('--classes', default=str(config_path('ycbv_classes.yaml')))
    p.add_argument('--poses', default=str(data_path('ycbv', 'train_poses.npz')))
    p.add_argument('--seed', type=int, default=0)
    return p


def synthesize_class(class_name, count, classes, poses, seed):
    """Synthesise ``count`` segments of one class; returns (table, SyntheticBatch)."""
    from cloudaae_ros.data.object_models import load_class_table, load_object_models, \
        stack_model_points
    from cloudaae_ros.data.pose_sources import FilePoseSource
    from cloudaae_ros.data.synthesis import Synthesizer
    if count < 1:
        raise ValueError(f'--count must be >= 1, got {count}')
    table = load_class_table(classes)
    class_id = table.id_of(class_name)
    rng = np.random.default_rng(seed)
    source = FilePoseSource.from_file(poses)
    ids, R, t = source.draw(count, rng, class_ids=np.full(count, class_id))
    synth = Synthesizer(stack_model_points(load_object_models(table)))
    return table, synth.synthesize(ids, R, t, rng)


def write_ply(path, batch):
    """Write every observed segment (camera frame, metres) with one colour per segment."""
    import open3d as o3d
    pts = batch.observed.reshape(-1, 3).astype(np.float64)
    colours = np.repeat(_palette(len(batch.observed)), batch.observed.shape[1], axis=0)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.colors = o3d.utility.Vector3dVector(colours)
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise ValueError(f'could not write {path}')


def write_png(path, batch, title):
    """Write a grid of 3D scatter plots: observed input (colour) over target P_vis (grey)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    b = len(batch.observed)
    cols = min(b, 4)
    rows = (b + cols - 1) // cols
    fig = plt.figure(figsize=(3.2 * cols, 3.2 * rows))
    for i in range(b):
        ax = fig.add_subplot(rows, cols, i + 1, projection='3d')
        tgt = batch.target[i] + batch.mean[i]
        obs = batch.observed[i]
        ax.scatter(tgt[:, 0], tgt[:, 2], -tgt[:, 1], s=1, c='0.75')
        ax.scatter(obs[:, 0], obs[:, 2], -obs[:, 1], s=2, c='tab:blue')
        ax.set_title(f'#{i} visible {batch.visible_count[i]}', fontsize=8)
        ax.set_axis_off()
    fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _palette(n):
    import matplotlib
    cmap = matplotlib.colormaps['tab10']
    return np.array([cmap(i % 10)[:3] for i in range(n)])


def main(argv=None):
    """Synthesise and write the output file."""
    args = build_parser().parse_args(argv)
    out = Path(args.output)
    if out.suffix.lower() not in ('.ply', '.png'):
        raise ValueError(f'--output must end in .ply or .png, got {out.name!r}')
    table, batch = synthesize_class(args.class_name, args.count, args.classes, args.poses,
                                    args.seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == '.ply':
        write_ply(out, batch)
    else:
        write_png(out, batch, f'{args.class_name}: input (blue) and target P_vis (grey)')
    print(f'wrote {args.count} segments of {args.class_name} to {out} '
          f'(visible points per segment: {batch.visible_count.tolist()})')
    return 0
