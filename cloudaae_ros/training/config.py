# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Training configuration (SPEC section 4): the recipe file, pose sources, batch tensors."""

from dataclasses import asdict, dataclass, fields, replace
import os
from pathlib import Path

import numpy as np
import torch

from cloudaae_ros.model.losses import LossConfig
from cloudaae_ros.model.network import NetworkConfig
from cloudaae_ros.data.object_models import ClassTable, load_class_table
from cloudaae_ros.data.pose_sources import FilePoseSource, KdePoseSource
from cloudaae_ros.resources import load_yaml, share_directory
from cloudaae_ros.data.synthesis import SynthesisConfig
from cloudaae_ros.model.device import resolve_device


LR_SCHEDULES = ('constant', 'cosine')
PRECISIONS = ('fp32', 'bf16', 'auto')


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and run knobs (defaults: the paper's Adam 8e-4, batch 128).

    Attributes:
        batch_size: samples per step and rank.
        learning_rate: Adam learning rate.
        max_steps: stop after this many steps.
        checkpoint_every: steps between checkpoints.
        keep_last: checkpoints kept.
        seed: seeds weights and every synthesised batch.
        workers: synthesis worker processes (0: in the training process).
        prefetch: batches synthesised ahead.
        device: auto, cpu, cuda or cuda:N.
        log_every: steps between TensorBoard scalars.
        early_stopping: stop when an epoch's mean loss improves on the best by less than
            ``min_improvement`` (relative) ``patience`` epochs in a row (paper: 10%).
        epoch_samples: samples per epoch for early stopping.
        min_improvement: relative improvement an epoch must reach.
        patience: epochs without improvement before stopping.
        lr_schedule: ``constant`` (paper) or ``cosine``: half a cosine from
            ``learning_rate`` down to ``learning_rate * lr_final`` at ``max_steps``.
        lr_final: final learning rate as a fraction of ``learning_rate`` (cosine), 0..1.
        warmup_steps: linear learning-rate warm-up steps from 0 (0: none).
        init_from: warm start: a checkpoint (or run directory) whose tensors of matching
            name and shape initialise the network ('' : random). When every tensor matches
            and the network config is the same, the step and sample counters continue from
            it (the optimizer state is not kept: Adam restarts).
        compile: wrap the network in ``torch.compile`` for training (on the CPU the fused
            Numba operations stay outside the compiled graphs, one break each).
        precision: ``fp32``, or ``bf16``: the encoder's shared point layer (its largest
            product) in bfloat16 with fp32 accumulation, on the CPU; ``auto``: bf16 where
            the CPU computes bfloat16 natively (AVX512-BF16 or AMX), fp32 elsewhere.
        threads: intra-op threads of the training process; 0: on the CPU one per core
            not taken by a synthesis worker (each worker runs one thread), on CUDA
            PyTorch's default.

    """

    batch_size: int = 128
    learning_rate: float = 8e-4
    max_steps: int = 100000
    checkpoint_every: int = 500
    keep_last: int = 3
    seed: int = 0
    workers: int = 1
    prefetch: int = 4
    device: str = 'auto'
    log_every: int = 10
    early_stopping: bool = True
    epoch_samples: int = 80000
    min_improvement: float = 0.1
    patience: int = 1
    lr_schedule: str = 'constant'
    lr_final: float = 0.05
    warmup_steps: int = 0
    init_from: str = ''
    compile: bool = False
    precision: str = 'fp32'
    threads: int = 0

    def __post_init__(self):
        """Validate ranges."""
        if self.precision not in PRECISIONS:
            raise ValueError(f'training precision must be one of {", ".join(PRECISIONS)}, '
                             f'got {self.precision!r}')
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) \
                or self.threads < 0:
            raise ValueError(f'training threads must be an integer >= 0 (0: one per core not '
                             f'taken by a synthesis worker), got {self.threads!r}')
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f'training lr_schedule must be one of {", ".join(LR_SCHEDULES)}, '
                             f'got {self.lr_schedule!r}')
        if not 0.0 <= self.lr_final <= 1.0:
            raise ValueError(f'training lr_final must lie in [0, 1], got {self.lr_final}')
        if int(self.warmup_steps) < 0:
            raise ValueError(f'training warmup_steps must be >= 0, got {self.warmup_steps}')
        for name in ('compile', 'early_stopping'):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f'training {name} must be true or false, got '
                                 f'{getattr(self, name)!r}')
        for name in ('batch_size', 'max_steps', 'checkpoint_every', 'keep_last', 'prefetch',
                     'log_every', 'epoch_samples', 'patience'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        if self.workers < 0:
            raise ValueError(f'workers must be >= 0, got {self.workers}')
        if not self.learning_rate > 0:
            raise ValueError(f'learning_rate must be > 0, got {self.learning_rate}')
        resolve_device(self.device, check_only=True)


def native_bf16():
    """Whether this CPU multiplies bfloat16 in hardware (AVX512-BF16 or AMX tiles)."""
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except (AttributeError, RuntimeError):
        try:
            with open('/proc/cpuinfo', encoding='ascii', errors='replace') as f:
                flags = f.read()
        except OSError:
            return False
        return ' avx512_bf16' in flags or ' amx_bf16' in flags


def usable_cores():
    """Cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def training_threads(config, device, local_world=1):
    """Intra-op threads for one training process.

    Args:
        config: TrainConfig.
        device: torch.device of the run.
        local_world: training processes on this machine (torchrun's LOCAL_WORLD_SIZE).

    Returns:
        int: ``config.threads`` when set; 0 (leave PyTorch's setting) on CUDA; else the
        usable cores not taken by the synthesis workers of every local process, shared
        out, at least 1.

    """
    if config.threads:
        return int(config.threads)
    if device.type != 'cpu':
        return 0
    free = usable_cores() - int(config.workers) * max(1, int(local_world))
    return max(1, free // max(1, int(local_world)))


def resolve_precision(precision, device):
    """The precision a run uses: ``fp32`` or ``bf16``.

    Args:
        precision: a TrainConfig precision, ``fp32``, ``bf16`` or ``auto``.
        device: torch.device of the run; bf16 applies to the CPU path only, CUDA stays fp32.

    Returns:
        ``'fp32'`` or ``'bf16'`` (``auto``: bf16 where :func:`native_bf16`).

    """
    if precision not in PRECISIONS:
        raise ValueError(f'precision must be one of {", ".join(PRECISIONS)}, got {precision!r}')
    if device.type != 'cpu' or precision == 'fp32':
        return 'fp32'
    if precision == 'auto':
        return 'bf16' if native_bf16() else 'fp32'
    return 'bf16'


def learning_rate_at(config, step, warmup_from=0):
    """Learning rate of optimiser step ``step`` (0-based) under ``config``'s schedule.

    The cosine follows the run's step counter; the linear warm-up covers the
    ``warmup_steps`` steps from ``warmup_from``, the step at which Adam's moments started
    empty (0 for a new run; the carried-over step after a warm start).
    """
    if step < 0 or warmup_from < 0:
        raise ValueError(f'step and warmup_from must be >= 0, got {step} and {warmup_from}')
    lr = config.learning_rate
    if config.lr_schedule == 'cosine':
        frac = min(step / max(config.max_steps, 1), 1.0)
        lr *= config.lr_final + (1.0 - config.lr_final) * 0.5 * (1.0 + np.cos(np.pi * frac))
    since = step - warmup_from
    if config.warmup_steps and 0 <= since < config.warmup_steps:
        lr *= (since + 1) / config.warmup_steps
    return float(lr)


@dataclass(frozen=True)
class TrainSpec:
    """Everything a run needs: classes, pose source, and the four configs."""

    classes: ClassTable
    pose_source: dict
    train: TrainConfig = TrainConfig()
    synthesis: SynthesisConfig = SynthesisConfig()
    network: NetworkConfig = NetworkConfig()
    loss: LossConfig = LossConfig()


def _dataclass_from(cls, data, section):
    data = data or {}
    if not isinstance(data, dict):
        raise ValueError(f'section {section!r} must be a mapping')
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f'unknown keys in section {section!r}: {", ".join(unknown)}')
    return cls(**data)


