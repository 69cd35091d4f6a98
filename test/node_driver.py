# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Test helper: the driver side of the pose_estimator node (frames in, poses out).

Used by the robustness tests and by ``benchmarks/overload.py`` (benchmarks may import test
helpers; tests never import benchmarks).
"""


from contextlib import contextmanager
import dataclasses
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.resources import data_path, default_checkpoint
from cloudaae_ros.ros import conversions as conv


# Whether the bundled model is present (tests that run the real network skip without it).
BUNDLED = (default_checkpoint() / 'config.json').is_file()
needs_model = pytest.mark.skipif(not BUNDLED, reason='needs the bundled model')


def demo_frames(frame_id='overload_cam', step=1, depth_encoding='16UC1'):
    """Build the messages of every bundled demo frame.

    Args:
        frame_id: str, frame_id of the headers.
        step: int, keep every ``step``-th pixel (K scaled to match); 1 = full size.
        depth_encoding: '16UC1' (millimetres) or '32FC1' (metres).

    Returns:
        list of (depth, camera_info, mask, number of objects) with headers to re-stamp.

    """
    dataset = BopDataset(data_path('demo_scenes'))
    out = []
    for frame in dataset.frames():
        msgs = conv.frame_to_messages(frame, Header(frame_id=frame_id), depth_encoding, step)
        out.append((*msgs, len(frame.gts)))
    return out


def sequence_frames(frame_id='sequence_cam', depth_encoding='16UC1'):
    """Build the messages of the bundled rendered sequence (data/demo_sequence), in time order.

    Args:
        frame_id: str, frame_id of the headers.
        depth_encoding: '16UC1' (millimetres) or '32FC1' (metres).

    Returns:
        list of (depth, camera_info, mask, number of objects) of its 30 consecutive 320x240
        frames (one scene, 30 Hz camera motion), headers to re-stamp.

    """
    dataset = BopDataset(data_path('demo_sequence'), 'test')
    return [(*conv.frame_to_messages(frame, Header(frame_id=frame_id), depth_encoding),
             len(frame.gts)) for frame in dataset.frames()]


def sequence_without(obj_id, indices, frame_id='sequence_cam'):
    """Frames of the bundled sequence with one object taken off the table.

    Where the object was seen, the depth becomes what is behind it (the table and the
    other objects, ray-cast from the bundled meshes at the scene's ground-truth poses,
    noiseless), and the object leaves the label image: as if it had been lifted away.

    Args:
        obj_id: int, BOP obj_id of the object (e.g. 2, the cracker box).
        indices: iterable of int, the frames (positions in the sequence) wanted.
        frame_id: str, frame_id of the headers.

    Returns:
        dict position -> (depth, camera_info, mask, number of objects), as
        :func:`sequence_frames`.

    """
    from cloudaae_ros.data.scene_rendering import load_meshes, render_frame, RenderConfig
    root = Path(data_path('demo_sequence'))
    cams = json.loads((root / 'test' / '000000' / 'scene_camera.json').read_text())
    frames = list(BopDataset(root, 'test').frames())
    meshes = load_meshes()
    out = {}
    for k in indices:
        frame = frames[k]
        cam = cams[str(frame.im_id)]
        R = np.reshape(cam['cam_R_w2c'], (3, 3))
        t = np.asarray(cam['cam_t_w2c'], np.float64) / 1000.0  # metres
        half = RenderConfig.table_size / 2  # the table quad of bop_rendering, world z = 0
        quad = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0],
                         [-half, half, 0]]) @ R.T + t
        table = (quad, np.array([[0, 1, 2], [0, 2, 3]]))
        gone = [g for g in frame.gts if g.obj_id == obj_id]
        kept = [g for g in frame.gts if g.obj_id != obj_id]
        if not gone:
            raise ValueError(f'obj_id {obj_id} is not in frame {frame.im_id}')
        poses = [np.block([[g.R, g.t.reshape(3, 1)], [np.zeros((1, 3)), np.ones((1, 1))]])
                 for g in kept]
        behind = render_frame([meshes[g.obj_id - 1] for g in kept], poses, frame.K,
                              RenderConfig(width=frame.depth.shape[1],
                                           height=frame.depth.shape[0]),
                              np.random.default_rng(0), [table])['depth_clean_m']
        raw, where = frame.depth_raw.copy(), gone[0].mask_visib
        raw[where] = np.round(behind[where] / frame.depth_scale).astype(raw.dtype)
        frame = dataclasses.replace(frame, depth_raw=raw,
                                    depth=raw * np.float32(frame.depth_scale), gts=tuple(kept))
        out[k] = (*conv.frame_to_messages(frame, Header(frame_id=frame_id)), len(kept))
    return out


def without_label(frame, obj_id):
    """Return ``frame`` (messages of :func:`sequence_frames`) with ``obj_id`` out of its mask."""
    labels = conv.image_to_labels(frame[2])
    labels[labels == obj_id] = 0
    mask = conv.labels_to_image(labels, frame[2].header, frame[2].encoding)
    return (frame[0], frame[1], mask, frame[3] - 1)


def stamp_ns(header):
    """Return a header's stamp as int nanoseconds."""
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def wait_locked(lock, predicate, timeout, period=0.02):
    """Poll ``predicate()`` under ``lock`` until it is true or ``timeout`` s pass.

    Returns:
        True when the predicate became true in time, else False.

    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with lock:
            if predicate():
                return True
        time.sleep(period)
    return False


class Driver:
    """A node that sends frames to the estimator and records every answer (own thread).

    Attributes:
        answers: dict stamp ns -> (arrival ns, number of poses, frame_id).
        order: list of the answers' stamps (ns) in arrival order (repeats included).
        diagnostics: list of (arrival ns, dict key -> str) of the pose_estimator status.

    """

    def __init__(self, name='overload_driver', qos=10, inputs=True):
        """Create the node on a fresh context and spin it on a daemon thread.

        Args:
            name: str, node name.
            qos: QoSProfile (or history depth) of the depth, camera_info and mask
                publishers; 10 = reliable, keep last 10 (the rclpy default).
            inputs: False for no depth, camera_info and mask publishers (another process
                sends the frames, e.g. a scene_player; :meth:`send` is then unusable).

        """
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, context=self.ctx)
        self.lock = threading.Lock()
        self.answers, self.order, self.diagnostics = {}, [], []
        self.node.create_subscription(PoseArray, 'poses', self._on_poses, 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.pubs = {k: self.node.create_publisher(t, k, qos) for k, t in (
            ('depth', Image), ('camera_info', CameraInfo), ('mask', Image)) if inputs}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def now_ns(self):
        """Return the node clock (system time), ns."""
        return self.node.get_clock().now().nanoseconds

    def _on_poses(self, msg):
        stamp = stamp_ns(msg.header)
        with self.lock:
            self.answers[stamp] = (self.now_ns(), len(msg.poses), msg.header.frame_id)
            self.order.append(stamp)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name.startswith('pose_estimator'):
                with self.lock:
                    self.diagnostics.append((self.now_ns(),
                                             {kv.key: kv.value for kv in status.values}))

    def wait(self, predicate, timeout):
        """Wait until ``predicate()`` (called under the lock) is true; return it."""
        return wait_locked(self.lock, predicate, timeout)

    def wait_for_estimator(self, timeout=60.0):
        """Wait until the estimator reports (and subscribes to the inputs); return True then."""
        return self.wait(lambda: self.diagnostics and all(
            p.get_subscription_count() > 0 for p in self.pubs.values()), timeout)

    def send(self, frame, stamp_ns=None, mask=True):
        """Publish one frame (camera_info, mask, then depth) stamped now; return the stamp.

        ``mask`` False publishes the depth image and camera_info only (a depth-only frame).
        """
        stamp_ns = self.now_ns() if stamp_ns is None else stamp_ns
        for msg in frame[:3]:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        depth, info, mask_msg = frame[:3]
        for key, msg in (('camera_info', info), ('mask', mask_msg), ('depth', depth)):
            if mask or key != 'mask':
                self.pubs[key].publish(msg)
        return stamp_ns

    def send_mask(self, frame, stamp_ns):
        """Publish the mask of ``frame`` alone, stamped ``stamp_ns`` (e.g. a late mask)."""
        mask = frame[2]
        mask.header.stamp.sec, mask.header.stamp.nanosec = divmod(stamp_ns, 10**9)
        self.pubs['mask'].publish(mask)

    def send_until(self, frame, received='answers', timeout=30.0, stamp_ns=None, tries=3,
                   mask=True):
        """Send a frame, resent if lost (best-effort input), until its stamp is received.

        Args:
            frame: the messages of :meth:`send`.
            received: name of this driver's dict keyed by stamp that the answer lands in
                (``answers``, ``markers``, ``detections``).
            timeout: seconds in all, split over the tries.
            stamp_ns: the stamp of every try, or None (each try stamped now).
            tries: sends at most.
            mask: False for a depth-only frame (see :meth:`send`).

        Returns:
            the stamp that was received, or None.

        """
        for _ in range(tries):
            stamp = self.send(frame, stamp_ns, mask)
            if self.wait(lambda: stamp in getattr(self, received), timeout / tries):
                return stamp
        return None

    def last_diagnostics(self, after_ns=0):
        """Return the newest pose_estimator diagnostics dict received after ``after_ns``."""
        with self.lock:
            for arrival, values in reversed(self.diagnostics):
                if arrival >= after_ns:
                    return values
        return {}

    def close(self):
        """Stop spinning, wait for the spin thread, then destroy the node and the context.

        The thread is joined before anything is destroyed: a spin thread still inside rcl
        at interpreter exit aborts the process ('terminate called without an active
        exception').
        """
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=10.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def measure_processing(driver, frames, count=4, timeout=60.0):
    """Send frames one at a time, each after the previous answer.

    Returns:
        median seconds from stamp to answer (processing plus transport).

    """
    latencies = []
    for i in range(count):
        stamp = driver.send_until(frames[i % len(frames)], timeout=timeout)
        if stamp is not None:
            with driver.lock:
                latencies.append((driver.answers[stamp][0] - stamp) / 1e9)
    if not latencies:
        raise RuntimeError('the estimator answered no frame')
    return float(np.median(latencies[1:] if len(latencies) > 1 else latencies))


def overload(driver, frames, rate_hz, seconds, window, settle=5.0):
    """Publish frames at ``rate_hz`` for ``seconds`` and summarise the answers per window.

    Args:
        driver: Driver.
        frames: list from :func:`demo_frames`.
        rate_hz: float, frames per second sent.
        seconds: float, how long to send.
        window: float, seconds of sending per reported window.
        settle: float, seconds to wait for the last answers.

    Returns:
        dict: 'windows' (list of dicts start_s, sent, answered, p50_ms, p95_ms), 'sent',
        'answered' (stamps answered), 'messages' (PoseArray messages of the sent stamps: a
        late mask's frame can be answered twice), 'wrong_answers' (answers with the wrong
        pose count or frame_id),
        'dropped' (mailbox drops from /diagnostics over the run), 'sync_dropped',
        'received' (complete frames the node took in, ``frames_received`` over the run;
        ``sent - received`` never reached its mailbox: lost in transport, or incomplete
        sets the synchroniser dropped, counted per topic in ``sync_dropped``),
        'processed' (``frames_processed`` over the run: answered, unless lost on the way
        back), 'counters' (every integer /diagnostics value that changed over the run, as
        its change; the counts are read from reports written before and after it).

    """
    def diag_counts():
        counts = {}
        for k, v in driver.last_diagnostics().items():
            try:
                counts[k] = int(v)
            except ValueError:
                pass
        return counts

    def settled_counts():
        with driver.lock:
            reports = len(driver.diagnostics)
        # the second report from now was written after the last frame: it holds its counts
        if not driver.wait(lambda: len(driver.diagnostics) >= reports + 2, settle):
            raise RuntimeError(f'no fresh /diagnostics report within {settle} s')
        return diag_counts()
    before = settled_counts()
    sent = []  # (stamp ns, expected poses, frame_id)
    period = 1.0 / rate_hz
    start = time.monotonic()
    next_t = start
    i = 0
    while time.monotonic() - start < seconds:
        frame = frames[i % len(frames)]
        sent.append((driver.send(frame), frame[3], frame[0].header.frame_id))
        i += 1
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    last = sent[-1][0]
    driver.wait(lambda: last in driver.answers, settle)
    after = settled_counts()
    delta = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
    t0 = sent[0][0]
    windows, wrong = [], 0
    with driver.lock:
        answers = dict(driver.answers)
        stamps = {s for s, _, _ in sent}
        messages = sum(1 for s in driver.order if s in stamps)  # repeats included
    for w in range(max(1, int(np.ceil(seconds / window)))):
        lo, hi = t0 + w * window * 1e9, t0 + (w + 1) * window * 1e9
        rows = [s for s in sent if lo <= s[0] < hi]
        lat = [(answers[s][0] - s) / 1e6 for s, _, _ in rows if s in answers]
        windows.append({'start_s': w * window, 'sent': len(rows), 'answered': len(lat),
                        'p50_ms': float(np.percentile(lat, 50)) if lat else float('nan'),
                        'p95_ms': float(np.percentile(lat, 95)) if lat else float('nan')})
    for s, n, frame_id in sent:
        if s in answers and answers[s][1:] != (n, frame_id):
            wrong += 1
    return {'windows': windows, 'sent': len(sent),
            'answered': sum(1 for s, _, _ in sent if s in answers), 'messages': messages,
            'wrong_answers': wrong,
            'dropped': delta.get('frames_dropped', 0),
            'sync_dropped': sum(v for k, v in delta.items() if k.startswith('sync_dropped_')),
            'received': delta.get('frames_received', 0),
            'processed': delta.get('frames_processed', 0), 'counters': delta}


def spawn_estimator(env, params):
    """Start the pose_estimator node process with ``-p`` parameters."""
    cmd = [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)


def stop_process(proc, timeout=20.0):
    """Stop a node process as Ctrl-C does (SIGINT); fail if it is still there ``timeout`` s on.

    A process that does not end gets a SIGABRT, then a kill: with ``PYTHONFAULTHANDLER=1``
    (set for every process of the suite, conftest) it writes every thread's stack to its
    log first, so the failing test shows where it hung.

    Raises:
        AssertionError: the process did not end within ``timeout`` seconds of SIGINT.

    """
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
        return
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    raise AssertionError(f'{proc.args[:3]} did not end within {timeout:g} s of SIGINT '
                         '(its log has its threads\' stacks)')


REPO = Path(__file__).resolve().parents[1]


NODE_ARGS = ('--params-file', str(REPO / 'config' / 'pose_estimator.yaml'),
             '-p', 'device:=cpu', '-p', 'diagnostics_period:=0.5',
             '-p', 'min_segment_points:=20', '-p', 'publish_overlay:=false')


@contextmanager
def pose_estimator_process(log_dir, make_driver, args=NODE_ARGS):
    """A pose_estimator process (by default: bundled parameter file, CPU) on a private domain.

    Args:
        log_dir: folder for ``pose_estimator.log`` (checked for a traceback at the end).
        make_driver: callable() -> a Driver, created with the process's environment.
        args: the ``--ros-args`` of the process.

    Yields:
        dict with ``proc``, ``log`` (path) and ``driver``.

    """
    log_path = Path(log_dir) / 'pose_estimator.log'
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(100, 200)), PYTHONUNBUFFERED='1',
               OMP_NUM_THREADS='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE',
                   str(REPO / 'config' / 'fastdds_large_images.xml'))
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args',
             *args], env=env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'FASTRTPS_DEFAULT_PROFILES_FILE')}
    os.environ.update({k: env[k] for k in saved})
    driver = None
    try:
        driver = make_driver()
        yield {'proc': proc, 'log': log_path, 'driver': driver}
    finally:
        if driver is not None:
            driver.close()
        stop_process(proc)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    assert 'Traceback' not in log_path.read_text()


class MarkerDriver(Driver):
    """A :class:`Driver` that also records the markers.

    Attributes:
        markers: dict stamp ns -> list of (ns, id, text) of the frame's ADD markers.

    """

    def __init__(self, name='marker_driver', qos=10):
        """Create the driver and subscribe to ``markers``."""
        super().__init__(name, qos)
        self.markers = {}
        self.node.create_subscription(MarkerArray, 'markers', self._on_markers, 50)

    def _on_markers(self, msg):
        added = [m for m in msg.markers if m.action == m.ADD]
        if msg.markers:
            with self.lock:
                self.markers[stamp_ns(msg.markers[0].header)] = [
                    (m.ns, int(m.id), m.text) for m in added]


class DetectionDriver(Driver):
    """A :class:`Driver` that also records ``detections`` and calls node services.

    Attributes:
        detections: dict stamp ns -> vision_msgs/Detection3DArray.

    """

    def __init__(self, name='detection_driver', qos=10):
        """Create the driver and subscribe to ``detections``."""
        from vision_msgs.msg import Detection3DArray
        super().__init__(name, qos)
        self.detections = {}
        self.node.create_subscription(Detection3DArray, 'detections', self._on_detections, 50)

    def _on_detections(self, msg):
        with self.lock:
            self.detections[stamp_ns(msg.header)] = msg

    def latched(self, msg_type, topic, timeout=10.0):
        """Subscribe now (transient local, reliable, depth 1) and return the first message.

        Returns:
            the message, or None when none came within ``timeout`` seconds.

        """
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        got = []
        sub = self.node.create_subscription(msg_type, topic, got.append, qos)
        try:
            self.wait(lambda: bool(got), timeout)
            return got[0] if got else None
        finally:
            self.node.destroy_subscription(sub)

    def call(self, srv_type, name, request, timeout=30.0):
        """Call a service of another node; return the response (None on timeout)."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return None
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            done.wait(timeout)
            return future.result() if future.done() else None
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name, **values):
        """Set parameters of another node; return the list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        response = self.call(SetParameters, f'/{node_name}/set_parameters', request)
        return None if response is None else list(response.results)

    def change_state(self, node_name, transition_id):
        """Ask a lifecycle node for a transition (lifecycle_msgs/Transition id).

        Returns:
            True / False as the node answered, None on timeout.

        """
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        response = self.call(ChangeState, f'/{node_name}/change_state', ChangeState.Request(
            transition=Transition(id=transition_id)), timeout=60.0)
        return None if response is None else bool(response.success)

    def get_state(self, node_name):
        """Return the label of a lifecycle node's state ('unconfigured', ...), None on timeout."""
        from lifecycle_msgs.srv import GetState
        response = self.call(GetState, f'/{node_name}/get_state', GetState.Request())
        return None if response is None else response.current_state.label
