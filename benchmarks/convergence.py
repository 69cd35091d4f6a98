# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: how fast training recipes learn pose, at an equal sample budget.

Each recipe (a training YAML) trains from the same seed for ``--samples`` samples and is
scored, network only (no ICP), on one fixed seeded validation set of synthetic segments of
all classes (``--per-class`` each) every ``--eval-every`` samples, and at the end also on a
rendered BOP test set (``--dataset``). Numbers: median symmetry-aware rotation error
(degrees; also over the classes without any symmetry), median translation error (mm, to the
matched symmetry twin's translation), AUC of ADD-S on the validation segments and, on the
test set, AUC ADD-S and ADD(-S) < 10 %.
Writes ``convergence.md`` (the table), ``convergence.png`` (learning curves) and
``convergence.json`` into ``--output``; the last lines are one ``key=value`` line per recipe.
"""

import dataclasses
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
import torch

from benchmarks.common import machine, parser
from cloudaae_ros.data.object_models import load_object_models, stack_model_points
from cloudaae_ros.data.synthesis import Synthesizer
from cloudaae_ros.evaluation.metrics import adds_batch, auc
from cloudaae_ros.model.losses import (symmetric_translation_target, symmetry_match,
                                       SymmetryTensors)
from cloudaae_ros.model.network import CloudAAE, NetworkConfig
from cloudaae_ros.resources import config_path
from cloudaae_ros.training.config import build_pose_source, load_train_spec
from cloudaae_ros.training.trainer import Trainer

_DEFAULT = config_path('train_ycbv.yaml')


def validation_set(spec, per_class, seed):
    """Synthesise the fixed validation segments: ``per_class`` of every class.

    Returns:
        SyntheticBatch of C * per_class segments (poses from the recipe's pose file).

    """
    models = load_object_models(spec.classes)
    synth = Synthesizer(stack_model_points(models), spec.synthesis)
    rng = np.random.default_rng(seed)
    ids = np.repeat(np.arange(len(spec.classes)), per_class)
    source = build_pose_source({**spec.pose_source, 'type': 'file'}, len(spec.classes))
    class_ids, R, t = source.draw(len(ids), rng, class_ids=ids)
    return synth.synthesize(class_ids, R, t, rng)


def score_segments(net, batch, table, model_points, chunk=64):
    """Network-only errors on validation segments.

    Args:
        net: CloudAAE (put in eval mode here).
        batch: SyntheticBatch.
        table: ClassTable (symmetries and the classes' names).
        model_points: (C, M, 3) float32, metres, for ADD-S.
        chunk: segments per forward pass.

    Returns:
        dict: rot_med_deg, rot_med_nosym_deg (classes with no symmetry listed),
        trans_med_mm (to the translation of the symmetry twin the rotation matched),
        auc_adds (0..100, 0.1 m), per-class rotation medians.

    """
    net.eval()
    rs, ts = [], []
    with torch.no_grad():
        for i in range(0, len(batch.inputs), chunk):
            R, t = net.predict_pose_matrix(torch.from_numpy(batch.inputs[i:i + chunk]))
            rs.append(R.numpy())
            ts.append(t.double().numpy())
    R_est = np.concatenate(rs)  # (V, 3, 3)
    t_est = np.concatenate(ts) + batch.mean  # (V, 3) metres, camera frame
    sym = SymmetryTensors.from_table(table, dtype=torch.float64)
    R_gt, ids = torch.from_numpy(batch.R.astype(np.float64)), torch.from_numpy(batch.class_ids)
    angle, index = symmetry_match(torch.from_numpy(R_est), R_gt, ids, sym)
    rot = np.degrees(angle.numpy())  # (V,)
    t_twin = symmetric_translation_target(R_gt, torch.from_numpy(batch.t.astype(np.float64)),
                                          ids, index, sym).numpy()  # (V, 3) metres
    trans = np.linalg.norm(t_est - t_twin, axis=1) * 1000.0  # (V,) mm, to the matched twin
    adds = np.concatenate([adds_batch(R_est[m], t_est[m], batch.R[m], batch.t[m],
                                      model_points[c]) for c in range(len(table))
                           for m in [batch.class_ids == c] if m.any()])
    plain = np.array([not (c.symmetries_continuous or c.symmetries_discrete)
                      for c in table.classes])
    return {'rot_med_deg': float(np.median(rot)),
            'rot_med_nosym_deg': float(np.median(rot[plain[batch.class_ids]])),
            'trans_med_mm': float(np.median(trans)), 'auc_adds': auc(adds, 0.1),
            'per_class_rot_deg': {c.name: float(np.median(rot[batch.class_ids == c.class_id]))
                                  for c in table.classes}}


def score_dataset(run_dir, dataset_root):
    """Network-only AUC ADD-S and ADD(-S) accuracy of a checkpoint on a BOP test set."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    with Estimator(EstimatorConfig(checkpoint=str(run_dir), device='cpu', threads=1,
                                   refinement='none')) as estimator:
        result = evaluate_dataset(BopDataset(dataset_root, 'test'), estimator)
    pooled = result.table()['all']
    return {'test_auc_adds': pooled['auc_adds'], 'test_accuracy': pooled['accuracy'],
            'test_instances': pooled['instances']}


def train_variant(path, args, val, out_dir):
    """Train one recipe for ``args.samples`` samples; return its curve and final scores."""
    spec = load_train_spec(path, {'seed': args.seed, 'device': 'cpu', 'workers': 1})
    steps = math.ceil(args.samples / spec.train.batch_size)
    train = dataclasses.replace(spec.train, max_steps=steps, early_stopping=False,
                                checkpoint_every=steps + 1, keep_last=1, log_every=10 ** 9)
    spec = dataclasses.replace(spec, train=train)
    run_dir = out_dir / Path(path).stem
    if run_dir.exists():
        raise FileExistsError(f'{run_dir} exists; pick another --output')
    trainer = Trainer(spec, run_dir, log=lambda *_: None)
    points = stack_model_points(load_object_models(spec.classes), 512)
    curve, spent = [], {'eval': 0.0}
    every = max(1, args.eval_every // spec.train.batch_size)

    def on_step(tr, terms, rate):
        if tr.step % every == 0 or tr.step == steps:
            t0 = time.perf_counter()
            scores = score_segments(tr.net, val, spec.classes, points)
            curve.append({'samples': tr.samples, 'loss': terms, **scores})
            spent['eval'] += time.perf_counter() - t0
            print(f'{run_dir.name}: {tr.samples} samples, rot {scores["rot_med_deg"]:.1f} '
                  f'deg (no-sym {scores["rot_med_nosym_deg"]:.1f}), trans '
                  f'{scores["trans_med_mm"]:.1f} mm, AUC ADD-S {scores["auc_adds"]:.1f}',
                  flush=True)
    t0 = time.perf_counter()
    summary = trainer.run(progress=False, on_step=on_step)
    wall = time.perf_counter() - t0 - spent['eval']
    final = {**curve[-1], 'train_seconds': wall, 'samples_per_s': summary['samples'] / wall}
    if args.dataset:
        final.update(score_dataset(run_dir, args.dataset))
    return {'name': run_dir.name, 'config': str(path), 'curve': curve, 'final': final}


def score_checkpoint(path, args, val):
    """Score an existing checkpoint (e.g. the bundled model) like a trained recipe."""
    from cloudaae_ros.model import checkpoint as ckpt
    directory = ckpt.resolve_checkpoint(path)
    meta = ckpt.read_config(directory)
    net = CloudAAE(NetworkConfig.from_dict(meta['network']))
    ckpt.apply_weights(net, ckpt.load_weights(directory), directory)
    # The current class table: every model is scored with the same symmetries.
    table = load_train_spec(args.configs[0] if args.configs else _DEFAULT).classes
    points = stack_model_points(load_object_models(table), 512)
    final = {'samples': int(meta.get('samples', 0)), **score_segments(net, val, table, points)}
    if args.dataset:
        final.update(score_dataset(directory, args.dataset))
    return {'name': f'checkpoint:{Path(path).name}', 'config': str(directory),
            'curve': [final], 'final': final}


def write_outputs(results, out_dir, args):
    """Write the markdown table, the learning-curve PNG and the JSON."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    cols = ('samples', 'rot_med_deg', 'rot_med_nosym_deg', 'trans_med_mm', 'auc_adds',
            'test_auc_adds', 'test_accuracy', 'samples_per_s')
    lines = [f'{args.samples} samples per trained recipe, seed {args.seed}, validation '
             f'{args.per_class} segments x {len(results[0]["final"]["per_class_rot_deg"])} '
             f'classes (seed {args.val_seed}); test set {args.dataset or "none"}',
             '', '| recipe | ' + ' | '.join(cols) + ' |', '|---' * (len(cols) + 1) + '|']
    for r in results:
        f = r['final']
        lines.append(f'| {r["name"]} | ' + ' | '.join(
            f'{f[c]:.1f}' if isinstance(f.get(c), float) else str(f.get(c, '-'))
            for c in cols) + ' |')
    (out_dir / 'convergence.md').write_text('\n'.join(lines) + '\n')
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for r in results:
        x = [p['samples'] for p in r['curve']]
        for ax, key in zip(axes, ('rot_med_deg', 'rot_med_nosym_deg', 'trans_med_mm')):
            ax.plot(x, [p[key] for p in r['curve']], marker='.', label=r['name'])
            ax.set_title(key)
            ax.set_xlabel('samples')
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(out_dir / 'convergence.png', dpi=100)
    (out_dir / 'convergence.json').write_text(json.dumps(results, indent=1))
    return '\n'.join(lines)


def main(argv=None):
    """Train and score every recipe; print the table and one key=value line each."""
    p = parser(__doc__)
    p.add_argument('--configs', nargs='*', default=[], help='training YAML files')
    p.add_argument('--samples', type=int, default=0, help='samples per recipe')
    p.add_argument('--checkpoints', nargs='*', default=[],
                   help='also score these trained checkpoints (no training), e.g. the '
                   'bundled models/ycbv_default')
    p.add_argument('--eval-every', type=int, default=2000, help='samples between scores')
    p.add_argument('--per-class', type=int, default=12, help='validation segments per class')
    p.add_argument('--seed', type=int, default=0, help='training seed of every recipe')
    p.add_argument('--val-seed', type=int, default=12345, help='validation set seed')
    p.add_argument('--dataset', default='', help='rendered BOP test set root (optional)')
    p.add_argument('--output', default='/tmp/cloudaae_convergence', help='output folder')
    p.add_argument('--threads', type=int, default=0, help='torch threads (0: default)')
    args = p.parse_args(argv)
    if not args.configs and not args.checkpoints:
        raise ValueError('give --configs to train and/or --checkpoints to score')
    if (args.configs and args.samples < 1) or args.per_class < 1:
        raise ValueError('--samples (with --configs) and --per-class must be >= 1')
    if args.threads:
        torch.set_num_threads(args.threads)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    val = validation_set(load_train_spec(args.configs[0] if args.configs else _DEFAULT),
                         args.per_class, args.val_seed)
    print(f'machine: {machine()}', flush=True)
    results = [score_checkpoint(path, args, val) for path in args.checkpoints]
    for path in args.configs:
        results.append(train_variant(path, args, val, out_dir))
        write_outputs(results, out_dir, args)
    print(write_outputs(results, out_dir, args))
    for r in results:
        f = r['final']
        keys = ('samples', 'rot_med_deg', 'rot_med_nosym_deg', 'trans_med_mm', 'auc_adds',
                'test_auc_adds', 'test_accuracy', 'samples_per_s', 'train_seconds')
        print(f'variant={r["name"]} ' + ' '.join(
            f'{k}={f[k]:.4g}' if isinstance(f[k], float) else f'{k}={f[k]}'
            for k in keys if k in f))
    return 0


if __name__ == '__main__':
    sys.exit(main())
