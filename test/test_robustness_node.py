# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Robustness of the pose_estimator node: malformed input, fuzzing over DDS, overload.

- Direct tests build the node in this process with the real Estimator on the bundled model
  and call its subscription callbacks and ``process`` with crafted messages of every bad
  kind: nothing raises, the right counter goes up and a warning is logged.
- The ``ros`` tests run the node as a separate process over Fast DDS (bundled large-image
  profile, own ROS_DOMAIN_ID): a seeded fuzzer sends a random mix of malformed message sets,
  then valid demo frames, which must still be answered; a short overload (frames at twice
  the measured processing rate) checks that latency does not grow and drops are counted.
  Frames sent from this process are half size (320x240, 150 KB): Fast DDS reads its XML
  profile once per process, so when another test created a participant here first, this
  process keeps the default 512 KB shared-memory segment, which a 640x480 image overflows
  (``benchmarks/overload.py`` sends full-size frames from a fresh process).
  The fuzz counts are printed (``pytest -s``) and written to
  ``/tmp/cloudaae_robustness_fuzz.json``.

The bundled model is weakly trained: poses are only checked to lie on the object (10 cm).
"""

import json
import os
from pathlib import Path
import random
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from cloudaae_ros.data.bop_dataset import BopDataset, obj_id_to_class_id  # noqa: E402
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table  # noqa: E402
from cloudaae_ros.resources import (data_path, default_checkpoint,  # noqa: E402
                                    use_large_image_transport)
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import (BAD_KINDS, PoseEstimatorNode,  # noqa: E402
                                                  PoseEstimatorParams)

import node_driver as ov  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not (default_checkpoint() / 'config.json').is_file(),
                                reason='needs the bundled model models/ycbv_default')
TABLE = default_class_table()
use_large_image_transport(os.environ)  # effective if no participant exists in this process yet
FUZZ_JSON = Path('/tmp/cloudaae_robustness_fuzz.json')
DATASET = BopDataset(data_path('demo_scenes'))


def _header(sec=10, frame_id='cam'):
    return Header(stamp=Time(sec=sec, nanosec=0), frame_id=frame_id)


def _frame(step=2, sec=10, frame_id='cam', scene_id=1, im_id=0):
    """Messages of a demo frame (every ``step``-th pixel, K scaled) and the BopFrame."""
    frame = DATASET.load_frame(scene_id, im_id)
    return list(conv.frame_to_messages(frame, _header(sec, frame_id), step=step)), frame


def _small(labels, depth=1.0, encoding='16UC1', sec=10, frame_id='cam'):
    """Messages of a flat scene at ``depth`` metres with the given label image."""
    labels = np.asarray(labels)
    h, w = labels.shape
    K = np.array([[max(w, 1) * 1.0, 0, w / 2], [0, max(w, 1) * 1.0, h / 2], [0, 0, 1]])
    # one header object each: a test may edit one message's header alone
    return [conv.depth_to_image(np.full((h, w), depth, np.float32), _header(sec, frame_id),
                                encoding),
            conv.matrix_to_camera_info(K, w, h, _header(sec, frame_id)),
            conv.labels_to_image(labels, _header(sec, frame_id), '32SC1')]


# -- direct callback tests (node in this process) --------------------------------------------
@pytest.fixture(scope='module')
def real_estimator():
    """The real Estimator on the bundled model (CPU), shared by the direct tests."""
    return Estimator(EstimatorConfig(device='cpu'))


@pytest.fixture
def node(real_estimator):
    """A fresh in-process node (own context and throttled loggers); its worker is stopped so
    that the test runs ``process`` itself."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    n = PoseEstimatorNode(lambda _config: real_estimator, context=ctx, parameter_overrides=[
        Parameter('max_segments', value=8), Parameter('min_segment_points', value=20),
        Parameter('max_pixels', value=1_000_000)])
    with n._cv:
        n._stop = True
        n._cv.notify()
    n._worker.join(timeout=5)
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _feed(node, depth, info, mask):
    """Call the node's subscription callbacks, then process the frame they matched."""
    callbacks = {s.topic_name.rsplit('/', 1)[-1]: s.callback for s in node.subscriptions}
    for key, msg in (('camera_info', info), ('mask', mask), ('depth', depth)):
        callbacks[key](msg)
    with node._cv:
        frame, node._mailbox = node._mailbox, None
    return None if frame is None else node.process(*frame)


