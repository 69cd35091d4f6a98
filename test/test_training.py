# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for training: config, loop, checkpoints, bit-identical resume, SIGKILL, DDP, CLI.

Everything runs a tiny run: three YCB-V classes sampled from their meshes, 64-point
segments, a narrow network, batch 4, synthesis in the training process.
"""

from dataclasses import replace
import json
import os
from pathlib import Path
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.data.batch_stream import batch_rng, BatchStream, make_batch
from cloudaae_ros.model.network import CloudAAE
from cloudaae_ros.training.trainer import distributed_context, EarlyStopping, Trainer
from cloudaae_ros.training.config import (build_pose_source, checkpoint_config, load_train_spec,
                                          resolve_device, TrainConfig)

REPO = Path(__file__).resolve().parents[1]
MESHES = REPO / 'data' / 'ycbv' / 'meshes'
CLASSES = """classes:
  - {{id: 0, name: master_chef_can, model: {m}/002_master_chef_can.ply}}
  - {{id: 1, name: cracker_box, model: {m}/003_cracker_box.ply}}
  - {{id: 2, name: bowl, model: {m}/024_bowl.ply, symmetric: true}}
"""
TRAIN = """classes: {classes}
pose_source: {{type: file, path: {poses}}}
training: {{batch_size: 4, max_steps: 4, checkpoint_every: 2, keep_last: 3, workers: 0,
           device: cpu, log_every: 1, seed: 3}}
synthesis: {{n_points: 64, n_target: 64}}
network: {{n_points: 64, n_target: 64, latent_size: 64, edge_channels: [32, 32, 32, 64],
          decoder_hidden: [128, 128], head_hidden: [64, 32]}}
"""
DDP_WORKER = """
import json, sys
import torch
torch.set_num_threads(1)
from cloudaae_ros.training.config import load_train_spec
from cloudaae_ros.training.trainer import Trainer
config, output, dump, early = sys.argv[1:5]
rank = int(__import__('os').environ['RANK'])
overrides = {'max_steps': 3}
if early == '1' and rank == 0:  # only rank 0 decides to stop early
    overrides.update(early_stopping=True, min_improvement=0.999, epoch_samples=4)
