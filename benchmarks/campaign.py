# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Score training-campaign checkpoints: the rows of the model card's learning curve.

Each checkpoint (a run directory or checkpoint folder; the bundled model by default) is
scored, on the CPU:

- on the real YCB-V frames (``--real``, default ``../shared/data/ycbv_real_video``, else the
  10 bundled ones in ``data/real_video``; ground-truth masks), network only and with the
  paper's ICP (``--refine none`` and ``icp`` of ``evaluate``): AUC ADD-S and ADD(-S) < 10 %;
- on a rendered BOP test set (``--rendered``, e.g. the model card's seed-2026 set), the same;
- with the estimator's segments (``--erode-px``: each mask's outer ring of that many pixels
  left out; by default as the estimator does for ``none`` and ``icp``, 1 px; the model
  card's rows up to and including step 86,002 were scored with whole masks, 0);
- on the fixed validation segments of ``benchmarks/convergence.py`` (``--per-class`` per
  class, seed 12345): the median symmetry-aware rotation error over the classes without a
  symmetry, network only.

Prints a markdown table and one ``key=value`` line per checkpoint.
"""

import dataclasses
from pathlib import Path
import sys
import time

from benchmarks.common import machine, parser, result_line
from benchmarks.convergence import score_segments, validation_set
from cloudaae_ros.data.object_models import load_object_models, stack_model_points
from cloudaae_ros.geometry.backprojection import SegmentConfig
from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.resources import config_path, share_directory
from cloudaae_ros.training.config import load_train_spec

SHARED_REAL = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'ycbv_real_video'


def real_frames(path=None):
    """The real frames scored: ``path``, else the shared YCB-V ones, else the bundled 10."""
    if path:
        return Path(path)
    return SHARED_REAL if SHARED_REAL.is_dir() else share_directory() / 'data' / 'real_video'


def add_set_arguments(p):
    """Add ``--real``, ``--rendered`` (the sets scored) and ``--erode-px`` (the segments')."""
    p.add_argument('--real', default=None, help='real BOP frames (default: see above)')
    p.add_argument('--rendered', default=None, help='rendered BOP test set (optional)')
    p.add_argument('--erode-px', type=int, default=SegmentConfig.erode_px,
                   help="each mask's outer ring of this many pixels is left out of its "
                   'segment (0: whole masks, as before 2026-12-22; default -1: by '
                   'refinement, 1 with none and icp, 0 with hypotheses)')
    p.add_argument('--min-component', type=float, default=SegmentConfig.min_component,
                   help="a cleaned segment's connected components smaller than this fraction "
                   'of its largest are dropped (0: none, as before 2026-12-22; default -1: by '
                   'refinement, 0.1 with none and icp, 0 with hypotheses)')


def scored_sets(args):
    """Name -> BOP dataset root of ``--real`` (see :func:`real_frames`) and ``--rendered``."""
    sets = {'real': real_frames(args.real)}
    if args.rendered:
        sets['rendered'] = Path(args.rendered)
    return sets


def dataset_scores(estimator, dataset):
    """(AUC ADD-S, ADD(-S) < 10 %, seconds per image) of ``estimator`` on a BOP test split."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    result = evaluate_dataset(BopDataset(dataset, 'test'), estimator)
    pooled = result.table()['all']
    return pooled['auc_adds'], pooled['accuracy'], result.seconds / max(result.frames, 1)


def segment_config(args):
    """The SegmentConfig of ``--erode-px`` and ``--min-component``."""
    return SegmentConfig(erode_px=args.erode_px, min_component=args.min_component)


def score(path, sets, val, table, points, segment=SegmentConfig()):
    """Every number of one checkpoint's row, from one estimator (weights loaded once)."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    directory = ckpt.resolve_checkpoint(path)
    config = EstimatorConfig(checkpoint=str(directory), device='cpu', refinement='none',
                             segment=segment)
    with Estimator(config) as estimator:
        row = {'checkpoint': str(path), 'samples': int(estimator.meta['samples'])}
        for refine in ('none', 'icp'):
            estimator = estimator.reconfigure(dataclasses.replace(config, refinement=refine))
            for name, dataset in sets.items():
                auc, acc, _seconds = dataset_scores(estimator, dataset)
                row[f'{name}_{refine}_auc'], row[f'{name}_{refine}_acc'] = auc, acc
        # the median rotation error of the no-symmetry classes on the validation segments
        row['val_rot_nosym_deg'] = score_segments(estimator.net, val, table,
                                                  points)['rot_med_nosym_deg']
    return row


def main(argv=None):
    """Score the checkpoints and print the table."""
    p = parser(__doc__)
    p.add_argument('--checkpoints', nargs='+',
                   default=[str(share_directory() / 'models' / 'ycbv_default')])
    add_set_arguments(p)
    p.add_argument('--per-class', type=int, default=8)
    args = p.parse_args(argv)
    sets = scored_sets(args)
    spec = load_train_spec(str(config_path('train_ycbv.yaml')))
    val = validation_set(spec, args.per_class, 12345)
    points = stack_model_points(load_object_models(spec.classes), 512)
    names = [f'{n} {r}' for n in sets for r in ('none', 'icp')]
    print('| checkpoint | samples | ' + ' | '.join(f'{n} AUC / ADD(-S)' for n in names)
          + ' | val. no-sym. rot., deg |')
    print('|---' * (len(names) + 3) + '|')
    rows = []
    for path in args.checkpoints:
        t0 = time.perf_counter()
        row = score(path, sets, val, spec.classes, points, segment_config(args))
        rows.append(row)
        cells = [f"{row[f'{n}_{r}_auc']:.1f} / {row[f'{n}_{r}_acc']:.1f} %"
                 for n in sets for r in ('none', 'icp')]
        print(f"| {path} | {row['samples']:,} | " + ' | '.join(cells)
              + f" | {row['val_rot_nosym_deg']:.1f} |  ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    print(f'machine: {machine()}; real frames: {sets["real"]}; erode_px {args.erode_px}, '
          f'min_component {args.min_component:g}')
    for row in rows:
        print(result_line(**{k: v for k, v in row.items()}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
