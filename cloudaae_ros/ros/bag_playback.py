# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Play a rosbag2 recording on a node's publishers, as ``ros2 bag play`` does.

Each topic of the recording is published under its name made relative (``/depth`` ->
``depth``, ``/camera/depth/image_rect_raw`` -> ``camera/depth/image_rect_raw``), so the
node's namespace and remappings apply, with the recorded message type (the type's Python
package must be installed). Messages go out unchanged (their CDR bytes, original header
stamps) at the recorded timing: a message logged ``dt`` after the first one is published
``dt`` after playback starts. Messages logged at the same time go out in recorded order.
Read with :func:`cloudaae_ros.data.bop_bags.read_bag` (the ``rosbags`` package); the
recording is streamed, not loaded whole.
"""

import importlib
import time

from cloudaae_ros.data.bop_bags import bag_topics, read_bag

#: the publishers' history depth
DEPTH = 10


def message_class(msgtype):
    """Return the Python class of a ROS 2 message type name.

    Args:
        msgtype: str, e.g. 'sensor_msgs/msg/Image'.

    Returns:
        the rosidl-generated class.

    Raises:
        ValueError: a malformed name, or a type whose package is not installed.

    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ValueError(f'not a ROS 2 message type name: {msgtype!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {msgtype} is not installed, so its topic cannot be '
                         f'played') from exc


def relative_topic(topic):
    """Return a recorded topic's name as a node-relative one ('/a/b' -> 'a/b')."""
    name = topic.lstrip('/')
    if not name:
        raise ValueError(f'recorded topic {topic!r} has no name')
    return name


class BagPlayback:
    """The publishers of a recording's topics and the clock that plays it.

    Attributes:
        path: str, the recording.
        topics: dict recorded topic -> (msgtype, message count).
        publishers: dict recorded topic -> rclpy Publisher.
        sent: dict recorded topic -> messages published (all loops).
        loops: int, playbacks finished.

    """

    def __init__(self, node, path, qos=DEPTH):
        """Open the recording and create one publisher per topic on ``node``.

        Raises:
            FileNotFoundError: no such recording.
            ValueError: an empty recording, or a topic whose type is not installed.

        """
        self.path = str(path)
        self.topics = bag_topics(self.path)
        if not any(count for _, count in self.topics.values()):
            raise ValueError(f'recording {self.path} holds no message')
        self.publishers = {topic: node.create_publisher(message_class(msgtype),
                                                        relative_topic(topic), qos)
                           for topic, (msgtype, _) in sorted(self.topics.items())}
        self.sent = dict.fromkeys(self.topics, 0)
        self.loops = 0
        self._messages = None
        self._next = None
        self._start = None  # (wall seconds, first log time ns) of the current playback

    def publisher(self, topic):
        """Return the publisher of a recorded topic (with or without its '/'), or None."""
        return self.publishers.get(topic) or self.publishers.get('/' + topic.lstrip('/'))

    def step(self, now=None):
        """Publish every message now due; return False once the recording is played out.

        Args:
            now: float, monotonic seconds (default: time.monotonic()).

        Returns:
            bool, True while messages are left (call again later).

        """
        now = time.monotonic() if now is None else now
        if self._messages is None:
            self._messages = read_bag(self.path)
            self._next = next(self._messages, None)
            self._start = (now, self._next.timestamp) if self._next else None
        while self._next is not None:
            due = self._start[0] + (self._next.timestamp - self._start[1]) * 1e-9
            if due > now:
                return True
            self.publishers[self._next.topic].publish(self._next.data)
            self.sent[self._next.topic] += 1
            self._next = next(self._messages, None)
        self._messages = None
        self.loops += 1
        return False

    def close(self):
        """Stop reading (the publishers stay the node's)."""
        if self._messages is not None:
            self._messages.close()
            self._messages = None
