# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The scene player's first frame waits for the estimator's inputs, not the ground truth.

Pure tests of the settling rule, in-process tests of the player node against a subscriber
in the same process (inputs only, ground truth never subscribed, nobody at all), and a
``ros`` test of the case the review found: a pose_estimator process running on its own
(best-effort subscriptions until it sees a publisher) and a player started beside it by
hand with no ``start_delay``, of whose 5 frames the estimator had received 1 or 2. It must
receive every frame. And the player publishes ``color`` (rgb8) where a scene has ``rgb/``
images (data/ycbv_real_video, the demo scenes), none where it has not (data/real_video).
"""

import os
import random
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import PoseArray  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.ros import parameters  # noqa: E402
from cloudaae_ros.ros import scene_player_node as player_mod  # noqa: E402
from cloudaae_ros.ros.scene_player_node import (ScenePlayerNode,  # noqa: E402
                                                ScenePlayerParams, subscribers_settled,
                                                topic_state)

REPO = node_driver.REPO
RELIABLE, BEST_EFFORT = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT


def _endpoint(gid, reliability=RELIABLE):
    return SimpleNamespace(endpoint_gid=[gid, 0, 0], qos_profile=SimpleNamespace(
        reliability=reliability))


# -- the settling rule ------------------------------------------------------------------------
def test_topic_state_and_settling_rule():
    assert topic_state(1, [_endpoint(2), _endpoint(1)]) == (1, ((1, 0, 0), (2, 0, 0)), True)
    assert topic_state(1, [_endpoint(1, BEST_EFFORT)])[2] is False
    assert topic_state(0, []) == (0, (), True)
    reliable = topic_state(1, [_endpoint(1)])
    best_effort = topic_state(1, [_endpoint(2, BEST_EFFORT)])
    short, long_ = player_mod.SETTLED_RELIABLE_S, player_mod.SETTLED_OTHER_S
    assert short < long_
    assert not subscribers_settled([reliable, topic_state(0, [])], 100.0)  # one unmatched
    assert not subscribers_settled([reliable] * 3, short * 0.5)
    assert subscribers_settled([reliable] * 3, short)
    # a best-effort subscriber may be an input_qos auto estimator about to turn reliable
    assert not subscribers_settled([reliable, best_effort], long_ * 0.9)
    assert subscribers_settled([reliable, best_effort], long_)
    # a subscriber in the graph that the publisher has not matched yet: wait longer too
    half = topic_state(1, [_endpoint(1), _endpoint(2)])
    assert not subscribers_settled([half], short * 2) and subscribers_settled([half], long_)
    with pytest.raises(ValueError, match='unchanged_s must be >= 0'):
        subscribers_settled([reliable], -1.0)


def test_yaml_matches_the_defaults():
    import yaml
    values = yaml.safe_load((REPO / 'config' / 'scene_player.yaml').read_text())
    values = values['/**']['ros__parameters']
    defaults = parameters.to_dict(ScenePlayerParams())
    assert set(values) == set(defaults)
    for name, value in values.items():
        assert value == defaults[name], name
    assert ScenePlayerParams().wait_for_inputs and not ScenePlayerParams().wait_for_subscribers
    with pytest.raises(parameters.ParameterError, match="'wait_timeout' = -1.0 is out of range"):
        ScenePlayerParams(wait_timeout=-1.0)


# -- in process -------------------------------------------------------------------------------
class _Run:
    """A player (and optionally a subscriber node) on a private context and domain."""

    def __init__(self, inputs=False, color=False, **params):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=random.randint(201, 230))
        self.nodes, self.got = [], {'depth': 0, 'camera_info': 0, 'mask': 0}
        if inputs:
            sub = Node('inputs', context=self.ctx)
            for key, kind in (('depth', Image), ('camera_info', CameraInfo), ('mask', Image)) \
                    + ((('color', Image),) if color else ()):
                self.got[key] = 0
                sub.create_subscription(kind, key, self._count(key), 10)
            self.nodes.append(sub)
        overrides = {'max_frames': 3, 'loop': False, 'exit_when_done': True, 'rate_hz': 20.0,
                     **params}
        self.player = ScenePlayerNode(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        self.nodes.append(self.player)

    def _count(self, key):
        def callback(_msg):
            self.got[key] += 1
        return callback

    def play(self, timeout):
        """Spin until the player is done; return the seconds it took."""
        executor = SingleThreadedExecutor(context=self.ctx)
        for node in self.nodes:
            executor.add_node(node)
        start = time.monotonic()
        executor.spin_until_future_complete(self.player.done, timeout_sec=timeout)
        took = time.monotonic() - start
        end = time.monotonic() + 0.5
        while time.monotonic() < end:  # the last messages reach the subscriber
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        return took

    @staticmethod
    def logged(err, level):
        """Return the player's log lines of ``level`` ('INFO', 'WARN') in stderr text."""
        return '\n'.join(line for line in err.splitlines()
                         if f'[{level}]' in line and '[scene_player]' in line)

    def close(self):
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_first_frame_waits_for_inputs_not_ground_truth(capfd):
    run = _Run(inputs=True, wait_timeout=20.0)
    try:
        took = run.play(30.0)
        assert run.player.done.done() and run.player.published == 3
        assert run.got == {'depth': 3, 'camera_info': 3, 'mask': 3}
        err = capfd.readouterr().err
        info, warning = run.logged(err, 'INFO'), run.logged(err, 'WARN')
        assert 'first frame waits for subscribers on depth, camera_info, mask (and color, if ' \
            'subscribed) (wait_timeout 20 s)' in info
        assert 'subscribers matched after' in info and 'depth 1, camera_info 1, mask 1' in info
        assert 'ground_truth' not in info and not warning
        assert took < 15.0  # settled, not timed out (no ground-truth subscriber exists)
    finally:
        run.close()