SECTIONS = {'classes', 'pose_source', 'training', 'synthesis', 'network', 'loss'}
POSE_SOURCE_KEYS = {'type', 'path', 'rotation_bandwidth'}


def load_train_spec(path, overrides=None):
    """Read a training YAML (see ``config/train_ycbv.yaml``).

    Args:
        path: YAML file.
        overrides: dict of TrainConfig fields to replace (CLI flags).

    Returns:
        TrainSpec.

    """
    data = load_yaml(path, 'training config')
    if not isinstance(data, dict):
        raise ValueError(f'{path} must hold a mapping')
    unknown = sorted(set(data) - SECTIONS)
    if unknown:
        raise ValueError(f'unknown sections in {path}: {", ".join(unknown)} '
                         f'(known: {", ".join(sorted(SECTIONS))})')
    base = share_directory()
    classes = load_class_table(_resolve(data.get('classes', 'config/ycbv_classes.yaml'), base))
    default_source = {'type': 'file', 'path': 'data/ycbv/train_poses.npz'}
    source = dict(data.get('pose_source') or default_source)
    bad = sorted(set(source) - POSE_SOURCE_KEYS)
    if bad:
        raise ValueError(f'unknown keys in section \'pose_source\': {", ".join(bad)} '
                         f'(known: {", ".join(sorted(POSE_SOURCE_KEYS))})')
    if 'path' not in source:
        raise ValueError("section 'pose_source' needs a 'path'")
    source['path'] = str(_resolve(source['path'], base))
    train = _dataclass_from(TrainConfig, data.get('training'), 'training')
    if overrides:
        train = replace(train, **{k: v for k, v in overrides.items() if v is not None})
    if train.init_from:
        train = replace(train, init_from=str(_resolve(train.init_from, base)))
    network = _dataclass_from(NetworkConfig, {'num_classes': len(classes),
                                              **(data.get('network') or {})}, 'network')
    synthesis = _dataclass_from(SynthesisConfig, data.get('synthesis'), 'synthesis')
    if network.n_points != synthesis.n_points or network.n_target != synthesis.n_target:
        raise ValueError('network and synthesis must agree on n_points and n_target')
    return TrainSpec(classes, source, train, synthesis, network,
                     _dataclass_from(LossConfig, data.get('loss'), 'loss'))