trainer = Trainer(load_train_spec(config, overrides), output)
summary = trainer.run(progress=False)
torch.save(dict(trainer.net.named_parameters()), f'{dump}/rank{rank}.pt')
print(json.dumps(summary))
"""


@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    """Paths of a tiny training YAML, its 3-class table and a 3-class pose file."""
    root = tmp_path_factory.mktemp('tiny')
    with np.load(REPO / 'data' / 'ycbv' / 'train_poses.npz') as data:
        keep = np.flatnonzero(data['class_id'] < 3)[::100]
        np.savez(root / 'poses.npz', **{k: data[k][keep] for k in data.files})
    (root / 'classes.yaml').write_text(CLASSES.format(m=MESHES))
    (root / 'train.yaml').write_text(TRAIN.format(classes=root / 'classes.yaml',
                                                  poses=root / 'poses.npz'))
    return root / 'train.yaml'


def _env():
    return {**os.environ, 'OMP_NUM_THREADS': '1',
            'PYTHONPATH': os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')])}


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'cloudaae_ros', *map(str, args)],
                          capture_output=True, text=True, env=_env(), cwd=REPO,
                          timeout=timeout)


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_bundled_train_config():
    spec = load_train_spec(REPO / 'config' / 'train_ycbv_paper.yaml')
    assert len(spec.classes) == 21 and spec.network.num_classes == 21
    assert spec.train.learning_rate == 8e-4 and spec.train.batch_size == 128
    assert (spec.network.n_points, spec.network.n_target) == (256, 1024)
    assert spec.network.latent_size == 1024 and spec.network.k == 10
    assert (spec.loss.w_chamfer, spec.loss.w_translation, spec.loss.w_rotation) == \
        (1000.0, 10.0, 1.0)
    assert Path(spec.pose_source['path']).is_file()
    default = load_train_spec(REPO / 'config' / 'train_ycbv.yaml')
    assert replace(default.network, rotation='axis_angle', class_heads=False) == spec.network
    over = load_train_spec(REPO / 'config' / 'train_ycbv.yaml',
                           {'batch_size': 8, 'device': None, 'seed': 5})
    assert over.train.batch_size == 8 and over.train.seed == 5
    assert over.train.device == 'auto'


@pytest.mark.parametrize('text, match', [
    ('training: [unclosed', 'bad YAML in'),
    ('- 1\n', 'must hold a mapping'),
    ('training: {epochs: 3}\n', "unknown keys in section 'training': epochs"),
    ('network: {depth: 3}\n', "unknown keys in section 'network': depth"),
    ('synthesis: 5\n', "section 'synthesis' must be a mapping"),
    ('network: {n_points: 128}\n', 'network and synthesis must agree on n_points'),
    ('training: {batch_size: 0}\n', 'batch_size must be >= 1, got 0'),
    ('training: {workers: -1}\n', 'workers must be >= 0, got -1'),
    ('training: {learning_rate: 0.0}\n', 'learning_rate must be > 0, got 0.0'),
    ('training: {device: tpu}\n', "device must be auto, cpu, cuda or cuda:N, got 'tpu'"),
])
def test_train_config_errors(tmp_path, text, match):
    path = tmp_path / 'train.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_train_spec(path)


def test_missing_train_config_and_pose_source_type(tmp_path):
    with pytest.raises(FileNotFoundError, match='training config not found: .*none.yaml'):
        load_train_spec(tmp_path / 'none.yaml')
    with pytest.raises(ValueError, match="pose_source type must be file or kde, got 'gmm'"):
        build_pose_source({'type': 'gmm', 'path': 'x'})


def test_kde_pose_source_from_config(tiny):
    path = str(tiny.parent / 'poses.npz')
    kde = build_pose_source({'type': 'kde', 'path': path, 'rotation_bandwidth': 0.2})
    assert kde.rotation_bandwidth == 0.2
    cid, R, t = kde.draw(8, np.random.default_rng(0))
    assert cid.max() <= 2 and R.shape == (8, 3, 3)


def test_devices_and_distributed_context(monkeypatch):
    assert resolve_device('cpu') == torch.device('cpu')
    assert resolve_device('auto').type in ('cpu', 'cuda')
    if not torch.cuda.is_available():
        assert resolve_device('cuda:1') == torch.device('cpu')
    with pytest.raises(ValueError, match="got 'cuda:x'"):
        resolve_device('cuda:x')
    for name in ('RANK', 'WORLD_SIZE', 'LOCAL_RANK'):
        monkeypatch.delenv(name, raising=False)
    assert distributed_context() == (0, 1, 0)
    monkeypatch.setenv('RANK', '3')
    monkeypatch.setenv('WORLD_SIZE', '4')
    monkeypatch.setenv('LOCAL_RANK', '1')
    assert distributed_context() == (3, 4, 1)


def test_batches_depend_only_on_seed_step_rank(tiny):
    spec = load_train_spec(tiny)
    trainer = Trainer(spec, tiny.parent / 'unused', log=lambda m: None)
    synth, source = trainer.synthesizer, trainer.pose_source
    a = make_batch(synth, source, 4, seed=3, step=5, rank=1)
    b = make_batch(synth, source, 4, seed=3, step=5, rank=1)
    c = make_batch(synth, source, 4, seed=3, step=5, rank=0)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    assert not np.array_equal(a.inputs, c.inputs)
    assert batch_rng(3, 5, 1).random() == batch_rng(3, 5, 1).random()
    with BatchStream(synth, source, 4, seed=3, start_step=4, rank=1) as stream:
        step, batch = next(stream)
        assert step == 4 and next(stream)[0] == 5
    np.testing.assert_array_equal(make_batch(synth, source, 4, 3, 4, 1).inputs, batch.inputs)
    with pytest.raises(ValueError, match='workers must be >= 0 and prefetch >= 1'):
        BatchStream(synth, source, 4, 0, workers=-1)
    with pytest.raises(TypeError, match='synthesizer must be a Synthesizer'):
        BatchStream(None, source, 4, 0)


@pytest.mark.slow
def test_worker_processes_give_the_same_batches(tiny):
    spec = load_train_spec(tiny)
    trainer = Trainer(spec, tiny.parent / 'unused', log=lambda m: None)
    args = (trainer.synthesizer, trainer.pose_source, 4, 3)
    own = signal.getsignal(signal.SIGINT)  # (SIG_IGN where the suite runs in the background)
    with BatchStream(*args, start_step=2, workers=0) as inline, \
            BatchStream(*args, start_step=2, workers=1, prefetch=2) as pooled:
        for _ in range(3):
            (s0, b0), (s1, b1) = next(inline), next(pooled)
            assert s0 == s1
            np.testing.assert_array_equal(b0.inputs, b1.inputs)
            np.testing.assert_array_equal(b0.target, b1.target)
        # Ctrl-C reaches the workers too (one process group): they leave it to the trainer
        assert pooled._pool.apply(signal.getsignal, (signal.SIGINT,)) == signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) is own  # this process keeps its own


def test_loss_falls_and_checkpoint_reloads(tiny, tmp_path):
    spec = load_train_spec(tiny, {'max_steps': 40, 'checkpoint_every': 100})
    history = []
    trainer = Trainer(spec, tmp_path / 'run')
    summary = trainer.run(progress=False,
                          on_step=lambda tr, terms, rate: history.append(terms['total']))
    assert summary['steps'] == 40 and summary['samples'] == 160
    assert summary['reason'] == 'max_steps'
    assert len(history) == 40 and np.all(np.isfinite(history))
    first, last = np.mean(history[:5]), np.mean(history[-10:])
    assert last < 0.8 * first, (first, last)
    # The final checkpoint is written and reloads into an equal network.
    directory = ckpt.resolve_checkpoint(tmp_path / 'run')
    assert directory == tmp_path / 'run' / 'ckpt-00000040' == Path(summary['checkpoint'])
    config = ckpt.read_config(directory)
    assert config['step'] == 40 and config['samples'] == 160
    assert config['network'] == spec.network.to_dict()
    assert [c['name'] for c in config['classes']['classes']] == [
        'master_chef_can', 'cracker_box', 'bowl']
    net = CloudAAE(spec.network)
    ckpt.apply_weights(net, ckpt.load_weights(directory))
    for name, value in trainer.net.state_dict().items():
        assert torch.equal(net.state_dict()[name], value), name
    assert (tmp_path / 'run' / 'tensorboard').is_dir()
    assert json.dumps(checkpoint_config(spec, 1, 4))  # JSON-serialisable


def test_resume_is_bit_identical(tiny, tmp_path):
    straight = Trainer(load_train_spec(tiny, {'max_steps': 4}), tmp_path / 'a')
    straight.run(progress=False)
    first = Trainer(load_train_spec(tiny, {'max_steps': 2}), tmp_path / 'b')
    first.run(progress=False)
    messages = []
    resumed = Trainer(load_train_spec(tiny, {'max_steps': 4}), tmp_path / 'b', resume=True,
                      log=messages.append)
    assert messages == ['resumed from step 2'] and resumed.step == 2
    summary = resumed.run(progress=False)
    assert summary['steps'] == 4 and summary['samples'] == 16
    a, b = straight.net.state_dict(), resumed.net.state_dict()
    assert set(a) == set(b)
    for name in a:
        assert torch.equal(a[name], b[name]), name
    state_a, state_b = straight.opt.state_dict()['state'], resumed.opt.state_dict()['state']
    for key in state_a:
        assert torch.equal(state_a[key]['exp_avg_sq'], state_b[key]['exp_avg_sq'])


def test_a_new_run_refuses_a_directory_holding_checkpoints(tiny, tmp_path):
    spec = load_train_spec(tiny, {'max_steps': 2})
    Trainer(spec, tmp_path / 'run', log=lambda *_: None).run(progress=False)
    with pytest.raises(ValueError, match=r'already holds checkpoints of a run \(newest '
                       r'ckpt-00000002\); resume it \(--resume\) or choose another output'):
        Trainer(spec, tmp_path / 'run')
    assert Trainer(spec, tmp_path / 'run', resume=True, log=lambda *_: None).step == 2


def test_resume_without_checkpoint_starts_at_zero(tiny, tmp_path):
    messages = []
    trainer = Trainer(load_train_spec(tiny), tmp_path / 'empty', resume=True,
                      log=messages.append)
    assert trainer.step == 0 and 'starting from step 0' in messages[0]


def test_early_stopping_rule(tiny, tmp_path):
    stop = EarlyStopping(epoch_samples=8, min_improvement=0.1, patience=1)
    assert not stop.update(10.0, 4)  # half an epoch
    assert not stop.update(10.0, 4)  # first epoch: the best so far
    assert not stop.update(8.9, 8)  # improved by more than 10%
    assert stop.update(8.5, 8)  # improved by less than 10%: stop
    spec = load_train_spec(tiny, {'max_steps': 50, 'early_stopping': True})
    spec = replace(spec, train=replace(spec.train, epoch_samples=4, min_improvement=0.999))
    summary = Trainer(spec, tmp_path / 'run').run(progress=False)
    assert summary['reason'] == 'early_stopping' and summary['steps'] == 2


def test_request_stop_writes_a_final_checkpoint(tiny, tmp_path):
    trainer = Trainer(load_train_spec(tiny, {'max_steps': 50, 'checkpoint_every': 50}),
                      tmp_path / 'run')
    summary = trainer.run(progress=False, on_step=lambda tr, terms, rate: (
        tr.request_stop() if tr.step == 3 else None))
    assert summary['reason'] == 'stopped' and summary['steps'] == 3
    assert ckpt.read_config(ckpt.resolve_checkpoint(tmp_path / 'run'))['step'] == 3


def test_trainer_spec_type():
    with pytest.raises(TypeError, match='spec must be a TrainSpec'):
        Trainer({'train': {}}, '/tmp/x')
    assert TrainConfig().batch_size == 128


def test_cli_help_lists_commands():
    result = _cli('--help')
    assert result.returncode == 0
    for command in ('synthesize', 'train', 'evaluate', 'export', 'demo', 'pose_estimator'):
        assert command in result.stdout
    train = _cli('train', '--help')
    assert train.returncode == 0 and '--resume' in train.stdout


def test_cli_train_device_takes_cuda_n_and_refuses_other_names(capsys):
    from cloudaae_ros.commands.train import build_parser
    parser = build_parser()
    for name in ('auto', 'cpu', 'cuda', 'cuda:0', 'cuda:3'):
        assert parser.parse_args(['--output', 'x', '--device', name]).device == name
    assert parser.parse_args(['--output', 'x']).device is None  # the YAML's
    for name in ('cuda:x', 'gpu', 'cuda:'):
        with pytest.raises(SystemExit):
            parser.parse_args(['--output', 'x', '--device', name])
        assert f"device must be auto, cpu, cuda or cuda:N, got '{name}'" in \
            capsys.readouterr().err


def test_cli_missing_config_is_one_error_line(tmp_path):
    result = _cli('train', '--config', tmp_path / 'missing.yaml', '--output', tmp_path / 'x')
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and 'missing.yaml' in lines[0]
    assert 'Traceback' not in result.stderr + result.stdout


def test_cli_train_and_resume(tiny, tmp_path):
    out = tmp_path / 'run'
    first = _cli('train', '--config', tiny, '--output', out, '--max-steps', 2, '--no-progress')
    assert first.returncode == 0, first.stderr
    assert json.loads(first.stdout.strip().splitlines()[-1])['steps'] == 2
    second = _cli('train', '--config', tiny, '--output', out, '--max-steps', 3, '--resume',
                  '--no-progress')
    assert second.returncode == 0, second.stderr
    assert 'resumed from step 2' in second.stdout
    assert json.loads(second.stdout.strip().splitlines()[-1])['steps'] == 3
    again = _cli('train', '--config', tiny, '--output', out, '--no-progress')
    assert again.returncode == 2 and 'already holds checkpoints' in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1, again.stderr


def test_cli_campaign_state_exported_in_half_and_continued(tiny, tmp_path):
    """The campaign's resumable state: weights in float16, counters in config.json."""
    run = tmp_path / 'run'
    assert _cli('train', '--config', tiny, '--output', run, '--max-steps', 2,
                '--no-progress').returncode == 0
    state = tmp_path / 'campaign'
    done = _cli('export', '--checkpoint', run, '--output', state, '--half')
    assert done.returncode == 0, done.stderr
    full = ckpt.load_weights(ckpt.resolve_checkpoint(run))
    half = ckpt.load_weights(state)
    assert json.loads((state / ckpt.CONFIG).read_text())['weights_dtype'] == 'float16'
    assert {k: v.dtype for k, v in half.items()} == {
        k: torch.float16 if v.is_floating_point() else v.dtype for k, v in full.items()}
    for name, value in full.items():
        torch.testing.assert_close(half[name].to(value.dtype), value, rtol=1e-3, atol=1e-6)
    more = _cli('train', '--config', tiny, '--output', tmp_path / 'next', '--init-from',
                state, '--max-steps', 3, '--no-progress')
    assert more.returncode == 0, more.stderr
    assert f'warm start from {state}' in more.stdout and 'step 2, samples 8' in more.stdout
    assert json.loads(more.stdout.strip().splitlines()[-1])['steps'] == 3


