# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: full training steps (synthesis + forward + backward + Adam), batch 128.

A recipe's network (``--config``, default the shipped one) on the 21 real YCB-V models
and poses. Synthesis runs in one worker process ahead of the optimiser, as the trainer
does. Baseline in the same process: the same steps with a straightforward gather-based
EdgeConv and a dense-matrix Chamfer. ``--compile`` also times the network under
``torch.compile`` (compile time reported apart). Last line:
``samples_per_s=... speedup_vs_naive=...`` (and ``compiled_speedup=...``).

``--end-to-end`` times the real command instead, ``python -m cloudaae_ros train`` with its
recipe, its synthesis workers and its threads, as a user runs it: on this tree with
``config/train_ycbv.yaml``, and on a git worktree of ``--baseline-rev`` (the code and recipe
as they were before the speed work) with that revision's recipe, as it is and with one
intra-op thread (``OMP_NUM_THREADS=1``), alternating. Each is run for a short and a long
number of steps and the rate is taken from the difference, so start-up (imports, worker
start, the first steps) cancels; medians over the rounds. Last line:
``end_to_end_samples_per_s=... baseline_samples_per_s=... ratio=... ratio_vs_1thread=...``.
"""

import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks.common import machine, parser, result_line
from reference_ops import edge_conv_naive
from cloudaae_ros.model import losses, network
from cloudaae_ros.model.fused_ops import compile_model
from cloudaae_ros.data.batch_stream import BatchStream
from cloudaae_ros.training.trainer import Trainer
from cloudaae_ros.training.config import load_train_spec
from cloudaae_ros.resources import config_path


def dense_chamfer(a, b, squared=False):
    """Straightforward Chamfer: full distance matrix under autograd."""
    d2 = ((a[:, :, None, :] - b[:, None, :, :]) ** 2).sum(-1)  # (B, N, M)
    ab, ba = d2.min(2).values, d2.min(1).values
    if not squared:
        ab, ba = (ab + 1e-12).sqrt(), (ba + 1e-12).sqrt()
    return ab.mean(1) + ba.mean(1)


def run_steps(trainer, stream, steps):
    """Time ``steps`` training steps fed by ``stream``; return samples per second."""
    t0 = time.perf_counter()
    for _ in range(steps):
        _, batch = next(stream)
        trainer.train_step(batch)
    return steps * trainer.spec.train.batch_size / (time.perf_counter() - t0)


BASELINE_REV = '528ffd4'  # main before the training-speed work (issue 19)


def baseline_tree(rev, root):
    """Check out ``rev`` of this repository as a detached worktree under ``root``."""
    repo = Path(__file__).resolve().parents[1]
    tree = Path(root) / f'baseline-{rev}'
    subprocess.run(['git', '-C', str(repo), 'worktree', 'add', '--detach', '--force',
                    str(tree), rev], check=True, capture_output=True)
    return tree


def _env(tree, threads=None):
    """Environment that makes ``python -m cloudaae_ros`` import ``tree``'s package."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'PYTHONSAFEPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(tree)
    if threads:
        env['OMP_NUM_THREADS'] = str(threads)
    return env


def check_import(tree, env):
    """Fail unless a child process with ``env`` imports the package of ``tree``."""
    done = subprocess.run([sys.executable, '-c', 'import cloudaae_ros; print(cloudaae_ros.'
                           '__file__)'], cwd=tree, env=env, capture_output=True, text=True)
    found = Path(done.stdout.strip()).resolve()
    if Path(tree).resolve() not in found.parents:
        raise RuntimeError(f'a run in {tree} would import {found or done.stderr}')


def time_command(tree, env, steps, output):
    """Wall seconds of ``train --max-steps steps`` with ``tree``'s package and recipe."""
    cmd = [sys.executable, '-m', 'cloudaae_ros', 'train', '--output', str(output),
           '--config', str(Path(tree) / 'config' / 'train_ycbv.yaml'), '--max-steps',
           str(steps), '--no-progress', '--checkpoint-every', '1000000']
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)} in {tree} failed:\n{done.stderr[-2000:]}')
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    if summary['steps'] != steps:
        raise RuntimeError(f'{tree}: ran {summary["steps"]} of {steps} steps')
    return seconds, summary['samples'] / steps


