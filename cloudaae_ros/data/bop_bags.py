# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""BOP frames as ROS 2 recordings (rosbag2, MCAP or SQLite3), without rclpy.

:func:`write_bop_bag` writes a BOP split as the scene player publishes it, one frame every
``1 / rate_hz`` seconds: on ``/depth`` (sensor_msgs/Image, '16UC1' millimetres or '32FC1'
metres), ``/camera_info`` (the frame's K, no distortion, P = [K | 0]), ``/mask`` ('16UC1'
label image: pixel = the BOP obj_id of the first ground-truth instance whose visible mask
covers it, 0 = background), ``/color`` ('bgr8', when the split has ``rgb/`` images) and the
ground truth (``/ground_truth/poses``, geometry_msgs/PoseArray; ``/ground_truth/labels``,
std_msgs/String JSON naming its objects). Every message of a frame has one header (stamp
``start + k / rate_hz`` for the k-th frame, ``frame_id``), and its log time is that stamp.
The messages are field for field those of :func:`cloudaae_ros.ros.conversions.
frame_to_messages`, so a played bag and a live scene player give the estimator the same
bytes. :func:`read_bag` reads any rosbag2 back (raw CDR, in log-time order).

Messages are built and serialised with the ``rosbags`` package (PyPI, pure Python) and its
ROS 2 Jazzy type store.
"""

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cloudaae_ros.data.bop_dataset import BopDataset, class_id_to_obj_id, label_image
from cloudaae_ros.geometry.rotations import matrix_to_quaternion

#: the topics of a BOP recording: role -> topic name (absolute, as a bag stores them)
TOPICS = {'depth': '/depth', 'camera_info': '/camera_info', 'mask': '/mask',
          'color': '/color', 'poses': '/ground_truth/poses',
          'labels': '/ground_truth/labels'}
#: role -> message type
TYPES = {'depth': 'sensor_msgs/msg/Image', 'camera_info': 'sensor_msgs/msg/CameraInfo',
         'mask': 'sensor_msgs/msg/Image', 'color': 'sensor_msgs/msg/Image',
         'poses': 'geometry_msgs/msg/PoseArray', 'labels': 'std_msgs/msg/String'}
#: the order of a frame's messages (the scene player's: the colour image first, since no
#: frame waits for it and it must be there when the depth image comes; the depth image last)
ORDER = ('poses', 'labels', 'color', 'camera_info', 'mask', 'depth')
DEPTH_ENCODINGS = ('16UC1', '32FC1')
STORAGES = ('mcap', 'sqlite3')

_STORE = []


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy (made once).

    Raises:
        ImportError: rosbags is not installed (``pip install rosbags``).

    """
    if not _STORE:
        try:
            from rosbags.typesys import get_typestore, Stores
        except ImportError as exc:  # pragma: no cover - rosbags is in requirements.txt
            raise ImportError('recordings need the rosbags package: pip install rosbags') \
                from exc
        _STORE.append(get_typestore(Stores.ROS2_JAZZY))
    return _STORE[0]


def _header(stamp_ns, frame_id):
    t = typestore().types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame_id)


def _image(pixels, encoding, header):
    """sensor_msgs/Image of (H, W) or (H, W, C) little-endian pixels, tightly packed."""
    pixels = np.ascontiguousarray(pixels, dtype=pixels.dtype.newbyteorder('<'))
    height, width = pixels.shape[:2]
    return typestore().types['sensor_msgs/msg/Image'](
        header=header, height=height, width=width, encoding=encoding, is_bigendian=0,
        step=pixels[0].nbytes if height else 0,
        data=np.frombuffer(pixels.tobytes(), np.uint8))


def depth_pixels(frame, encoding):
    """The depth image of a frame as the scene player encodes it (REP 118).

    Args:
        frame: BopFrame.
        encoding: '16UC1' (millimetres: the stored PNG values when depth_scale is 1 mm,
            else the metres rounded, beyond 65.535 m 0) or '32FC1' (float32 metres).

    Returns:
        (H, W) uint16 or float32 array, 0 = invalid.

    """
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f'unsupported depth encoding {encoding!r}; expected one of '
                         f'{", ".join(DEPTH_ENCODINGS)}')
    if encoding == '16UC1' and np.isclose(frame.depth_scale, 0.001):
        return frame.depth_raw
    metres = frame.depth.astype(np.float64)
    metres[~np.isfinite(metres) | (metres < 0)] = 0.0
    if encoding == '32FC1':
        return metres.astype(np.float32)
    mm = np.round(metres * 1000.0)
    mm[mm > np.iinfo(np.uint16).max] = 0
    return mm.astype(np.uint16)


