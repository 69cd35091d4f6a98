# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The library outside ``cloudaae_ros/ros/`` must work without ROS: no rclpy, no *_msgs."""

import ast
import json
import os
from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'cloudaae_ros'


def _library_files():
    return sorted(p for p in PACKAGE.rglob('*.py')
                  if (PACKAGE / 'ros') not in p.parents and '__pycache__' not in p.parts)


def _module_name(path):
    parts = path.relative_to(REPO).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _is_ros(module):
    top = module.split('.')[0]
    return top == 'rclpy' or any(part.endswith('_msgs') for part in module.split('.'))


def test_library_files_found():
    names = {_module_name(p) for p in _library_files()}
    assert {'cloudaae_ros.data.synthesis', 'cloudaae_ros.model.network',
            'cloudaae_ros.training.trainer',
            'cloudaae_ros.commands.train'} <= names
    assert not any(n.startswith('cloudaae_ros.ros') for n in names)


def test_no_ros_imports_in_the_library_source():
    offenders = []
    for path in _library_files():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules = [node.module]
            else:
                continue
            offenders += [f'{path.relative_to(REPO)}:{node.lineno} imports {m}'
                          for m in modules if _is_ros(m)]
    assert not offenders, '\n'.join(offenders)


def test_importing_the_library_loads_no_ros_module():
    names = [_module_name(p) for p in _library_files()]
    code = (
        'import importlib, json, sys\n'
        f'for name in {names!r}:\n'
        '    importlib.import_module(name)\n'
        "print(json.dumps([sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'\n"
        "                         or any(p.endswith('_msgs') for p in m.split('.'))),\n"
        "                  'torch._dynamo' in sys.modules]))\n")
    env = {**os.environ, 'OMP_NUM_THREADS': '1',
           'PYTHONPATH': os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')])}
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=REPO, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    ros, dynamo = json.loads(result.stdout.strip().splitlines()[-1])
    assert ros == []
    # torch.compile's machinery (2.6 s) loads only when a model is compiled
    assert not dynamo, 'a library module imports torch._dynamo (e.g. torch.compiler.disable)'
