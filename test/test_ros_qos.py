# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Input QoS over DDS with no Fast DDS profile anywhere (as a new user runs the node).

The pose_estimator and two camera-like publishers (test/qos_driver.py) each run in a
process of their own, every one with ``FASTRTPS_DEFAULT_PROFILES_FILE`` unset, on a private
ROS_DOMAIN_ID. First a reliable publisher (the QoS most camera drivers use): the node
(``input_qos`` auto) follows it to reliable, and after 200 malformed message sets every
one of four full-size 640x480 frames at 1 Hz (16UC1 and 32FC1 depth) is answered. Then a
best-effort publisher appears: the node follows it back to best effort, and its frames
are answered too; it also subscribes to ``overlay``, which the node then draws (``bgr8``,
the depth's header). With the old best-effort subscription and Fast DDS's default transport
(no ``config/fastdds_pose_estimator.xml``) the reliable run answered 1 of 4 frames, and a
best-effort publisher 2 of 6 (README, "Input QoS and transport").
"""

import json
import os
from pathlib import Path
import random
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')

import node_driver  # noqa: E402
from cloudaae_ros.resources import default_checkpoint  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.ros, pytest.mark.skipif(
    not (default_checkpoint() / 'config.json').is_file(), reason='needs the bundled model')]


@pytest.fixture(scope='module')
def no_profile(tmp_path_factory):
    """The environment of every process (no Fast DDS profile) and the node process."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')}
    env.update(ROS_DOMAIN_ID=str(random.randint(100, 200)), PYTHONUNBUFFERED='1',
               OMP_NUM_THREADS='1', RCUTILS_COLORIZED_OUTPUT='0')
    log_path = tmp_path_factory.mktemp('qos') / 'pose_estimator.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args',
             '-p', 'device:=cpu', '-p', 'diagnostics_period:=0.5', '-p',
             'publish_markers:=false'], env=env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    yield {'env': env, 'proc': proc, 'log': log_path}
    node_driver.stop_process(proc)
    assert 'Traceback' not in log_path.read_text()


def _publish(no_profile, *args):
    """Run test/qos_driver.py with ``args``; return its JSON report."""
    out = subprocess.run([sys.executable, str(REPO / 'test' / 'qos_driver.py'), *args],
                         env=no_profile['env'], cwd=REPO, capture_output=True, text=True,
                         timeout=150)
    assert out.returncode == 0, out.stderr[-3000:] + no_profile['log'].read_text()[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_reliable_publisher_every_frame_answered_after_malformed(no_profile):
    report = _publish(no_profile, '--reliability', 'reliable', '--malformed', '200',
                      '--frames', '4', '--rate', '1', '--wait-qos', 'reliable')
    print('\nreliable, no profile:', {k: v for k, v in report.items() if k != 'diagnostics'})
    diag = report['diagnostics']
    assert all(diag[f'input_qos_{k}'] == 'reliable' for k in ('depth', 'camera_info', 'mask'))
    assert report['answered'] == report['sent'] == 4, report
    assert int(diag['bad_depth_encoding']) >= 1 and int(diag['bad_depth_truncated']) >= 1
    assert int(diag['bad_camera_info_intrinsics']) >= 1 and int(diag['bad_size_mismatch']) >= 1
    # no malformed set reached the worker (one it estimated would hold back the first frame)
    assert int(diag['frames_received']) <= 4, diag
    assert no_profile['proc'].poll() is None
    log = no_profile['log'].read_text()
    assert "input 'depth': reliable (input_qos auto" in log
    assert log.count('large images on Fast DDS') == 1 and 'fastdds_large_images.xml' in log


def test_best_effort_publisher_is_followed_and_overlay_drawn(no_profile):
    report = _publish(no_profile, '--reliability', 'best_effort', '--malformed', '20',
                      '--frames', '2', '--rate', '2', '--wait-qos', 'best_effort',
                      '--resend', '--overlay')
    print('\nbest effort, no profile:', {k: v for k, v in report.items()
                                         if k != 'diagnostics'})
    diag = report['diagnostics']
    assert all(diag[f'input_qos_{k}'] == 'best_effort'
               for k in ('depth', 'camera_info', 'mask'))
    assert report['answered'] == report['sent'] == 2, report
    assert report['overlays'], report  # drawn while subscribed
    for encoding, width, height, frame_id in report['overlays'].values():
        assert (encoding, width, height) == ('bgr8', 640, 480)
        assert frame_id.startswith('qos_')
    assert no_profile['proc'].poll() is None
    assert "input 'depth': best_effort (input_qos auto" in no_profile['log'].read_text()
