# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: full training steps (synthesis + forward + backward + Adam), batch 128.

A recipe's network (``--config``, default the shipped one) on the 21 real YCB-V models
and poses. Synthesis runs in one worker process ahead of the optimiser, as the trainer
does. Baseline in the same process: the same steps with a straightforward gather-based
EdgeConv and a dense-matrix Chamfer. ``--compile`` also times the network under
``torch.compile`` (compile time reported apart). Last line:
``samples_per_s=... speedup_vs_naive=...`` (and ``compiled_speedup=...``).
"""

import sys
import time

import torch


from benchmarks.common import machine, parser, result_line
from reference_ops import edge_conv_naive
from cloudaae_ros.model import losses, network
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


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--batch-size', type=int, default=128)
    p.add_argument('--config', default=str(config_path('train_ycbv.yaml')),
                   help='training recipe YAML')
    p.add_argument('--compile', action='store_true', help='also time torch.compile')
    args = p.parse_args(argv)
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
            trainer.model = torch.compile(trainer.net)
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