def _camera_info(K, width, height, header):
    t = typestore().types
    K = np.asarray(K, np.float64)
    return t['sensor_msgs/msg/CameraInfo'](
        header=header, height=int(height), width=int(width), distortion_model='plumb_bob',
        d=np.zeros(5), k=K.reshape(9).copy(), r=np.eye(3).reshape(9),
        p=np.hstack([K, np.zeros((3, 1))]).reshape(12), binning_x=0, binning_y=0,
        roi=t['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False))


def _pose_array(frame, header):
    t = typestore().types
    poses = []
    for g in frame.gts:
        x, y, z, w = (float(v) for v in matrix_to_quaternion(np.asarray(g.R, np.float64)))
        px, py, pz = (float(v) for v in np.asarray(g.t, np.float64).reshape(3))
        poses.append(t['geometry_msgs/msg/Pose'](
            position=t['geometry_msgs/msg/Point'](x=px, y=py, z=pz),
            orientation=t['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w)))
    return t['geometry_msgs/msg/PoseArray'](header=header, poses=poses)


def _labels(frame, header, class_names):
    obj_ids = [int(g.obj_id) for g in frame.gts]
    return typestore().types['std_msgs/msg/String'](data=json.dumps({
        'stamp': [header.stamp.sec, header.stamp.nanosec], 'frame_id': header.frame_id,
        'scene_id': frame.scene_id, 'im_id': frame.im_id, 'obj_ids': obj_ids,
        'classes': [class_names.get(i, '') for i in obj_ids]}))


def frame_messages(frame, stamp_ns, frame_id, depth_encoding='16UC1', class_names=None):
    """Build the messages of one frame.

    Args:
        frame: BopFrame (``rgb`` set for a colour image).
        stamp_ns: int, the header stamp, nanoseconds.
        frame_id: str, the header frame_id.
        depth_encoding: '16UC1' or '32FC1' (see :func:`depth_pixels`).
        class_names: dict obj_id -> class name for the labels JSON ('' for others), or None.

    Returns:
        list of (role, rosbags message) in :data:`ORDER` (no 'color' without ``frame.rgb``).

    Raises:
        ValueError: an unknown depth encoding, a negative stamp or an empty frame_id.

    """
    if int(stamp_ns) < 0:
        raise ValueError(f'stamp must be >= 0 ns, got {stamp_ns}')
    if not frame_id:
        raise ValueError('frame_id must not be empty')
    header = _header(stamp_ns, frame_id)
    depth = depth_pixels(frame, depth_encoding)
    height, width = depth.shape
    made = {'poses': _pose_array(frame, header),
            'labels': _labels(frame, header, class_names or {}),
            'camera_info': _camera_info(frame.K, width, height, header),
            'mask': _image(label_image(frame), '16UC1', header),
            'depth': _image(depth, depth_encoding, header)}
    if frame.rgb is not None:
        made['color'] = _image(np.asarray(frame.rgb, np.uint8), 'bgr8', header)
    return [(role, made[role]) for role in ORDER if role in made]


class BagSummary(NamedTuple):
    """What :func:`write_bop_bag` wrote.

    Attributes:
        path: Path of the bag folder.
        frames: int, frames written.
        counts: dict topic -> messages written.
        duration: float, seconds from the first stamp to the last.

    """

    path: Path
    frames: int
    counts: dict
    duration: float


def _check_write_args(rate_hz, start, depth_encoding, storage, max_frames):
    if not (isinstance(rate_hz, (int, float)) and np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f'rate must be > 0 frames per second, got {rate_hz!r}')
    if not (isinstance(start, (int, float)) and np.isfinite(start) and start >= 0):
        raise ValueError(f'start must be >= 0 s, got {start!r}')
    if depth_encoding not in DEPTH_ENCODINGS:
        raise ValueError(f'unsupported depth encoding {depth_encoding!r}; expected one of '
                         f'{", ".join(DEPTH_ENCODINGS)}')
    if storage not in STORAGES:
        raise ValueError(f'storage must be one of {", ".join(STORAGES)}, got {storage!r}')
    if max_frames is not None and (isinstance(max_frames, bool) or
                                   not isinstance(max_frames, int) or max_frames < 1):
        raise ValueError(f'max_frames must be None or an int >= 1, got {max_frames!r}')


def write_bop_bag(root, output, split='test', rate_hz=2.0, depth_encoding='16UC1',
                  frame_id='camera_color_optical_frame', start=1.0, max_frames=None,
                  color=True, ground_truth=True, storage='mcap', progress=None):
    """Write a BOP split as a rosbag2 recording (see the module docstring).

    Args:
        root: BOP dataset root (``models/``, ``<split>/``).
        output: the bag folder to create (it must not exist).
        split: str, the split folder.
        rate_hz: float > 0, frames per second (stamps ``start + k / rate_hz``).
        depth_encoding: '16UC1' (millimetres) or '32FC1' (metres).
        frame_id: str, every header's frame_id (the scene player's default).
        start: float >= 0, the first stamp, seconds (not 0: tf2 reads 0 as 'the latest').
        max_frames: None (all) or int >= 1.
        color: also write ``/color`` where the split has ``rgb/`` images.
        ground_truth: also write ``/ground_truth/poses`` and ``/ground_truth/labels``.
        storage: 'mcap' or 'sqlite3'.
        progress: None or callable(frames_written, total_frames).

    Returns:
        BagSummary.

    Raises:
        FileNotFoundError: no dataset or split.
        FileExistsError: ``output`` exists.
        ValueError: a bad argument, or a split without frames.

    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    _check_write_args(rate_hz, start, depth_encoding, storage, max_frames)
    output = Path(output)
    if output.exists():
        raise FileExistsError(f'{output} exists already: a recording is a new folder')
    dataset = BopDataset(root, split, load_rgb=color)
    frames = [(s, i) for s in dataset.scene_ids() for i in dataset.image_ids(s)]
    frames = frames[:max_frames] if max_frames else frames
    if not frames:
        raise ValueError(f'no frame in {root}/{split}')
    from cloudaae_ros.data.object_models import default_class_table
    names = {class_id_to_obj_id(i): n for i, n in enumerate(default_class_table().names)}
    store, counts, conns = typestore(), {}, {}
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    step_ns = 1e9 / float(rate_hz)
    with Writer(output, version=9, storage_plugin=plugin) as writer:
        for k, (scene_id, im_id) in enumerate(frames):
            stamp = int(round(start * 1e9 + k * step_ns))
            messages = frame_messages(dataset.load_frame(scene_id, im_id), stamp, frame_id,
                                      depth_encoding, names)
            for role, msg in messages:
                if role in ('poses', 'labels') and not ground_truth:
                    continue
                topic = TOPICS[role]
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, TYPES[role], typestore=store)
                writer.write(conns[topic], stamp, store.serialize_cdr(msg, TYPES[role]))
                counts[topic] = counts.get(topic, 0) + 1
            if progress is not None:
                progress(k + 1, len(frames))
    return BagSummary(output, len(frames), counts, (len(frames) - 1) * step_ns / 1e9)


class BagMessage(NamedTuple):
    """One message of a recording: topic, type, log time (ns) and the CDR bytes."""

    topic: str
    msgtype: str
    timestamp: int
    data: bytes


def read_bag(path, topics=None):
    """Yield the messages of a rosbag2 recording (a folder, or an .mcap / .db3 file).

    Args:
        path: the bag.
        topics: None (all) or a collection of topic names to keep.

    Yields:
        BagMessage, in log-time order.

    Raises:
        FileNotFoundError: no such bag.

    """
    from rosbags.rosbag2 import Reader
    if not Path(path).exists():
        raise FileNotFoundError(f'recording not found: {path}')
    with Reader(path) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        for conn, timestamp, data in reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))


def bag_topics(path):
    """Return {topic: (msgtype, message count)} of a recording."""
    from rosbags.rosbag2 import Reader
    if not Path(path).exists():
        raise FileNotFoundError(f'recording not found: {path}')
    with Reader(path) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def deserialize(message):
    """Decode a :class:`BagMessage` with the Jazzy type store (its rosbags dataclass)."""
    return typestore().deserialize_cdr(message.data, message.msgtype)