@pytest.mark.slow
def test_sigkill_then_resume_loses_at_most_one_interval(tiny, tmp_path):
    out = tmp_path / 'run'
    err = open(tmp_path / 'stderr.txt', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'cloudaae_ros', 'train', '--config', str(tiny), '--output',
         str(out), '--max-steps', '1000', '--checkpoint-every', '2'],
        stdout=subprocess.DEVNULL, stderr=err, env=_env(), cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while not (out / 'latest').exists():
            assert proc.poll() is None, (tmp_path / 'stderr.txt').read_text()
            assert time.monotonic() < deadline, 'no checkpoint within 60 s'
            time.sleep(0.05)
        time.sleep(0.5)  # kill mid-run, possibly mid-write
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        err.close()
    assert proc.returncode == -signal.SIGKILL
    bar = re.findall(r'(\d+)/1000', (tmp_path / 'stderr.txt').read_text())
    steps_done = max(map(int, bar)) if bar else 0
    for directory in ckpt.list_checkpoints(out):  # every listed checkpoint is whole
        ckpt.read_config(directory)
        ckpt.load_weights(directory)
    newest = ckpt.list_checkpoints(out)[-1]
    result = _cli('train', '--config', tiny, '--output', out, '--max-steps',
                  int(newest.name[5:]) + 1, '--resume', '--no-progress')
    assert result.returncode == 0, result.stderr
    step = int(re.search(r'resumed from step (\d+)', result.stdout).group(1))
    assert step >= 2 and step % 2 == 0
    assert step >= steps_done - 2, (step, steps_done)


