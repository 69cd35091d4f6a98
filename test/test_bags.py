# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Recordings: BOP frames -> rosbag2 (``bag --from-bop``) -> read back and played.

* the recorded depth, camera_info, mask, colour and ground-truth messages are field for
  field (pixel bytes included) what the scene player publishes for the same frames
  (``conversions.frame_to_messages`` and the player's ground truth, read back with rclpy's
  deserialiser; the CDR padding bytes, which Fast CDR leaves uninitialised, are not
  compared), in both depth encodings and both storage formats;
* the command's refusals and ``--info``;
* the scene player's ``bag`` parameter plays a recording over DDS: every message arrives
  unchanged (stamps included) at the recorded timing, on remappable relative names.
"""

import json
import random
import time

import numpy as np
import pytest

from cloudaae_ros import cli
from cloudaae_ros.data import bop_bags
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.resources import data_path

REAL = data_path('ycbv_real_video')  # 3 scenes of 20 frames, with rgb/


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """4 frames of the real set (2 of scene 0, 2 of scene 1) at 10 Hz."""
    out = tmp_path_factory.mktemp('bags') / 'real'
    frames = [(0, 1), (0, 2)]
    summary = bop_bags.write_bop_bag(REAL, out, rate_hz=10.0, max_frames=2)
    assert summary.frames == 2
    return out, frames


def test_recorded_messages_are_the_players_bytes(bag):
    pytest.importorskip('rclpy')  # the comparison needs rclpy's messages
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import PoseArray
    from std_msgs.msg import Header
    from cloudaae_ros.ros import conversions as conv
    path, frames = bag
    dataset = BopDataset(REAL, 'test', load_rgb=True)
    got = {}
    for m in bop_bags.read_bag(path):
        got.setdefault(m.topic, []).append(m)
    assert sorted(got) == sorted(bop_bags.TOPICS.values())
    for k, (scene_id, im_id) in enumerate(frames):
        frame = dataset.load_frame(scene_id, im_id)
        stamp = 1_000_000_000 + k * 100_000_000  # start 1 s, 10 Hz
        header = Header(frame_id='camera_color_optical_frame')
        header.stamp.sec, header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        depth, info, mask = conv.frame_to_messages(frame, header, '16UC1')
        expected = {'/depth': depth, '/camera_info': info, '/mask': mask,
                    '/color': conv.bgr_to_image(frame.rgb, header),
                    '/ground_truth/poses': PoseArray(header=header, poses=[
                        conv.pose_to_msg(g.R, g.t) for g in frame.gts])}
        for topic, msg in expected.items():
            assert deserialize_message(got[topic][k].data, type(msg)) == msg, topic
            assert got[topic][k].timestamp == stamp
        # the node's colour input reads the recorded bgr8 as the frame's RGB image
        np.testing.assert_array_equal(conv.image_to_rgb(deserialize_message(
            got['/color'][k].data, type(depth))), frame.color())
        labels = json.loads(bop_bags.deserialize(got['/ground_truth/labels'][k]).data)
        assert labels == {'stamp': [header.stamp.sec, header.stamp.nanosec],
                          'frame_id': 'camera_color_optical_frame', 'scene_id': scene_id,
                          'im_id': im_id, 'obj_ids': [g.obj_id for g in frame.gts],
                          'classes': labels['classes']}
        assert all(labels['classes'])  # YCB-V objects: every one named


def test_float_depth_and_sqlite3(tmp_path):
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Header
    from cloudaae_ros.ros import conversions as conv
    path = tmp_path / 'metres'
    summary = bop_bags.write_bop_bag(data_path('real_video'), path, rate_hz=30.0,
                                     depth_encoding='32FC1', frame_id='cam', start=5.0,
                                     max_frames=1, color=False, ground_truth=False,
                                     storage='sqlite3')
    assert summary.counts == {'/camera_info': 1, '/mask': 1, '/depth': 1}
    assert list(path.glob('*.db3'))
    frame = next(iter(BopDataset(data_path('real_video'), 'test').frames()))
    header = Header(frame_id='cam')
    header.stamp.sec = 5
    expected = conv.frame_to_messages(frame, header, '32FC1')
    got = {m.topic: m for m in bop_bags.read_bag(path)}
    for topic, msg in zip(('/depth', '/camera_info', '/mask'), expected):
        assert deserialize_message(got[topic].data, type(msg)) == msg
    depth = bop_bags.deserialize(got['/depth'])
    np.testing.assert_array_equal(np.frombuffer(depth.data.tobytes(), '<f4').reshape(
        frame.depth.shape), frame.depth)


def test_write_refusals(tmp_path, bag):
    with pytest.raises(FileExistsError, match='exists already'):
        bop_bags.write_bop_bag(REAL, bag[0])
    with pytest.raises(ValueError, match='rate must be > 0'):
        bop_bags.write_bop_bag(REAL, tmp_path / 'a', rate_hz=0.0)
    with pytest.raises(ValueError, match="unsupported depth encoding 'mono8'"):
        bop_bags.write_bop_bag(REAL, tmp_path / 'a', depth_encoding='mono8')
    with pytest.raises(ValueError, match='storage must be one of mcap, sqlite3'):
        bop_bags.write_bop_bag(REAL, tmp_path / 'a', storage='zip')
    with pytest.raises(FileNotFoundError, match='not found'):
        bop_bags.write_bop_bag(tmp_path / 'nothing', tmp_path / 'a')
    with pytest.raises(FileNotFoundError, match='recording not found'):
        list(bop_bags.read_bag(tmp_path / 'nothing'))
    assert not (tmp_path / 'a').exists()


def test_cli(tmp_path, capsys, bag):
    out = tmp_path / 'demo'
    assert cli.main(['bag', '--from-bop', str(data_path('demo_scenes')), '--output', str(out),
                     '--rate', '5', '--quiet']) == 0
    printed = capsys.readouterr().out
    assert '6 frames at 5 Hz (1.00 s)' in printed and '/depth (6)' in printed
    assert '/color (6)' in printed  # the demo scenes have rgb/ (rendered colour images)
    assert cli.main(['bag', '--info', str(out)]) == 0
    listing = capsys.readouterr().out
    assert '/mask' in listing and 'sensor_msgs/msg/CameraInfo' in listing
    for argv, message in ((['--from-bop', str(REAL), '--output', str(out)], 'exists already'),
                          (['--from-bop', str(REAL)], '--from-bop needs --output'),
                          (['--from-bop', str(REAL), '--output', str(tmp_path / 'x'),
                            '--max-frames', '0'], '--max-frames must be >= 1'),
                          (['--info', str(tmp_path / 'none')], 'recording not found')):
        assert cli.main(['bag'] + argv) == 2
        err = capsys.readouterr().err
        assert err.startswith('error:') and message in err and 'Traceback' not in err


# -- the scene player plays a recording -------------------------------------------------------
def _play(path, remap=(), timeout=30.0, **params):
    """Run a scene player on ``path`` beside a raw subscriber; return what arrived."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from cloudaae_ros.ros.bag_playback import message_class
    from cloudaae_ros.ros.scene_player_node import ScenePlayerNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    try:
        sub = Node('recorder', context=ctx)
        got = {}
        names = dict(remap)
        for topic, (msgtype, _) in bop_bags.bag_topics(path).items():
            name = names.get(topic.lstrip('/'), topic.lstrip('/'))
            sub.create_subscription(
                message_class(msgtype), name,
                lambda data, t=topic: got.setdefault(t, []).append((time.monotonic(), data)),
                10, raw=True)
        overrides = {'bag': str(path), 'loop': False, 'exit_when_done': True, **params}
        args = ['--ros-args'] + [a for k, v in remap for a in ('-r', f'{k}:={v}')]
        player = ScenePlayerNode(context=ctx, cli_args=args, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(sub)
        executor.add_node(player)
        executor.spin_until_future_complete(player.done, timeout_sec=timeout)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        done, published = player.done.done(), player.published
        executor.shutdown()
        player.destroy_node()
        sub.destroy_node()
        return done, published, got
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.ros
def test_the_scene_player_plays_a_recording(bag):
    path, frames = bag
    remap = [('depth', 'camera/depth'), ('mask', 'segmentation')]
    done, published, got = _play(path, remap=remap)
    assert done and published == len(frames)
    recorded = {}
    for m in bop_bags.read_bag(path):
        recorded.setdefault(m.topic, []).append(m.data)
    assert sorted(got) == sorted(recorded)
    for topic, messages in recorded.items():
        assert [data for _, data in got[topic]] == messages, topic  # unchanged, in order


@pytest.mark.ros
def test_a_recording_plays_at_its_rate(tmp_path):
    path = tmp_path / 'slow'
    bop_bags.write_bop_bag(data_path('real_video'), path, rate_hz=4.0, max_frames=3,
                           color=False, ground_truth=False)
    done, published, got = _play(path)
    assert done and published == 3
    arrivals = [t for t, _ in got['/depth']]
    assert arrivals[2] - arrivals[0] == pytest.approx(0.5, abs=0.15)  # 3 frames at 4 Hz


@pytest.mark.ros
def test_a_recording_without_messages_is_refused(tmp_path):
    rclpy = pytest.importorskip('rclpy')
    from rclpy.parameter import Parameter
    from rosbags.rosbag2 import StoragePlugin, Writer
    from cloudaae_ros.ros.scene_player_node import ScenePlayerNode
    path = tmp_path / 'empty'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection('/depth', 'sensor_msgs/msg/Image',
                              typestore=bop_bags.typestore())
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    try:
        with pytest.raises(ValueError, match='holds no message'):
            ScenePlayerNode(context=ctx, parameter_overrides=[Parameter('bag',
                                                                        value=str(path))])
    finally:
        rclpy.try_shutdown(context=ctx)
