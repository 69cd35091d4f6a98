# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""On-line training batches: pose draws plus synthesis, prefetched by worker processes.

Batch ``s`` of rank ``r`` depends only on ``(seed, s, r)``, so a resumed run sees the
same data as an uninterrupted one, whatever the number of workers. Prefetching is
bounded: at most ``max(prefetch, workers)`` batches are in flight, so memory stays flat.
"""

from collections import deque
from dataclasses import replace
import multiprocessing as mp
import signal

import numpy as np

from cloudaae_ros.data.synthesis import Synthesizer

_WORKER = {}


def batch_rng(seed, step, rank=0):
    """Return the numpy Generator that batch ``step`` of ``rank`` is drawn with."""
    return np.random.default_rng([int(seed), int(step), int(rank)])


def make_batch(synthesizer, pose_source, batch_size, seed, step, rank=0):
    """Draw poses and synthesise one batch.

    Args:
        synthesizer: Synthesizer.
        pose_source: object with ``draw(count, rng)`` -> (class_ids, R, t).
        batch_size: B.
        seed: run seed.
        step: global step index.
        rank: distributed rank.

    Returns:
        SyntheticBatch.

    """
    rng = batch_rng(seed, step, rank)
    class_ids, R, t = pose_source.draw(batch_size, rng)
    return synthesizer.synthesize(class_ids, R, t, rng)


def _init_worker(synthesizer, pose_source, batch_size, seed, rank):
    import torch
    from cloudaae_ros.model.device import keep_freed_memory
    keep_freed_memory()
    # Ctrl-C (or `timeout -s INT`) reaches the whole process group: the training process
    # checkpoints and closes the pool, so a worker ignores it instead of dying mid-batch
    # with a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    # One thread per worker process: the processes are the parallelism, and HPR threads on
    # top would oversubscribe the cores the optimiser step runs on.
    synthesizer = Synthesizer(synthesizer.model_points,
                              replace(synthesizer.config, parallel=False))
    _WORKER.update(synthesizer=synthesizer, pose_source=pose_source,
                   batch_size=batch_size, seed=seed, rank=rank)


def _work(step):
    w = _WORKER
    return step, make_batch(w['synthesizer'], w['pose_source'], w['batch_size'],
                            w['seed'], step, w['rank'])


class BatchStream:
    """Iterator of (step, SyntheticBatch) from ``start_step`` on, in order."""

    def __init__(self, synthesizer, pose_source, batch_size, seed, start_step=0, rank=0,
                 workers=0, prefetch=4):
        """Start ``workers`` processes (0: synthesise in the calling process)."""
        if not isinstance(synthesizer, Synthesizer):
            raise TypeError('synthesizer must be a Synthesizer')
        if workers < 0 or prefetch < 1:
            raise ValueError(f'workers must be >= 0 and prefetch >= 1, got {workers}, '
                             f'{prefetch}')
        self._args = (synthesizer, pose_source, batch_size, seed, rank)
        self._next = int(start_step)
        self._pool = None
        self._pending = deque()
        if workers > 0:
            ctx = mp.get_context('forkserver')
            self._pool = ctx.Pool(workers, initializer=_init_worker, initargs=self._args)
            for _ in range(max(prefetch, workers)):
                self._submit()

    def _submit(self):
        self._pending.append(self._pool.apply_async(_work, (self._next,)))
        self._next += 1

    def __iter__(self):
        """Return self."""
        return self

    def __next__(self):
        """Return the next (step, batch)."""
        if self._pool is None:
            step = self._next
            self._next += 1
            synth, source, bs, seed, rank = self._args
            return step, make_batch(synth, source, bs, seed, step, rank)
        result = self._pending.popleft().get()
        self._submit()
        return result

    def close(self):
        """Stop the workers."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self):
        """Enter a with block."""
        return self

    def __exit__(self, *exc):
        """Close on leaving a with block."""
        self.close()
