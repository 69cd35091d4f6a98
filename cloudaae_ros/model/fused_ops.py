# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""EdgeConv's per-edge batch norm, ReLU and neighbour mean as one memory-lean operation.

An EdgeConv layer's edge feature is ``e_ik = v_j + c_i`` with ``j = idx[i, k]`` (the
neighbour term ``v = x W_b^T`` and the centre term ``c = x (W_a - W_b)^T``); the layer
returns ``y_i = mean_k relu(BN(e_ik))``. Written with autograd, about twenty passes go over
the (rows, k, C) edge tensor and several copies of it are kept for the backward pass.

:func:`edge_bn_relu_mean` computes the same function with compact (rows, C) tensors
wherever the maths allows:

- the batch statistics of ``e`` are sums over points: with ``deg_j`` the number of edges
  that point at ``j`` and ``S_i = sum_k v_j``,
  ``sum e = k sum c + sum deg v`` and ``sum e^2 = k sum c^2 + 2 sum c S + sum deg v^2``
  (evaluated about the means, so float32 does not cancel);
- the backward pass needs the ReLU mask only through ``G_ik = mask_ik g_i``, its sums over
  k and over the edges that point at each ``j``; the batch-norm terms then reduce to
  compact sums again.

The per-edge loops are the compiled kernels of ``kernels`` (no edge tensor is formed
or saved); :func:`edge_bn_relu_mean_naive` is the autograd reference the tests compare
against.
"""

import functools

import torch

from cloudaae_ros.model.kernels import (channel_moments, neighbour_sum, pool_relu_grad,
                                        pool_relu_mean,
                                        pool_relu_sums, relu_backward_sums, relu_mean,
                                        reverse_lists, reverse_sum)


_EAGER = []  # the entry points to the Numba kernels, see :func:`compile_model`


def _eager(fn):
    """Mark ``fn`` as an entry point torch.compile must call, not trace.

    ``torch.compiler.disable`` imports ``torch._dynamo`` (2.6 s on the shared CPU) as it
    decorates, so every process that only runs the network would pay for it: the mark is
    applied by :func:`compile_model`, when a model is compiled.
    """
    impl = [fn]

    @functools.wraps(fn)
    def call(*args, **kwargs):
        return impl[0](*args, **kwargs)
    call._eager_impl = impl
    _EAGER.append(call)
    return call


def compile_model(model):
    """Return ``torch.compile(model)``, the fused kernels one clean graph break each.

    Use it instead of a bare ``torch.compile`` on a network with these operations.
    """
    for call in _EAGER:
        if call._eager_impl[0] is call.__wrapped__:
            call._eager_impl[0] = torch.compiler.disable(call.__wrapped__)
    return torch.compile(model)


def _outputs(ctx, batch_stats, y, mean, var):
    """A fused forward's outputs: y, and the statistics used (copies, not differentiable)."""
    ctx.batch_stats = batch_stats
    mean, var = mean.detach().clone(), var.detach().clone()
    ctx.mark_non_differentiable(mean, var)
    return y, mean, var


