# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Shared helpers of the benchmarks: timing, machine description, the result line."""

import argparse
import os
from pathlib import Path
import platform
import statistics
import sys
import time

REPO = Path(__file__).resolve().parents[1]
# Benchmarks may use the tests' helpers (the slow references of the fast ops), never the reverse.
sys.path.insert(0, str(REPO / 'test'))


def parser(description):
    """Argument parser with the common ``--device`` and ``--repeats`` flags."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument('--device', default='cpu', help='cpu, cuda or auto')
    p.add_argument('--repeats', type=int, default=5, help='timed repetitions')
    return p


def timed(fn, repeats, warmup=1):
    """Run ``fn`` ``warmup`` + ``repeats`` times; return the median seconds of the timed runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def machine(device='cpu'):
    """One-line description of the machine (CPU model, cores, torch threads, GPU)."""
    import torch
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if str(device).startswith('cuda') \
        and torch.cuda.is_available() else 'none'
    return f'{cpu}, {os.cpu_count()} cores, torch threads {torch.get_num_threads()}, gpu {gpu}'


def result_line(**values):
    """Format the machine-readable last line: ``key=value`` pairs."""
    def fmt(v):
        return f'{v:.4g}' if isinstance(v, float) else str(v)
    return ' '.join(f'{k}={fmt(v)}' for k, v in values.items())