def _resolve(p, base):
    p = Path(p)
    return p if p.is_absolute() else base / p


def build_pose_source(source, num_classes=None):
    """Build a pose source from its config dict (``type: file`` or ``type: kde``).

    Args:
        source: dict with ``type`` and ``path`` (an npz of class_id, axis_angle,
            translation), and for KDE optionally ``rotation_bandwidth`` (radians).
        num_classes: keep only poses of classes 0..num_classes-1 (a class table that
            covers the first classes of a larger pose file).

    """
    kind = source.get('type', 'file')
    if kind not in ('file', 'kde'):
        raise ValueError(f'pose_source type must be file or kde, got {kind!r}')
    base = FilePoseSource.from_file(source['path'])
    if num_classes is not None:
        keep = base.class_id < int(num_classes)
        if not keep.any():
            raise ValueError(f"pose file {source['path']} has no pose of classes "
                             f'0..{num_classes - 1}')
        base = FilePoseSource(base.class_id[keep], base.axis_angle[keep],
                              base.translation[keep])
    if kind == 'file':
        return base
    return KdePoseSource(base.class_id, base.axis_angle, base.translation,
                         rotation_bandwidth=float(source.get('rotation_bandwidth', 0.15)))


def portable_table(table):
    """Class table dict with paths under the share directory made relative."""
    base = share_directory().resolve()
    data = table.to_dict()

    def rel(p):
        try:
            return str(Path(p).resolve().relative_to(base)) if p else p
        except ValueError:
            return p
    data['points_file'] = rel(data['points_file'])
    for row in data['classes']:
        row['model'] = rel(row['model'])
    return data


def checkpoint_config(spec, step, samples):
    """The JSON config stored with a checkpoint."""
    return {'network': spec.network.to_dict(), 'classes': portable_table(spec.classes),
            'synthesis': asdict(spec.synthesis), 'loss': asdict(spec.loss),
            'train': asdict(spec.train), 'pose_source': spec.pose_source,
            'step': int(step), 'samples': int(samples)}


def batch_to_tensors(batch, device):
    """Move a SyntheticBatch to tensors: inputs, target, R, residual translation."""
    def tt(a):
        return torch.from_numpy(np.ascontiguousarray(a)).to(device)
    return tt(batch.inputs), tt(batch.target), tt(batch.R), tt(batch.t - batch.mean)