def test_a_colour_subscriber_is_waited_for_too(capfd):
    run = _Run(inputs=True, color=True, wait_timeout=20.0)
    try:
        run.play(30.0)
        assert run.got == {'depth': 3, 'camera_info': 3, 'mask': 3, 'color': 3}
        info = run.logged(capfd.readouterr().err, 'INFO')
        assert 'depth 1, camera_info 1, mask 1, color 1' in info
    finally:
        run.close()


def test_paced_frames_keep_the_stamps_they_were_due_at():
    """pace_answers: held frames are stamped 1 / rate_hz apart, not when they went out."""
    run = _Run(pace_answers=True, pace_timeout=0.1, rate_hz=20.0, wait_for_inputs=False)
    try:
        sent = []
        publish = run.player.pub_depth.publish
        run.player.pub_depth.publish = lambda msg: (
            sent.append((_stamp_ns(msg), time.monotonic())), publish(msg))
        run.play(30.0)
        assert len(sent) == 3
        stamps, times = zip(*sent)
        assert [b - a for a, b in zip(stamps, stamps[1:])] == [50_000_000] * 2
        assert all(b - a >= 0.09 for a, b in zip(times, times[1:]))  # held for an answer
    finally:
        run.close()


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_nobody_subscribed_plays_after_the_timeout(capfd):
    run = _Run(wait_timeout=0.5, max_frames=1)
    try:
        took = run.play(20.0)
        assert run.player.published == 1 and took >= 0.5
        warning = run.logged(capfd.readouterr().err, 'WARN')
        assert 'after 0.5 s (wait_timeout) no subscriber on depth, camera_info, mask: ' \
            'playing anyway' in warning
    finally:
        run.close()


def test_ground_truth_waited_for_only_with_wait_for_subscribers(capfd):
    run = _Run(inputs=True, wait_for_subscribers=True, wait_timeout=1.0, max_frames=1)
    try:
        run.play(20.0)
        assert run.player.published == 1
        assert 'no subscriber on ground_truth/poses, ground_truth/labels: playing anyway' in \
            run.logged(capfd.readouterr().err, 'WARN')
    finally:
        run.close()
    run = _Run(wait_for_inputs=False, max_frames=1)
    try:
        run.play(20.0)
        assert run.player.published == 1
        err = capfd.readouterr().err
        assert 'done: published 1 frames' in err
        assert 'waits for subscribers' not in err and '[WARN]' not in err
    finally:
        run.close()


