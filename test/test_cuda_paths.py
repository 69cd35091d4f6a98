# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The CUDA-only branches, run on any machine with tensors that behave as if on a GPU.

``test/fake_cuda.py`` reports CUDA as present and keeps "device" tensors in CPU memory, with
the real errors: an op mixing device and CPU tensors raises RuntimeError, ``.numpy()`` of a
device tensor raises TypeError. Each test runs a whole CUDA path (a frame estimated, train
steps with the fused Adam, a checkpoint saved and resumed, DDP start-up, the benchmarks'
device code) and checks that the CUDA-only branch it means ran: the gather-based EdgeConv
and the unfused point layer (``model/network.py``), the dense nearest neighbours of the
Chamfer loss (``model/losses.py``), the grid-less search (``inference/hypotheses.py``).
Nothing is skipped.
"""

from concurrent.futures import ThreadPoolExecutor
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import torch

from cloudaae_ros.data.bop_dataset import frame_segments
from cloudaae_ros.data.object_models import model_diameter
from cloudaae_ros.evaluation.metrics import adds
from cloudaae_ros.geometry.rotations import geodesic_angle
from cloudaae_ros.inference import estimator as estimator_module
from cloudaae_ros.inference import hypotheses
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.inference.segment_search import SearchError
from cloudaae_ros.inference.verification import FrameTensors
from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.model import losses, network
from cloudaae_ros.training.config import load_train_spec
from cloudaae_ros.training.trainer import Trainer
from fake_cuda import fake_cuda

REPO = Path(__file__).resolve().parents[1]
MESHES = REPO / 'data' / 'ycbv' / 'meshes'
CLASSES = """classes:
  - {{id: 0, name: master_chef_can, model: {m}/002_master_chef_can.ply}}
  - {{id: 1, name: cracker_box, model: {m}/003_cracker_box.ply}}
  - {{id: 2, name: bowl, model: {m}/024_bowl.ply, symmetric: true}}
"""
TINY = """classes: {classes}
pose_source: {{type: file, path: {poses}}}
training: {{batch_size: 4, max_steps: 2, checkpoint_every: 2, keep_last: 3, workers: 0,
           device: cuda, log_every: 1, seed: 3}}
synthesis: {{n_points: 64, n_target: 64}}
network: {{n_points: 64, n_target: 64, latent_size: 64, edge_channels: [32, 32, 32, 64],
          decoder_hidden: [128, 128], head_hidden: [64, 32]}}