def _truncate(msg, keep=0.5):
    msg.data = bytes(msg.data)[:int(len(msg.data) * keep)]
    return msg


def _bad_cases():
    """name -> (build messages, expected counter, text expected in the warning)."""
    def edit(fn):
        def build():
            msgs = _small(np.pad(np.full((8, 8), 2), 4))
            fn(msgs)
            return msgs
        return build

    def setattrs(i, **fields):
        return edit(lambda m: [setattr(m[i], k, v) for k, v in fields.items()])
    nan_k = [float('nan')] * 9
    return {
        'depth_encoding': (setattrs(0, encoding='rgb8'), 'bad_depth_encoding',
                           "unsupported depth encoding 'rgb8'"),
        'depth_encoding_long': (setattrs(0, encoding='x' * 5000), 'bad_depth_encoding',
                                'unsupported depth encoding'),
        'mask_encoding': (setattrs(2, encoding='32FC1'), 'bad_mask_encoding',
                          "unsupported label image encoding '32FC1'"),
        'depth_truncated': (edit(lambda m: _truncate(m[0])), 'bad_depth_truncated',
                            'depth image data is truncated'),
        'mask_truncated': (edit(lambda m: _truncate(m[2], 0.0)), 'bad_mask_truncated',
                           'label image data is truncated'),
        'depth_step': (setattrs(0, step=16), 'bad_depth_step', 'depth image step 16 is smaller'),
        'mask_empty': (setattrs(2, width=0, height=0, step=0, data=b''), 'bad_mask_empty',
                       'label image is empty'),
        'depth_too_large': (setattrs(0, width=100000, height=100000, step=200000),
                            'bad_depth_too_large', 'has more than max_pixels = 1000000'),
        'mask_too_large': (setattrs(2, width=2000, height=1000), 'bad_mask_too_large',
                           'max_pixels'),
        'zero_intrinsics': (setattrs(1, k=[0.0] * 9, p=[0.0] * 12),
                            'bad_camera_info_intrinsics',
                            'camera_info K is all zeros'),
        'nan_intrinsics': (setattrs(1, k=nan_k), 'bad_camera_info_intrinsics',
                           'camera_info K has NaN'),
        'negative_focal': (setattrs(1, k=[-5.0, 0, 8, 0, 5, 8, 0, 0, 1]),
                           'bad_camera_info_intrinsics', 'positive fx and fy'),
        'size_mismatch': (edit(lambda m: m.__setitem__(2, conv.labels_to_image(
            np.zeros((4, 4), np.int32), m[2].header))), 'bad_size_mismatch', 'must agree'),
        'info_size_mismatch': (setattrs(1, width=17), 'bad_size_mismatch', 'must agree'),
        'frame_id_mismatch': (edit(lambda m: setattr(m[2].header, 'frame_id', 'other')),
                              'bad_frame_id_mismatch', 'must share one frame_id'),
        'all_nan_depth': (lambda: _small(np.pad(np.full((8, 8), 2), 4), float('nan'), '32FC1'),
                          'bad_depth_no_valid', 'no depth pixel'),
        'all_inf_depth': (lambda: _small(np.pad(np.full((8, 8), 2), 4), float('inf'), '32FC1'),
                          'bad_depth_no_valid', 'no depth pixel'),
        'all_zero_depth': (lambda: _small(np.pad(np.full((8, 8), 2), 4), 0.0),
                           'bad_depth_no_valid', 'no depth pixel'),
        'hundreds_of_labels': (lambda: _small(np.arange(1, 601).reshape(20, 30)),
                               'rejected_too_many_segments', 'beyond max_segments = 8'),
        'labels_without_class': (lambda: _small(np.full((16, 16), 500)),
                                 'rejected_unknown_label', None),
    }


