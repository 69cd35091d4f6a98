# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Checkpoints: safetensors weights plus a JSON config, written atomically, loaded safely.

A checkpoint is a directory holding ``model.safetensors`` (weights and batch-norm
buffers), ``config.json`` (network config, class table, synthesis config, step) and,
for resuming, ``training_state.pt`` (optimizer state and RNG state, tensors and plain
containers only, read with ``torch.load(weights_only=True)``). Nothing is unpickled.
A training run keeps ``ckpt-<step>`` directories and a ``latest`` file naming the newest.
"""

import json
import os
from pathlib import Path
import shutil
import tempfile

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
import torch

WEIGHTS = 'model.safetensors'
CONFIG = 'config.json'
STATE = 'training_state.pt'
LATEST = 'latest'
FORMAT = 'cloudaae_ros/1'


class CheckpointError(ValueError):
    """A checkpoint file is missing parts, truncated, corrupt or unsafe."""


def _write_atomic_text(path, text):
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.')
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_checkpoint(directory, model, config, training_state=None):
    """Write a checkpoint directory atomically (temp directory, then rename).

    Args:
        directory: target directory; must not exist yet (checkpoints are immutable).
        model: torch.nn.Module whose ``state_dict`` is saved.
        config: JSON-serialisable dict (network, class table, ...); ``format`` is added.
        training_state: optional dict of tensors / numbers / lists for ``--resume``.

    Returns:
        Path of the written directory.

    """
    directory = Path(directory)
    if directory.exists():
        raise FileExistsError(f'checkpoint already exists: {directory}')
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=directory.parent, prefix=f'.{directory.name}.'))
    try:
        state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        save_file(state, str(tmp / WEIGHTS))
        (tmp / CONFIG).write_text(json.dumps({'format': FORMAT, **config}, indent=1))
        if training_state is not None:
            torch.save(training_state, tmp / STATE)
        os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def resolve_checkpoint(path):
    """Find the checkpoint directory that ``path`` names.

    Args:
        path: a checkpoint directory, a training output directory (its ``latest``), or a
            ``model.safetensors`` / ``config.json`` file inside a checkpoint.

    Returns:
        Path of the checkpoint directory.

    """
    path = Path(path)
    if path.is_file() and path.name in (WEIGHTS, CONFIG, STATE):
        path = path.parent
    if (path / LATEST).is_file():
        name = (path / LATEST).read_text().strip()
        path = path / name
    if not path.exists():
        raise FileNotFoundError(f'checkpoint not found: {path}')
    for part in (WEIGHTS, CONFIG):
        if not (path / part).is_file():
            raise FileNotFoundError(f'checkpoint {path} has no {part}')
    return path


def read_config(directory):
    """Read and check ``config.json`` of a checkpoint directory; returns a dict."""
    file = Path(directory) / CONFIG
    try:
        config = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f'corrupt checkpoint config {file}: {exc}') from exc
    if not isinstance(config, dict) or config.get('format') != FORMAT:
        raise CheckpointError(f'{file} is not a {FORMAT} checkpoint config')
    return config


def load_weights(directory, device='cpu'):
    """Read ``model.safetensors`` of a checkpoint directory (no pickle involved).

    The file is parsed on the CPU, then the tensors are put on ``device``: a file that
    cannot be parsed is a bad checkpoint; weights that were read but do not fit on the
    device (out of memory, a CUDA error) are the device's failure and say so.

    Returns:
        dict name -> tensor on ``device``.

    Raises:
        CheckpointError: the file is missing, unreadable, corrupt, truncated or not
            safetensors.
        RuntimeError: the weights could not be put on ``device`` (the cause attached).

    """
    file = Path(directory) / WEIGHTS
    try:
        weights = load_file(str(file), device='cpu')
    except OSError as exc:
        raise CheckpointError(f'cannot read checkpoint weights {file}: {exc}') from exc
    except (SafetensorError, ValueError) as exc:
        raise CheckpointError(f'corrupt or truncated checkpoint weights {file}: {exc}') \
            from exc
    device = torch.device(device)
    if device.type == 'cpu':
        return weights
    try:
        return {name: value.to(device) for name, value in weights.items()}
    except Exception as exc:  # noqa: BLE001 - the file is read: what fails now is the device
        raise RuntimeError(f'checkpoint weights {file} were read but cannot be put on '
                           f'{device}: {type(exc).__name__}: {exc}') from exc


def load_training_state(directory):
    """Read ``training_state.pt`` with ``weights_only=True``; ``None`` when absent."""
    file = Path(directory) / STATE
    if not file.is_file():
        return None
    try:
        return torch.load(file, map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: BLE001 - unpickling errors come in many types
        raise CheckpointError(f'refused to load training state {file} (corrupt, truncated '
                              f'or not weights-only): {exc}') from exc


def _first_names(names, count=5):
    """The first ``count`` of ``names`` joined by commas, with " ..." when there are more."""
    return ', '.join(names[:count]) + (' ...' if len(names) > count else '')


def apply_weights(model, weights, source='checkpoint'):
    """Load ``weights`` into ``model`` strictly.

    Raises:
        CheckpointError: names or shapes differ from the network's ("does not match").
        RuntimeError: they match, but copying them into the network failed (its device).

    """
    own = model.state_dict()
    missing = sorted(set(own) - set(weights))
    unexpected = sorted(set(weights) - set(own))
    shapes = [f'{k}: {tuple(weights[k].shape)} for {tuple(own[k].shape)}' for k in sorted(own)
              if k in weights and tuple(weights[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shapes:
        problems = [f'{label} {_first_names(items)}'
                    for label, items in (('missing', missing), ('unexpected', unexpected),
                                         ('shape', shapes)) if items]
        raise CheckpointError(f'{source} does not match the network: {"; ".join(problems)}')
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        device = next(iter(own.values())).device if own else 'cpu'
        raise RuntimeError(f'{source}: the weights match the network but could not be copied '
                           f'into it on {device}: {exc}') from exc


def average_weights(weights):
    """Return the mean of several checkpoints' weights (stochastic weight averaging).

    The checkpoints of one run late in its schedule lie near one another; their mean is a
    steadier model than any one of them (Izmailov et al., 2018). Floating-point tensors
    (weights and batch-norm running statistics) are averaged in float32; integer ones
    (batch-norm ``num_batches_tracked``) are taken from the last dict.

    Args:
        weights: sequence of dicts name -> tensor (e.g. from :func:`load_weights`), at
            least one, all with the same names and shapes (any floating dtype).

    Returns:
        dict name -> tensor, float32 for the floating-point ones.

    Raises:
        ValueError: no dicts, or names or shapes that differ between them.
        TypeError: an item is not a dict of tensors.

    """
    weights = list(weights)
    if not weights:
        raise ValueError('average_weights needs at least one set of weights')
    for i, w in enumerate(weights):
        if not isinstance(w, dict) or not all(torch.is_tensor(v) for v in w.values()):
            raise TypeError(f'weights[{i}] is not a dict of tensors')
    last = weights[-1]
    for i, w in enumerate(weights[:-1]):
        if set(w) != set(last):
            raise ValueError(f'weights[{i}] and the last differ in names: '
                             f'{_first_names(sorted(set(w) ^ set(last)))}')
        shapes = [k for k in sorted(last) if w[k].shape != last[k].shape]
        if shapes:
            raise ValueError(f'weights[{i}] and the last differ in shape: '
                             f'{_first_names(shapes)}')
    return {k: torch.stack([w[k].float() for w in weights]).mean(0)  # (*shape,)
            if v.is_floating_point() else v.clone() for k, v in last.items()}


def write_latest(run_dir, name):
    """Point ``run_dir/latest`` at checkpoint ``name`` (atomic)."""
    _write_atomic_text(Path(run_dir) / LATEST, name + '\n')


def list_checkpoints(run_dir):
    """Return checkpoint directories ``ckpt-<step>`` of a run, oldest first."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = [p for p in run_dir.glob('ckpt-*') if p.is_dir() and p.name[5:].isdigit()]
    return sorted(found, key=lambda p: int(p.name[5:]))


def prune_checkpoints(run_dir, keep):
    """Delete all but the newest ``keep`` checkpoints of a run (never the latest)."""
    if keep < 1:
        raise ValueError(f'keep must be >= 1, got {keep}')
    ckpts = list_checkpoints(run_dir)
    latest = Path(run_dir) / LATEST
    named = latest.read_text().strip() if latest.is_file() else None
    for old in ckpts[:-keep]:
        if old.name != named:
            shutil.rmtree(old, ignore_errors=True)
