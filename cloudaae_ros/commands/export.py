# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros export``: turn a training checkpoint into a deployable model.

The exported directory holds only ``model.safetensors`` and ``config.json`` (no optimizer
state), which is what the estimator and the ROS node load. Several checkpoints of one run
are exported as the mean of their weights (:func:`cloudaae_ros.model.average_weights`).
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import tempfile

from safetensors.torch import save_file
import torch


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros export',
                                description='Export weights + config of a checkpoint.')
    p.add_argument('--checkpoint', required=True, nargs='+',
                   help='checkpoint or run directory; several (of one run): the mean of '
                        'their weights, with the config of the highest step')
    p.add_argument('--output', required=True, help='model directory to (re)write')
    p.add_argument('--note', action='append', default=[], metavar='KEY=VALUE',
                   help='extra facts stored under "model_card" in config.json')
    p.add_argument('--half', action='store_true',
                   help='store the floating-point weights as float16 (half the file: the '
                        "campaign's resumable state; loading casts them back to float32)")
    return p


def _read_sources(checkpoints):
    """Return (config, weights) of one checkpoint, or of several averaged.

    Several are taken in the order of their ``step`` (the newest's config is written) and
    must be different checkpoints with the same network and class table.
    """
    from cloudaae_ros.model import checkpoint as ckpt
    sources = [ckpt.resolve_checkpoint(c) for c in checkpoints]
    if len(sources) == 1:
        return ckpt.read_config(sources[0]), ckpt.load_weights(sources[0])
    if len({s.resolve() for s in sources}) < len(sources):
        raise ValueError('cannot average a checkpoint with itself: '
                         f'{", ".join(str(s) for s in sources)}')
    configs = [ckpt.read_config(s) for s in sources]
    order = sorted(range(len(sources)), key=lambda i: configs[i].get('step', 0))
    sources, configs = [sources[i] for i in order], [configs[i] for i in order]
    config = configs[-1]
    for source, other in zip(sources[:-1], configs[:-1]):
        for key in ('network', 'classes'):
            if other.get(key) != config.get(key):
                raise ValueError(f'cannot average {source} with {sources[-1]}: their {key} '
                                 'configs differ')
    try:
        weights = ckpt.average_weights([ckpt.load_weights(s) for s in sources])
    except ValueError as exc:
        raise ValueError(f'cannot average {", ".join(str(s) for s in sources)} (by step, '
                         f'weights[i] in that order): {exc}') from exc
    steps = ', '.join(str(c.get('step', '?')) for c in configs)
    config['model_card'] = {**config.get('model_card', {}),
                            'averaged_checkpoints': f'{len(sources)} (steps {steps})'}
    return config, weights


def export_checkpoint(checkpoint, output, notes=None, half=False):
    """Write the weights and config of ``checkpoint`` into ``output`` atomically.

    A ``README.md`` (the model card) already in ``output`` is kept. The floating-point
    tensors are stored as float32, or with ``half`` as float16 (``config.json`` says which
    under ``weights_dtype``); integer tensors are kept as they are.

    Args:
        checkpoint: a checkpoint or run directory, or a list of them: the mean of their
            weights (the config written is that of the one with the highest ``step``, with
            ``model_card.averaged_checkpoints`` naming their steps).
        output: the model directory to (re)write.
        notes: dict of extra facts stored under ``model_card`` in ``config.json``.
        half: store float16 weights.

    Returns:
        Path of the written model directory.

    Raises:
        ValueError: checkpoints to average that are the same one, or whose network or
            class configs, tensor names or shapes differ.

    """
    from cloudaae_ros.model import checkpoint as ckpt
    sources = [checkpoint] if isinstance(checkpoint, (str, os.PathLike)) else list(checkpoint)
    if not sources:
        raise ValueError('export needs at least one checkpoint')
    config, weights = _read_sources(sources)
    config['model_card'] = {**config.get('model_card', {}), **(notes or {})}
    config.pop('optimizer', None)
    config['weights_dtype'] = 'float16' if half else 'float32'
    dtype = torch.float16 if half else torch.float32
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=output.parent, prefix=f'.{output.name}.'))
    try:
        save_file({k: v.to(dtype) if v.is_floating_point() else v
                   for k, v in weights.items()}, str(tmp / ckpt.WEIGHTS))
        (tmp / ckpt.CONFIG).write_text(json.dumps(config, indent=1))
        if (output / 'README.md').is_file():
            shutil.copy2(output / 'README.md', tmp / 'README.md')  # the model card stays
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if output.exists():
        old = output.with_name(f'.{output.name}.old')
        shutil.rmtree(old, ignore_errors=True)
        os.replace(output, old)
    os.replace(tmp, output)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return output


def main(argv=None):
    """Export and print the destination."""
    args = build_parser().parse_args(argv)
    notes = {}
    for item in args.note:
        key, sep, value = item.partition('=')
        if not sep or not key:
            raise ValueError(f'--note must be KEY=VALUE, got {item!r}')
        notes[key] = value
    out = export_checkpoint(args.checkpoint, args.output, notes, args.half)
    print(f'exported {" + ".join(args.checkpoint)} to {out}')
    return 0
