# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros bag``: write a BOP set as a ROS 2 recording (rosbag2).

``bag --from-bop DIR --output BAG`` writes the frames of ``DIR/<split>`` as the scene player
publishes them (``/depth``, ``/camera_info``, ``/mask``, ``/color`` where the set has
``rgb/`` images, and the ground truth), one frame every ``1 / --rate`` seconds, to the
rosbag2 folder BAG (MCAP by default; ``ros2 bag play BAG`` or the scene player's ``bag``
parameter plays it). ``bag --info BAG`` lists a recording's topics. See
:mod:`cloudaae_ros.data.bop_bags`.
"""

import argparse
import sys

from cloudaae_ros.data import bop_bags


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros bag',
                                description='Write a BOP dataset split as a ROS 2 recording '
                                '(rosbag2, MCAP), or list the topics of one.')
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument('--from-bop', metavar='DIR', help='BOP dataset root (models/, <split>/)')
    what.add_argument('--info', metavar='BAG', help='list the topics of a recording and exit')
    p.add_argument('--output', metavar='BAG', help='the recording to write: a new folder '
                   '(rosbag2 layout: metadata.yaml and the storage file)')
    p.add_argument('--split', default='test', help='split folder (default: test)')
    p.add_argument('--rate', type=float, default=2.0, metavar='HZ', help='frames per second '
                   '(stamps start + k / rate; default: 2, as the scene player)')
    p.add_argument('--start', type=float, default=1.0, metavar='S', help='stamp of the first '
                   "frame, seconds (default: 1; 0 is tf2's 'latest')")
    p.add_argument('--depth-encoding', default='16UC1', choices=bop_bags.DEPTH_ENCODINGS,
                   help="'16UC1' millimetres (default) or '32FC1' metres")
    p.add_argument('--frame-id', default='camera_color_optical_frame',
                   help='frame_id of every header (default: camera_color_optical_frame)')
    p.add_argument('--max-frames', type=int, default=None, metavar='N', help='the first N '
                   'frames only')
    p.add_argument('--no-color', action='store_true', help='leave out /color')
    p.add_argument('--no-ground-truth', action='store_true', help='leave out '
                   '/ground_truth/poses and /ground_truth/labels')
    p.add_argument('--storage', default='mcap', choices=bop_bags.STORAGES,
                   help='storage format (default: mcap)')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    return p


def _progress(quiet):
    def report(done, total):
        if not quiet and (done == total or done % max(1, total // 10) == 0):
            print(f'wrote {done}/{total} frames', file=sys.stderr, flush=True)
    return report


def main(argv=None):
    """Write (or list) a recording; return 0 (errors raise ValueError / FileNotFoundError)."""
    args = build_parser().parse_args(argv)
    if args.info:
        for topic, (msgtype, count) in sorted(bop_bags.bag_topics(args.info).items()):
            print(f'{topic:24s} {msgtype:34s} {count:6d} messages')
        return 0
    if not args.output:
        raise ValueError('--from-bop needs --output (the recording folder to write)')
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f'--max-frames must be >= 1, got {args.max_frames}')
    try:
        summary = bop_bags.write_bop_bag(
            args.from_bop, args.output, args.split, args.rate, args.depth_encoding,
            args.frame_id, args.start, args.max_frames, not args.no_color,
            not args.no_ground_truth, args.storage, _progress(args.quiet))
    except FileExistsError as exc:
        raise ValueError(str(exc)) from exc
    topics = ', '.join(f'{t} ({n})' for t, n in summary.counts.items())
    print(f'{summary.frames} frames at {args.rate:g} Hz ({summary.duration:.2f} s): {topics}')
    print(f'wrote {summary.path}')
    return 0