def _run_ddp(tiny, tmp_path, early):
    script = tmp_path / 'ddp_worker.py'
    script.write_text(DDP_WORKER)
    port = str(_free_port())
    procs = []
    for rank in (0, 1):
        env = {**_env(), 'MASTER_ADDR': '127.0.0.1', 'MASTER_PORT': port, 'RANK': str(rank),
               'WORLD_SIZE': '2', 'LOCAL_RANK': str(rank)}
        procs.append(subprocess.Popen(
            [sys.executable, str(script), str(tiny), str(tmp_path / 'run'), str(tmp_path),
             early], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
            cwd=REPO))
    outputs = []
    try:
        for proc in procs:
            stdout, stderr = proc.communicate(timeout=90)
            assert proc.returncode == 0, stderr
            outputs.append(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    weights = [torch.load(tmp_path / f'rank{r}.pt') for r in (0, 1)]
    return outputs, weights


@pytest.mark.slow
def test_ddp_two_cpu_ranks_stay_identical(tiny, tmp_path):
    (s0, s1), (w0, w1) = _run_ddp(tiny, tmp_path, '0')
    assert s0['steps'] == s1['steps'] == 3
    assert s0['samples'] == s1['samples'] == 3 * 4 * 2
    assert set(w0) == set(w1)
    for name in w0:
        assert torch.equal(w0[name], w1[name]), name
    # Only rank 0 writes checkpoints; they hold rank 0's parameters.
    assert s1['checkpoint'] == 'None'
    saved = ckpt.load_weights(ckpt.resolve_checkpoint(tmp_path / 'run'))
    for name in w0:
        assert torch.equal(saved[name], w0[name]), name


@pytest.mark.slow
def test_ddp_ranks_stop_together(tiny, tmp_path):
    # Rank 0 stops early after two steps; rank 1 must stop with it instead of hanging.
    (s0, s1), (w0, w1) = _run_ddp(tiny, tmp_path, '1')
    assert s0['reason'] == s1['reason'] == 'early_stopping'
    assert s0['steps'] == s1['steps'] == 2
    for name in w0:
        assert torch.equal(w0[name], w1[name]), name


def test_warm_start_continues_or_initialises_matching_tensors(tiny, tmp_path):
    spec = load_train_spec(tiny)
    Trainer(spec, tmp_path / 'a', log=lambda *_: None).run(progress=False)
    same = replace(spec, train=replace(spec.train, init_from=str(tmp_path / 'a')))
    logs = []
    full = Trainer(same, tmp_path / 'b', log=logs.append)
    assert (full.step, full.samples) == (4, 16)  # every tensor matched: counters continue
    assert full.warmup_from == 4  # Adam starts empty here: the warm-up counts from step 4
    longer = replace(same, train=replace(same.train, max_steps=6))
    Trainer(longer, tmp_path / 'b6', log=logs.append).run(progress=False)
    resumed = Trainer(longer, tmp_path / 'b6', resume=True, log=logs.append)
    assert (resumed.step, resumed.warmup_from) == (6, 4)  # the origin is saved with Adam
    source = ckpt.load_weights(ckpt.resolve_checkpoint(tmp_path / 'a'))
    for name, value in full.net.state_dict().items():
        torch.testing.assert_close(value, source[name])
    heads = replace(same, network=replace(spec.network, rotation='6d', class_heads=True))
    partial = Trainer(heads, tmp_path / 'c', log=logs.append)
    assert (partial.step, partial.samples) == (0, 0)
    own = partial.net.state_dict()
    assert all(torch.equal(own[k], source[k]) for k in own if k.startswith(('edges', 'decoder')))
    assert 'rotation_head.out.linear.weight' not in source
    # The shared head's hidden layers carry over; each class starts from its translation
    # output; the 6D rotation output cannot come from an axis-angle one and stays random.
    torch.testing.assert_close(own['translation_head.hidden.0.weight'],
                               source['translation_head.0.weight'])
    torch.testing.assert_close(own['translation_head.out.linear.weight'],
                               source['translation_head.6.weight'].repeat(3, 1))
    assert own['rotation_head.out.linear.weight'].shape == (18, 32)
    assert re.search(r'warm start from .*: \d+/\d+ tensors', logs[-1])
    # A checkpoint from before the recipe keys (like the first bundled model) continues too.
    meta_file = ckpt.resolve_checkpoint(tmp_path / 'a') / ckpt.CONFIG
    meta = json.loads(meta_file.read_text())
    for key in ('rotation', 'class_heads'):
        del meta['network'][key]
    meta_file.write_text(json.dumps(meta))
    assert Trainer(same, tmp_path / 'e', log=logs.append).step == 4
    bad = replace(spec, train=replace(spec.train, init_from=str(tmp_path / 'missing')))
    with pytest.raises(FileNotFoundError, match='checkpoint not found'):
        Trainer(bad, tmp_path / 'd')


def test_compile_wraps_the_ddp_module_not_the_bare_network(tiny, monkeypatch):
    # Compiling first and wrapping the bare network in DDP afterwards dropped the compiled
    # graph under DDP; the step must call compile(DDP(net)).
    class FakeDDP(torch.nn.Module):
        def __init__(self, module, **kwargs):
            super().__init__()
            self.module = module

    monkeypatch.setattr(torch.nn.parallel, 'DistributedDataParallel', FakeDDP)
    trainer = Trainer(load_train_spec(tiny, {'compile': True}), tiny.parent / 'unused',
                      log=lambda m: None)
    assert trainer.model._orig_mod is trainer.net  # alone: the compiled network
    trainer.world = 2
    wrapped = trainer._wrap_model()
    assert isinstance(wrapped._orig_mod, FakeDDP)
    assert wrapped._orig_mod.module is trainer.net
    trainer.spec = replace(trainer.spec, train=replace(trainer.spec.train, compile=False))
    assert isinstance(trainer._wrap_model(), FakeDDP)


def test_training_threads_setting(monkeypatch):
    from cloudaae_ros.training import config as tc
    cpu, cuda = torch.device('cpu'), torch.device('cuda')
    monkeypatch.setattr(tc, 'usable_cores', lambda: 8)
    assert tc.training_threads(TrainConfig(workers=1), cpu) == 7
    assert tc.training_threads(TrainConfig(workers=2), cpu, local_world=2) == 2
    assert tc.training_threads(TrainConfig(workers=9), cpu) == 1
    assert tc.training_threads(TrainConfig(threads=3, workers=1), cpu) == 3
    assert tc.training_threads(TrainConfig(workers=1), cuda) == 0
    for bad in ('auto', 2.7, True, -1):
        with pytest.raises(ValueError, match=r'training threads must be an integer >= 0'):
            TrainConfig(threads=bad)
    with pytest.raises(ValueError, match=r'training precision must be one of fp32, bf16, '
                       r'auto, got .half.'):
        TrainConfig(precision='half')
    assert tc.resolve_precision('bf16', cuda) == 'fp32'
    assert tc.resolve_precision('fp32', cpu) == 'fp32'
    monkeypatch.setattr(tc, 'native_bf16', lambda: False)
    assert tc.resolve_precision('auto', cpu) == 'fp32'
    assert tc.resolve_precision('bf16', cpu) == 'bf16'
