# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.model.network: shapes, EdgeConv fast path, k-NN, config, overfitting."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from cloudaae_ros.model import network
from cloudaae_ros.model.losses import total_loss
from cloudaae_ros.model.network import (CloudAAE, EdgeConv, knn_indices, NetworkConfig)
from cloudaae_ros.data.synthesis import Synthesizer, YCBV_SYNTHESIS
from cloudaae_ros.training.config import batch_to_tensors
from reference_ops import edge_conv_naive

SMALL = NetworkConfig(n_points=64, n_target=64, latent_size=128, decoder_hidden=(256, 256),
                      head_hidden=(256, 128))


def _inputs(b, n, num_classes=21, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(b, n, 3, generator=g, dtype=dtype) * 0.05
    onehot = torch.zeros(b, n, num_classes, dtype=dtype)
    onehot[torch.arange(b), :, torch.arange(b) % num_classes] = 1.0
    return torch.cat([pts, onehot], -1)


def test_output_shapes_default_network():
    torch.manual_seed(0)
    net = CloudAAE()
    out = net(_inputs(2, 256))
    assert out['latent'].shape == (2, 1024)
    assert out['reconstruction'].shape == (2, 1024, 3)
    assert out['axis_angle'].shape == (2, 3)
    assert out['translation'].shape == (2, 3)
    assert all(v.dtype == torch.float32 and torch.all(torch.isfinite(v)) for v in out.values())
    # Paper sizes: EdgeConv 64, 64, 64, 128 with k = 10, 320 -> 1024 shared MLP.
    assert [e.linear.out_features for e in net.edges] == [64, 64, 64, 128]
    assert [e.k for e in net.edges] == [10] * 4
    assert net.point_mlp.in_features == 320 and net.point_mlp.out_features == 1024


def test_batch_of_one_in_eval_mode():
    torch.manual_seed(0)
    net = CloudAAE(SMALL)
    net(_inputs(4, 64))  # one training-mode pass fills the batch-norm statistics
    net.eval()
    with torch.no_grad():
        one = net(_inputs(1, 64, seed=3))
        both = net(torch.cat([_inputs(1, 64, seed=3), _inputs(1, 64, seed=4)]))
    assert one['reconstruction'].shape == (1, 64, 3)
    # Eval mode: a sample's output does not depend on the rest of the batch.
    torch.testing.assert_close(one['axis_angle'], both['axis_angle'][:1])
    torch.testing.assert_close(one['reconstruction'], both['reconstruction'][:1])


@pytest.mark.parametrize('train', [True, False])
def test_edge_conv_fast_equals_naive(train):
    torch.manual_seed(1)
    layer = EdgeConv(7, 16, k=5).double()
    layer.train(train)
    if not train:  # non-trivial running statistics
        layer.bn.running_mean.uniform_(-1, 1)
        layer.bn.running_var.uniform_(0.5, 2)
    x = torch.randn(3, 40, 7, dtype=torch.float64, requires_grad=True)
    fast = layer(x)
    naive = edge_conv_naive(layer, x)
    assert fast.shape == (3, 40, 16)
    torch.testing.assert_close(fast, naive, atol=1e-10, rtol=0)
    g_fast, = torch.autograd.grad(fast.sum(), x)
    g_naive, = torch.autograd.grad(naive.sum(), x)
    torch.testing.assert_close(g_fast, g_naive, atol=1e-10, rtol=0)


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_gather_matches_per_sample_indexing(dtype):
    # _gather (the CUDA path of EdgeConv and edge_conv_naive) flattens the batch with row
    # offsets; the reference indexes each sample on its own.
    g = torch.Generator().manual_seed(3)
    values = torch.randn(3, 30, 5, generator=g, dtype=dtype)
    idx = knn_indices(values, 7)
    v1 = values.clone().requires_grad_()
    v2 = values.clone().requires_grad_()
    out = network._gather(v1, idx)
    ref = torch.stack([v2[s][idx[s]] for s in range(3)])  # (3, 30, 7, 5)
    assert out.shape == (3, 30, 7, 5)
    assert torch.equal(out, ref)
    assert torch.equal(out[2, 4, 6], values[2, idx[2, 4, 6]])
    weight = torch.randn(out.shape, generator=g, dtype=dtype)
    (out * weight).sum().backward()
    (ref * weight).sum().backward()
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(v1.grad, v2.grad, atol=tol, rtol=tol)


def test_edge_conv_gradcheck():
    torch.manual_seed(4)
    layer = EdgeConv(4, 6, k=4).double()
    x = torch.randn(2, 12, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(layer, (x,))


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_knn_matches_brute_force_and_includes_self(dtype):
    g = torch.Generator().manual_seed(2)
    f = torch.randn(2, 50, 6, generator=g, dtype=dtype)
    idx = knn_indices(f, 10)
    assert idx.shape == (2, 50, 10) and idx.dtype == torch.int64
    assert torch.all((idx == torch.arange(50)[None, :, None]).any(-1))
    d = torch.cdist(f, f)
    ref = d.topk(10, dim=-1, largest=False).indices
    assert torch.equal(idx.sort(-1).values, ref.sort(-1).values)


def test_network_config_round_trip_and_validation():
    cfg = NetworkConfig(edge_channels=[8, 8], decoder_hidden=[16])
    assert cfg.edge_channels == (8, 8) and cfg.decoder_hidden == (16,)
    d = cfg.to_dict()
    assert d['edge_channels'] == [8, 8]
    assert NetworkConfig.from_dict(d) == cfg
    with pytest.raises(ValueError, match=r"unknown network config keys: \['depth'\]"):
        NetworkConfig.from_dict({**d, 'depth': 3})


@pytest.mark.parametrize('kwargs, match', [
    ({'num_classes': 0}, 'num_classes must be >= 1, got 0'),
    ({'n_points': 0, 'k': 1}, 'n_points must be >= 1, got 0'),
    ({'n_target': 0}, 'n_target must be >= 1, got 0'),
    ({'k': 0}, 'k must be >= 1, got 0'),
    ({'latent_size': 0}, 'latent_size must be >= 1, got 0'),
    ({'k': 300}, 'k=300 exceeds n_points=256'),
    ({'edge_channels': ()}, 'edge_channels must be non-empty positive sizes'),
    ({'edge_channels': (64, 0)}, 'edge_channels must be non-empty positive sizes'),
])
def test_network_config_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NetworkConfig(**kwargs)


def test_network_input_errors():
    net = CloudAAE(SMALL)
    with pytest.raises(TypeError, match='config must be a NetworkConfig'):
        CloudAAE({'num_classes': 21})
    with pytest.raises(ValueError, match=r'input must have shape \(B, n, 24\), got \(2, 64, 3\)'):
        net(torch.zeros(2, 64, 3))
    with pytest.raises(ValueError, match='need at least k=10 points, got 5'):
        net(_inputs(2, 5))


def test_overfits_a_small_real_batch(ycbv_points, ycbv_pose_source):
    rng = np.random.default_rng(0)
    cid, R, t = ycbv_pose_source.draw(4, rng)
    synth = Synthesizer(ycbv_points, replace(YCBV_SYNTHESIS, n_points=64, n_target=64))
    inputs, target, R_gt, t_res = batch_to_tensors(synth.synthesize(cid, R, t, rng), 'cpu')
    torch.manual_seed(0)
    net = CloudAAE(SMALL)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    history = []
    for _ in range(300):
        loss, terms = total_loss(net(inputs), target, R_gt, t_res)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history.append(terms['total'])
    first, last = np.mean(history[:3]), np.mean(history[-10:])
    assert last < first / 10, (first, last)
    assert np.all(np.isfinite(history))
