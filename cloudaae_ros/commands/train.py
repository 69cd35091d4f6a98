# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros train``: train with on-line synthesis."""

import argparse
import json
from pathlib import Path
import signal

from cloudaae_ros.resources import config_path


def _device(name):
    """Argument type of ``--device``: auto, cpu, cuda or cuda:N (as the training config)."""
    from cloudaae_ros.model.device import resolve_device
    try:
        resolve_device(name, check_only=True)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros train',
                                description='Train CloudAAE with on-line synthesis.')
    p.add_argument('--config', default=str(config_path('train_ycbv.yaml')),
                   help='training YAML (default: config/train_ycbv.yaml)')
    p.add_argument('--output', required=True, help='run directory for checkpoints and logs')
    p.add_argument('--device', type=_device, default=None,
                   help='auto, cpu, cuda or cuda:N (default from the YAML)')
    p.add_argument('--max-steps', type=int, default=None)
    p.add_argument('--batch-size', type=int, default=None)
    p.add_argument('--checkpoint-every', type=int, default=None)
    p.add_argument('--workers', type=int, default=None)
    p.add_argument('--seed', type=int, default=None)
    p.add_argument('--early-stopping', action=argparse.BooleanOptionalAction, default=None,
                   help="the paper's early-stopping rule (default from the YAML: on)")
    p.add_argument('--init-from', default=None, metavar='CHECKPOINT',
                   help='warm start from this checkpoint or run directory instead of the '
                        "YAML's init_from (the step and sample counters continue when the "
                        'network matches), e.g. models/ycbv_campaign')
    p.add_argument('--resume', action='store_true', help='continue from the latest checkpoint')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv=None):
    """Run training; Ctrl-C or SIGTERM writes a final checkpoint and exits cleanly."""
    from cloudaae_ros.training.trainer import Trainer
    from cloudaae_ros.training.config import load_train_spec
    args = build_parser().parse_args(argv)
    overrides = {'device': args.device, 'max_steps': args.max_steps,
                 'batch_size': args.batch_size, 'checkpoint_every': args.checkpoint_every,
                 'workers': args.workers, 'seed': args.seed,
                 'early_stopping': args.early_stopping,
                 'init_from': None if args.init_from is None else str(
                     Path(args.init_from).resolve())}
    spec = load_train_spec(args.config, overrides)
    trainer = Trainer(spec, args.output, resume=args.resume)

    def stop(signum, _frame):
        print(f'signal {signum}: stopping after this step and writing a checkpoint',
              flush=True)
        trainer.request_stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    summary = trainer.run(progress=not args.no_progress)
    print(json.dumps(summary))
    return 0
