# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The README's main job: ``python -m cloudaae_ros demo`` answers every demo object over DDS."""

import os
from pathlib import Path
import random
import re
import subprocess
import sys

import pytest


@pytest.mark.ros
@pytest.mark.slow
def test_demo_answers_every_object(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(201, 230)), PYTHONUNBUFFERED='1')
    run = subprocess.run([sys.executable, '-m', 'cloudaae_ros', 'demo', '--rate', '1',
                          '--overlays', str(tmp_path / 'overlays')],
                         capture_output=True, text=True, timeout=180, env=env)
    out = run.stdout
    assert run.returncode == 0, out + run.stderr
    summary = re.search(r'summary: (\d+) frames, (\d+)/(\d+) objects answered', out)
    assert summary, out
    frames, answered, total = map(int, summary.groups())
    assert frames == 6 and answered == total == 24
    assert len(re.findall(r'^  \w+ +t=\[.*\] m  ADD(-S)? +[\d.]+ mm', out, re.M)) == 24
    surface = re.search(r'ADD-S < 10% diameter: (\d+)/24, ADD\(-S\) < 10% diameter: (\d+)/24', out)
    assert surface, out
    # the default pipeline (hypotheses) puts the surface of most demo objects in place
    assert int(surface.group(1)) >= 18, out
    # the summary is the last line, and it is the one the README promises (deterministic)
    assert out.strip().splitlines()[-1].startswith('summary: '), out
    readme = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    promised = re.search(r'ends with `(ADD-S < 10% diameter: \d+/24, ADD\(-S\) < 10%\s+'
                         r'diameter: \d+/24)`', readme)
    assert promised, 'the README names the summary make demo ends with'
    assert ' '.join(promised.group(1).split()) == surface.group(0), (promised.group(1), out)
    assert 'Traceback' not in run.stderr
    # the node's overlay topic, one PNG per frame, named by scene and image
    assert f'overlays: 6 PNGs in {tmp_path / "overlays"}' in out, out
    assert sorted(p.name for p in (tmp_path / 'overlays').iterdir()) == [
        f'{s:06d}_{i:06d}.png' for s in (0, 1) for i in (0, 1, 2)]