class _EdgeNormReluMean(torch.autograd.Function):
    """Autograd of the fused operation; see the module docstring for the maths."""

    @staticmethod
    def forward(ctx, v, c, gamma, beta, idx, batch_stats, mean, var, eps, needs_grad):
        rows, k = idx.shape
        m_edges = rows * k
        ptr = src = deg = None
        if batch_stats or needs_grad:  # inference with running statistics needs neither
            ptr, src = reverse_lists(idx)
            deg = (ptr[1:] - ptr[:-1]).to(v.dtype)  # (R,): edges that point at each row
        if batch_stats:
            mc = c.mean(0)  # (C,)
            mv = (deg[:, None] * v).sum(0) / m_edges  # (C,)
            mean = mc + mv
            v0, c0 = v - mv, c - mc
            s0 = neighbour_sum(v0, idx)  # (R, C): sum_k v0[idx]
            var = ((deg[:, None] * v0 * v0).sum(0) + 2.0 * (c0 * s0).sum(0)
                   + k * (c0 * c0).sum(0)) / m_edges  # (C,), biased
        rstd = torch.rsqrt(var + eps)
        a = gamma * rstd
        b = beta - a * mean
        u, w = v * a, c * a + b
        y = relu_mean(u, w, idx)
        if needs_grad and batch_stats:
            ctx.save_for_backward(v0, c0, s0, deg, u, w, idx, ptr, src, gamma, rstd)
        elif needs_grad:
            ctx.save_for_backward(v - mean, c, None, deg, u, w, idx, ptr, src, gamma, rstd)
        return _outputs(ctx, batch_stats, y, mean, var)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy, _gm, _gv):
        v0, c0, s0, deg, u, w, idx, ptr, src, gamma, rstd = ctx.saved_tensors
        rows, k = idx.shape
        m_edges = rows * k
        g = (gy * (1.0 / k)).contiguous()  # (R, C)
        # count: active edges per point and channel; h: per j, the sum of the gradient of
        # the active edges (i -> j), i.e. of G_ik = mask_ik g_i.
        count, h = relu_backward_sums(u, w, idx, g, ptr, src)
        gc = g * count  # (R, C): sum_k G_ik
        dbeta = gc.sum(0)  # (C,)
        # sum_ik G_ik (e_ik - mean) = sum_j v0_j h_j + sum_i c0_i gc_i (on the
        # running-statistics path v0 is v - mean and c0 is c alone).
        dgamma = rstd * ((v0 * h).sum(0) + (c0 * gc).sum(0))  # (C,)
        a = gamma * rstd
        if not ctx.batch_stats:  # fixed statistics: e -> BN(e) is affine per channel
            return h * a, gc * a, dgamma, dbeta, None, None, None, None, None, None
        t0 = reverse_sum(c0, idx, ptr, src)  # (R, C): sum over edges (i -> j) of c0_i
        mb, mg = dbeta / m_edges, dgamma * rstd / m_edges
        dc = a * (gc - k * mb - mg * (s0 + k * c0))
        dv = a * (h - deg[:, None] * mb - mg * (deg[:, None] * v0 + t0))
        return dv, dc, dgamma, dbeta, None, None, None, None, None, None


def _bn_factor(bn):
    """Count the batch and return the running-statistics update factor (0: none)."""
    if not (bn.training and bn.track_running_stats):
        return 0.0
    bn.num_batches_tracked.add_(1)
    return bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)


def _update_running(bn, factor, mean, var, count):
    """BatchNorm1d's running-statistics update (unbiased variance) from batch statistics."""
    if factor:
        with torch.no_grad():
            bn.running_mean.mul_(1.0 - factor).add_(mean, alpha=factor)
            bn.running_var.mul_(1.0 - factor).add_(var * (count / max(count - 1, 1)),
                                                   alpha=factor)


def _check_bn(bn, channels):
    if not isinstance(bn, torch.nn.BatchNorm1d) or not bn.affine \
            or bn.num_features != channels:
        raise ValueError(f'bn must be an affine BatchNorm1d over {channels} channels')


def _with_bn(bn, count, unit, apply):
    """Run a fused op with ``bn``'s semantics: batch or running statistics, the update.

    Args:
        bn: the (checked) BatchNorm1d.
        count: values per channel the batch statistics are taken over.
        unit: what those values are, for the error message (``edge``, ``point``).
        apply: ``f(batch_stats, mean, var) -> (y, mean, var)``: the op's Function, given
            the running statistics (or None) and returning the statistics it used.

    Returns:
        y.

    """
    batch_stats = bn.training or bn.running_mean is None
    if batch_stats and count < 2:
        raise ValueError(f'batch statistics need more than 1 {unit} per channel')
    factor = _bn_factor(bn)
    mean, var = (None, None) if batch_stats else (bn.running_mean, bn.running_var)
    y, mean, var = apply(batch_stats, mean, var)
    _update_running(bn, factor, mean, var, count)
    return y


