# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Device selection shared by training and inference."""

import warnings

import torch


def resolve_device(name, check_only=False):
    """Map ``auto``/``cpu``/``cuda``/``cuda:N`` to a torch.device (CPU if CUDA is absent)."""
    name = str(name)
    if name not in ('auto', 'cpu', 'cuda') and not (
            name.startswith('cuda:') and name[5:].isdigit()):
        raise ValueError(f'device must be auto, cpu, cuda or cuda:N, got {name!r}')
    if check_only:
        return None
    if name == 'auto':
        name = 'cuda' if torch.cuda.is_available() else 'cpu'
    if name.startswith('cuda') and not torch.cuda.is_available():
        warnings.warn(f'device {name!r} requested but CUDA is not available: using the CPU',
                      RuntimeWarning, stacklevel=2)
        return torch.device('cpu')
    if name.startswith('cuda:') and int(name[5:]) >= torch.cuda.device_count():
        raise ValueError(f'device {name!r}: only {torch.cuda.device_count()} CUDA device(s)')
    return torch.device(name)
