# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""BOP frames -> recording -> played by the scene player -> the same poses as sent directly.

Two pose_estimator processes (the bundled model, CPU, frame by frame so that no timing
enters the result) answer the same frames of ``data/demo_sequence``: once sent directly
(``conversions.frame_to_messages``, stamped as in the recording, each after the previous
answer) and once from ``bag --from-bop`` played by the scene player's ``bag`` parameter.
Both answer every frame with the same poses (to 1e-6) under the same stamps.
"""

import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data import bop_bags  # noqa: E402
from cloudaae_ros.data.bop_dataset import BopDataset  # noqa: E402
from cloudaae_ros.resources import data_path  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402

FRAMES, RATE = 4, 0.5  # frames of the sequence, Hz (slower than the node answers)
# the recording carries the sequence's colour images (rgb/); the direct frames have none:
# both estimators pose on depth alone, so the answers compare
ARGS = node_driver.NODE_ARGS + ('-p', 'tracking:=false', '-p', 'use_color:=false')


class PoseDriver(node_driver.Driver):
    """A Driver that keeps every answer's poses: stamp ns -> (N, 7) x y z qx qy qz qw."""

    def __init__(self, **kwargs):
        self.poses = {}
        super().__init__(**kwargs)

    def _on_poses(self, msg):
        rows = [[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                 p.orientation.z, p.orientation.w] for p in msg.poses]
        with self.lock:
            self.poses[node_driver.stamp_ns(msg.header)] = np.array(rows).reshape(-1, 7)
        super()._on_poses(msg)


def _stamps():
    return [int(round(1e9 + k * 1e9 / RATE)) for k in range(FRAMES)]


def _direct(tmp_path):
    frames = list(BopDataset(data_path('demo_sequence'), 'test').frames())[:FRAMES]
    with node_driver.pose_estimator_process(tmp_path, PoseDriver, ARGS) as run:
        driver = run['driver']
        assert driver.wait_for_estimator(120.0)
        for frame, stamp in zip(frames, _stamps()):
            msgs = conv.frame_to_messages(frame, Header(frame_id='camera_color_optical_frame'))
            assert driver.send_until((*msgs, len(frame.gts)), stamp_ns=stamp,
                                     timeout=120.0) == stamp
        with driver.lock:
            return dict(driver.poses)


def _played(tmp_path, bag):
    from cloudaae_ros.ros.scene_player_node import ScenePlayerNode
    with node_driver.pose_estimator_process(tmp_path, lambda: PoseDriver(inputs=False),
                                            ARGS) as run:
        driver = run['driver']
        assert driver.wait(lambda: driver.diagnostics, 120.0)
        ctx = rclpy.Context()
        rclpy.init(context=ctx)  # the process's domain (set in the environment)
        try:
            player = ScenePlayerNode(context=ctx, parameter_overrides=[
                Parameter('bag', value=str(bag)), Parameter('loop', value=False),
                Parameter('exit_when_done', value=True)])
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(player)
            spin = threading.Thread(target=executor.spin_until_future_complete,
                                    args=(player.done, 120.0), daemon=True)
            spin.start()
            spin.join(150.0)
            assert player.done.done() and player.published == FRAMES
            last = _stamps()[-1]
            assert driver.wait(lambda: last in driver.poses, 120.0)
            time.sleep(1.0)
            executor.shutdown()
            player.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
        with driver.lock:
            return dict(driver.poses)


@pytest.mark.ros
@pytest.mark.slow
@needs_model
def test_played_recording_gives_the_direct_poses(tmp_path):
    bag = tmp_path / 'sequence'
    bop_bags.write_bop_bag(data_path('demo_sequence'), bag, rate_hz=RATE, max_frames=FRAMES)
    (tmp_path / 'direct').mkdir()
    (tmp_path / 'played').mkdir()
    direct = _direct(tmp_path / 'direct')
    played = _played(tmp_path / 'played', bag)
    assert sorted(direct) == sorted(played) == _stamps()  # every frame answered, same stamps
    for stamp in _stamps():
        assert direct[stamp].shape == played[stamp].shape and len(direct[stamp]) > 0
        np.testing.assert_allclose(played[stamp], direct[stamp], atol=1e-6)