"""


@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    """A tiny training YAML (three YCB-V classes, 64 points, a narrow network) on 'cuda'."""
    root = tmp_path_factory.mktemp('tiny_cuda')
    with np.load(REPO / 'data' / 'ycbv' / 'train_poses.npz') as data:
        keep = np.flatnonzero(data['class_id'] < 3)[::100]
        np.savez(root / 'poses.npz', **{k: data[k][keep] for k in data.files})
    (root / 'classes.yaml').write_text(CLASSES.format(m=MESHES))
    (root / 'train.yaml').write_text(TINY.format(classes=root / 'classes.yaml',
                                                 poses=root / 'poses.npz'))
    return root / 'train.yaml'


@pytest.fixture
def cuda(monkeypatch):
    """The fake CUDA device for one test (its FakeCuda mode: ``calls``, failure knobs)."""
    with fake_cuda(monkeypatch) as mode:
        yield mode


@pytest.fixture
def branches(monkeypatch):
    """Count the CUDA-only branches taken; a CPU-only branch taken on the device fails."""
    ran = {'gather': 0, 'dense_search': 0, 'dense_loss': 0}
    gather, coarse, nearest = network._gather, hypotheses.coarse_icp, losses.nearest_indices

    def count_gather(values, idx):
        ran['gather'] += values.is_cuda
        return gather(values, idx)

    def count_coarse(observed, valid, models, R, t, radii, grids=None, *args, **kwargs):
        ran['dense_search'] += observed.is_cuda and grids is None
        return coarse(observed, valid, models, R, t, radii, grids, *args, **kwargs)

    def count_nearest(query, ref):
        ran['dense_loss'] += query.is_cuda
        return nearest(query, ref)

    def cpu_only(name, fn):
        def guarded(*args, **kwargs):
            assert not any(isinstance(a, torch.Tensor) and a.is_cuda for a in args), \
                f'{name}, a CPU path, ran on the device'
            return fn(*args, **kwargs)
        return guarded
    monkeypatch.setattr(network, '_gather', count_gather)
    monkeypatch.setattr(hypotheses, 'coarse_icp', count_coarse)
    monkeypatch.setattr(losses, 'nearest_indices', count_nearest)
    for name in ('edge_bn_relu_mean', 'pool_bn_relu_mean'):
        monkeypatch.setattr(network, name, cpu_only(name, getattr(network, name)))
    return ran


@pytest.fixture(scope='module')
def gpu_estimator():
    """The bundled model on the fake device, two worker threads (they see the device too)."""
    with fake_cuda() as mode:
        def pool(workers, **kwargs):
            return ThreadPoolExecutor(workers, initializer=mode.__enter__, **kwargs)
        real = estimator_module.ThreadPoolExecutor
        estimator_module.ThreadPoolExecutor = pool
        try:
            est = Estimator(EstimatorConfig(device='cuda', threads=2))
        finally:
            estimator_module.ThreadPoolExecutor = real
        est.start_calls = list(mode.calls)
    with est:
        yield est


def test_the_fake_device_raises_the_real_errors(cuda):
    x, y = torch.ones(3, device='cuda'), torch.ones(3)
    assert x.is_cuda and x.device == torch.device('cuda', 0) and not y.is_cuda
    assert x.get_device() == 0 and y.get_device() == -1
    assert (x + torch.tensor(2.0)).is_cuda  # a CPU 0-dim tensor is a scalar
    with pytest.raises(RuntimeError, match='Expected all tensors to be on the same device'):
        x + y
    with pytest.raises(RuntimeError, match='Expected all tensors to be on the same device'):
        torch.nn.Linear(3, 2).to('cuda')(y)
    with pytest.raises(TypeError, match="can't convert cuda:0 device type tensor to numpy"):
        x.numpy()
    with pytest.raises(TypeError, match="can't convert cuda:0 device type tensor to numpy"):
        np.asarray(x)
    with pytest.raises(RuntimeError, match='indices should be either on cpu'):
        y[torch.zeros(1, dtype=torch.long, device='cuda')]
    back = x.cpu()
    assert not back.is_cuda and back.numpy().tolist() == [1.0, 1.0, 1.0] and x.is_cuda
    assert torch.cuda.is_available() and torch.cuda.device_count() == 1


@pytest.mark.slow
def test_an_estimated_frame_matches_the_cpu(estimator, gpu_estimator, frame, cuda, branches):
    gpu = gpu_estimator
    assert gpu.device.type == 'cuda'
    assert all(p.is_cuda for p in gpu.net.parameters())
    assert ('synchronize', gpu.device) in gpu.start_calls  # the GPU warm-up waited for it
    segments = frame_segments(frame)
    res = gpu.estimate_frame(frame.depth_raw, frame.K, segments, depth_scale=frame.depth_scale)
    assert branches['gather'] > 0 and branches['dense_search'] > 0
    assert not res.rejected
    assert [e.segment_index for e in res.estimates] == list(range(len(segments)))
    cpu = estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                   depth_scale=frame.depth_scale)
    angles = []
    for e, ref in zip(res.estimates, cpu.estimates):
        assert e.class_id == ref.class_id and 0.0 <= e.score <= 1.0
        gt = frame.gts[e.segment_index]
        pts = gpu.model_points(e.class_id)
        assert adds(e.R, e.t, gt.R, gt.t, pts) < 0.1 * model_diameter(pts)
        # The dense search may keep another of the poses depth cannot tell apart (a box's
        # half turn) than the CPU's grid: the same surface, not the same rotation.
        assert adds(e.R, e.t, ref.R, ref.t, pts) < 0.05 * model_diameter(pts), e.segment_index
        assert np.linalg.norm(e.t - ref.t) < 0.01, e.segment_index
        points, classes = _network_input(gpu, segments, frame, e)
        R_net, t_net = estimator.predict(points, classes)
        # The same network pass, fused on the CPU, gather-based on the device: float32 sums
        # in another order. Each EdgeConv recomputes its k-nearest graph in feature space,
        # where some point of a 256-point segment nearly always has two neighbours within
        # 1e-5 (relative) of each other at the k-th place: the two passes may keep
        # different ones, which moves the network's pose by up to about a degree (0.85
        # degrees, 0.33 mm measured on one of these five segments). With one graph the
        # two layers agree to float precision (test_fused_ops), and so do most segments'
        # passes (0.06 degrees: four of the five here).
        angles.append(np.degrees(geodesic_angle(e.R_network, R_net[0])))
        assert angles[-1] < 3.0, (e.segment_index, angles)
        np.testing.assert_allclose(e.t_network, t_net[0], atol=2e-3)
    assert sum(a < 0.06 for a in angles) >= len(angles) / 2, angles


def _network_input(est, segments, frame, estimate):
    prepared = est.prepare_frame(frame.depth_raw, frame.K, segments, frame.depth_scale)
    k = prepared.index.index(estimate.segment_index)
    return prepared.segments[k][1][None], [estimate.class_id]


def test_a_missing_copy_to_the_host_fails(gpu_estimator, frame, cuda):
    # As if a .cpu() were removed where results leave the device (Estimator.predict).
    segments = frame_segments(frame)[:1]
    cuda.forget_cpu = True
    with pytest.raises(TypeError, match="can't convert cuda:0 device type tensor to numpy"):
        gpu_estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                     depth_scale=frame.depth_scale)


@pytest.mark.slow
def test_frame_tensors_left_on_the_host_are_a_raised_search_error(gpu_estimator, frame, cuda,
                                                                  monkeypatch):
    segments = frame_segments(frame)[:2]
    frame_tensors = gpu_estimator._frame_tensors

    def on_host(*args):
        t = frame_tensors(*args)
        return FrameTensors(t.depth.cpu(), t.masks.cpu(), t.K.cpu())
    monkeypatch.setattr(gpu_estimator, '_frame_tensors', on_host)
    with pytest.raises(SearchError, match=r'every segment \(2\) failed with RuntimeError: '
                                          r'indices should be either on cpu or on the same '
                                          r'device as the indexed tensor'):
        gpu_estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                     depth_scale=frame.depth_scale)


def test_train_steps_save_and_resume_on_the_device(tiny, tmp_path, cuda, branches):
    run = tmp_path / 'run'
    trainer = Trainer(load_train_spec(tiny), run, log=lambda *_: None)
    assert trainer.device.type == 'cuda' and trainer.opt.defaults['fused']
    summary = trainer.run(progress=False)
    assert summary['steps'] == 2 and np.isfinite(summary['terms']['total'])
    assert branches['gather'] > 0 and branches['dense_loss'] > 0
    for p in trainer.net.parameters():
        state = trainer.opt.state[p]
        assert p.is_cuda and p.grad.is_cuda and state['step'].is_cuda
        assert state['exp_avg'].is_cuda and state['exp_avg_sq'].is_cuda
    saved = ckpt.load_weights(ckpt.resolve_checkpoint(run))  # written from the device
    for name, value in trainer.net.state_dict().items():
        assert torch.equal(saved[name], value.cpu()), name
    resumed = Trainer(load_train_spec(tiny, {'max_steps': 3}), run, resume=True,
                      log=lambda *_: None)
    assert resumed.step == 2 and all(p.is_cuda for p in resumed.net.parameters())
    for name, value in resumed.net.state_dict().items():
        assert value.is_cuda and torch.equal(saved[name], value.cpu()), name
    for state in resumed.opt.state.values():  # the fused step needs Adam's state on the device
        assert all(v.is_cuda for v in state.values() if isinstance(v, torch.Tensor))
    assert resumed.run(progress=False)['steps'] == 3  # a fused Adam step on resumed moments


def test_ddp_binds_each_rank_to_its_device_and_destroys_the_group(tiny, tmp_path, monkeypatch):
    events, ddp = [], {}

    class FakeDDP(torch.nn.Module):
        def __init__(self, module, **kwargs):
            super().__init__()
            self.module = module
            ddp.update(kwargs)

        def forward(self, x):
            return self.module(x)

    group = {'up': False}

    def init(backend):
        events.append(('init', backend))
        group['up'] = True

    def destroy():
        events.append(('destroy',))
        group['up'] = False
    dist = torch.distributed
    monkeypatch.setattr(dist, 'is_initialized', lambda: group['up'])
    monkeypatch.setattr(dist, 'init_process_group', init)
    monkeypatch.setattr(dist, 'destroy_process_group', destroy)
    monkeypatch.setattr(dist, 'all_reduce', lambda value, op=None: events.append(('reduce',)))
    monkeypatch.setattr(torch.nn.parallel, 'DistributedDataParallel', FakeDDP)
    for key, value in (('WORLD_SIZE', '2'), ('RANK', '1'), ('LOCAL_RANK', '1'),
                       ('LOCAL_WORLD_SIZE', '2')):
        monkeypatch.setenv(key, value)
    spec = load_train_spec(tiny, {'max_steps': 1})
    with fake_cuda(monkeypatch, devices=2):
        monkeypatch.setattr(torch.cuda, 'set_device', lambda d: events.append(('set', d)))
        trainer = Trainer(spec, tmp_path / 'cuda', log=lambda *_: None)
        assert events == [('set', torch.device('cuda', 1)), ('init', 'nccl')]
        assert trainer.device == torch.device('cuda', 1)
        assert all(p.device == torch.device('cuda', 1) for p in trainer.net.parameters())
        assert ddp == {'device_ids': [1], 'output_device': 1}
        trainer.run(progress=False)
        assert events[-1] == ('destroy',) and events.count(('destroy',)) == 1
        assert ('reduce',) in events
    events.clear()
    cpu = Trainer(load_train_spec(tiny, {'max_steps': 1, 'device': 'cpu'}), tmp_path / 'cpu',
                  log=lambda *_: None)
    assert events == [('init', 'gloo')] and ddp == {'device_ids': None, 'output_device': None}
    cpu.run(progress=False)
    assert events[-1] == ('destroy',)
    events.clear()
    group['up'] = True  # a group made by the caller is the caller's to destroy
    Trainer(load_train_spec(tiny, {'max_steps': 1, 'device': 'cpu'}), tmp_path / 'own',
            log=lambda *_: None).run(progress=False)
    assert ('destroy',) not in events and group['up']


def _run_on_fake_cuda(script, *args):
    """Run ``script`` in a fresh process on the fake device; return its last JSON line."""
    prelude = ('import sys\n'
               f'sys.path[:0] = [{str(REPO)!r}, {str(REPO / "test")!r}]\n'
               'import torch\n'
               'torch.set_num_threads(1)\n'
               'import fake_cuda\n'
               'mode = fake_cuda.install()\n')
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    proc = subprocess.run([sys.executable, '-c', prelude + script, *map(str, args)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_precision_benchmark_reads_device_results(tiny, tmp_path):
    out = _run_on_fake_cuda('''
import json
from benchmarks.precision import gradient_vector, held_out, score
from cloudaae_ros.training.config import load_train_spec
from cloudaae_ros.training.trainer import Trainer
trainer = Trainer(load_train_spec(sys.argv[1]), sys.argv[2], log=lambda *_: None)
assert trainer.device.type == 'cuda'
val = held_out(trainer, 5, 1)
result, preds = score(trainer, val, False)
grad = gradient_vector(trainer, val[0], False)
print(json.dumps({**result, 'grad': float(grad.norm()), 'preds': len(preds)}))
''', tiny, tmp_path / 'run')
    assert out['preds'] == 1 and all(np.isfinite(out[k]) for k in
                                     ('rot_deg', 'trans_mm', 'chamfer_mm', 'grad'))


@pytest.mark.slow
def test_inference_benchmark_waits_for_the_device_before_the_clock(tmp_path):
    out = _run_on_fake_cuda('''
import json
import types
import benchmarks.inference as bench
from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.resources import data_path
frame = next(iter(BopDataset(data_path('demo_scenes'), 'test').frames()))
est = Estimator(EstimatorConfig(device='cuda', threads=1))
prepared = est.prepare_frame(frame.depth_raw, frame.K, frame_segments(frame)[:1],
                             frame.depth_scale)
class_id, points, _cleaned = prepared.segments[0]
naive = bench.naive_forward
def recorded(net, x):
    mode.calls.append(('naive',))
    return naive(net, x)
bench.naive_forward = recorded
del mode.calls[:]
forward, reference = bench.forward_costs(est, class_id, types.SimpleNamespace(points=points), 2)
print(json.dumps({'calls': [c[0] for c in mode.calls], 'seconds': [forward, reference]}))
''')
    calls = [c for c in out['calls'] if c in ('naive', 'synchronize')]
    assert calls.count('naive') == 5  # 3 warm-up runs, 2 timed
    assert calls == ['naive', 'synchronize'] * 5  # each run waits for its kernels
    assert all(s > 0 for s in out['seconds'])
