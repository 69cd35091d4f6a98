# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.model.kernels and cloudaae_ros.model.fused_ops.

The Numba kernels are checked against their PyTorch fallbacks (and ``k_nearest`` against
``torch.topk``, ``reverse_lists`` against a stable argsort); the fused batch norm + ReLU +
mean operations against their autograd references (outputs, gradients, running statistics)
and against finite differences; the whole encoder through the fused path against the naive
path.
"""

import copy
import re

import numpy as np
import pytest
import torch
from torch import nn

from cloudaae_ros.model import fused_ops, kernels, network
from cloudaae_ros.model.network import CloudAAE, NetworkConfig

DTYPES = [torch.float32, torch.float64]
needs_numba = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason='numba is not installed')
R, K, C = 300, 10, 16  # edge rows (3 samples of 100 points), neighbours, channels
POOL = (4, 50, 32)  # pooled point features (B, N, C)


def _close(got, want, dtype, rel=None):
    """Assert ``got`` equals ``want`` to a tolerance relative to ``want``'s magnitude."""
    rel = rel if rel is not None else (1e-4 if dtype == torch.float32 else 1e-10)
    assert got.dtype == want.dtype and got.shape == want.shape
    scale = max(float(want.detach().abs().max()), 1e-30)
    torch.testing.assert_close(got, want, rtol=rel, atol=rel * scale)


def _fallback(monkeypatch, fn, *args):
    """``fn(*args)`` with the Numba kernels switched off (the PyTorch expressions)."""
    with monkeypatch.context() as m:
        m.setattr(kernels, 'HAVE_NUMBA', False)
        assert not kernels.use_kernels(*[a for a in args if torch.is_tensor(a)])
        return fn(*args)


def _stacked_knn(gen, dtype, b=3, n=100, k=K, c_feat=6):
    """Neighbour rows of ``b`` samples of ``n`` points, stacked: (b n, k) int64."""
    feats = torch.randn(b, n, c_feat, generator=gen, dtype=dtype)
    idx = kernels.k_nearest(feats, k)
    return (idx + torch.arange(b)[:, None, None] * n).reshape(b * n, k)


def _edge_inputs(dtype, seed):
    gen = torch.Generator().manual_seed(seed)
    idx = _stacked_knn(gen, dtype)
    v = torch.randn(R, C, generator=gen, dtype=dtype)
    c = torch.randn(R, C, generator=gen, dtype=dtype) * 0.7 + 0.3
    return gen, idx, v, c


# ----------------------------------------------------------------------------- kernels


@needs_numba
@pytest.mark.parametrize('dtype', DTYPES)
def test_k_nearest_equals_topk_and_fallback(dtype, monkeypatch):
    gen = torch.Generator().manual_seed(10)
    feats = torch.randn(4, 50, 6, generator=gen, dtype=dtype)
    k = 10
    d2 = torch.cdist(feats.double(), feats.double()) ** 2  # (4, 50, 50)
    ranked = d2.sort(-1).values[..., :k + 1]
    # Tie-free data: consecutive distances among the k + 1 nearest are well apart, so the
    # float32 rounding of the two distance formulas cannot reorder them.
    assert float((ranked[..., 1:] - ranked[..., :-1]).min()) > 1e-4
    assert kernels.use_kernels(feats)
    idx = kernels.k_nearest(feats, k)
    assert idx.shape == (4, 50, k) and idx.dtype == torch.int64
    ref = d2.topk(k, dim=-1, largest=False).indices  # smallest first
    assert torch.equal(idx, ref)
    assert torch.equal(idx[..., 0], torch.arange(50).expand(4, 50))  # itself, first
    assert torch.equal(_fallback(monkeypatch, kernels.k_nearest, feats, k), idx)


@needs_numba
def test_k_nearest_breaks_ties_to_the_lower_index():
    # Points 1, 2 and 3 are all at distance 1 from point 0; the kernel keeps 1 and 2.
    pts = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [5.0, 5.0]]])
    assert kernels.k_nearest(pts, 3)[0, 0].tolist() == [0, 1, 2]


