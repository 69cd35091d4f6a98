# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``colcon build`` builds the package and installs the executables where ros2 run looks."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ('pose_estimator', 'trainer', 'scene_player')


def _copy_package(dst):
    ignore = shutil.ignore_patterns('.venv', 'build', 'install', 'log', '.git', '__pycache__',
                                    '.pytest_cache', '*.egg-info')
    shutil.copytree(REPO, dst, ignore=ignore)


@pytest.mark.slow
def test_colcon_build_installs_executables_and_share(tmp_path):
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        pytest.skip('colcon is not installed in this environment')
    _copy_package(tmp_path / 'src' / 'cloudaae_ros')
    env = dict(os.environ, PATH=f'{colcon.parent}{os.pathsep}{os.environ.get("PATH", "")}')
    run = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    prefix = tmp_path / 'install' / 'cloudaae_ros'
    for name in EXECUTABLES:
        exe = prefix / 'lib' / 'cloudaae_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    share = prefix / 'share' / 'cloudaae_ros'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'pose_estimator.yaml').is_file()
    for name in ('pose_estimator.launch.py', 'demo.launch.py'):  # where ros2 launch looks
        assert (share / 'launch' / name).is_file(), name
    assert (share / 'models' / 'ycbv_default' / 'model.safetensors').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'cloudaae_ros').is_file()
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    assert not (site / 'benchmarks').exists()
    code = ('import cloudaae_ros.resources as r; '
            'print(r.__file__); print(r.share_directory())')
    probe = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, capture_output=True,
                           text=True, timeout=60,
                           env=dict(os.environ, PYTHONPATH=str(site),
                                    AMENT_PREFIX_PATH=str(prefix)))
    assert probe.returncode == 0, probe.stderr
    module_file, share_dir = probe.stdout.split()
    assert module_file.startswith(str(site))
    assert Path(share_dir) == share