@_eager  # Numba kernels: one clean graph break under torch.compile (compile_model)
def edge_bn_relu_mean(v, c, idx, bn):
    """``mean_k relu(bn(v[idx] + c))`` per point, with ``bn``'s training semantics.

    Args:
        v: (R, C) float: neighbour term per point (rows of all batch samples stacked).
        c: (R, C) float: centre term per point.
        idx: (R, k) int64: flat neighbour rows into ``v`` (distinct within a row).
        bn: torch.nn.BatchNorm1d over C channels (affine): batch statistics over all
            R * k edges in training mode (its running statistics are updated as
            BatchNorm1d does), its running statistics in eval mode.

    Returns:
        (R, C) float, same dtype as ``v``.

    """
    if v.ndim != 2 or c.shape != v.shape or idx.ndim != 2 or idx.shape[0] != v.shape[0]:
        raise ValueError(f'v and c must be (R, C) and idx (R, k), got {tuple(v.shape)}, '
                         f'{tuple(c.shape)} and {tuple(idx.shape)}')
    if idx.dtype != torch.int64 or idx.device != v.device or (
            idx.numel() and (idx.min() < 0 or idx.max() >= v.shape[0])):
        raise ValueError(f'idx must be int64 on {v.device} indexing rows 0..{v.shape[0] - 1}, '
                         f'got {idx.dtype} on {idx.device}'
                         + (f', {int(idx.min())}..{int(idx.max())}' if idx.numel() else ''))
    _check_bn(bn, v.shape[1])
    needs_grad = torch.is_grad_enabled() and any(
        t.requires_grad for t in (v, c, bn.weight, bn.bias))
    return _with_bn(bn, idx.numel(), 'edge', lambda batch_stats, mean, var:
                    _EdgeNormReluMean.apply(v, c, bn.weight, bn.bias, idx, batch_stats, mean,
                                            var, bn.eps, needs_grad))


class _PoolNormReluMean(torch.autograd.Function):
    """Autograd of :func:`pool_bn_relu_mean`."""

    @staticmethod
    def forward(ctx, h, gamma, beta, batch_stats, mean, var, eps):
        if batch_stats:
            mean, var = channel_moments(h)  # (C,) each
        rstd = torch.rsqrt(var + eps)
        a = gamma * rstd
        b = beta - a * mean
        y = pool_relu_mean(h, a, b)
        ctx.save_for_backward(h, a, b, mean, gamma, rstd)
        return _outputs(ctx, batch_stats, y, mean, var)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gy, _gm, _gv):
        h, a, b, mean, gamma, rstd = ctx.saved_tensors
        count = h.shape[0] * h.shape[1]
        g = (gy * (1.0 / h.shape[1])).contiguous()  # (B, C): per active point
        s1, s2 = pool_relu_sums(h, a, b, g, mean)  # dbeta, and dgamma / rstd
        zero = torch.zeros_like(s1)
        p, q = (s1 / count, s2 * rstd * rstd / count) if ctx.batch_stats else (zero, zero)
        dh = pool_relu_grad(h, a, b, g, mean, p, q)
        return dh, s2 * rstd, s1, None, None, None, None


@_eager
def pool_bn_relu_mean(h, bn):
    """``mean_i relu(bn(h[s, i]))`` per sample: batch norm over all points, then pooling.

    Args:
        h: (B, N, C) float point features.
        bn: affine torch.nn.BatchNorm1d over C (training: batch statistics over the
            B * N points and BatchNorm1d's running update; eval: running statistics).

    Returns:
        (B, C) float.

    """
    if h.ndim != 3:
        raise ValueError(f'h must be (B, N, C), got {tuple(h.shape)}')
    _check_bn(bn, h.shape[2])
    h = h.contiguous()
    return _with_bn(bn, h.shape[0] * h.shape[1], 'point', lambda batch_stats, mean, var:
                    _PoolNormReluMean.apply(h, bn.weight, bn.bias, batch_stats, mean, var,
                                            bn.eps))


def pool_bn_relu_mean_naive(h, bn):
    """Reference of :func:`pool_bn_relu_mean` under autograd."""
    return torch.relu(bn(h.reshape(-1, h.shape[-1])).reshape(h.shape)).mean(1)


def edge_bn_relu_mean_naive(v, c, idx, bn):
    """Reference of :func:`edge_bn_relu_mean`: the full edge tensor under autograd."""
    edge = v[idx] + c[:, None, :]  # (R, k, C)
    out = bn(edge.reshape(-1, edge.shape[-1])).reshape(edge.shape)
    return torch.relu(out).mean(1)