def test_color_is_published_where_a_scene_has_rgb_images():
    """data/ycbv_real_video and the demo scenes have rgb/: rgb8 on color, first of a frame.

    data/real_video (the tests' 10 real frames) has none: nothing on color.
    """
    import numpy as np
    from cloudaae_ros.resources import data_path
    from cloudaae_ros.ros import conversions as conv
    for dataset, has_rgb in ((str(data_path('ycbv_real_video')), True), ('', True),
                             (str(data_path('real_video')), False)):
        run = _Run(dataset=dataset, max_frames=1, wait_for_inputs=False)
        try:
            sent = []
            for name in ('pub_info', 'pub_mask', 'pub_color', 'pub_depth'):
                getattr(run.player, name).publish = \
                    lambda msg, name=name: sent.append((name, msg))
            frame = run.player.dataset.load_frame(*run.player.frame_ids[0])
            header = run.player.publish_frame(frame)
            names = [name for name, _ in sent]
            if not has_rgb:  # no rgb/ images: no color
                assert names == ['pub_info', 'pub_mask', 'pub_depth']
                continue
            assert names == ['pub_color', 'pub_info', 'pub_mask', 'pub_depth']
            color = dict(sent)['pub_color']
            depth = dict(sent)['pub_depth']
            assert (color.encoding, color.width, color.height) == ('rgb8', depth.width,
                                                                   depth.height)
            assert color.header == header == dict(sent)['pub_depth'].header
            np.testing.assert_array_equal(conv.image_to_rgb(color), frame.color())
        finally:
            run.close()


def test_pace_answers_holds_each_frame_for_the_answer_to_the_last(capfd):
    """An estimator stand-in answers the first frame at once and the second never."""
    run = _Run(pace_answers=True, pace_timeout=1.5, wait_for_inputs=False, rate_hz=50.0)
    answerer = Node('answerer', context=run.ctx)
    answers = answerer.create_publisher(PoseArray, 'poses', 10)
    depth_stamps = []

    def answer(msg):
        depth_stamps.append(time.monotonic())
        if len(depth_stamps) == 1:
            answers.publish(PoseArray(header=msg.header))
    answerer.create_subscription(Image, 'depth', answer, 10)
    run.nodes.append(answerer)
    try:
        took = run.play(30.0)
        assert run.player.published == 3 and len(depth_stamps) == 3
        gaps = np.diff(depth_stamps)  # (2,) seconds between the frames
        assert gaps[0] < 1.0  # answered: the next frame goes at the next tick
        assert 1.4 <= gaps[1] < 3.0  # not answered: held for pace_timeout, then played on
        assert took < 10.0
        assert 'no answer to the last frame in 1.5 s: playing on' in \
            run.logged(capfd.readouterr().err, 'WARN')
    finally:
        run.close()


# -- over DDS: a player started by hand beside a running estimator -----------------------------
@pytest.mark.ros
@needs_model
def test_player_beside_a_running_estimator_delivers_every_frame(tmp_path):
    frames = 5
    with node_driver.pose_estimator_process(
            tmp_path, lambda: node_driver.Driver('player_probe', inputs=False)) as run:
        driver = run['driver']
        assert driver.wait_for_estimator(90), run['log'].read_text()
        # no start_delay, and nothing else publishes the inputs: the estimator's
        # subscriptions are best effort until it sees the player's reliable publishers
        player = subprocess.run(
            [sys.executable, '-m', 'cloudaae_ros.ros.scene_player_node', '--ros-args',
             '-p', f'max_frames:={frames}', '-p', 'loop:=false', '-p', 'exit_when_done:=true',
             '-p', 'frame_id:=player_cam'], cwd=REPO, env=dict(os.environ),
            capture_output=True, text=True, timeout=120)
        log = player.stdout + player.stderr
        assert player.returncode == 0, log
        assert 'subscribers matched after' in log and 'playing anyway' not in log, log
        assert f'done: published {frames} frames' in log, log
        counts = {}

        def settled():  # every frame delivered was answered or displaced by a newer one
            diag = next((v for _, v in reversed(driver.diagnostics)), {})
            counts.update(received=int(diag.get('frames_received', 0)),
                          dropped=int(diag.get('frames_dropped', 0)),
                          answered=sum(1 for _, _, fid in driver.answers.values()
                                       if fid == 'player_cam'))
            return counts['received'] >= frames and \
                counts['answered'] + counts['dropped'] >= frames
        driver.wait(settled, 30)
        assert counts['received'] == frames, (counts, run['log'].read_text()[-2000:])
        assert counts['answered'] + counts['dropped'] == frames, counts
