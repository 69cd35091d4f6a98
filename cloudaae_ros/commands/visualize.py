# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros visualize``: one overlay PNG per frame of a results CSV.

Each PNG is the frame's depth as a colour map with every estimate's model points in its
class colour, 'name score' beside them, and the white outline of the ground truth (the
pose estimator node's ``overlay`` topic draws the same picture, without ground truth).
Frames are those the BOP19 CSV lists, in (scene_id, im_id) order; a CSV with a frame or
obj_id the dataset does not have is refused in one line.
"""

import argparse
import sys


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros visualize',
                                description='Draw the estimates of a BOP19 results CSV on '
                                'the depth images of its dataset, one PNG per frame.')
    p.add_argument('--dataset', required=True, help='BOP dataset root (models/, <split>/)')
    p.add_argument('--split', default='test', help='split folder (default: test)')
    p.add_argument('--results', required=True, help='BOP19 results CSV (e.g. from evaluate)')
    p.add_argument('--output', required=True, help='folder for the PNGs (created)')
    p.add_argument('--limit', type=int, default=None, help='draw only the first N frames')
    return p


def main(argv=None):
    """Write the PNGs; return 0 (errors raise ValueError / FileNotFoundError)."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.data.object_models import default_class_table
    from cloudaae_ros.evaluation.dataset_evaluation import read_bop_csv
    from cloudaae_ros.evaluation.overlay import estimates_by_frame, write_overlays
    args = build_parser().parse_args(argv)
    if args.limit is not None and args.limit < 1:
        raise ValueError(f'--limit must be >= 1, got {args.limit}')
    dataset = BopDataset(args.dataset, args.split)
    frames = estimates_by_frame(read_bop_csv(args.results))
    if not frames:
        raise ValueError(f'{args.results} holds no estimate')
    try:
        paths = write_overlays(dataset, frames, args.output, args.limit,
                               default_class_table().names)
    except ValueError as exc:
        raise ValueError(f'{args.results}: {exc}') from None
    print(f'wrote {len(paths)} overlays to {args.output}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