def test_reverse_lists_small_case():
    # Row 0 is a neighbour of rows 0, 1, 2; row 3 of none.
    idx = torch.tensor([[0, 1], [0, 1], [0, 2], [2, 0]])
    ptr, src = kernels.reverse_lists(idx)
    assert ptr.tolist() == [0, 4, 6, 8, 8]
    assert src.tolist() == [0, 1, 2, 3, 0, 1, 2, 3]


def test_reverse_lists_match_stable_argsort(monkeypatch):
    gen, idx, _, _ = _edge_inputs(torch.float64, 11)
    ptr, src = kernels.reverse_lists(idx)
    flat = idx.reshape(-1).numpy()
    assert ptr.shape == (R + 1,) and src.shape == (R * K,)
    assert ptr.dtype == src.dtype == torch.int64
    deg = np.array([(flat == j).sum() for j in range(R)])  # in-degree per row
    assert deg.min() != deg.max()  # kNN in-degrees vary
    assert np.array_equal(np.diff(ptr.numpy()), deg) and ptr[0] == 0
    assert np.array_equal(src.numpy(), np.argsort(flat, kind='stable') // K)
    for j in (0, 57, R - 1):  # the rows grouped under j are those with j as a neighbour
        assert sorted(src[ptr[j]:ptr[j + 1]].tolist()) \
            == [i for i in range(R) if j in idx[i].tolist()]
    ptr_f, src_f = _fallback(monkeypatch, kernels.reverse_lists, idx)
    assert torch.equal(ptr_f, ptr) and torch.equal(src_f, src)


@needs_numba
@pytest.mark.parametrize('dtype', DTYPES)
def test_edge_kernels_equal_fallback(dtype, monkeypatch):
    gen, idx, u, w = _edge_inputs(dtype, 12)
    g = torch.randn(R, C, generator=gen, dtype=dtype)
    ptr, src = kernels.reverse_lists(idx)
    assert kernels.use_kernels(u, w, g)

    got = kernels.relu_mean(u, w, idx)
    want = _fallback(monkeypatch, kernels.relu_mean, u, w, idx)
    assert 0.2 < float((got > 0).double().mean()) < 1.0  # a mix of active and dead edges
    _close(got, want, dtype)

    count, h = kernels.relu_backward_sums(u, w, idx, g, ptr, src)
    count_f, h_f = _fallback(monkeypatch, kernels.relu_backward_sums, u, w, idx, g, ptr, src)
    assert count.dtype == dtype and torch.equal(count, count_f)
    assert bool((count == 0).any()) and bool((count == K).any())  # all counts occur
    _close(h, h_f, dtype)

    _close(kernels.neighbour_sum(u, idx),
           _fallback(monkeypatch, kernels.neighbour_sum, u, idx), dtype)
    _close(kernels.reverse_sum(w, idx, ptr, src),
           _fallback(monkeypatch, kernels.reverse_sum, w, idx, ptr, src), dtype)


@needs_numba
@pytest.mark.parametrize('dtype', DTYPES)
def test_pool_kernels_equal_fallback(dtype, monkeypatch):
    gen = torch.Generator().manual_seed(13)
    b, n, c_n = POOL
    h = torch.randn(POOL, generator=gen, dtype=dtype) * 2.0 + 1.0
    a = torch.randn(c_n, generator=gen, dtype=dtype)
    beta = torch.randn(c_n, generator=gen, dtype=dtype)
    g = torch.randn(b, c_n, generator=gen, dtype=dtype)
    mean = torch.randn(c_n, generator=gen, dtype=dtype)
    p = torch.randn(c_n, generator=gen, dtype=dtype)
    q = torch.randn(c_n, generator=gen, dtype=dtype)
    assert kernels.use_kernels(h)

    mean_k, var_k = kernels.channel_moments(h)
    mean_f, var_f = _fallback(monkeypatch, kernels.channel_moments, h)
    _close(mean_k, mean_f, dtype)
    _close(var_k, var_f, dtype)
    flat = h.double().reshape(-1, c_n)  # and against the definition in float64
    _close(var_k.double(), flat.var(0, correction=0), torch.float64, rel=1e-5)

    _close(kernels.pool_relu_mean(h, a, beta),
           _fallback(monkeypatch, kernels.pool_relu_mean, h, a, beta), dtype)
    s1, s2 = kernels.pool_relu_sums(h, a, beta, g, mean)
    s1_f, s2_f = _fallback(monkeypatch, kernels.pool_relu_sums, h, a, beta, g, mean)
    assert s1.shape == s2.shape == (c_n,)
    _close(s1, s1_f, dtype)
    _close(s2, s2_f, dtype)
    _close(kernels.pool_relu_grad(h, a, beta, g, mean, p, q),
           _fallback(monkeypatch, kernels.pool_relu_grad, h, a, beta, g, mean, p, q), dtype)


def test_use_kernels_needs_float32_or_float64():
    assert kernels.use_kernels(torch.zeros(2, 2)) == kernels.HAVE_NUMBA
    assert not kernels.use_kernels(torch.zeros(2, 2, dtype=torch.bfloat16))
    assert not kernels.use_kernels(torch.zeros(2, 2, dtype=torch.float16))


# --------------------------------------------------------------------------- fused ops

# (training, momentum, track_running_stats)
BN_MODES = {'train': (True, 0.1, True), 'eval': (False, 0.1, True),
            'cumulative': (True, None, True), 'untracked_eval': (False, 0.1, False)}


def _bn_pair(c_n, dtype, gen, mode):
    """Two BatchNorm1d with the same non-trivial state (weight, bias, running stats)."""
    training, momentum, track = BN_MODES[mode]
    bn = nn.BatchNorm1d(c_n, momentum=momentum, track_running_stats=track).to(dtype)
    with torch.no_grad():
        bn.weight.copy_(torch.randn(c_n, generator=gen, dtype=dtype) * 0.8 + 0.5)
        bn.bias.copy_(torch.randn(c_n, generator=gen, dtype=dtype) * 0.5)
        if track:
            bn.running_mean.copy_(torch.randn(c_n, generator=gen, dtype=dtype) * 0.3)
            bn.running_var.copy_(torch.rand(c_n, generator=gen, dtype=dtype) * 1.5 + 0.5)
            bn.num_batches_tracked.fill_(3)
    twin = nn.BatchNorm1d(c_n, momentum=momentum, track_running_stats=track).to(dtype)
    twin.load_state_dict(bn.state_dict())
    bn.train(training)
    twin.train(training)
    return bn, twin


def _check_bn_state(bn, twin, dtype, before):
    """Running statistics equal; in training with tracking they moved from ``before``."""
    state, ref = bn.state_dict(), twin.state_dict()
    assert state.keys() == ref.keys()
    for name in state:
        if name == 'num_batches_tracked':
            assert torch.equal(state[name], ref[name])
        elif name.startswith('running'):
            _close(state[name], ref[name], dtype)
    if bn.track_running_stats:
        moved = not torch.equal(bn.running_mean, before['running_mean'])
        assert moved == bn.training
        assert int(bn.num_batches_tracked) == int(before['num_batches_tracked']) \
            + (2 if bn.training else 0)


@pytest.mark.parametrize('use_numba', [True, False])
@pytest.mark.parametrize('mode', sorted(BN_MODES))
@pytest.mark.parametrize('dtype', DTYPES)
def test_edge_bn_relu_mean_equals_naive(dtype, mode, use_numba, monkeypatch):
    if use_numba and not kernels.HAVE_NUMBA:
        pytest.skip('numba is not installed')
    if not use_numba:
        monkeypatch.setattr(kernels, 'HAVE_NUMBA', False)
    gen, idx, _, _ = _edge_inputs(dtype, 20)
    bn, twin = _bn_pair(C, dtype, gen, mode)
    before = copy.deepcopy(bn.state_dict())
    for _ in range(2):  # two batches: the running update (cumulative: 1/n) twice
        v = (torch.randn(R, C, generator=gen, dtype=dtype) + 0.2).requires_grad_()
        c = (torch.randn(R, C, generator=gen, dtype=dtype) * 0.7 - 0.1).requires_grad_()
        gy = torch.randn(R, C, generator=gen, dtype=dtype)
        y = fused_ops.edge_bn_relu_mean(v, c, idx, bn)
        y_ref = fused_ops.edge_bn_relu_mean_naive(v, c, idx, twin)
        _close(y, y_ref, dtype)
        assert 0.01 < float((y == 0).double().mean()) < 0.5  # some (row, channel) all dead
        grads = torch.autograd.grad(y, (v, c, bn.weight, bn.bias), gy)
        grads_ref = torch.autograd.grad(y_ref, (v, c, twin.weight, twin.bias), gy)
        for got, want in zip(grads, grads_ref):
            _close(got, want, dtype)
    _check_bn_state(bn, twin, dtype, before)


@pytest.mark.parametrize('use_numba', [True, False])
@pytest.mark.parametrize('mode', sorted(BN_MODES))
@pytest.mark.parametrize('dtype', DTYPES)
def test_pool_bn_relu_mean_equals_naive(dtype, mode, use_numba, monkeypatch):
    if use_numba and not kernels.HAVE_NUMBA:
        pytest.skip('numba is not installed')
    if not use_numba:
        monkeypatch.setattr(kernels, 'HAVE_NUMBA', False)
    gen = torch.Generator().manual_seed(21)
    bn, twin = _bn_pair(POOL[2], dtype, gen, mode)
    before = copy.deepcopy(bn.state_dict())
    for _ in range(2):
        h = (torch.randn(POOL, generator=gen, dtype=dtype) * 1.5 + 0.5).requires_grad_()
        gy = torch.randn(POOL[0], POOL[2], generator=gen, dtype=dtype)
        y = fused_ops.pool_bn_relu_mean(h, bn)
        y_ref = fused_ops.pool_bn_relu_mean_naive(h, twin)
        _close(y, y_ref, dtype)
        grads = torch.autograd.grad(y, (h, bn.weight, bn.bias), gy)
        grads_ref = torch.autograd.grad(y_ref, (h, twin.weight, twin.bias), gy)
        for got, want in zip(grads, grads_ref):
            _close(got, want, dtype)
    _check_bn_state(bn, twin, dtype, before)


def test_pool_bn_relu_mean_takes_non_contiguous_input():
    gen = torch.Generator().manual_seed(22)
    bn, twin = _bn_pair(8, torch.float64, gen, 'train')
    h = torch.randn(8, 20, 3, generator=gen, dtype=torch.float64).permute(2, 1, 0)
    assert not h.is_contiguous()
    _close(fused_ops.pool_bn_relu_mean(h, bn), fused_ops.pool_bn_relu_mean_naive(h, twin),
           torch.float64)


def _as_bn(weight, bias, mode):
    """A fresh BatchNorm1d whose affine parameters are the given (gradcheck) tensors."""
    training, momentum, track = BN_MODES[mode]
    bn = nn.BatchNorm1d(weight.shape[0], momentum=momentum,
                        track_running_stats=track).double()
    if track:
        bn.running_mean.copy_(torch.linspace(-0.3, 0.4, weight.shape[0]))
        bn.running_var.copy_(torch.linspace(0.6, 1.7, weight.shape[0]))
    del bn.weight, bn.bias
    bn.weight, bn.bias = weight, bias
    return bn.train(training)


@pytest.mark.parametrize('mode', ['train', 'eval'])
def test_edge_bn_relu_mean_gradcheck(mode):
    gen = torch.Generator().manual_seed(30)
    idx = _stacked_knn(gen, torch.float64, b=2, n=8, k=3, c_feat=3)  # (16, 3)
    v, c = (torch.randn(16, 4, generator=gen, dtype=torch.float64, requires_grad=True)
            for _ in range(2))
    weight = (torch.rand(4, generator=gen, dtype=torch.float64) + 0.5).requires_grad_()
    bias = (torch.randn(4, generator=gen, dtype=torch.float64) * 0.3).requires_grad_()

    def f(v, c, weight, bias):
        return fused_ops.edge_bn_relu_mean(v, c, idx, _as_bn(weight, bias, mode))

    assert torch.autograd.gradcheck(f, (v, c, weight, bias))


@pytest.mark.parametrize('mode', ['train', 'eval'])
def test_pool_bn_relu_mean_gradcheck(mode):
    gen = torch.Generator().manual_seed(31)
    h = torch.randn(3, 6, 4, generator=gen, dtype=torch.float64, requires_grad=True)
    weight = (torch.rand(4, generator=gen, dtype=torch.float64) + 0.5).requires_grad_()
    bias = (torch.randn(4, generator=gen, dtype=torch.float64) * 0.3).requires_grad_()

    def f(h, weight, bias):
        return fused_ops.pool_bn_relu_mean(h, _as_bn(weight, bias, mode))

    assert torch.autograd.gradcheck(f, (h, weight, bias))


def test_edge_bn_relu_mean_errors():
    _, idx, v, c = _edge_inputs(torch.float32, 40)
    bn = nn.BatchNorm1d(C)

    def shapes(*arrays):
        return re.escape(f'v and c must be (R, C) and idx (R, k), got {arrays[0]}, '
                         f'{arrays[1]} and {arrays[2]}')

    with pytest.raises(ValueError, match=shapes((300, 16), (300, 8), (300, 10))):
        fused_ops.edge_bn_relu_mean(v, c[:, :8], idx, bn)
    with pytest.raises(ValueError, match=shapes((300, 16, 1), (300, 16, 1), (300, 10))):
        fused_ops.edge_bn_relu_mean(v[..., None], c[..., None], idx, bn)
    with pytest.raises(ValueError, match=shapes((300, 16), (300, 16), (299, 10))):
        fused_ops.edge_bn_relu_mean(v, c, idx[1:], bn)
    with pytest.raises(ValueError, match=shapes((300, 16), (300, 16), (3000,))):
        fused_ops.edge_bn_relu_mean(v, c, idx.reshape(-1), bn)
    for bad in (nn.BatchNorm1d(8), nn.BatchNorm1d(C, affine=False), nn.BatchNorm2d(C)):
        with pytest.raises(ValueError,
                           match='bn must be an affine BatchNorm1d over 16 channels'):
            fused_ops.edge_bn_relu_mean(v, c, idx, bad)
    assert int(nn.BatchNorm1d(8).num_batches_tracked) == 0  # nothing counted before checks


def test_pool_bn_relu_mean_errors():
    h = torch.zeros(POOL)
    with pytest.raises(ValueError, match=re.escape('h must be (B, N, C), got (200, 32)')):
        fused_ops.pool_bn_relu_mean(h.reshape(200, 32), nn.BatchNorm1d(32))
    bad = nn.BatchNorm1d(16)
    with pytest.raises(ValueError, match='bn must be an affine BatchNorm1d over 32 channels'):
        fused_ops.pool_bn_relu_mean(h, bad)
    assert int(bad.num_batches_tracked) == 0  # rejected before the batch was counted


# ----------------------------------------------------------------------- whole network

NET = NetworkConfig(num_classes=3, n_points=32, n_target=64, k=5, edge_channels=(8, 8, 16),
                    latent_size=32, decoder_hidden=(32,), head_hidden=(16, 8))


def _net_inputs(dtype, b=4, seed=50):
    gen = torch.Generator().manual_seed(seed)
    pts = torch.randn(b, NET.n_points, 3, generator=gen, dtype=dtype) * 0.05
    onehot = torch.zeros(b, NET.n_points, NET.num_classes, dtype=dtype)
    onehot[torch.arange(b), :, torch.arange(b) % NET.num_classes] = 1.0
    return torch.cat([pts, onehot], -1), gen


def _encode_with_grads(net, x, gy):
    """encode(x) and the gradients of ``(z * gy).sum()`` for the encoder parameters."""
    params = [p for name, p in net.named_parameters() if name.startswith(('edges', 'point'))]
    z = net.encode(x)
    return z, torch.autograd.grad(z, params, gy)


def test_network_fused_path_equals_naive_path(monkeypatch):
    # network.py must bind the fused ops by these names for the monkeypatch to reach them.
    assert network.edge_bn_relu_mean is fused_ops.edge_bn_relu_mean
    assert network.pool_bn_relu_mean is fused_ops.pool_bn_relu_mean
    torch.manual_seed(51)
    net = CloudAAE(NET).double()
    twin = copy.deepcopy(net)
    x, gen = _net_inputs(torch.float64)
    gy = torch.randn(x.shape[0], NET.latent_size, generator=gen, dtype=torch.float64)
    z, grads = _encode_with_grads(net, x, gy)

    calls = []

    def counted(fn):
        def wrapper(*args):
            calls.append(fn.__name__)
            return fn(*args)
        return wrapper

    monkeypatch.setattr(network, 'edge_bn_relu_mean',
                        counted(fused_ops.edge_bn_relu_mean_naive))
    monkeypatch.setattr(network, 'pool_bn_relu_mean',
                        counted(fused_ops.pool_bn_relu_mean_naive))
    z_ref, grads_ref = _encode_with_grads(twin, x, gy)
    assert calls == ['edge_bn_relu_mean_naive'] * 3 + ['pool_bn_relu_mean_naive']
    _close(z, z_ref, torch.float64)
    assert len(grads) == 3 * 3 + 3 and all(float(g.abs().max()) > 0 for g in grads)
    for got, want in zip(grads, grads_ref):
        _close(got, want, torch.float64)
    for (name, got), want in zip(net.state_dict().items(), twin.state_dict().values()):
        if 'running' in name or 'num_batches' in name:
            assert torch.allclose(got, want, rtol=1e-10, atol=1e-12), name


def test_network_bf16_point_layer_is_close_to_fp32():
    torch.manual_seed(52)
    net = CloudAAE(NET)
    twin = copy.deepcopy(net)
    twin.bf16_point_mlp = True
    x, gen = _net_inputs(torch.float32)
    gy = torch.randn(x.shape[0], NET.latent_size, generator=gen)
    z, grads = _encode_with_grads(net, x, gy)
    z16, grads16 = _encode_with_grads(twin, x, gy)
    assert z16.dtype == torch.float32
    z, z16 = z.detach(), z16.detach()
    err = float((z16 - z).abs().max() / z.abs().max())
    # bfloat16 keeps 8 bits of mantissa (relative rounding 2^-9 = 2e-3 per operand). The
    # measured error here is 5.2e-3 (2.4e-3 to 6.1e-3 over seven network seeds); the bf16
    # product did run (the error is far above float32 rounding).
    assert 1e-4 < err < 1e-2, err
    # The point layer's weight gradient (its backward product is in bfloat16 too), relative
    # in norm: 9.3e-3 measured (6.5e-3 to 3.2e-2 over the seeds; the largest element error
    # is noisier, up to 0.1).
    w_err = float((grads16[-3] - grads[-3]).norm() / grads[-3].norm())
    assert 1e-4 < w_err < 5e-2, w_err


@pytest.mark.parametrize('use_numba', [True, False])
def test_k_nearest_refuses_more_neighbours_than_points(use_numba, monkeypatch):
    monkeypatch.setattr(kernels, 'HAVE_NUMBA', use_numba and kernels.HAVE_NUMBA)
    with pytest.raises(ValueError, match=r'1 <= k <= N, got \(1, 5, 3\) and k=7'):
        kernels.k_nearest(torch.randn(1, 5, 3), 7)


def test_fused_ops_refuse_double_backward():
    g = torch.Generator().manual_seed(9)
    v = torch.randn(20, 4, generator=g, dtype=torch.float64, requires_grad=True)
    c = torch.randn(20, 4, generator=g, dtype=torch.float64)
    idx = kernels.k_nearest(v.detach()[None], 3)[0]
    bn = nn.BatchNorm1d(4).double()
    y = fused_ops.edge_bn_relu_mean(v, c, idx, bn)
    dv, = torch.autograd.grad((y ** 2).sum(), v, create_graph=True)
    with pytest.raises(RuntimeError, match='differentiat|require grad'):
        torch.autograd.grad((dv ** 2).sum(), v)
    h = torch.randn(2, 6, 4, generator=g, dtype=torch.float64, requires_grad=True)
    z = fused_ops.pool_bn_relu_mean(h, bn)
    dh, = torch.autograd.grad((z ** 2).sum(), h, create_graph=True)
    with pytest.raises(RuntimeError, match='differentiat|require grad'):
        torch.autograd.grad((dh ** 2).sum(), h)


def test_batch_statistics_need_two_values():
    bn = nn.BatchNorm1d(3)
    with pytest.raises(ValueError, match='more than 1 edge per channel'):
        fused_ops.edge_bn_relu_mean(torch.randn(1, 3), torch.randn(1, 3),
                                    torch.zeros(1, 1, dtype=torch.int64), bn)
    with pytest.raises(ValueError, match='more than 1 point per channel'):
        fused_ops.pool_bn_relu_mean(torch.randn(1, 1, 3), bn)
    bn.eval()  # running statistics: one value is fine
    assert fused_ops.pool_bn_relu_mean(torch.randn(1, 1, 3), bn).shape == (1, 3)


def test_edge_op_refuses_out_of_range_neighbours():
    bn = nn.BatchNorm1d(3)
    v = torch.randn(4, 3)
    with pytest.raises(ValueError, match=r'indexing rows 0..3, got torch.int64 on cpu, -1..5'):
        fused_ops.edge_bn_relu_mean(v, v, torch.tensor([[0, 5], [1, 2], [-1, 0], [3, 1]]), bn)
    with pytest.raises(ValueError, match='idx must be int64'):
        fused_ops.edge_bn_relu_mean(v, v, torch.zeros(4, 2, dtype=torch.int32), bn)
    with pytest.raises(ValueError, match=r'int64 rows in 0..3, got torch.int64 0..9'):
        kernels.reverse_lists(torch.tensor([[0, 9], [1, 2], [0, 0], [3, 1]]))


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason='needs Numba')
def test_kernels_survive_concurrent_callers():
    # Numba's work-queue layer aborts the process on concurrent launches; the wrappers
    # serialise them. A subprocess, so that a failure cannot take the test run down.
    code = '''
import threading, torch
from cloudaae_ros.model import kernels
g = torch.Generator().manual_seed(0)
u = torch.randn(3000, 16, generator=g)
idx = torch.randint(0, 3000, (3000, 8), generator=g)
ref = kernels.relu_mean(u, u, idx)
bad = []
def work():
    for _ in range(30):
        if not torch.equal(kernels.relu_mean(u, u, idx), ref):
            bad.append(1)
threads = [threading.Thread(target=work) for _ in range(4)]
[t.start() for t in threads]
[t.join() for t in threads]
print('mismatches', len(bad))
'''
    import subprocess
    import sys
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-800:]
    assert 'mismatches 0' in done.stdout


def test_compile_model_marks_the_kernels_entry_points_for_torch_compile(monkeypatch):
    """compile_model applies torch.compiler.disable to the entry points, once; calls use it."""
    compiled = []
    monkeypatch.setattr(torch, 'compile', lambda model: compiled.append(model) or 'compiled')
    entry = fused_ops.edge_bn_relu_mean
    before = entry._eager_impl[0]
    try:
        entry._eager_impl[0] = entry.__wrapped__
        model = torch.nn.Linear(2, 2)
        assert fused_ops.compile_model(model) == 'compiled' and compiled == [model]
        marked = entry._eager_impl[0]
        assert marked is not entry.__wrapped__ and marked._torchdynamo_disable
        fused_ops.compile_model(model)
        assert entry._eager_impl[0] is marked  # marked once
        entry._eager_impl[0] = lambda *args, **kwargs: ('called', args)
        assert entry(1, 2) == ('called', (1, 2))  # the entry point calls what is marked
    finally:
        entry._eager_impl[0] = before