def end_to_end(rev, short, long, rounds):
    """Median samples/s of the real command per variant: new, baseline, baseline 1 thread.

    ``baseline_1thread`` is the baseline revision with ``OMP_NUM_THREADS=1`` (its
    optimiser on one thread beside its worker, the thread policy of the new default).
    Each variant first runs 2 untimed steps (Numba's cache, ``.pyc`` files); the rounds
    alternate the order.
    """
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix='cloudaae_e2e_') as root:
        old = baseline_tree(rev, root)
        variants = {'new': (repo, _env(repo)), 'baseline': (old, _env(old)),
                    'baseline_1thread': (old, _env(old, threads=1))}
        rates = {name: [] for name in variants}
        try:
            for name, (tree, env) in variants.items():
                check_import(tree, env)
                time_command(tree, env, 2, Path(root) / f'{name}-warm')
            for r in range(rounds):
                for name in (list(variants) if r % 2 == 0 else list(variants)[::-1]):
                    tree, env = variants[name]
                    t_short, batch = time_command(tree, env, short, Path(root) / f'{name}{r}s')
                    t_long, _ = time_command(tree, env, long, Path(root) / f'{name}{r}l')
                    if t_long <= t_short:
                        raise RuntimeError(f'{name}: {long} steps took no longer than {short}')
                    rates[name].append((long - short) * batch / (t_long - t_short))
                    print(f'round {r} {name}: {rates[name][-1]:.1f} samples/s '
                          f'({short} steps {t_short:.1f} s, {long} steps {t_long:.1f} s)',
                          flush=True)
        finally:
            subprocess.run(['git', '-C', str(repo), 'worktree', 'remove', '--force',
                            str(old)], capture_output=True)
    return {name: statistics.median(v) for name, v in rates.items()}


def report_end_to_end(args):
    """Run :func:`end_to_end` and print its result line."""
    rate = end_to_end(args.baseline_rev, args.steps[0], args.steps[1], args.rounds)
    print(f'machine: {machine()}')
    print(result_line(end_to_end_samples_per_s=rate['new'],
                      baseline_samples_per_s=rate['baseline'],
                      ratio=rate['new'] / rate['baseline'],
                      baseline_1thread_samples_per_s=rate['baseline_1thread'],
                      ratio_vs_1thread=rate['new'] / rate['baseline_1thread'],
                      baseline_rev=args.baseline_rev))


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--batch-size', type=int, default=128)
    p.add_argument('--config', default=str(config_path('train_ycbv.yaml')),
                   help='training recipe YAML')
    p.add_argument('--compile', action='store_true', help='also time torch.compile')
    p.add_argument('--end-to-end', action='store_true',
                   help='time the train command against --baseline-rev instead')
    p.add_argument('--baseline-rev', default=BASELINE_REV)
    p.add_argument('--steps', type=int, nargs=2, default=(15, 75), metavar=('SHORT', 'LONG'))
    p.add_argument('--rounds', type=int, default=2, help='alternating rounds (median kept)')
    args = p.parse_args(argv)
    if args.end_to_end:
        report_end_to_end(args)
        return 0
    spec = load_train_spec(args.config, {'device': args.device, 'batch_size': args.batch_size,
                                         'init_from': ''})
    trainer = Trainer(spec, '/tmp/cloudaae_bench_training', log=lambda *_: None)
    steps = max(2, args.repeats - 2)
    with BatchStream(trainer.synthesizer, trainer.pose_source, spec.train.batch_size, 0,
                     workers=1, prefetch=3) as stream:
        run_steps(trainer, stream, 1)  # warm-up
        fast = run_steps(trainer, stream, steps)
        fwd_edge, chamfer = network.EdgeConv.forward, losses.chamfer_distance
        network.EdgeConv.forward = lambda self, x: edge_conv_naive(self, x)
        losses.chamfer_distance = dense_chamfer
        try:
            naive = run_steps(trainer, stream, max(1, steps // 2))
        finally:
            network.EdgeConv.forward, losses.chamfer_distance = fwd_edge, chamfer
        extra = {}
        if args.compile:
            trainer.model = compile_model(trainer.net)
            t0 = time.perf_counter()
            run_steps(trainer, stream, 2)  # compiles forward and backward
            compile_s = time.perf_counter() - t0
            compiled = run_steps(trainer, stream, steps)
            print(f'torch.compile: {compiled:.1f} samples/s after {compile_s:.0f} s compiling')
            extra = {'compiled_samples_per_s': compiled, 'compiled_speedup': compiled / fast}
    print(f'machine: {machine(args.device)}; device {trainer.device}')
    print(f'batch {spec.train.batch_size}: {fast:.1f} samples/s '
          f'(gather EdgeConv + dense Chamfer: {naive:.1f} samples/s)')
    print(result_line(samples_per_s=fast, speedup_vs_naive=fast / naive, **extra,
                      batch=spec.train.batch_size, device=str(trainer.device)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
