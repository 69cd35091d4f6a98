# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Configuration errors end with one clear line and a non-zero exit, never a traceback.

The commands run as subprocesses, in parallel: ``python -m cloudaae_ros train`` and
``synthesize`` exit 2 with one ``error:`` line on stderr; the pose_estimator node exits 1
with one ``cannot start:`` line naming the problem (the parameter or the checkpoint file).
Unknown sections and unknown pose_source keys of a training YAML are refused by name.
"""

import os
from pathlib import Path
import random
import subprocess
import sys

import pytest

from cloudaae_ros.resources import default_checkpoint

REPO = Path(__file__).resolve().parents[1]
TRAIN_YAML = (REPO / 'config' / 'train_ycbv_paper.yaml').read_text()
CLASSES_YAML = (REPO / 'config' / 'ycbv_classes.yaml').read_text()


def _absolute(text):
    """Make the share-relative data paths of a bundled YAML absolute."""
    return text.replace(' data/', f' {REPO}/data/').replace(' config/', f' {REPO}/config/')


def _run_all(commands, env=None, timeout=120):
    """Run commands in parallel; return [(returncode, stdout, stderr)] in order."""
    procs = [subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for cmd in commands]
    out = []
    for proc in procs:
        try:
            stdout, stderr = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        out.append((proc.returncode, stdout, stderr))
    return out


def _train_configs(tmp):
    """name -> (config path, text the error line must contain)."""
    def write(name, text):
        path = tmp / f'{name}.yaml'
        path.write_text(text)
        return path
    train = _absolute(TRAIN_YAML)
    classes = _absolute(CLASSES_YAML)
    bad_name = write('classes_bad_name', classes.replace('name: mug,', 'name: my mug!,'))
    no_mesh = write('classes_no_mesh', '\n'.join(
        line for line in classes.splitlines() if not line.startswith('points_file')).replace(
        'data/ycbv/meshes/025_mug.ply', 'data/ycbv/meshes/nope.ply'))
    return {
        'bad_yaml': (write('bad_yaml', 'training: [1, 2\n'), 'bad YAML in'),
        'not_a_mapping': (write('list', '- 1\n- 2\n'), 'must hold a mapping'),
        'missing_config': (tmp / 'missing.yaml', 'training config not found'),
        'class_name': (write('class_name', train.replace(
            f'classes: {REPO}/config/ycbv_classes.yaml', f'classes: {bad_name}')),
            "class name 'my mug!' is not a valid ROS topic token"),
        'missing_class_table': (write('no_table', train.replace(
            'ycbv_classes.yaml', 'nope_classes.yaml')), 'class table not found'),
        'missing_model_file': (write('no_mesh', train.replace(
            f'classes: {REPO}/config/ycbv_classes.yaml', f'classes: {no_mesh}')),
            'model file not found'),
        'missing_pose_file': (write('no_poses', train.replace(
            'train_poses.npz', 'nope_poses.npz')), 'pose file not found'),
        'unknown_key': (write('unknown_key', train.replace(
            '  batch_size: 128', '  batch_size: 128\n  bach_size: 64')),
            "unknown keys in section 'training': bach_size"),
        'unknown_network_key': (write('unknown_net', train.replace(
            '  latent_size: 1024', '  latent_size: 1024\n  layers: 3')),
            "unknown keys in section 'network': layers"),
        'out_of_range': (write('range', train.replace('batch_size: 128', 'batch_size: -5')),
                         'batch_size must be >= 1'),
        'out_of_range_lr': (write('lr', train.replace('learning_rate: 0.0008',
                                                      'learning_rate: -1.0')),
                            'learning_rate'),
    }


def _check_error_output(code, stdout, stderr, expected, exit_code=2):
    assert code == exit_code, (code, stdout, stderr)
    assert 'Traceback' not in stderr + stdout, stderr
    lines = [line for line in stderr.splitlines() if line.startswith('error:')]
    assert len(lines) == 1, stderr
    assert expected in stderr, stderr


def test_train_config_errors_exit_2_with_one_error_line(tmp_path, capsys):
    """Each bad config is one error line and status 2, before any training step.

    The first case runs as a user runs it (its own process); the others call the same
    ``cli.main`` in this process, which saves an interpreter start (8 s) each.
    """
    from cloudaae_ros import cli
    cases = _train_configs(tmp_path)
    names = sorted(cases)

    def argv(name):
        return ['train', '--config', str(cases[name][0]), '--output',
                str(tmp_path / f'run_{name}'), '--max-steps', '1', '--no-progress', '--device',
                'cpu']
    results = _run_all([[sys.executable, '-m', 'cloudaae_ros'] + argv(names[0])])
    for name in names[1:]:
        code = cli.main(argv(name))
        results.append((code,) + tuple(capsys.readouterr()))
    for name, (code, stdout, stderr) in zip(names, results):
        _check_error_output(code, stdout, stderr, cases[name][1])
        assert not (tmp_path / f'run_{name}').exists() or not any(
            (tmp_path / f'run_{name}').glob('ckpt-*')), name  # no training step ran


def test_unknown_top_level_key_is_refused(tmp_path):
    from cloudaae_ros.training.config import load_train_spec
    path = tmp_path / 'typo.yaml'
    path.write_text(_absolute(TRAIN_YAML).replace('training:', 'trainng:'))
    with pytest.raises(ValueError, match='trainng'):
        load_train_spec(path)


def test_unknown_pose_source_key_is_refused(tmp_path):
    from cloudaae_ros.training.config import load_train_spec
    path = tmp_path / 'typo.yaml'
    path.write_text(_absolute(TRAIN_YAML).replace('  type: file', '  type: file\n  pth: x'))
    with pytest.raises(ValueError, match='pth'):
        load_train_spec(path)


def test_synthesize_unknown_class_exits_2(tmp_path):
    (code, stdout, stderr), = _run_all([[
        sys.executable, '-m', 'cloudaae_ros', 'synthesize', '--class', 'nope', '--output',
        str(tmp_path / 'x.ply')]])
    _check_error_output(code, stdout, stderr, "unknown class 'nope'")
    assert not (tmp_path / 'x.ply').exists()


def test_pose_estimator_start_up_errors_exit_1_with_one_line(tmp_path):
    source = default_checkpoint()
    truncated = tmp_path / 'truncated'
    truncated.mkdir()
    (truncated / 'config.json').write_text((source / 'config.json').read_text())
    weights = (source / 'model.safetensors').read_bytes()
    (truncated / 'model.safetensors').write_bytes(weights[:len(weights) // 3])
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'config.json').write_text('{"format": ')
    (garbage / 'model.safetensors').write_bytes(weights)
    no_weights = tmp_path / 'no_weights'
    no_weights.mkdir()
    (no_weights / 'config.json').write_text((source / 'config.json').read_text())
    cases = [
        (['-p', 'icp_iterations:=0'], "'icp_iterations'"),
        (['-p', 'checkpoint:=/nonexistent'], 'checkpoint not found: /nonexistent'),
        (['-p', f'checkpoint:={truncated}'], f'{truncated / "model.safetensors"}'),
        (['-p', f'checkpoint:={garbage}'], f'{garbage / "config.json"}'),
        (['-p', f'checkpoint:={no_weights}'], 'model.safetensors'),
        (['-p', 'max_segments:=0'], "'max_segments'"),
        (['-p', "label_map:=['1:nope']"], "unknown class 'nope'"),
        (['-p', 'label_map:=[1:nope]'], 'bad ROS arguments'),  # not YAML: rcl refuses it
    ]
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(100, 200)),
               RCUTILS_COLORIZED_OUTPUT='0', OMP_NUM_THREADS='1')
    node = 'cloudaae_ros.ros.pose_estimator_node'
    results = _run_all([[sys.executable, '-m', node, '--ros-args',
                         '-p', 'device:=cpu', *args] for args, _ in cases], env=env)
    for (args, expected), (code, stdout, stderr) in zip(cases, results):
        text = stdout + stderr
        assert code == 1, (args, text)
        assert 'Traceback' not in text, text
        lines = [line for line in text.splitlines() if 'cannot start:' in line]
        assert len(lines) == 1 and expected in lines[0], (args, text)
