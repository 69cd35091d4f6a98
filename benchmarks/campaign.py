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
  symmetry, network only;
- with ``--seeds``, each AUC and ADD(-S) is the mean over those seeds of the estimator's
  resampling of the cleaned segments to 256 points (default: the estimator's own, seed 0,
  as every row of the model card up to 2026-12-22); on the 60 real frames that draw alone
  moves the AUC by 0.3 to 1.0, so a margin below that needs several.

Prints a markdown table and one ``key=value`` line per checkpoint.
"""

import dataclasses
from pathlib import Path
import sys
import time

import numpy as np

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


class SeededEstimator:
    """An Estimator whose frames are resampled from a given seed (else seed 0 each frame)."""

    def __init__(self, estimator, seed):
        """Wrap ``estimator``; ``seed`` (int) seeds each frame's resampling."""
        self._estimator, self._seed = estimator, int(seed)

    def __getattr__(self, name):
        """Everything but estimate_frame is the wrapped estimator's."""
        return getattr(self._estimator, name)

    def estimate_frame(self, *args, **kwargs):
        """Estimate a frame, resampled from this seed."""
        kwargs['rng'] = np.random.default_rng(self._seed)
        return self._estimator.estimate_frame(*args, **kwargs)


def dataset_scores(estimator, dataset, seeds=None, masks=None):
    """(AUC ADD-S, ADD(-S) < 10 %, seconds per image) of ``estimator`` on a BOP test split.

    With ``seeds`` (list of int) the AUC and ADD(-S) are means over those resampling seeds;
    ``masks`` is ``evaluate_dataset``'s (a MaskSchedule, or None: the ground-truth masks).
    """
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    runs = [estimator] if not seeds else [SeededEstimator(estimator, s) for s in seeds]
    aucs, accs, seconds = [], [], []
    for run in runs:
        result = evaluate_dataset(BopDataset(dataset, 'test'), run, masks=masks)
        pooled = result.table()['all']
        aucs.append(pooled['auc_adds'])
        accs.append(pooled['accuracy'])
        seconds.append(result.seconds / max(result.frames, 1))
    return float(np.mean(aucs)), float(np.mean(accs)), float(np.mean(seconds))


def segment_config(args):
    """The SegmentConfig of ``--erode-px`` and ``--min-component``."""
    return SegmentConfig(erode_px=args.erode_px, min_component=args.min_component)


def score(path, sets, val, table, points, segment=SegmentConfig(), seeds=None):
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
                auc, acc, _seconds = dataset_scores(estimator, dataset, seeds)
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
    p.add_argument('--seeds', type=int, nargs='+', default=None,
                   help='resampling seeds to average over (default: the estimator\'s own)')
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
        row = score(path, sets, val, spec.classes, points, segment_config(args), args.seeds)
        rows.append(row)
        cells = [f"{row[f'{n}_{r}_auc']:.1f} / {row[f'{n}_{r}_acc']:.1f} %"
                 for n in sets for r in ('none', 'icp')]
        print(f"| {path} | {row['samples']:,} | " + ' | '.join(cells)
              + f" | {row['val_rot_nosym_deg']:.1f} |  ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    print(f'machine: {machine()}; real frames: {sets["real"]}; erode_px {args.erode_px}, '
          f'min_component {args.min_component:g}; seeds {args.seeds or "estimator"}')
    for row in rows:
        print(result_line(**{k: v for k, v in row.items()}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
