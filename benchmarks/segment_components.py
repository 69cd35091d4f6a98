# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The segments' small components (``SegmentConfig.min_component``): how much to drop.

After outlier removal a segment's points are linked into connected components on a voxel
grid (``geometry.point_components``), and the components with fewer points than a fraction
of the largest one's are dropped. For each voxel edge of ``--voxels`` and each fraction of
``--fractions`` (0: none, 1: the largest component and any of its size) the bundled model (or
``--checkpoint``) is scored network only and with the paper's ICP, AUC ADD-S, on:

- the rendered test set (``--rendered``, required; the model card's seed-2026 set), with its
  masks and with the masks spoilt as a segmentation network's (``MaskNoise``, seed 0): the
  sets the fraction is chosen on;
- the real YCB-V frames (``--real``, as ``benchmarks.campaign``), the same two ways: reported,
  not chosen on.

Each cell is the mean (and spread) over ``--seeds``, the seeds of the estimator's resampling
of the cleaned segments to the network's 256 points: on the 60 real frames that draw alone
moves the AUC by 0.3 to 1.0, on the rendered set by up to 0.3.
"""

import dataclasses
from pathlib import Path
import sys
import time

import numpy as np

from benchmarks.campaign import dataset_scores, real_frames
from benchmarks.common import machine, parser, result_line
from cloudaae_ros.geometry.backprojection import SegmentConfig
from cloudaae_ros.resources import default_checkpoint


def set_auc(estimator, root, noisy, seed):
    """AUC ADD-S of the ``all`` row on a BOP test split (spoilt masks when ``noisy``)."""
    from cloudaae_ros.evaluation.mask_schedule import MaskNoise, MaskSchedule
    masks = MaskSchedule(noise=MaskNoise(), seed=0) if noisy else None
    return dataset_scores(estimator, root, [seed], masks)[0]


def fraction_scores(estimator, config, sets, seeds):
    """Cell name -> list of AUC ADD-S (one per seed) for one SegmentConfig."""
    cells = {}
    for refine in ('none', 'icp'):
        estimator = estimator.reconfigure(dataclasses.replace(config, refinement=refine))
        for name, root in sets.items():
            for noisy in (False, True):
                key = f"{name}{' noisy' if noisy else ''} {refine}"
                cells[key] = [set_auc(estimator, root, noisy, s) for s in seeds]
    return cells


def main(argv=None):
    """Score each fraction and print the table."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    p = parser(__doc__)
    p.add_argument('--rendered', required=True, help='rendered BOP test set')
    p.add_argument('--real', default=None, help='real BOP frames (default: see above)')
    p.add_argument('--checkpoint', default=str(default_checkpoint()))
    p.add_argument('--fractions', type=float, nargs='+', default=[0.0, 0.1, 0.25, 0.5, 1.0])
    p.add_argument('--voxels', type=float, nargs='+', default=[SegmentConfig.component_voxel],
                   help='voxel edges, metres')
    p.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    args = p.parse_args(argv)
    sets = {'rendered': Path(args.rendered), 'real': real_frames(args.real)}
    base = EstimatorConfig(checkpoint=args.checkpoint, device='cpu', refinement='none')
    rows = []
    with Estimator(base) as estimator:
        for voxel, fraction in [(v, f) for v in args.voxels for f in args.fractions]:
            if fraction == 0 and rows and any(r[1] == 0 for r in rows):
                continue  # no component is dropped: the voxel does not matter
            t0 = time.perf_counter()
            segment = SegmentConfig(component_voxel=voxel, min_component=fraction)
            cells = fraction_scores(estimator, dataclasses.replace(base, segment=segment),
                                    sets, args.seeds)
            if not rows:
                print('| voxel, m | min_component | ' + ' | '.join(cells) + ' |')
                print('|---' * (len(cells) + 2) + '|')
            rows.append((voxel, fraction, cells))
            print(f'| {voxel:g} | {fraction:g} | ' + ' | '.join(
                f'{np.mean(v):.2f} ± {np.std(v):.2f}' for v in cells.values())
                + f' |  ({time.perf_counter() - t0:.0f} s)', flush=True)
    print(f'machine: {machine()}; seeds {args.seeds}; real frames: {sets["real"]}; '
          f'checkpoint: {args.checkpoint}')
    for voxel, fraction, cells in rows:
        print(result_line(voxel=voxel, min_component=fraction, **{
            k.replace(' ', '_'): round(float(np.mean(v)), 3) for k, v in cells.items()}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
