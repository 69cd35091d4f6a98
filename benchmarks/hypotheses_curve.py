# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Accuracy of the default pipeline (``hypotheses``) against ``num_hypotheses``.

For each value of ``--values`` (the size of the fixed near-uniform rotation set the search
adds to the network's estimate and its symmetry twins; the node's default is 64), the
bundled model (or ``--checkpoint``) is scored frame by frame on the real YCB-V frames
(``--real``, default ``../shared/data/ycbv_real_video``, else the 10 bundled ones in
``data/real_video``; ground-truth masks) and on a rendered BOP test set (``--rendered``,
e.g. the model card's seed-2026 set): AUC ADD-S, ADD(-S) < 10 % and the seconds per image.
``--no-network`` runs the same curve with every object posed from its mesh alone (the
search without the network's start), so the two curves show what the network saves.

Prints a markdown table, then one ``key=value`` line per row; the seconds are measured in
this process, so only their ratios to the default row's mean anything.
"""

import dataclasses
import sys

from benchmarks.campaign import add_set_arguments, dataset_scores, scored_sets, \
    segment_config
from benchmarks.common import machine, parser, result_line


def score_curve(estimator, sets, values):
    """Rows ``{'num_hypotheses', '<set>_auc', '<set>_acc', '<set>_s'}``, one per value."""
    rows = []
    for n in values:
        config = estimator.config
        estimator = estimator.reconfigure(dataclasses.replace(
            config, hypotheses=dataclasses.replace(config.hypotheses, num_hypotheses=n)))
        row = {'num_hypotheses': n}
        for name, dataset in sets.items():
            row[f'{name}_auc'], row[f'{name}_acc'], row[f'{name}_s'] = dataset_scores(
                estimator, dataset)
        rows.append(row)
    return rows


def main(argv=None):
    """Score the curve and print the table."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    p = parser(__doc__)
    p.add_argument('--checkpoint', default='', help='checkpoint (default: the bundled model)')
    p.add_argument('--values', type=int, nargs='+', default=[64, 32, 16, 8, 0])
    add_set_arguments(p)
    p.add_argument('--no-network', action='store_true', help='mesh-only search (no network)')
    args = p.parse_args(argv)
    if any(v < 0 for v in args.values):
        raise ValueError(f'--values must be >= 0, got {args.values}')
    sets = scored_sets(args)
    with Estimator(EstimatorConfig(checkpoint=args.checkpoint, device=args.device,
                                   segment=segment_config(args))) as est:
        if args.no_network:
            est = est.reconfigure(dataclasses.replace(est.config, network_off=tuple(
                est.class_table.names[:est.network_classes])))
        rows = score_curve(est, sets, args.values)
        samples = est.meta.get('samples')
    print(f'{"mesh only" if args.no_network else "network"}, samples {samples}')
    print('| num_hypotheses | ' + ' | '.join(f'{n} AUC ADD-S / ADD(-S) | {n} s/image'
                                             for n in sets) + ' |')
    print('|---' * (2 * len(sets) + 1) + '|')
    for row in rows:
        cells = [f"{row[f'{n}_auc']:.1f} / {row[f'{n}_acc']:.1f} % | {row[f'{n}_s']:.3f}"
                 for n in sets]
        print(f"| {row['num_hypotheses']} | " + ' | '.join(cells) + ' |')
    print(f'machine: {machine(args.device)}; real frames: {sets["real"]}')
    for row in rows:
        print(result_line(network=not args.no_network, **row))
    return 0


if __name__ == '__main__':
    sys.exit(main())