@pytest.mark.parametrize('case', sorted(_bad_cases()))
def test_bad_input_is_counted_and_logged(node, case, capfd):
    build, counter, text = _bad_cases()[case]
    result = _feed(node, *build())  # must not raise
    values = {kv.key: kv.value for kv in node.diagnostics().values}
    assert int(values.get(counter, 0)) >= 1, values
    if counter.startswith('bad_'):
        assert result is None or not result.estimates
        assert sum(node.stats.bad.values()) == 1, dict(node.stats.bad)
        assert values['last_bad_input'].startswith(counter[4:] + ': ')
        assert len(values['last_bad_input']) < 400  # quoted fields are shortened
    else:
        assert result is not None and not result.estimates and not node.stats.bad
    if text is not None:
        err = capfd.readouterr().err
        assert text in err, err
        assert 'Traceback' not in err
    for kind in node.stats.bad:
        assert kind in BAD_KINDS


def test_segment_limits_are_parameters():
    # labels_to_segments' own limits are tested ROS-free in test_segmentation.py
    with pytest.raises(ParameterError, match='max_segments'):
        PoseEstimatorParams(max_segments=0)
    with pytest.raises(ParameterError, match='max_pixels'):
        PoseEstimatorParams(max_pixels=0)


def test_valid_odd_and_empty_frames_do_not_raise(node):
    msgs, frame = _frame(step=2)
    result = _feed(node, *msgs)
    assert len(result.estimates) == len(frame.gts)
    empty = _feed(node, *_small(np.zeros((16, 16), int), sec=11))  # empty mask: no segment
    assert empty is not None and not empty.estimates and not empty.rejected
    one = _feed(node, *_small(np.ones((1, 1), int), sec=12))  # 1x1: one tiny segment
    assert not one.estimates and [e.reason for _, e in one.rejected] == ['too_few_points']
    assert not node.stats.bad and node.stats.counts['frames_processed'] == 3


def test_callbacks_never_raise(node, real_estimator, monkeypatch, capfd):
    callbacks = {s.topic_name.rsplit('/', 1)[-1]: s.callback for s in node.subscriptions}
    for key in callbacks:
        callbacks[key](object())  # not even a message
    assert sorted(callbacks) == ['camera_info', 'color', 'depth', 'mask']
    assert node.stats.bad['callback_error'] == len(callbacks)
    assert 'callback failed: AttributeError' in capfd.readouterr().err
    # a frame the estimator fails on is counted; the worker thread lives on
    monkeypatch.setattr(real_estimator, 'prepare_frame',
                        lambda *a, **k: (_ for _ in ()).throw(RuntimeError('boom')))
    node._stop = False
    node._worker = threading.Thread(target=node._run, daemon=True)
    node._worker.start()
    node._offer(tuple(_frame(step=4)[0]))
    end = time.monotonic() + 10
    while not node.stats.bad['estimator_error'] and time.monotonic() < end:
        time.sleep(0.02)
    assert node.stats.bad['estimator_error'] == 1 and node._worker.is_alive()


def test_unmatched_stamps_stay_bounded(node):
    callbacks = {s.topic_name.rsplit('/', 1)[-1]: s.callback for s in node.subscriptions}
    for i in range(300):  # every topic on its own clock: nothing ever matches
        msgs = _small(np.ones((4, 4), int), sec=1000 + 3 * i)
        for offset, (key, msg) in enumerate(zip(('depth', 'camera_info', 'mask'), msgs)):
            msg.header.stamp.sec += offset
            callbacks[key](msg)
    assert node._mailbox is None and node.sync.matched == 0
    assert sum(node.sync.pending().values()) <= 3 * node.sync.queue_size
    values = {kv.key: kv.value for kv in node.diagnostics().values}
    assert all(int(values[f'sync_dropped_{k}']) >= 290 for k in ('depth', 'camera_info', 'mask'))


