# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``--help`` of the node executables and the CLI's command list.

``ros2 run cloudaae_ros <node> --help`` runs the setup.py console script, i.e. the node's
``main()`` with ``sys.argv = [<node>, '--help']``; ``python -m cloudaae_ros <node> --help``
goes through cli.py to the same ``main``. Both must print the usage (what the node does,
every declared parameter with its default and description, how to pass them) and exit 0
without starting ROS; before, they started the node (and the estimator never returned).
"""

from pathlib import Path
import re
import subprocess
import sys

import pytest

rclpy = pytest.importorskip('rclpy')

from cloudaae_ros import cli  # noqa: E402
from cloudaae_ros.ros import node_help  # noqa: E402
from cloudaae_ros.ros.parameters import descriptor, parameter_fields  # noqa: E402
from cloudaae_ros.ros.pose_estimator_params import PoseEstimatorParams  # noqa: E402
from cloudaae_ros.ros.scene_player_node import ScenePlayerParams  # noqa: E402
from cloudaae_ros.ros.trainer_node import TrainerParams  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NODES = {'pose_estimator': PoseEstimatorParams, 'scene_player': ScenePlayerParams,
         'trainer': TrainerParams}


def _console_scripts():
    """Return {name: (module, function)} of setup.py's console_scripts."""
    text = (REPO / 'setup.py').read_text()
    return {m[1]: (m[2], m[3]) for m in re.finditer(
        r"'(\w+) = ([\w.]+):(\w+)'", text)}


def test_help_requested_reads_only_the_program_arguments():
    assert node_help.help_requested(['pose_estimator', '--help'])
    assert node_help.help_requested(['pose_estimator', '-h', '--ros-args', '-p', 'a:=1'])
    assert not node_help.help_requested(['pose_estimator'])
    assert not node_help.help_requested(['--help'])  # the program's own name
    assert not node_help.help_requested(['x', '--ros-args', '-p', 'frame_id:=x', '--help'])
    assert node_help.help_requested(['x', '--ros-args', '-p', 'a:=1', '--', '--help'])
    with pytest.raises(TypeError, match='argv must be a list of str'):
        node_help.help_requested('pose_estimator --help')
    with pytest.raises(ValueError, match='executable must name'):
        node_help.usage('', 'doc', TrainerParams)


@pytest.mark.parametrize('name', sorted(NODES))
def test_usage_lists_every_parameter(name):
    cls = NODES[name]
    text = node_help.usage(name, 'What it does.\n\nMore.', cls, '/x/config.yaml', 'mod.m')
    assert text.startswith(f'usage: ros2 run cloudaae_ros {name} [--ros-args')
    assert f'python -m cloudaae_ros {name}' in text and 'What it does.' in text
    assert 'More.' not in text  # the first paragraph only
    for flag in ('-p NAME:=VALUE', '--params-file FILE', '/x/config.yaml', '-r FROM:=TO',
                 'python -m pydoc mod.m'):
        assert flag in text, flag
    assert max(len(line) for line in text.splitlines()) <= node_help.WIDTH
    blocks = text.split('\nparameters:\n')[1]
    names = re.findall(r'^  (\w+) \(', blocks, flags=re.M)
    assert names == [f.name for f in parameter_fields(cls)]
    for f in parameter_fields(cls):
        entry = re.search(rf'^  {f.name} \((.*)\)\n((?:      .*\n?)*)', blocks, flags=re.M)
        facts, described = entry[1], ' '.join(entry[2].split())
        assert ' '.join(descriptor(f).description.split()) == described, f.name
        assert f'default {node_help._value_text(f.default)}' in facts, f.name
        assert ('read-only' in facts) == descriptor(f).read_only, f.name
    runtime = any(not descriptor(f).read_only for f in parameter_fields(cls))
    assert ('ros2 param set' in text) == runtime


def test_usage_shows_defaults_as_they_are_typed():
    assert node_help._value_text(True) == 'true' and node_help._value_text(False) == 'false'
    assert node_help._value_text('') == "''" and node_help._value_text('16UC1') == '16UC1'
    assert node_help._value_text(()) == '[]' and node_help._value_text(('a', 'b')) == '[a, b]'
    assert node_help._value_text(0.5) == '0.5' and node_help._value_text(3) == '3'
    text = ' '.join(' '.join(node_help.parameter_lines(ScenePlayerParams)).split())
    assert 'rate_hz (float, default 2.0, range 0.01..100.0, read-only)' in text
    assert "depth_encoding (str, default 16UC1)" in text and 'One of: 16UC1, 32FC1.' in text


def test_help_starts_no_ros(monkeypatch, capsys):
    """The usage comes before rclpy.init: with init broken, --help still answers 0."""
    from cloudaae_ros.ros import scene_player_node, trainer_node

    def no_init(*args, **kwargs):
        raise AssertionError('rclpy.init called for --help')
    monkeypatch.setattr(rclpy, 'init', no_init)
    for module, name in ((scene_player_node, 'scene_player'), (trainer_node, 'trainer')):
        assert module.main([name, '--help']) == 0
        assert capsys.readouterr().out.startswith(f'usage: ros2 run cloudaae_ros {name}')


def test_every_cli_command_answers_help(capsys):
    for name in cli.COMMANDS:
        try:
            code = cli.main([name, '--help'])
        except SystemExit as exc:  # argparse
            code = exc.code
        out = capsys.readouterr().out
        assert code == 0 and out.startswith('usage:'), (name, out[:200])


@pytest.mark.slow
def test_node_executables_print_usage_and_exit():
    """The console scripts (what ros2 run starts) and python -m cloudaae_ros <node>."""
    scripts = _console_scripts()
    assert set(NODES) <= set(scripts)
    commands = {}
    for name in NODES:
        module, function = scripts[name]
        code = (f'import sys; sys.argv = [{name!r}, "--help"]; from {module} import '
                f'{function}; sys.exit({function}())')
        commands[f'ros2 run {name}'] = [sys.executable, '-c', code]
        commands[f'-m {name}'] = [sys.executable, '-m', 'cloudaae_ros', name, '--help']
    procs = {key: subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
             for key, cmd in commands.items()}
    for key, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:  # the node started instead
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f'{key} --help did not exit: {out[-500:]} {err[-500:]}')
        name = key.split()[-1]
        assert proc.returncode == 0, (key, err[-2000:])
        assert out.startswith(f'usage: ros2 run cloudaae_ros {name}'), (key, out[:300])
        assert '\nparameters:\n' in out and '--params-file' in out, key
        assert 'cannot start' not in out + err and '[INFO]' not in out + err, key


def test_readme_cli_list_names_every_command():
    text = (REPO / 'README.md').read_text()
    bullet = re.search(r'^- \*\*CLI\*\*: `python -m cloudaae_ros <command>`:(.*?)(?:\n-|\n\n)',
                       text, flags=re.M | re.S)
    assert bullet is not None, 'the README has no CLI bullet'
    assert re.findall(r'`(\w+)`', bullet[1]) == list(cli.COMMANDS)
