#!/usr/bin/env python3
# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Render a BOP-layout YCB-Video-like depth test set by ray casting the bundled meshes.

Example: ``render_ycbv_bop.py --output data/demo_scenes --scenes 2 --frames-per-scene 3``.
With ``--sequence`` each scene's frames (``im_id`` order) are consecutive frames of one smooth
hand-held camera path around the static table (``--speed``, ``--angular-speed``, ``--rate``).
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys

try:
    from cloudaae_ros.data.bop_rendering import render_bop_dataset
    from cloudaae_ros.data.camera_trajectories import TrajectoryConfig
    from cloudaae_ros.data.scene_rendering import RenderConfig
except ImportError:  # run from the source tree without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from cloudaae_ros.data.bop_rendering import render_bop_dataset
    from cloudaae_ros.data.camera_trajectories import TrajectoryConfig
    from cloudaae_ros.data.scene_rendering import RenderConfig


def parse_args(argv=None):
    """Parse the command line.

    Args:
        argv: argument list (default: ``sys.argv[1:]``).

    Returns:
        argparse.Namespace.

    """
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--output', required=True, help='dataset root folder')
    p.add_argument('--scenes', type=int, default=2, help='number of scenes')
    p.add_argument('--frames-per-scene', type=int, default=3, help='camera views per scene')
    p.add_argument('--seed', type=int, default=0, help='seed of the one random generator')
    p.add_argument('--split', default='test', help='split folder name')
    p.add_argument('--objects', type=int, nargs=2, default=(3, 6), metavar=('MIN', 'MAX'),
                   help='objects per scene, inclusive range')
    p.add_argument('--class-ids', type=int, nargs='+', default=(),
                   help='draw the objects from these class ids (0..20; default: all)')
    p.add_argument('--intrinsics', type=float, nargs=4, metavar=('FX', 'FY', 'CX', 'CY'),
                   help='override the YCB-V camera intrinsics, px')
    p.add_argument('--size', type=int, nargs=2, metavar=('W', 'H'), help='image size, px')
    p.add_argument('--scale', type=float, default=1.0,
                   help='scale image size and intrinsics (e.g. 0.25 for a quick preview)')
    p.add_argument('--min-visib-fract', type=float, default=0.1,
                   help='instances less visible than this are not written')
    p.add_argument('--all-models', action='store_true', help='write all 21 models')
    p.add_argument('--sequence', action='store_true',
                   help='frames of a scene are consecutive frames of a camera path')
    p.add_argument('--speed', type=float, default=0.5,
                   help='--sequence: maximum camera speed, m/s')
    p.add_argument('--angular-speed', type=float, default=30.0,
                   help='--sequence: maximum camera rotation speed, deg/s')
    p.add_argument('--rate', type=float, default=30.0, help='--sequence: frame rate, Hz')
    return p.parse_args(argv)


def main(argv=None):
    """Render the dataset and print its counts; return the process exit status."""
    args = parse_args(argv)
    try:
        config = RenderConfig(objects_per_scene=tuple(args.objects), seed=args.seed,
                              min_visib_fract=args.min_visib_fract,
                              class_ids=tuple(args.class_ids))
        if args.size:
            config = replace(config, width=args.size[0], height=args.size[1])
        if args.intrinsics:
            fx, fy, cx, cy = args.intrinsics
            config = replace(config, K=(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0))
        config = config.scaled(args.scale) if args.scale != 1.0 else config
        motion = TrajectoryConfig(speed=args.speed, angular_speed_deg=args.angular_speed,
                                  rate_hz=args.rate) if args.sequence else None
        summary = render_bop_dataset(args.output, args.scenes, args.frames_per_scene, config,
                                     split=args.split, all_models=args.all_models,
                                     motion=motion)
    except (ValueError, RuntimeError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {summary["scenes"]} scenes, {summary["frames"]} frames, '
          f'{summary["instances"]} instances ({summary["skipped_instances"]} below '
          f'min visib_fract skipped), objects {summary["obj_ids"]} to {args.output} in '
          f'{summary["seconds"]:.1f} s ({summary["seconds_per_frame"]:.2f} s/frame)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
