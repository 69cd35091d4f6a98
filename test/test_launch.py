# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The launch files (``launch/*.launch.py``), tested without the ``launch`` package.

``launch`` and ``launch_ros`` come with a ROS install, not from PyPI. Here each file is
compiled, linted, and its ``generate_launch_description()`` run against small stand-ins
of the launch API that record what they are given: every Node names this package and an
executable ``setup.py`` declares, every parameter file it defaults to exists in
``config/``, the estimator's inputs are remapped to launch arguments of their names, and
each parameter of a node is one its parameter dataclass declares. ``setup.py`` installs
the files to ``share/cloudaae_ros/launch`` (``test_colcon.py`` checks a colcon build).
"""

import ast
from dataclasses import fields
import importlib.util
from pathlib import Path
import subprocess
import sys
import types

import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / 'launch').glob('*.launch.py'))


class Recorded:
    """A stand-in launch object: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Config(Recorded):
    """LaunchConfiguration(name)."""


class Join(Recorded):
    """PathJoinSubstitution([parts])."""


class Share(Recorded):
    """FindPackageShare(package)."""


class Env(Recorded):
    """EnvironmentVariable(name, default_value=...)."""


class Argument(Recorded):
    """DeclareLaunchArgument(name, default_value=..., description=...)."""


class Node(Recorded):
    """launch_ros.actions.Node(**kwargs)."""


class Value(Recorded):
    """ParameterValue(value, value_type=...)."""


class Description(Recorded):
    """LaunchDescription([actions])."""


@pytest.fixture
def launch_api(monkeypatch):
    """Install the stand-ins as launch, launch.actions, ... launch_ros.substitutions."""
    modules = {
        'launch': {'LaunchDescription': Description},
        'launch.actions': {'DeclareLaunchArgument': Argument},
        'launch.substitutions': {'LaunchConfiguration': Config, 'PathJoinSubstitution': Join,
                                 'EnvironmentVariable': Env},
        'launch_ros': {},
        'launch_ros.actions': {'Node': Node},
        'launch_ros.parameter_descriptions': {'ParameterValue': Value},
        'launch_ros.substitutions': {'FindPackageShare': Share},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)


def _load(path):
    spec = importlib.util.spec_from_file_location(path.stem.replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def _console_scripts():
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                ' = cloudaae_ros.' in node.value:
            yield node.value.split(' = ')[0].strip()


def _config_file(value):
    """The config/ file a PathJoinSubstitution([FindPackageShare(pkg), 'config', f]) names."""
    assert isinstance(value, Join), value
    share, folder, name = value.args[0]
    assert isinstance(share, Share) and share.args == ('cloudaae_ros',) and folder == 'config'
    return REPO / 'config' / name


def test_the_files_compile_and_pass_flake8():
    assert [p.name for p in LAUNCH_FILES] == ['demo.launch.py', 'pose_estimator.launch.py']
    for path in LAUNCH_FILES:
        compile(path.read_text(), str(path), 'exec')
    proc = subprocess.run([sys.executable, '-m', 'ament_flake8.main', '--linelength', '99',
                           str(REPO / 'launch')], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:]


def test_nodes_name_declared_executables_and_existing_files(launch_api):
    scripts = set(_console_scripts())
    assert {'pose_estimator', 'scene_player'} <= scripts
    seen = set()
    for path in LAUNCH_FILES:
        description = _load(path)
        actions = description.args[0]
        declared = {a.args[0]: a.kwargs for a in actions if isinstance(a, Argument)}
        nodes = [a for a in actions if isinstance(a, Node)]
        assert nodes, path.name
        for node in nodes:
            assert node.kwargs['package'] == 'cloudaae_ros'
            assert node.kwargs['executable'] in scripts
            seen.add(node.kwargs['executable'])
            for item in node.kwargs['parameters']:
                if isinstance(item, Config):  # a parameter file argument
                    default = declared[item.args[0]]['default_value']
                    assert _config_file(default).is_file(), (path.name, default.args)
        for name, kwargs in declared.items():
            assert kwargs.get('description'), (path.name, name)
            default = kwargs['default_value']
            if isinstance(default, Join):
                assert _config_file(default).is_file()
    assert seen == {'pose_estimator', 'scene_player'}


def test_estimator_inputs_are_remapped_by_arguments(launch_api):
    from cloudaae_ros.ros.node_inputs import BOX_INPUT, COLOR_INPUT, INPUTS
    actions = _load(REPO / 'launch' / 'pose_estimator.launch.py').args[0]
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions
                if isinstance(a, Argument)}
    node = next(a for a in actions if isinstance(a, Node))
    remaps = {src: dst.args[0] for src, dst in node.kwargs['remappings']}
    for name in [name for name, _ in INPUTS] + [BOX_INPUT[0], COLOR_INPUT[1]]:
        assert remaps[name] == name and declared[name] == name  # default: unchanged
    assert declared['namespace'] == '' and declared['use_sim_time'] == 'false'
    assert _config_file(declared['params_file']).name == 'pose_estimator.yaml'


def test_player_parameters_are_declared_ones(launch_api):
    from cloudaae_ros.ros.scene_player_node import ScenePlayerParams
    actions = _load(REPO / 'launch' / 'demo.launch.py').args[0]
    player = next(a for a in actions if isinstance(a, Node)
                  and a.kwargs['executable'] == 'scene_player')
    overrides = next(p for p in player.kwargs['parameters'] if isinstance(p, dict))
    names = {f.name for f in fields(ScenePlayerParams)}
    assert set(overrides) <= names and {'bag', 'dataset'} <= set(overrides)
    types_ = {k: v.kwargs['value_type'] for k, v in overrides.items()}
    for f in fields(ScenePlayerParams):
        if f.name in types_:
            assert isinstance(getattr(ScenePlayerParams(), f.name), types_[f.name]), f.name


def test_setup_installs_the_launch_files(monkeypatch):
    import setuptools
    captured = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: captured.update(kw))
    monkeypatch.chdir(REPO)
    spec = importlib.util.spec_from_file_location('cloudaae_setup', REPO / 'setup.py')
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
    files = dict(captured['data_files'])
    assert sorted(files['share/cloudaae_ros/launch']) == [
        'launch/demo.launch.py', 'launch/pose_estimator.launch.py']
