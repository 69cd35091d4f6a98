# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Compiled CPU loops of EdgeConv: k smallest per row, and the edge ReLU passes.

Each loop reads the compact (rows, C) tensors and the neighbour lists and writes compact
results, so the (rows, k, C) edge tensor is never formed. They are Numba kernels (parallel
over rows, thread count following ``torch.get_num_threads()``); where Numba cannot be
imported, the same functions run as PyTorch expressions (``HAVE_NUMBA`` says which). The
tests check the kernels against those expressions and against ``torch.topk``.

Neighbour lists: ``idx`` (R, k) int64 rows of each point's neighbours (distinct within a
row); the reverse lists of :func:`reverse_lists` give, per row ``j``, the rows ``i`` that
have ``j`` among their neighbours.
"""

from contextlib import contextmanager
import os
import threading

import numpy as np
import torch

try:
    import numba
    from numba import njit, prange
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a listed requirement
    HAVE_NUMBA = False

_LOCK = threading.Lock()


def _jit(**options):
    """``numba.njit`` with the on-disk cache where one can be written, without it where not.

    Numba picks the cache location when the decorator runs and raises if none is
    writable (an installed package run by a user without a writable home).
    """
    def decorate(fn):
        try:
            return njit(cache=True, **options)(fn)
        except RuntimeError:
            return njit(cache=False, **options)(fn)
    return decorate


if HAVE_NUMBA and 'NUMBA_THREADING_LAYER' not in os.environ:
    # Numba's own thread pool: its OpenMP layer would be a second OpenMP runtime beside
    # PyTorch's, whose idle threads spin and steal the cores from the synthesis workers.
    numba.config.THREADING_LAYER = 'workqueue'

if HAVE_NUMBA:
    @_jit(parallel=True, fastmath=False)
    def _k_nearest(gram, sq, k, out):  # pragma: no cover - compiled
        batch, n = sq.shape
        for s in prange(batch):
            best = np.empty(k, dtype=gram.dtype)
            arg = np.empty(k, dtype=np.int64)
            row = np.empty(n, dtype=gram.dtype)
            for i in range(n):
                # The ranking of |f_i - f_j|^2 = sq_i - 2 gram_ij + sq_j drops sq_i.
                for m in range(n):
                    row[m] = sq[s, m] - 2.0 * gram[s, i, m]
                for m in range(k):
                    best[m] = row[m]
                    arg[m] = m
                for a in range(1, k):  # insertion sort of the first k
                    bv, ba, b = best[a], arg[a], a - 1
                    while b >= 0 and best[b] > bv:
                        best[b + 1], arg[b + 1] = best[b], arg[b]
                        b -= 1
                    best[b + 1], arg[b + 1] = bv, ba
                worst = best[k - 1]
                for m in range(k, n):
                    v = row[m]
                    if v < worst:
                        b = k - 2
                        while b >= 0 and best[b] > v:
                            best[b + 1], arg[b + 1] = best[b], arg[b]
                            b -= 1
                        best[b + 1], arg[b + 1] = v, m
                        worst = best[k - 1]
                for m in range(k):
                    out[s, i, m] = arg[m]

    @_jit()
    def _reverse_lists(flat, rows, k, ptr, src):  # pragma: no cover - compiled
        for e in range(len(flat)):
            ptr[flat[e] + 1] += 1
        for j in range(rows):
            ptr[j + 1] += ptr[j]
        fill = ptr[:-1].copy()
        for e in range(len(flat)):  # in edge order: a stable counting sort
            j = flat[e]
            src[fill[j]] = e // k
            fill[j] += 1

    @_jit(parallel=True, fastmath=True)
    def _relu_mean(u, w, idx, out):  # pragma: no cover - compiled
        rows, k = idx.shape
        c_n = u.shape[1]
        for i in prange(rows):
            acc = np.zeros(c_n, dtype=u.dtype)
            for m in range(k):
                j = idx[i, m]
                for c in range(c_n):
                    e = u[j, c] + w[i, c]
                    if e > 0:
                        acc[c] += e
            for c in range(c_n):
                out[i, c] = acc[c] / k

    @_jit(parallel=True, fastmath=True)
    def _active_counts(u, w, idx, out):  # pragma: no cover - compiled
        rows, k = idx.shape
        c_n = u.shape[1]
        for i in prange(rows):
            for c in range(c_n):
                out[i, c] = 0
            for m in range(k):
                j = idx[i, m]
                for c in range(c_n):
                    if u[j, c] + w[i, c] > 0:
                        out[i, c] += 1

    @_jit(parallel=True, fastmath=True)
    def _masked_reverse_sum(u, w, g, ptr, src, out):  # pragma: no cover - compiled
        rows, c_n = u.shape
        for j in prange(rows):
            for c in range(c_n):
                out[j, c] = 0
            for e in range(ptr[j], ptr[j + 1]):
                i = src[e]
                for c in range(c_n):
                    if u[j, c] + w[i, c] > 0:
                        out[j, c] += g[i, c]

    @_jit(parallel=True, fastmath=True)
    def _neighbour_sum(v, idx, out):  # pragma: no cover - compiled
        rows, k = idx.shape
        for i in prange(rows):
            for c in range(v.shape[1]):
                out[i, c] = 0
            for m in range(k):
                j = idx[i, m]
                for c in range(v.shape[1]):
                    out[i, c] += v[j, c]

    @_jit(parallel=True, fastmath=True)
    def _reverse_sum(c_in, ptr, src, out):  # pragma: no cover - compiled
        for j in prange(len(ptr) - 1):
            for c in range(c_in.shape[1]):
                out[j, c] = 0
            for e in range(ptr[j], ptr[j + 1]):
                i = src[e]
                for c in range(c_in.shape[1]):
                    out[j, c] += c_in[i, c]

    @_jit(parallel=True, fastmath=True)
    def _pool_relu_mean(h, a, b, out):  # pragma: no cover - compiled
        batch, n, c_n = h.shape
        for s in prange(batch):
            for c in range(c_n):
                out[s, c] = 0
            for i in range(n):
                for c in range(c_n):
                    e = a[c] * h[s, i, c] + b[c]
                    if e > 0:
                        out[s, c] += e
            for c in range(c_n):
                out[s, c] /= n

    @_jit(parallel=True, fastmath=True)
    def _pool_relu_sums(h, a, b, g, mean, s1, s2):  # pragma: no cover - compiled
        batch, n, c_n = h.shape
        for s in prange(batch):  # per-sample partial sums; reduced by the caller
            for c in range(c_n):
                s1[s, c] = 0
                s2[s, c] = 0
            for i in range(n):
                for c in range(c_n):
                    if a[c] * h[s, i, c] + b[c] > 0:
                        s1[s, c] += g[s, c]
                        s2[s, c] += g[s, c] * (h[s, i, c] - mean[c])

    @_jit(parallel=True, fastmath=True)
    def _pool_relu_grad(h, a, b, g, mean, p, q, out):  # pragma: no cover - compiled
        batch, n, c_n = h.shape
        zero = g.dtype.type(0)  # a 0.0 literal made the select float64: half the SIMD width
        for s in prange(batch):
            for i in range(n):
                for c in range(c_n):
                    x = h[s, i, c]
                    active = g[s, c] if a[c] * x + b[c] > 0 else zero
                    out[s, i, c] = a[c] * (active - p[c] - (x - mean[c]) * q[c])

    @_jit(parallel=True, fastmath=True)
    def _sample_moments(h, shift, square, out):  # pragma: no cover - compiled
        batch, n, c_n = h.shape
        for s in prange(batch):
            for c in range(c_n):
                out[s, c] = 0
            for i in range(n):
                for c in range(c_n):
                    d = h[s, i, c] - shift[c]
                    out[s, c] += d * d if square else d


def _np(t):
    return t.detach().contiguous().numpy()


@contextmanager
def _launch(*tensors):
    """Run one kernel launch at a time, with PyTorch's intra-op thread count.

    The work-queue layer is not thread-safe: concurrent launches abort the process.
    Yields ``tensors`` as contiguous numpy arrays, each converted once.
    """
    arrays = [_np(t) for t in tensors]
    with _LOCK:
        numba.set_num_threads(max(1, min(torch.get_num_threads(),
                                         numba.config.NUMBA_NUM_THREADS)))
        yield arrays


def use_kernels(*tensors):
    """Whether the compiled loops apply: Numba present, CPU tensors of float32/64."""
    return HAVE_NUMBA and all(t.device.type == 'cpu' for t in tensors) \
        and tensors[0].dtype in (torch.float32, torch.float64)


def k_nearest(features, k):
    """Indices of each point's k nearest points in feature space (itself included).

    Args:
        features: (B, N, C) float (finite), k <= N.
        k: neighbours.

    Returns:
        (B, N, k) int64 indices into N, nearest first; ties go to the lower index
        (``torch.topk`` may pick another of equal distance).

    """
    if features.ndim != 3 or not 1 <= k <= features.shape[1]:
        raise ValueError(f'k_nearest needs (B, N, C) features and 1 <= k <= N, got '
                         f'{tuple(features.shape)} and k={k}')
    sq = (features * features).sum(-1)  # (B, N)
    gram = features @ features.transpose(1, 2)  # (B, N, N)
    if not use_kernels(features):
        d2 = sq[:, :, None] - 2.0 * gram + sq[:, None, :]
        return d2.topk(k, dim=-1, largest=False).indices
    with _launch(gram, sq) as (gram_n, sq_n):
        out = np.empty(sq.shape + (k,), dtype=np.int64)
        _k_nearest(gram_n, sq_n, int(k), out)
        return torch.from_numpy(out)


def reverse_lists(idx):
    """Per row j, the rows i with j among their neighbours (a CSR layout).

    Args:
        idx: (R, k) int64.

    Returns:
        ptr: (R + 1,) int64 offsets; src: (R * k,) int64 rows i, grouped by j.

    """
    rows, k = idx.shape
    flat = idx.reshape(-1)
    if idx.dtype != torch.int64 or (len(flat) and (flat.min() < 0 or flat.max() >= rows)):
        raise ValueError(f'idx must be int64 rows in 0..{rows - 1}, got {idx.dtype} '
                         f'{int(flat.min()) if len(flat) else 0}..'
                         f'{int(flat.max()) if len(flat) else 0}')
    if HAVE_NUMBA and idx.device.type == 'cpu':
        ptr = np.zeros(rows + 1, dtype=np.int64)
        src = np.empty(rows * k, dtype=np.int64)
        _reverse_lists(_np(flat), rows, k, ptr, src)
        return torch.from_numpy(ptr), torch.from_numpy(src)
    order = torch.argsort(flat, stable=True)
    ptr = torch.zeros(rows + 1, dtype=torch.int64, device=idx.device)
    ptr[1:] = torch.cumsum(torch.bincount(flat, minlength=rows), 0)
    return ptr, torch.div(order, k, rounding_mode='floor')


def relu_mean(u, w, idx):
    """``mean_k relu(u[idx[i, k]] + w[i])``: u, w (R, C) float, idx (R, k) -> (R, C)."""
    if not use_kernels(u, w):
        pre = u.index_select(0, idx.reshape(-1)).view(idx.shape[0], idx.shape[1], -1)
        return pre.add_(w[:, None, :]).clamp_(min=0.0).sum(1) * (1.0 / idx.shape[1])
    with _launch(u, w, idx) as (un, wn, idx_n):
        out = np.empty_like(un)
        _relu_mean(un, wn, idx_n, out)
        return torch.from_numpy(out)


def relu_backward_sums(u, w, idx, g, ptr, src):
    """The two sums the ReLU passes back, with ``m_ik = [u[idx[i, k]] + w[i] > 0]``.

    Args:
        u, w: (R, C) float; idx: (R, k) int64; g: (R, C) float, gradient per edge of i.
        ptr, src: :func:`reverse_lists` of ``idx``.

    Returns:
        count: (R, C) float, ``sum_k m_ik``.
        h: (R, C) float, per j: ``sum`` over edges (i -> j) of ``m_ij g_i``.

    """
    if not use_kernels(u, w, g):
        rows, k = idx.shape
        mask = (u.index_select(0, idx.reshape(-1)).view(rows, k, -1)
                + w[:, None, :]) > 0  # (R, k, C)
        edge_g = (mask * g[:, None, :]).reshape(rows * k, -1)
        h = torch.zeros_like(u).index_add_(0, idx.reshape(-1), edge_g)
        return mask.sum(1).to(u.dtype), h
    with _launch(u, w, idx, g, ptr, src) as (un, wn, idx_n, gn, ptr_n, src_n):
        count = np.empty_like(un)
        h = np.empty_like(un)
        _active_counts(un, wn, idx_n, count)
        _masked_reverse_sum(un, wn, gn, ptr_n, src_n, h)
        return torch.from_numpy(count), torch.from_numpy(h)


def neighbour_sum(v, idx):
    """``sum_k v[idx[i, k]]``: v (R, C) float, idx (R, k) int64 -> (R, C)."""
    if not use_kernels(v):
        return v.index_select(0, idx.reshape(-1)).view(idx.shape[0], idx.shape[1], -1).sum(1)
    with _launch(v, idx) as (vn, idx_n):
        out = np.empty_like(vn)
        _neighbour_sum(vn, idx_n, out)
        return torch.from_numpy(out)


def reverse_sum(c, idx, ptr, src):
    """Per row j, ``sum`` over the rows i that have j as a neighbour of ``c[i]``.

    Args:
        c: (R, C) float; idx: (R, k) int64; ptr, src: :func:`reverse_lists` of idx.

    Returns:
        (R, C) float.

    """
    if not use_kernels(c):
        k = idx.shape[1]
        return torch.zeros_like(c).index_add_(0, idx.reshape(-1),
                                              c.repeat_interleave(k, dim=0))
    with _launch(c, ptr, src) as (cn, ptr_n, src_n):
        out = np.empty_like(cn)
        _reverse_sum(cn, ptr_n, src_n, out)
        return torch.from_numpy(out)


def channel_moments(h):
    """Mean and biased variance per channel over all samples and points (two passes).

    Args:
        h: (B, N, C) float.

    Returns:
        mean, var: (C,) float.

    """
    if not use_kernels(h):
        var, mean = torch.var_mean(h.reshape(-1, h.shape[-1]), dim=0, correction=0)
        return mean, var
    with _launch(h) as (hn,):
        count = h.shape[0] * h.shape[1]
        part = np.empty((h.shape[0], h.shape[2]), dtype=hn.dtype)
        _sample_moments(hn, np.zeros(h.shape[2], dtype=hn.dtype), False, part)
        mean = part.sum(0, dtype=np.float64) / count  # (C,)
        mean = mean.astype(hn.dtype)
        _sample_moments(hn, mean, True, part)
        var = (part.sum(0, dtype=np.float64) / count).astype(hn.dtype)
        return torch.from_numpy(mean), torch.from_numpy(var)


def pool_relu_mean(h, a, b):
    """``mean_i relu(a * h[s, i] + b)``: h (B, N, C) float, a, b (C,) -> (B, C)."""
    if not use_kernels(h):
        return torch.relu(h * a + b).mean(1)
    with _launch(h, a, b) as (hn, an, bn):
        out = np.empty((h.shape[0], h.shape[2]), dtype=hn.dtype)
        _pool_relu_mean(hn, an, bn, out)
        return torch.from_numpy(out)


def pool_relu_sums(h, a, b, g, mean):
    """Sums over samples and points of ``G = [a h + b > 0] g`` and of ``G (h - mean)``.

    Args:
        h: (B, N, C) float; a, b, mean: (C,) float; g: (B, C) float, the gradient each
            active point of sample s receives (the pooled gradient over N).

    Returns:
        s1, s2: (C,) float.

    """
    if not use_kernels(h):
        active = (h * a + b > 0) * g[:, None, :]  # (B, N, C)
        return active.sum((0, 1)), (active * (h - mean)).sum((0, 1))
    with _launch(h, a, b, g, mean) as (hn, an, bn, gn, mean_n):
        s1 = np.empty(g.shape, dtype=hn.dtype)
        s2 = np.empty(g.shape, dtype=hn.dtype)
        _pool_relu_sums(hn, an, bn, gn, mean_n, s1, s2)
        return torch.from_numpy(s1).sum(0), torch.from_numpy(s2).sum(0)


def pool_relu_grad(h, a, b, g, mean, p, q):
    """``a * ([a h + b > 0] g - p - (h - mean) q)`` per point: (B, N, C) float.

    Args:
        h: (B, N, C) float.
        a: (C,) float, the batch norm's scale ``gamma / std``.
        b: (C,) float, its shift ``beta - a mean``.
        g: (B, C) float, the gradient each active point of sample s receives.
        mean: (C,) float, the normalising mean.
        p: (C,) float, the mean of G over all points (0 with fixed statistics).
        q: (C,) float, ``rstd^2`` times the mean of ``G (h - mean)`` (0 likewise).

    """
    if not use_kernels(h):
        return a * ((h * a + b > 0) * g[:, None, :] - p - (h - mean) * q)
    with _launch(h, a, b, g, mean, p, q) as arrays:
        out = np.empty_like(arrays[0])
        _pool_relu_grad(*arrays, out)
        return torch.from_numpy(out)


def warm_up():
    """Compile (or load from Numba's cache) every float32 kernel on tiny inputs.

    The first call of a kernel compiles it (a few seconds in all, once per machine with the
    on-disk cache); an estimator calls this at start-up so that no frame waits for it.
    """
    if not HAVE_NUMBA:
        return
    g = torch.Generator().manual_seed(0)
    v = torch.randn(4, 2, generator=g)
    idx = k_nearest(v[None], 2)[0]
    ptr, src = reverse_lists(idx)
    relu_mean(v, v, idx)
    relu_backward_sums(v, v, idx, v, ptr, src)
    neighbour_sum(v, idx)
    reverse_sum(v, idx, ptr, src)
    h, c = v[None], v[0]
    channel_moments(h)
    pool_relu_mean(h, c, c)
    pool_relu_sums(h, c, c, v[:1], c)
    pool_relu_grad(h, c, c, v[:1], c, c, c)
