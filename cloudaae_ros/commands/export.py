# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros export``: turn a training checkpoint into a deployable model.

The exported directory holds only ``model.safetensors`` and ``config.json`` (no optimizer
state), which is what the estimator and the ROS node load.
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import tempfile

from safetensors.torch import save_file


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros export',
                                description='Export weights + config of a checkpoint.')
    p.add_argument('--checkpoint', required=True, help='checkpoint or run directory')
    p.add_argument('--output', required=True, help='model directory to (re)write')
    p.add_argument('--note', action='append', default=[], metavar='KEY=VALUE',
                   help='extra facts stored under "model_card" in config.json')
    p.add_argument('--half', action='store_true',
                   help='store the floating-point weights as float16 (half the file: the '
                        "campaign's resumable state; loading casts them back to float32)")
    return p


def export_checkpoint(checkpoint, output, notes=None, half=False):
    """Copy weights and config of ``checkpoint`` into ``output`` atomically.

    A ``README.md`` (the model card) already in ``output`` is kept. With ``half`` the
    floating-point tensors are stored as float16 (``config.json`` says so under
    ``weights_dtype``); integer tensors are kept as they are.

    Returns:
        Path of the written model directory.

    """
    from cloudaae_ros.model import checkpoint as ckpt
    source = ckpt.resolve_checkpoint(checkpoint)
    config = ckpt.read_config(source)
    weights = ckpt.load_weights(source)  # refuse to export corrupt weights
    config['model_card'] = {**config.get('model_card', {}), **(notes or {})}
    config.pop('optimizer', None)
    config['weights_dtype'] = 'float16' if half else 'float32'
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=output.parent, prefix=f'.{output.name}.'))
    if half:
        save_file({k: v.half() if v.is_floating_point() else v for k, v in weights.items()},
                  str(tmp / ckpt.WEIGHTS))
    else:
        shutil.copy2(source / ckpt.WEIGHTS, tmp / ckpt.WEIGHTS)
    (tmp / ckpt.CONFIG).write_text(json.dumps(config, indent=1))
    if (output / 'README.md').is_file():
        shutil.copy2(output / 'README.md', tmp / 'README.md')  # the model card stays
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
    print(f'exported {args.checkpoint} to {out}')
    return 0
