# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.model.checkpoint: round trip, atomic writes, safe loading, pruning."""

import json

import pytest
import torch
from torch import nn

from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.model.checkpoint import CheckpointError
from fake_cuda import fake_cuda


class _Payload:
    """Unpickling this creates ``marker``: the file must never appear on a safe load."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, 'w'))


def _model(seed=0):
    torch.manual_seed(seed)
    model = nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8), nn.ReLU(), nn.Linear(8, 2))
    model(torch.randn(16, 4))  # non-trivial batch-norm buffers
    return model


def _state(model):
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(5, 4)).sum().backward()
    opt.step()
    return {'optimizer': opt.state_dict(), 'torch_rng': torch.get_rng_state(), 'step': 3,
            'history': [1.5, 2.5]}


def test_round_trip(tmp_path):
    model = _model()
    state = _state(model)
    target = tmp_path / 'run' / 'ckpt-00000003'
    out = ckpt.save_checkpoint(target, model, {'step': 3, 'network': {'k': 10}}, state)
    assert out == target and target.is_dir()
    assert sorted(p.name for p in target.iterdir()) == [ckpt.CONFIG, ckpt.WEIGHTS, ckpt.STATE]
    config = ckpt.read_config(target)
    assert config == {'format': ckpt.FORMAT, 'step': 3, 'network': {'k': 10}}
    weights = ckpt.load_weights(target)
    assert set(weights) == set(model.state_dict())
    for name, value in model.state_dict().items():
        assert torch.equal(weights[name], value), name
    fresh = _model(seed=5)
    ckpt.apply_weights(fresh, weights)
    x = torch.randn(3, 4)
    fresh.eval()
    model.eval()
    assert torch.equal(fresh(x), model(x))
    loaded = ckpt.load_training_state(target)
    assert loaded['step'] == 3 and loaded['history'] == [1.5, 2.5]
    assert torch.equal(loaded['torch_rng'], state['torch_rng'])
    opt = torch.optim.Adam(fresh.parameters(), lr=1e-3)
    opt.load_state_dict(loaded['optimizer'])
    # No stray temporary directory next to the checkpoint.
    assert [p.name for p in target.parent.iterdir()] == ['ckpt-00000003']


def test_resolve_checkpoint(tmp_path):
    run = tmp_path / 'run'
    for step in (2, 4):
        ckpt.save_checkpoint(run / f'ckpt-{step:08d}', _model(), {'step': step})
    ckpt.write_latest(run, 'ckpt-00000002')
    assert (run / 'latest').read_text() == 'ckpt-00000002\n'
    assert ckpt.resolve_checkpoint(run) == run / 'ckpt-00000002'
    assert ckpt.resolve_checkpoint(run / 'ckpt-00000004') == run / 'ckpt-00000004'
    assert ckpt.resolve_checkpoint(run / 'ckpt-00000004' / ckpt.WEIGHTS) == \
        run / 'ckpt-00000004'
    assert ckpt.resolve_checkpoint(run / 'ckpt-00000004' / ckpt.CONFIG) == \
        run / 'ckpt-00000004'
    assert ckpt.load_training_state(run / 'ckpt-00000004') is None
    with pytest.raises(FileNotFoundError, match='checkpoint not found: .*nowhere'):
        ckpt.resolve_checkpoint(tmp_path / 'nowhere')
    (run / 'ckpt-00000004' / ckpt.CONFIG).unlink()
    with pytest.raises(FileNotFoundError, match='has no config.json'):
        ckpt.resolve_checkpoint(run / 'ckpt-00000004')
    with pytest.raises(FileExistsError, match='checkpoint already exists'):
        ckpt.save_checkpoint(run / 'ckpt-00000002', _model(), {})


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    def broken_save(tensors, filename):
        with open(filename, 'wb') as f:
            f.write(b'\x00' * 10)  # a partial file, then the crash
        raise OSError('disk full')
    monkeypatch.setattr(ckpt, 'save_file', broken_save)
    run = tmp_path / 'run'
    with pytest.raises(OSError, match='disk full'):
        ckpt.save_checkpoint(run / 'ckpt-00000001', _model(), {'step': 1})
    assert list(run.iterdir()) == []
    assert ckpt.list_checkpoints(run) == []


def test_atomic_write_when_the_state_fails(tmp_path):
    run = tmp_path / 'run'
    with pytest.raises(Exception):
        ckpt.save_checkpoint(run / 'ckpt-00000001', _model(), {'step': 1},
                             {'bad': lambda: None})  # not picklable
    assert list(run.iterdir()) == []


def test_truncated_weights_raise_checkpoint_error_naming_the_file(tmp_path):
    target = ckpt.save_checkpoint(tmp_path / 'ckpt-00000001', _model(), {'step': 1})
    weights = target / ckpt.WEIGHTS
    data = weights.read_bytes()
    weights.write_bytes(data[:len(data) // 2])
    with pytest.raises(CheckpointError, match=r'corrupt or truncated .*model\.safetensors'):
        ckpt.load_weights(target)
    weights.write_bytes(b'')
    with pytest.raises(CheckpointError, match=r'model\.safetensors'):
        ckpt.load_weights(target)
    weights.unlink()
    with pytest.raises(CheckpointError, match=r'model\.safetensors'):
        ckpt.load_weights(target)


def test_pickle_payload_in_training_state_is_refused(tmp_path):
    # Control: the payload is live, an unsafe load does run it.
    live_marker = tmp_path / 'live_marker'
    torch.save({'optimizer': _Payload(live_marker)}, tmp_path / 'live.pt')
    torch.load(tmp_path / 'live.pt', weights_only=False)
    assert live_marker.exists()

    marker = tmp_path / 'pwned_marker'
    target = ckpt.save_checkpoint(tmp_path / 'ckpt-00000001', _model(), {'step': 1})
    torch.save({'optimizer': _Payload(marker), 'step': 1}, target / ckpt.STATE)
    with pytest.raises(CheckpointError, match=r'refused to load training state .*'
                                              r'training_state\.pt'):
        ckpt.load_training_state(target)
    assert not marker.exists()


def test_truncated_training_state(tmp_path):
    target = ckpt.save_checkpoint(tmp_path / 'ckpt-00000001', _model(), {'step': 1},
                                  _state(_model()))
    state = target / ckpt.STATE
    state.write_bytes(state.read_bytes()[:100])
    with pytest.raises(CheckpointError, match=r'training_state\.pt'):
        ckpt.load_training_state(target)


def test_bad_config(tmp_path):
    target = ckpt.save_checkpoint(tmp_path / 'ckpt-00000001', _model(), {'step': 1})
    (target / ckpt.CONFIG).write_text('{"format": ')
    with pytest.raises(CheckpointError, match=r'corrupt checkpoint config .*config\.json'):
        ckpt.read_config(target)
    (target / ckpt.CONFIG).write_text(json.dumps({'format': 'other/9'}))
    with pytest.raises(CheckpointError, match=r'is not a cloudaae_ros/1 checkpoint config'):
        ckpt.read_config(target)
    (target / ckpt.CONFIG).write_text('[1, 2]')
    with pytest.raises(CheckpointError, match='is not a cloudaae_ros/1 checkpoint config'):
        ckpt.read_config(target)


def test_apply_weights_mismatch():
    weights = _model().state_dict()
    other = nn.Sequential(nn.Linear(4, 3))
    with pytest.raises(CheckpointError, match=r'my.ckpt does not match the network: '
                                              r'unexpected 1\.bias, .* \.\.\.; shape 0\.bias: '
                                              r'\(8,\) for \(3,\)'):
        ckpt.apply_weights(other, weights, source='my.ckpt')
    fewer = {k: v for k, v in weights.items() if k != '3.bias'}
    with pytest.raises(CheckpointError, match=r'checkpoint does not match the network: missing '
                                              r'3\.bias$'):
        ckpt.apply_weights(_model(), fewer)


def test_a_device_failure_while_loading_is_not_called_corruption(tmp_path, monkeypatch):
    target = ckpt.save_checkpoint(tmp_path / 'ckpt-00000001', _model(), {'step': 1})
    oom = torch.OutOfMemoryError('CUDA out of memory. Tried to allocate 20.00 MiB')
    with fake_cuda(monkeypatch) as cuda:
        weights = ckpt.load_weights(target, 'cuda')
        assert weights and all(v.is_cuda for v in weights.values())
        cuda.fail_on_move = oom
        with pytest.raises(RuntimeError, match=r'model\.safetensors were read but cannot be put '
                                               r'on cuda: OutOfMemoryError: CUDA out of '
                                               r'memory') as info:
            ckpt.load_weights(target, 'cuda')
        assert not isinstance(info.value, CheckpointError) and info.value.__cause__ is oom
        cuda.fail_on_move = None
        net = _model(seed=5).to('cuda')
        cuda.fail_on_move = oom
        with pytest.raises(RuntimeError, match='my.ckpt: the weights match the network but '
                                               'could not be copied into it on cuda:0') as info:
            ckpt.apply_weights(net, ckpt.load_weights(target), source='my.ckpt')
        assert not isinstance(info.value, CheckpointError)
    weights = target / ckpt.WEIGHTS
    weights.write_bytes(weights.read_bytes()[:50])  # still corruption, on any device
    with pytest.raises(CheckpointError, match=r'corrupt or truncated .*model\.safetensors'):
        ckpt.load_weights(target, 'cuda')


def test_list_and_prune_keep_the_last_k(tmp_path):
    run = tmp_path / 'run'
    assert ckpt.list_checkpoints(run) == []
    for step in (1, 2, 9, 10, 11):
        ckpt.save_checkpoint(run / f'ckpt-{step}', _model(), {'step': step})
    (run / 'ckpt-notes').mkdir()
    (run / '.ckpt-12.tmpabc').mkdir()  # a crashed write
    (run / 'ckpt-13').write_text('not a directory')
    assert [p.name for p in ckpt.list_checkpoints(run)] == [
        'ckpt-1', 'ckpt-2', 'ckpt-9', 'ckpt-10', 'ckpt-11']
    ckpt.prune_checkpoints(run, 2)
    assert [p.name for p in ckpt.list_checkpoints(run)] == ['ckpt-10', 'ckpt-11']
    assert (run / 'ckpt-notes').is_dir()
    ckpt.prune_checkpoints(run, 5)
    assert len(ckpt.list_checkpoints(run)) == 2
    ckpt.save_checkpoint(run / 'ckpt-3', _model(), {'step': 3})
    ckpt.write_latest(run, 'ckpt-3')  # the latest is never pruned, whatever its step
    ckpt.prune_checkpoints(run, 1)
    assert [p.name for p in ckpt.list_checkpoints(run)] == ['ckpt-3', 'ckpt-11']
    with pytest.raises(ValueError, match='keep must be >= 1, got 0'):
        ckpt.prune_checkpoints(run, 0)


def test_export_keeps_the_model_card(tmp_path):
    from cloudaae_ros.commands.export import export_checkpoint
    from cloudaae_ros.resources import default_checkpoint
    out = tmp_path / 'model'
    out.mkdir()
    (out / 'README.md').write_text('# model card\n')
    (out / 'stale.txt').write_text('from an older export\n')
    export_checkpoint(default_checkpoint(), out, {'note': 'test'})
    assert (out / 'README.md').read_text() == '# model card\n'
    assert not (out / 'stale.txt').exists()
    assert (out / 'model.safetensors').is_file() and (out / 'config.json').is_file()


def test_average_weights_is_the_mean_and_refuses_mismatches():
    a, b, c = (_model(seed).state_dict() for seed in (1, 2, 3))
    c = {k: v + 5 if k.endswith('num_batches_tracked') else v for k, v in c.items()}
    mean = ckpt.average_weights([a, b, c])
    for name, value in c.items():
        if value.is_floating_point():
            # a naive reference: the sum of the three, one tensor at a time, over three
            torch.testing.assert_close(mean[name], (a[name] + b[name] + c[name]) / 3)
            assert mean[name].dtype == torch.float32
        else:  # batch-norm step counters: the last one's
            assert torch.equal(mean[name], value)
    one = ckpt.average_weights([a])
    assert all(torch.equal(one[k].to(v.dtype), v) for k, v in a.items())  # identity
    a16 = {k: v.half() if v.is_floating_point() else v for k, v in a.items()}
    half = ckpt.average_weights([a16, b])
    for name, value in half.items():
        if value.is_floating_point():
            assert value.dtype == torch.float32
            torch.testing.assert_close(value, (a16[name].float() + b[name]) / 2)
    with pytest.raises(ValueError, match='at least one set of weights'):
        ckpt.average_weights([])
    with pytest.raises(TypeError, match=r'weights\[0\] is not a dict of tensors'):
        ckpt.average_weights([[1, 2], b])
    fewer = {k: v for k, v in a.items() if k != next(iter(a))}
    with pytest.raises(ValueError, match=r'weights\[0\] and the last differ in names'):
        ckpt.average_weights([fewer, b])
    other = dict(a)
    name = next(k for k, v in a.items() if v.dim() == 2)
    other[name] = torch.zeros(3, 3)
    with pytest.raises(ValueError, match=rf'weights\[0\] and the last differ in shape: {name}'):
        ckpt.average_weights([other, b])


def test_export_averages_checkpoints_and_writes_float32(tmp_path):
    from cloudaae_ros.commands.export import export_checkpoint, main
    paths = []
    for step, seed in ((10, 1), (20, 2)):
        model = _model(seed)
        paths.append(ckpt.save_checkpoint(tmp_path / f'ckpt-{step}', model,
                                          {'step': step, 'network': {'n': 1}}))
    # given newest first (a run directory names its newest): taken in the order of steps
    out = export_checkpoint(paths[::-1], tmp_path / 'avg', {'note': 'x'})
    config = json.loads((out / ckpt.CONFIG).read_text())
    assert config['step'] == 20 and config['weights_dtype'] == 'float32'
    assert config['model_card'] == {'averaged_checkpoints': '2 (steps 10, 20)', 'note': 'x'}
    mean = ckpt.load_weights(out)
    a, b = (ckpt.load_weights(p) for p in paths)
    for name, value in b.items():
        if value.is_floating_point():
            torch.testing.assert_close(mean[name], (a[name] + value) / 2)
    # a float16 source exported without --half is stored as the float32 it says it is
    assert main(['--checkpoint', str(paths[0]), '--output', str(tmp_path / 'h'),
                 '--half']) == 0
    assert main(['--checkpoint', str(tmp_path / 'h'), '--output', str(tmp_path / 'f')]) == 0
    back = ckpt.load_weights(tmp_path / 'f')
    assert all(v.dtype == torch.float32 for v in back.values() if v.is_floating_point())
    assert json.loads((tmp_path / 'f' / ckpt.CONFIG).read_text())['weights_dtype'] == 'float32'
    other = ckpt.save_checkpoint(tmp_path / 'ckpt-30', _model(3),
                                 {'step': 30, 'network': {'n': 2}})
    with pytest.raises(ValueError, match='their network configs differ'):
        export_checkpoint([paths[0], other], tmp_path / 'bad')
    assert not (tmp_path / 'bad').exists()
    classes = ckpt.save_checkpoint(tmp_path / 'ckpt-40', _model(4),
                                   {'step': 40, 'network': {'n': 1}, 'classes': ['a']})
    with pytest.raises(ValueError, match='their classes configs differ'):
        export_checkpoint([paths[0], classes], tmp_path / 'bad')
    with pytest.raises(ValueError, match='cannot average a checkpoint with itself'):
        export_checkpoint([paths[0], tmp_path / 'ckpt-10'], tmp_path / 'bad')
    wider = nn.Sequential(nn.Linear(4, 9))
    shape = ckpt.save_checkpoint(tmp_path / 'ckpt-50', wider, {'step': 50, 'network': {'n': 1}})
    with pytest.raises(ValueError, match=r'cannot average .*ckpt-10.*differ in names'):
        export_checkpoint([paths[0], shape], tmp_path / 'bad')
    assert not (tmp_path / 'bad').exists()
    with pytest.raises(ValueError, match='at least one checkpoint'):
        export_checkpoint([], tmp_path / 'none')
