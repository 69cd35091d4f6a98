# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros record``: record the pose estimator's outputs to a rosbag2.

``record --output BAG`` subscribes to the estimator's output topics as their publishers
appear (``poses``, ``detections``, ``detection_info``, ``label_info``, ``markers``, every
``pose/<class>`` and ``/tf``; relative names resolve in ``--namespace``; ``--topic`` adds
others) and writes every message, unchanged (its CDR bytes), with its receive time, to the
rosbag2 folder BAG (MCAP by default) until Ctrl-C (or ``--duration`` seconds). Each
subscription takes its publishers' reliability and durability (the latched info topics are
recorded from a late start too). Message definitions come from the rosbags package's Jazzy
type store, or from the installed package's ``.msg`` files (vision_msgs); a topic whose
type is neither is skipped with a warning. ``ros2 bag info BAG`` / ``ros2 bag play BAG`` and
the scene player's ``bag`` parameter read the result.
"""

import argparse
import importlib
from pathlib import Path
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from cloudaae_ros.data.bop_bags import STORAGES, typestore
from cloudaae_ros.ros.runtime import init_ros

#: the estimator's outputs recorded by default (relative to --namespace; /tf absolute)
DEFAULT_TOPICS = ('poses', 'detections', 'detection_info', 'label_info', 'markers', '/tf')
#: prefixes whose every topic is recorded (the per-class poses)
DEFAULT_PREFIXES = ('pose/',)
#: seconds between looks at the graph for new topics
DISCOVERY_PERIOD = 0.5


def _share_msg(msgtype):
    """The text of an installed message's ``.msg`` file, or None."""
    package, _, name = msgtype.split('/')
    try:
        module = importlib.import_module(f'{package}.msg')
    except ImportError:
        return None
    # <prefix>/lib/pythonX.Y/site-packages/<package>/msg/__init__.py
    for parent in Path(module.__file__).resolve().parents:
        path = parent / 'share' / package / 'msg' / f'{name}.msg'
        if path.is_file():
            return path.read_text()
    return None


def _names(desc):
    """The message type names a rosbags field description refers to."""
    kind, sub = desc
    if kind.name == 'NAME':
        return [sub]
    if kind.name in ('ARRAY', 'SEQUENCE'):
        return _names(sub[0])
    return []


def ensure_type(store, msgtype):
    """Register ``msgtype`` (and what it refers to) in a rosbags type store if missing.

    Args:
        store: rosbags Typestore.
        msgtype: str, e.g. 'vision_msgs/msg/Detection3DArray'.

    Raises:
        ValueError: the type (or one it refers to) is neither in the store nor installed.

    """
    from rosbags.typesys import get_types_from_msg
    todo = [msgtype]
    while todo:
        name = todo.pop()
        if name in store.fielddefs:
            continue
        text = _share_msg(name)
        if text is None:
            raise ValueError(f'no definition of {name}: not in the Jazzy type store and no '
                             'installed .msg file')
        types = get_types_from_msg(text, name)
        store.register(types)
        for _, fields in types.values():
            todo += [n for _, desc in fields for n in _names(desc)]


class Recording:
    """A rosbag2 being written: one connection per topic, raw CDR messages."""

    def __init__(self, path, storage='mcap'):
        """Create the bag folder ``path`` (it must not exist).

        Raises:
            ValueError: ``path`` exists, or an unknown storage.

        """
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {", ".join(STORAGES)}, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f'{self.path} exists already: a recording is a new folder')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._writer.open()
        self._store = typestore()
        self._conns = {}
        self.counts = {}

    def add_topic(self, topic, msgtype):
        """Add a topic (see :func:`ensure_type` for the ValueError of an unknown type)."""
        if topic not in self._conns:
            ensure_type(self._store, msgtype)
            self._conns[topic] = self._writer.add_connection(topic, msgtype,
                                                             typestore=self._store)
            self.counts[topic] = 0

    def write(self, topic, timestamp_ns, data):
        """Write one serialised message of an added topic."""
        self._writer.write(self._conns[topic], int(timestamp_ns), data)
        self.counts[topic] += 1

    def close(self):
        """Finish the bag (writes its metadata); further writes are refused."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _qos(infos):
    """Subscription QoS that matches every publisher in ``infos`` (TopicEndpointInfo)."""
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Subscribe to the wanted topics as they appear and write them to a Recording."""

    def __init__(self, recording, topics=DEFAULT_TOPICS, prefixes=DEFAULT_PREFIXES, **kwargs):
        """Start discovering.

        Args:
            recording: :class:`Recording`.
            topics: topic names (relative names resolve in the node's namespace).
            prefixes: topic name prefixes (resolved the same way) whose every topic is
                recorded.

        """
        super().__init__('cloudaae_recorder', **kwargs)
        self.recording = recording
        self.wanted = {self.resolve_topic_name(t) for t in topics}
        self.prefixes = [self.resolve_topic_name(p.rstrip('/')) + '/' for p in prefixes]
        self.skipped = set()
        self._subs = {}
        self.create_timer(DISCOVERY_PERIOD, self.discover)
        self.discover()

    def discover(self):
        """Subscribe to the wanted topics that have publishers now."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self.skipped:
                continue
            if topic not in self.wanted and not any(topic.startswith(p) for p in self.prefixes):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            try:
                cls = getattr(importlib.import_module(msgtype.rsplit('/', 2)[0] + '.msg'),
                              msgtype.rsplit('/', 1)[1])
                self.recording.add_topic(topic, msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warning(f'not recording {topic} ({msgtype}): {exc}')
                self.skipped.add(topic)
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._write(t, data), _qos(infos), raw=True)
            self.get_logger().info(f'recording {topic} ({msgtype})')

    def _write(self, topic, data):
        self.recording.write(topic, self.get_clock().now().nanoseconds, data)


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros record',
                                description="Record the pose estimator's outputs to a "
                                'rosbag2 until Ctrl-C.')
    p.add_argument('--output', required=True, metavar='BAG', help='the recording to write: a '
                   'new folder')
    p.add_argument('--topic', action='append', default=[], metavar='T', help='also record '
                   'topic T (repeatable)')
    p.add_argument('--only', action='store_true', help='record only the --topic topics, not '
                   'the default outputs')
    p.add_argument('--namespace', default='', help="the estimator's namespace: relative "
                   'names resolve in it (default: none)')
    p.add_argument('--storage', default='mcap', choices=STORAGES, help='default: mcap')
    p.add_argument('--duration', type=float, default=None, metavar='S', help='stop after S '
                   'seconds (default: at Ctrl-C)')
    return p


def main(argv=None):
    """Record until Ctrl-C (or --duration); return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    args = build_parser().parse_args(argv[:split])
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration must be > 0 s, got {args.duration}')
    if args.only and not args.topic:
        raise ValueError('--only needs at least one --topic')
    recording = Recording(args.output, args.storage)
    if not init_ros('cloudaae_recorder', ['record'] + argv[split:]):
        recording.close()
        return 1
    node = None
    try:
        node = RecorderNode(recording, tuple(args.topic) if args.only else
                            DEFAULT_TOPICS + tuple(args.topic),
                            () if args.only else DEFAULT_PREFIXES, namespace=args.namespace)
        end = None if args.duration is None else time.monotonic() + args.duration
        while rclpy.ok() and (end is None or time.monotonic() < end):
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        recording.close()
        rclpy.try_shutdown()
    counts = ', '.join(f'{t} ({n})' for t, n in sorted(recording.counts.items())) or 'nothing'
    print(f'recorded {counts}')
    print(f'wrote {recording.path}')
    return 0