def test_class_publishers_exist_at_start_up(node):
    topics = {p.topic_name for p in node.publishers}
    assert {f'/pose/{name}' for name in TABLE.names} <= topics
    assert set(node.pub_class) == set(TABLE.names)


# -- over DDS: the node in its own process ---------------------------------------------------
@pytest.fixture(scope='module')
def dds(tmp_path_factory):
    """The pose_estimator process and a Driver (fuzzer / listener) on a private domain."""
    tmp = tmp_path_factory.mktemp('robustness')
    extra = {'ROS_DOMAIN_ID': str(random.randint(100, 200)), 'PYTHONUNBUFFERED': '1',
             'OMP_NUM_THREADS': '1', 'RCUTILS_COLORIZED_OUTPUT': '0'}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in extra.items():
            mp.setenv(k, v)
        mp.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
        use_large_image_transport(os.environ)
        log_path = tmp / 'pose_estimator.log'
        with open(log_path, 'w') as log:
            proc = subprocess.Popen(
                [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args',
                 '-p', 'device:=cpu', '-p', 'diagnostics_period:=0.5',
                 '-p', 'min_segment_points:=20', '-p', 'max_segments:=8',
                 '-p', 'publish_markers:=false'],
                env=dict(os.environ), cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        driver = ov.Driver('robustness_driver')
        per_class = {}

        def on_class(name):
            def callback(msg):
                with driver.lock:
                    key = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                    per_class.setdefault((key, name), []).append(msg)
            return callback
        for name in TABLE.names:
            driver.node.create_subscription(PoseStamped, f'pose/{name}', on_class(name), 50)
        try:
            assert driver.wait_for_estimator(60), log_path.read_text()
            time.sleep(0.5)
            yield {'proc': proc, 'driver': driver, 'log': log_path, 'per_class': per_class}
        finally:
            driver.close()
            ov.stop_process(proc)
            assert 'Traceback' not in log_path.read_text()


def _fuzz_kinds():
    """kind -> (counter expected to rise, builder(rng, base messages) -> messages)."""
    def with_fields(i, make):
        def build(rng, m):
            for k, v in make(rng, m[i]).items():
                setattr(m[i], k, v)
            return m
        return build

    def truncated(i):
        return with_fields(i, lambda rng, msg: {
            'data': bytes(msg.data)[:int(rng.integers(0, len(msg.data)))]})

    def mask_of(labels):
        def build(rng, m):
            m[2] = conv.labels_to_image(labels(rng, m), m[2].header, '32SC1')
            return m
        return build

    def shape(m):
        return int(m[0].height), int(m[0].width)

    def no_match(rng, m):
        for offset, msg in enumerate(m):
            msg.header.stamp.nanosec = (msg.header.stamp.nanosec + 200_000_000 * offset) % 10**9
        return m
    return {
        'depth_encoding': ('bad_depth_encoding', with_fields(0, lambda rng, _: {
            'encoding': str(rng.choice(['rgb8', 'bgr8', '32FC3', '', 'mono8', 'z' * 300]))})),
        'mask_encoding': ('bad_mask_encoding', with_fields(2, lambda rng, _: {
            'encoding': str(rng.choice(['rgb8', '32FC1', '16SC1', 'bayer_rggb8']))})),
        'depth_truncated': ('bad_depth_truncated', truncated(0)),
        'mask_truncated': ('bad_mask_truncated', truncated(2)),
        'depth_step': ('bad_depth_step', with_fields(0, lambda rng, msg: {
            'step': int(rng.integers(0, 2 * msg.width))})),
        'depth_too_large': ('bad_depth_too_large', with_fields(0, lambda rng, _: {
            'width': int(rng.integers(5000, 100000)), 'height': int(rng.integers(5000, 100000))})),
        'mask_empty': ('bad_mask_empty', with_fields(2, lambda rng, _: {
            'width': 0, 'height': int(rng.integers(0, 5)), 'step': 0, 'data': b''})),
        'intrinsics': ('bad_camera_info_intrinsics', with_fields(1, lambda rng, _: {
            'p': [0.0] * 12,  # P unset: K is used (a malformed K is refused even with P)
            'k': [[0.0] * 9, [float('nan')] * 9, [float('inf'), 0, 1, 0, 1, 1, 0, 0, 1],
                  [-500.0, 0, 1, 0, 500, 1, 0, 0, 1], [500.0, 0, 1, 0, 500, 1, 1, 1, 1]][
                int(rng.integers(0, 5))]})),
        'size_mismatch': ('bad_size_mismatch', mask_of(lambda rng, m: np.zeros(
            (shape(m)[0] + int(rng.integers(1, 9)), shape(m)[1]), np.int32))),
        'frame_id_mismatch': ('bad_frame_id_mismatch', lambda rng, m: (
            setattr(m[int(rng.integers(0, 3))].header, 'frame_id', 'elsewhere'), m)[1]),
        'depth_no_valid': ('bad_depth_no_valid', lambda rng, m: [conv.depth_to_image(
            np.full(shape(m), [0.0, np.nan, np.inf, 50.0][int(rng.integers(0, 4))], np.float32),
            m[0].header, '32FC1')] + m[1:]),
        'unknown_labels': ('rejected_unknown_label', mask_of(lambda rng, m: rng.integers(
            22, 1000, shape(m)).astype(np.int32))),
        'too_many_segments': ('rejected_too_many_segments', mask_of(lambda rng, m: np.kron(
            rng.permutation(np.arange(1, 22)).reshape(3, 7), np.ones((4, 4), int)).astype(
                np.int32))),
        'stamps_never_match': ('sync_dropped', no_match),
    }


def _counts(values):
    """Counters of a diagnostics dict: bad_*, rejected_*, frames_*, sync_dropped (summed)."""
    out = {k: int(v) for k, v in values.items()
           if k.startswith(('bad_', 'rejected_', 'frames_'))}
    out['sync_dropped'] = sum(int(v) for k, v in values.items() if k.startswith('sync_dropped_'))
    return out


@pytest.mark.ros
def test_fuzz_then_valid_frames_over_dds(dds):
    driver, proc = dds['driver'], dds['proc']
    rng = np.random.default_rng(20260101)
    kinds = _fuzz_kinds()
    names = sorted(kinds)
    before = _counts(driver.last_diagnostics())
    sent = {}
    base_sec = driver.now_ns() // 10**9 - 10000  # stamps far from the valid frames'
    t0 = time.monotonic()
    for i in range(280):
        name = names[int(rng.integers(0, len(names)))]
        m = _small(np.zeros((12, 28), int), sec=base_sec + i, frame_id='fuzz')
        m[2] = conv.labels_to_image(np.pad(np.full((4, 4), 2), ((4, 4), (12, 12))),
                                    m[2].header, '16UC1')
        m = kinds[name][1](rng, m)
        for key, msg in (('camera_info', m[1]), ('mask', m[2]), ('depth', m[0])):
            driver.pubs[key].publish(msg)
        sent[name] = sent.get(name, 0) + 1
        time.sleep(0.015)
    fuzz_s = time.monotonic() - t0
    assert len(sent) >= 8 and sum(sent.values()) >= 200
    # valid frames of both demo scenes, full size, still answered correctly
    answered, errors = 0, []
    for scene_id in DATASET.scene_ids():
        msgs, frame = _frame(step=2, frame_id='after_fuzz', scene_id=scene_id,
                             im_id=DATASET.image_ids(scene_id)[0])
        stamp = driver.send_until(msgs, timeout=30)
        assert proc.poll() is None, dds['log'].read_text()[-3000:]
        assert stamp is not None, dds['log'].read_text()[-3000:]
        with driver.lock:
            _, n_poses, frame_id = driver.answers[stamp]
        assert frame_id == 'after_fuzz' and n_poses == len(frame.gts)
        assert driver.wait(lambda: sum(len(v) for (k, _), v in dds['per_class'].items()
                                       if k == stamp) == len(frame.gts), 5)
        for gt in frame.gts:
            name = TABLE.names[obj_id_to_class_id(gt.obj_id)]
            with driver.lock:
                found = dds['per_class'].get((stamp, name), [])
            assert all(m.header.frame_id == 'after_fuzz' for m in found)
            errors.append(min(float(np.linalg.norm(conv.msg_to_pose(m)[1] - gt.t))
                              for m in found))
        answered += 1
    assert max(errors) < 0.10, errors  # on the object (weakly trained model)
    # the node's counters reflect the bad input (a report written after the last frame)
    with driver.lock:
        reports = len(driver.diagnostics)
    assert driver.wait(lambda: len(driver.diagnostics) >= reports + 2, 5)
    after = _counts(driver.last_diagnostics())
    delta = {k: v - before.get(k, 0) for k, v in sorted(after.items())}
    report = {'seed': 20260101, 'sets_sent': sum(sent.values()), 'sent_by_kind': sent,
              'seconds_sending': round(fuzz_s, 2), 'counters': delta,
              'valid_frames_answered': answered,
              'valid_translation_errors_m': [round(e, 4) for e in errors]}
    FUZZ_JSON.write_text(json.dumps(report, indent=2))
    print('\nfuzz sent by kind:', json.dumps(sent, sort_keys=True))
    print('node counters (delta):', json.dumps({k: v for k, v in delta.items() if v}))
    missing = {name: kinds[name][0] for name in sent if delta.get(kinds[name][0], 0) < 1}
    assert not missing, (missing, delta)
    for name in ('depth_encoding', 'depth_too_large', 'intrinsics', 'size_mismatch'):
        # checked in the callbacks: each set that arrived is counted (allow DDS losses)
        assert delta[kinds[name][0]] >= 0.5 * sent[name], (name, delta)
    assert not delta.get('bad_callback_error') and not delta.get('bad_estimator_error')
    assert proc.poll() is None


@pytest.mark.ros
def test_short_overload_latency_stays_bounded(dds):
    driver, proc = dds['driver'], dds['proc']
    frames = ov.demo_frames(frame_id='overload', step=2)
    per_frame = ov.measure_processing(driver, frames, count=3, timeout=30)
    result = ov.overload(driver, frames, 2.0 / per_frame, seconds=max(15.0, 6 * per_frame),
                         window=max(5.0, 2 * per_frame), settle=max(5.0, 4 * per_frame))
    first, last = result['windows'][0], result['windows'][-1]
    print(f'\noverload: {1000 * per_frame:.0f} ms per frame; windows {result["windows"]}; '
          f'dropped {result["dropped"]}, sync dropped {result["sync_dropped"]}, '
          f'received {result["received"]} of {result["sent"]}, counters {result["counters"]}')
    assert proc.poll() is None
    assert first['answered'] and last['answered'], result
    assert last['p95_ms'] < 2 * first['p95_ms'] + 500, result
    assert result['wrong_answers'] == 0
    assert result['dropped'] >= 1, result  # the mailbox dropped (and counted) the excess
    # every frame the node took in is processed, or counted: dropped from the mailbox, or a
    # late mask (a masked frame that a depth-only one displaced, see FrameInputs._offer)
    # ignored, or used on the tracks without an answer of its own. A lower bound: a mask
    # that comes after its frame was answered also counts as a late mask (a few a run).
    counters = result['counters']
    accounted = result['processed'] + result['dropped'] + \
        counters.get('late_masks_ignored', 0) + counters.get('late_masks_used', 0)
    assert accounted >= result['received'] - 1, result
    assert result['messages'] >= 0.9 * result['processed'], result  # few lost on the way back
    # what never reached the mailbox (a keep-last reader overwritten while the executor was
    # starved on a loaded machine, or sets left incomplete) is bounded separately
    assert result['received'] >= 0.7 * result['sent'], result
