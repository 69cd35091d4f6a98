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


def synchronize(device):
    """Wait until the work queued on ``device`` is done (a CUDA device; nothing on the CPU).

    GPU kernels run asynchronously: a timing or a warm-up that does not wait measures, or
    finishes, only the launches.
    """
    device = torch.device(device)
    if device.type == 'cuda':
        torch.cuda.synchronize(device)


# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_HEAP_SETTINGS = ((_M_MMAP_THRESHOLD, 1 << 30), (_M_TRIM_THRESHOLD, (1 << 31) - 1),
                  (_M_TOP_PAD, 1 << 28))


def keep_freed_memory():
    """Let glibc keep freed memory for reuse instead of returning it to the kernel.

    A training step allocates and frees tensors of tens of MiB; by default glibc maps each
    one afresh and unmaps it on free, so every step pays a page fault per 4 KiB page
    (on a 2-core VM about a tenth of the step). With the mapping threshold raised and
    trimming off, the same heap pages serve every step. Process-wide and for good: the
    process's resident memory stays at its peak heap (the trainer and its workers call it).
    A no-op where the C library is not glibc.

    Returns:
        True when the settings were applied.

    """
    import ctypes
    import ctypes.util
    import platform
    if platform.system() != 'Linux' or platform.libc_ver()[0] != 'glibc':
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
        applied = [libc.mallopt(key, value) == 1 for key, value in _HEAP_SETTINGS]
        return all(applied)
    except (OSError, AttributeError):
        return False
