# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Scene player node: publishes the frames of a BOP dataset as a depth camera would.

Topics (all messages of one frame share one header: stamp = publish time, frame_id from the
``frame_id`` parameter; with ``pace_answers`` the stamp is the time the frame was due, see
below):

- ``depth`` (sensor_msgs/Image): '16UC1' millimetres or '32FC1' metres (REP 118).
- ``camera_info`` (sensor_msgs/CameraInfo): the frame's K, no distortion.
- ``mask`` (sensor_msgs/Image, '16UC1'): label image; pixel = BOP ``obj_id`` of the
  ground-truth instance whose ``mask_visib`` covers it (first instance wins on overlaps),
  0 = background. For YCB-V, label L is class L - 1, the estimator's default mapping.
- ``color`` (sensor_msgs/Image, 'rgb8'): the frame's ``rgb/`` image (PNG or JPG,
  registered to the depth image), for the frames that have one (the bundled demo scenes,
  the demo sequence and ``data/ycbv_real_video`` have them); none for the others. An
  unreadable one is skipped with a warning and the frame goes out without it. The first
  frame does not wait for its subscribers (colour is optional).
- ``ground_truth/poses`` (geometry_msgs/PoseArray): the ground-truth poses in
  ``scene_gt.json`` order.
- ``ground_truth/labels`` (std_msgs/String): JSON ``{"stamp": [sec, nanosec], "frame_id",
  "scene_id", "im_id", "obj_ids": [...], "classes": [...]}`` naming the objects of
  ``ground_truth/poses`` in the same order (class '' when the obj_id is not in the table).

With ``bag`` set (a rosbag2 recording, e.g. from ``python -m cloudaae_ros bag --from-bop``
or ``ros2 bag record``), the player plays the recording instead of a dataset: each recorded
topic on its name made relative (``/depth`` -> ``depth``; remappable), the messages
unchanged (original stamps) at the recorded timing (:mod:`cloudaae_ros.ros.bag_playback`);
``loop`` and ``exit_when_done`` apply, the dataset parameters (``rate_hz``,
``depth_encoding``, ``frame_id``, ``max_frames``, ``cache_frames``) do not. A frame is then
one message on ``depth``.

With ``pace_answers`` (lock step with a slow estimator, as ``make demo`` plays) a frame held
for the answer to the last one keeps the stamp it was due at: the first frame's publish
time plus one ``1 / rate_hz`` per frame, as a camera at that rate would have stamped it
(never later than the publish time). So the stamps, and what a tracker makes of them
(gaps, speeds), follow the dataset's timing, not how long the estimator took.

