# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Where the AUC of ADD-S goes: the points each object loses, to misses and to near hits.

The exact AUC of ADD-S over 0..0.1 m is 100 minus the sum over instances of
``100 * min(e, 0.1 m) / (0.1 m * N)``, so the gap to 100 splits exactly into the instances'
losses (``evaluation.metrics.auc_losses``). For each refinement of ``--refine`` (default the
network alone and the paper's ICP) on the real YCB-V frames (``--real``, default
``../shared/data/ycbv_real_video``, else the 10 bundled ones in ``data/real_video``;
ground-truth masks) and on ``--rendered`` if given, prints per object:

- the instances and the misses (ADD-S >= 10 % of the diameter, or no estimate; ADD-S for
  every object, as the AUC, so an asymmetric object turned onto a look-alike pose can count
  as a near hit here and still fail ADD(-S));
- how many misses are turned over: symmetry-aware rotation error above 90 degrees (to the
  nearest symmetry twin of the ground truth, as the class table lists them), the errors a
  refinement with a 1 cm correspondence radius cannot undo;
- the AUC points lost to the misses and to the rest (near hits);
- the misses' median rotation error (degrees) and translation error (mm, to that twin).
"""

from collections import defaultdict
import dataclasses
import sys

import numpy as np

from benchmarks.campaign import add_set_arguments, scored_sets, segment_config
from benchmarks.common import machine, parser, result_line
from cloudaae_ros.evaluation.metrics import auc_losses
from cloudaae_ros.geometry.rotations import geodesic_angle

#: rotation error (degrees, to the nearest twin) above which a miss counts as turned over
TURNED_DEG = 90.0


def record_errors(record, twins):
    """(rotation error deg, translation error mm) of one record, to the nearest twin.

    Args:
        record: EvalRecord with an estimate.
        twins: SymmetryTwins of its class.

    Returns:
        (float degrees, float mm).

    """
    R_twin, t_twin = twins.nearest(record.R_gt, record.t_gt, record.R_est)
    angle = float(np.degrees(geodesic_angle(record.R_est, R_twin)))
    return angle, float(np.linalg.norm(record.t_est - t_twin) * 1000.0)


def object_budget(records, diameter, twins, total):
    """One object's row: misses, turned-over misses, AUC points lost, misses' errors.

    Args:
        records: list of EvalRecord of one object.
        diameter: float, metres.
        twins: SymmetryTwins of the object's class.
        total: int, instances of the whole set (the AUC's N).

    Returns:
        dict with instances, misses, turned, lost_misses, lost_hits, rot_deg, trans_mm.

    """
    lost = auc_losses([r.adds for r in records]) * len(records) / total  # (K,) AUC points
    miss = np.array([r.adds >= 0.1 * diameter for r in records])  # (K,)
    errors = [record_errors(r, twins) for r, m in zip(records, miss) if m and r.estimated]
    rot = np.array([e[0] for e in errors])
    trans = np.array([e[1] for e in errors])
    return {'instances': len(records), 'misses': int(miss.sum()),
            'turned': int((rot > TURNED_DEG).sum()),
            'lost_misses': float(lost[miss].sum()), 'lost_hits': float(lost[~miss].sum()),
            'rot_deg': float(np.median(rot)) if rot.size else float('nan'),
            'trans_mm': float(np.median(trans)) if trans.size else float('nan')}


def budget(estimator, dataset):
    """Rows per object name (and 'all') of ``estimator`` on a BOP test split."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    result = evaluate_dataset(BopDataset(dataset, 'test'), estimator)
    by_object = defaultdict(list)
    for record in result.records:
        by_object[record.obj_id].append(record)
    total = len(result.records)
    rows = {result.names[o]: object_budget(recs, result.diameters[o],
                                           estimator.twins(recs[0].class_id), total)
            for o, recs in sorted(by_object.items())}
    rows['all'] = {k: sum(r[k] for r in rows.values()) for k in
                   ('instances', 'misses', 'turned', 'lost_misses', 'lost_hits')}
    rows['all']['auc_adds'] = 100.0 - rows['all']['lost_misses'] - rows['all']['lost_hits']
    return rows


def print_rows(title, rows):
    """Print one markdown table of :func:`budget` rows."""
    print(f'\n{title}: AUC ADD-S {rows["all"]["auc_adds"]:.1f}')
    print('| object | instances | misses | turned over | AUC lost to misses | '
          'AUC lost to hits | misses: rot. deg | misses: trans. mm |')
    print('|---' * 8 + '|')
    for name, r in rows.items():
        errs = ('', '') if name == 'all' else (f'{r["rot_deg"]:.0f}', f'{r["trans_mm"]:.0f}')
        print(f'| {name} | {r["instances"]} | {r["misses"]} | {r["turned"]} | '
              f'{r["lost_misses"]:.2f} | {r["lost_hits"]:.2f} | {errs[0]} | {errs[1]} |')


def main(argv=None):
    """Score each refinement on each set and print the tables."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    p = parser(__doc__)
    p.add_argument('--checkpoint', default='', help='checkpoint (default: the bundled model)')
    p.add_argument('--refine', nargs='+', default=['none', 'icp'],
                   help='refinements scored (none, icp, hypotheses)')
    add_set_arguments(p)
    args = p.parse_args(argv)
    sets = scored_sets(args)
    config = EstimatorConfig(checkpoint=args.checkpoint, device=args.device,
                             refinement=args.refine[0],
                             segment=segment_config(args))
    with Estimator(config) as estimator:
        print(f'samples {estimator.meta.get("samples")}; machine: {machine(args.device)}')
        for refine in args.refine:
            estimator = estimator.reconfigure(dataclasses.replace(config, refinement=refine))
            for name, dataset in sets.items():
                rows = budget(estimator, dataset)
                print_rows(f'{name} ({dataset}), refine {refine}', rows)
                a = rows['all']
                print(result_line(set=name, refine=refine, auc_adds=a['auc_adds'],
                                  misses=a['misses'], turned=a['turned'],
                                  lost_misses=a['lost_misses'], lost_hits=a['lost_hits']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