The first frame waits (``wait_for_inputs``, default on) until the estimator's inputs,
``depth``, ``camera_info`` and ``mask``, each have a subscriber matched and settled: every
subscriber on them reliable (as an ``input_qos auto`` estimator becomes once it follows
this player's reliable publishers, replacing its best-effort subscription) and unchanged
for :data:`SETTLED_RELIABLE_S`, or unchanged for :data:`SETTLED_OTHER_S` while one stays
best effort. ``color`` is waited for in the same way when it has a subscriber in the
graph (an estimator with ``use_color``), and not at all otherwise. So a player started
beside a running estimator delivers every frame: no frame goes out before discovery, or
into a subscription about to be replaced. The ground
truth is not waited for unless ``wait_for_subscribers``; after ``wait_timeout`` seconds
the player plays anyway, with a warning naming the topics still waiting.

Parameters: see :class:`ScenePlayerParams` and ``config/scene_player.yaml``.
"""

from dataclasses import dataclass
import json
import time

import rclpy
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.task import Future
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header, String

from cloudaae_ros.data.bop_dataset import BopDataset, class_id_to_obj_id
from cloudaae_ros.data.object_models import default_class_table
from cloudaae_ros.resources import config_path, data_path
from cloudaae_ros.ros import parameters
from cloudaae_ros.ros.bag_playback import BagPlayback
from cloudaae_ros.ros.conversions import frame_to_messages, pose_to_msg, rgb_to_image
from cloudaae_ros.ros.node_help import usage
from cloudaae_ros.ros.parameters import param
from cloudaae_ros.ros.runtime import run_node


#: waited topics whose subscribers are all reliable and matched release the first frame
#: once unchanged this long, s (the graph and the match counts catch up)
SETTLED_RELIABLE_S = 0.5
#: with a subscriber that stays best effort (or is not matched), once unchanged this long, s
#: (longer than an ``input_qos auto`` estimator takes to replace it by a reliable one)
SETTLED_OTHER_S = 3.0
#: seconds between looks at the subscribers while the first frame waits
WAIT_PERIOD = 0.1
#: seconds between looks at the clock while a recording plays
BAG_PERIOD = 0.005
#: seconds the last message of a recording has to leave before 'done'
BAG_FINISH = 0.5


def topic_state(matched, endpoints):
    """Summarise the subscribers of one topic for :func:`subscribers_settled`.

    Args:
        matched: int, subscriptions matched by the topic's publisher
            (``get_subscription_count``).
        endpoints: iterable of rclpy TopicEndpointInfo, the topic's subscriptions in the
            graph (``get_subscriptions_info_by_topic``).

    Returns:
        (matched, gids, reliable): int, sorted tuple of the endpoint gids, bool (every
        subscriber reliable).

    """
    endpoints = list(endpoints)
    gids = tuple(sorted(tuple(e.endpoint_gid) for e in endpoints))
    reliable = all(e.qos_profile.reliability == ReliabilityPolicy.RELIABLE for e in endpoints)
    return int(matched), gids, reliable


def subscribers_settled(states, unchanged_s):
    """Return True when the waited topics may get the first frame.

    Args:
        states: list of :func:`topic_state` tuples, one per waited topic.
        unchanged_s: float, seconds for which ``states`` have not changed.

    Returns:
        bool: every topic has a matched subscriber, and the states are unchanged for
        :data:`SETTLED_RELIABLE_S` (all reliable and matched) or :data:`SETTLED_OTHER_S`.

    Raises:
        ValueError: a negative ``unchanged_s``.

    """
    if unchanged_s < 0:
        raise ValueError(f'unchanged_s must be >= 0, got {unchanged_s}')
    if any(matched < 1 for matched, _, _ in states):
        return False
    final = all(reliable and matched >= len(gids) for matched, gids, reliable in states)
    return unchanged_s >= (SETTLED_RELIABLE_S if final else SETTLED_OTHER_S)


@dataclass(frozen=True)
class ScenePlayerParams:
    """Parameters of the scene player node (each is a ROS parameter)."""

    dataset: str = param('', 'BOP dataset root; empty = the bundled demo set '
                         '(data/demo_scenes).', read_only=True)
    bag: str = param('', 'A rosbag2 recording (folder, .mcap or .db3) to play instead of the '
                     'dataset: every recorded topic on its name made relative (remappable), '
                     'messages unchanged at the recorded timing; empty = play the dataset.',
                     read_only=True)
    split: str = param('test', 'Split folder of the dataset (test, train_pbr, ...).',
                       read_only=True)
    rate_hz: float = param(2.0, 'Frames published per second, Hz.', range=(0.01, 100.0),
                           read_only=True)
    loop: bool = param(True, 'Start again after the last frame.')
    depth_encoding: str = param('16UC1', "Depth encoding: '16UC1' millimetres or '32FC1' "
                                'metres.', choices=('16UC1', '32FC1'))
    frame_id: str = param('camera_color_optical_frame', 'frame_id of every published '
                          'header (an optical frame: x right, y down, z forward).')
    max_frames: int = param(0, 'Play only the first max_frames frames; 0 = all.',
                            range=(0, 100000000), read_only=True)
    start_delay: float = param(0.0, 'Seconds to wait before the first frame, s.',
                               range=(0.0, 3600.0), read_only=True)
    exit_when_done: bool = param(False, 'Exit after the last frame when loop is false.',
                                 read_only=True)
    wait_for_inputs: bool = param(True, "Hold the first frame until the estimator's inputs "
                                  '(depth, camera_info, mask) each have a matched, settled '
                                  'subscriber (not the ground truth).', read_only=True)
    wait_for_subscribers: bool = param(False, 'Also hold the first frame for subscribers on '
                                       'ground_truth/poses and ground_truth/labels (a '
                                       'recorder of the ground truth).', read_only=True)
    wait_timeout: float = param(30.0, 'Seconds the first frame waits for subscribers at most, '
                                'then the player plays anyway with a warning (0 = no limit), '
                                's.', range=(0.0, 3600.0), read_only=True)
    cache_frames: int = param(32, 'Frames kept in memory after their first read, so a loop '
                              'does not decode PNGs again (0 = none).', range=(0, 100000),
                              read_only=True)
    pace_answers: bool = param(False, "Hold each next frame until the estimator's poses topic "
                               'has answered the last one (its stamp) or pace_timeout has '
                               'passed: lock step with a slow estimator, as make demo plays, '
                               'instead of frames it drops as stale (datasets only). A held '
                               'frame keeps the stamp it was due at (1 / rate_hz after the '
                               'last one).',
                               read_only=True)
    pace_timeout: float = param(30.0, 'Seconds a frame waits for the answer to the last one at '
                                'most (pace_answers), s.', range=(0.1, 3600.0), read_only=True)

    def __post_init__(self):
        """Validate the fields."""
        parameters.check_fields(self)
        if not self.frame_id:
            raise parameters.ParameterError("parameter 'frame_id' must not be empty")


class ScenePlayerNode(Node):
    """Publish the frames of a BOP dataset split at a fixed rate (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, open the dataset and start the timer.

        Raises:
            cloudaae_ros.ros.parameters.ParameterError: a refused parameter value.
            FileNotFoundError: the dataset or split does not exist.
            ValueError: the split holds no frame.

        """
        super().__init__('scene_player', **kwargs)
        self.params = parameters.declare(self, ScenePlayerParams)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.done = Future()
        self.published = 0
        self._finishing = False
        self._start_timer = self._wait_timer = None
        self._wait = None  # while the first frame waits: [start, states, unchanged since]
        self.timer = None
        self.playback = None
        if self.params.bag:
            self._open_bag()
        else:
            self._open_dataset()
        if self.params.start_delay > 0:
            self._start_timer = self.create_timer(self.params.start_delay, self._start)
        else:
            self._start()

    def _open_bag(self):
        """Create the publishers of the recording's topics."""
        self.playback = BagPlayback(self, self.params.bag)
        for name, topic in (('pub_depth', 'depth'), ('pub_info', 'camera_info'),
                            ('pub_mask', 'mask'), ('pub_color', 'color'),
                            ('pub_gt', 'ground_truth/poses'),
                            ('pub_labels', 'ground_truth/labels')):
            setattr(self, name, self.playback.publisher(topic))
        topics = ', '.join(f'{t} ({n})' for t, (_, n) in sorted(self.playback.topics.items()))
        self.get_logger().info(f'playing the recording {self.params.bag}: {topics}; '
                               f'loop={self.params.loop}')

    def _open_dataset(self):
        """Open the BOP dataset and create the publishers of its frames."""
        root = self.params.dataset or str(data_path('demo_scenes'))
        self.dataset = BopDataset(root, self.params.split)
        self.frame_ids = [(s, i) for s in self.dataset.scene_ids()
                          for i in self.dataset.image_ids(s)]
        if self.params.max_frames:
            self.frame_ids = self.frame_ids[:self.params.max_frames]
        if not self.frame_ids:
            raise ValueError(f'no frame in {root}/{self.params.split}')
        table = default_class_table()
        self.class_names = {class_id_to_obj_id(i): name for i, name in enumerate(table.names)}
        self.pub_depth = self.create_publisher(Image, 'depth', 5)
        self.pub_info = self.create_publisher(CameraInfo, 'camera_info', 5)
        self.pub_mask = self.create_publisher(Image, 'mask', 5)
        self.pub_color = self.create_publisher(Image, 'color', 5)
        self.pub_gt = self.create_publisher(PoseArray, 'ground_truth/poses', 10)
        self.pub_labels = self.create_publisher(String, 'ground_truth/labels', 10)
        self._pending = None  # (stamp ns, monotonic seconds) of the frame not answered yet
        self._first_stamp = None  # pace_answers: ns the first frame was stamped with
        if self.params.pace_answers:
            self.create_subscription(PoseArray, 'poses', self._on_answer, 10)
        self._cache = {}
        self.index = 0
        self.get_logger().info(
            f'playing {len(self.frame_ids)} frames of {root}/{self.params.split} at '
            f'{self.params.rate_hz} Hz, depth {self.params.depth_encoding}, frame '
            f'{self.params.frame_id!r}, loop={self.params.loop}')

    def _start(self):
        if self._start_timer is not None:
            self._start_timer.cancel()
        if not self._waited():
            self._play()
            return
        names = ', '.join(topic for topic, _ in self._waited() if topic != 'color')
        limit = f'{self.params.wait_timeout:g} s' if self.params.wait_timeout else 'no limit'
        also = ' (and color, if subscribed)' if 'color' in dict(self._waited()) else ''
        self.get_logger().info(f'first frame waits for subscribers on {names}{also} '
                               f'(wait_timeout {limit})')
        now = time.monotonic()
        self._wait = [now, None, now]
        self._wait_timer = self.create_timer(WAIT_PERIOD, self._check_subscribers)

    def _play(self):
        if self.playback is not None:
            self.timer = self.create_timer(BAG_PERIOD, self._tick_bag)
        else:
            self.timer = self.create_timer(1.0 / self.params.rate_hz, self._tick)

    def _waited(self):
        """Return the (topic, publisher) pairs the first frame waits for.

        ``color`` is among them (with the inputs) but counts only while it has a subscriber
        in the graph (:meth:`_check_subscribers`).
        """
        pubs = [('depth', self.pub_depth), ('camera_info', self.pub_info),
                ('mask', self.pub_mask), ('color', self.pub_color)] \
            if self.params.wait_for_inputs else []
        if self.params.wait_for_subscribers:
            pubs += [('ground_truth/poses', self.pub_gt),
                     ('ground_truth/labels', self.pub_labels)]
        return [(topic, pub) for topic, pub in pubs if pub is not None]  # a recording's

    def _check_subscribers(self):
        """Release the first frame once the waited subscribers settle, or at the timeout."""
        now = time.monotonic()
        start, before, since = self._wait
        waited = self._waited()
        try:
            states = [topic_state(pub.get_subscription_count(),
                                  self.get_subscriptions_info_by_topic(pub.topic_name))
                      for _, pub in waited]
        except RuntimeError:  # rcl error while shutting down: look again next time
            return
        # colour is optional: waited for only when someone subscribes to it
        kept = [(w, s) for w, s in zip(waited, states) if w[0] != 'color' or s[1]]
        waited, states = [w for w, _ in kept], [s for _, s in kept]
        if states != before:
            self._wait[1:] = [states, now]
            since = now
        if subscribers_settled(states, now - since):
            counts = ', '.join(f'{topic} {s[0]}' for (topic, _), s in zip(waited, states))
            self.get_logger().info(f'subscribers matched after {now - start:.1f} s ({counts}): '
                                   'playing')
        elif self.params.wait_timeout and now - start >= self.params.wait_timeout:
            missing = [topic for (topic, _), s in zip(waited, states) if s[0] < 1]
            self.get_logger().warning(
                f'after {self.params.wait_timeout:g} s (wait_timeout) '
                + (f'no subscriber on {", ".join(missing)}' if missing
                   else 'the subscribers have not settled') + ': playing anyway')
        else:
            return
        self._wait_timer.cancel()
        self._wait = None
        self._play()

    def _on_set_parameters(self, params):
        try:
            self.params = parameters.apply(self.params, params)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _tick(self):
        if self._finishing:
            self.timer.cancel()
            self.get_logger().info(f'done: published {self.published} frames')
            if self.params.exit_when_done:
                self.done.set_result(True)
            return
        scene_id, im_id = self.frame_ids[self.index]
        if not self.context.ok() or self._awaiting_answer():
            return  # shutting down (SIGINT/SIGTERM), or the last frame not answered yet
        try:
            self.publish_frame(self._frame(scene_id, im_id))
        except RuntimeError:  # rclpy's RCLError when the context closes mid-publish
            if self.context.ok():
                raise
            return
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f'skipping scene {scene_id} image {im_id}: {exc}',
                                      throttle_duration_sec=5.0)
        self.index += 1
        if self.index >= len(self.frame_ids):
            self.index = 0
            # one more tick lets the last frame leave before 'done'
            self._finishing = not self.params.loop

    def _on_answer(self, msg):
        """An answer on poses: the frame of its stamp (or an earlier one) is answered."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._pending is not None and stamp >= self._pending[0]:
            self._pending = None

    def _awaiting_answer(self):
        """True while pace_answers holds the next frame for the last one's answer."""
        if self._pending is None:
            return False
        if time.monotonic() - self._pending[1] <= self.params.pace_timeout:
            return True
        self.get_logger().warning(f'no answer to the last frame in {self.params.pace_timeout:g}'
                                  ' s: playing on', throttle_duration_sec=5.0)
        self._pending = None
        return False

    def _tick_bag(self):
        """Publish the recording's messages now due; finish (or loop) at its end."""
        if not self.context.ok():  # shutting down (SIGINT/SIGTERM): publish nothing
            return
        now = time.monotonic()
        if self._finishing:
            if now >= self._finishing:
                self.timer.cancel()
                self.playback.close()
                self.get_logger().info(f'done: published {self.published} frames of the '
                                       'recording')
                if self.params.exit_when_done:
                    self.done.set_result(True)
            return
        try:
            more = self.playback.step(now)
        except RuntimeError:  # rclpy's RCLError when the context closes mid-publish
            if self.context.ok():
                raise
            return
        self.published = self.playback.sent.get(self._bag_frame_topic(), 0)
        if not more and not self.params.loop:
            self._finishing = now + BAG_FINISH  # the last messages leave before 'done'

    def _bag_frame_topic(self):
        """The recorded topic whose messages count as frames (depth, else the first)."""
        for topic in ('/depth', 'depth'):
            if topic in self.playback.topics:
                return topic
        return min(self.playback.topics)

    def _frame(self, scene_id, im_id):
        """Load a frame, from the bounded cache when it was read before."""
        key = (scene_id, im_id)
        frame = self._cache.get(key)
        if frame is None:
            frame = self.dataset.load_frame(scene_id, im_id)
            if len(self._cache) < self.params.cache_frames:
                self._cache[key] = frame
        return frame

    def _color(self, frame, header):
        """The frame's ``color`` message (rgb8), or None (no ``rgb/`` image, or unreadable)."""
        try:
            rgb = frame.color()
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f'scene {frame.scene_id} image {frame.im_id} goes '
                                      f'without colour: {exc}', throttle_duration_sec=5.0)
            return None
        return None if rgb is None else rgb_to_image(rgb, header)

    def _frame_stamp(self):
        """The next frame's stamp: now, or with ``pace_answers`` the time it was due.

        Paced, frame k (counted over loops) is stamped k / ``rate_hz`` after the first
        frame's publish time, never later than now.
        """
        now = self.get_clock().now()
        if not self.params.pace_answers:
            return now.to_msg()
        if self._first_stamp is None:
            self._first_stamp = now.nanoseconds - round(self.published * 1e9 / self.params.rate_hz)
        due = self._first_stamp + round(self.published * 1e9 / self.params.rate_hz)
        return Time(nanoseconds=min(due, now.nanoseconds), clock_type=now.clock_type).to_msg()

    def publish_frame(self, frame):
        """Publish one frame on every topic with one shared header.

        The colour image (when the frame has one) goes first and the depth image last: an
        estimator answers a frame when its depth image and mask are there and never waits
        for the colour image, so the largest message gets the longest head start.

        Args:
            frame: cloudaae_ros.data.bop_dataset.BopFrame.

        Returns:
            std_msgs/Header used for the frame.

        """
        header = Header(stamp=self._frame_stamp(), frame_id=self.params.frame_id)
        if self.params.pace_answers:
            self._pending = (Time.from_msg(header.stamp).nanoseconds, time.monotonic())
        depth, info, mask = frame_to_messages(frame, header, self.params.depth_encoding)
        color = self._color(frame, header)
        gt = PoseArray(header=header, poses=[pose_to_msg(g.R, g.t) for g in frame.gts])
        obj_ids = [int(g.obj_id) for g in frame.gts]
        labels = String(data=json.dumps({
            'stamp': [header.stamp.sec, header.stamp.nanosec], 'frame_id': header.frame_id,
            'scene_id': frame.scene_id, 'im_id': frame.im_id, 'obj_ids': obj_ids,
            'classes': [self.class_names.get(i, '') for i in obj_ids]}))
        self.pub_gt.publish(gt)
        self.pub_labels.publish(labels)
        if color is not None:  # first: the largest message
            self.pub_color.publish(color)
        self.pub_info.publish(info)
        self.pub_mask.publish(mask)
        self.pub_depth.publish(depth)
        self.published += 1
        return header


def main(args=None):
    """Run the scene player node until shut down (or done, with exit_when_done)."""
    return run_node('scene_player', ScenePlayerNode,
                    spin=lambda node: rclpy.spin_until_future_complete(node, node.done),
                    startup_errors=(OSError, ValueError), args=args,
                    usage=usage('scene_player', __doc__, ScenePlayerParams,
                                config_path('scene_player.yaml'),
                                'cloudaae_ros.ros.scene_player_node'))


if __name__ == '__main__':
    raise SystemExit(main())
