# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tracking in the pose_estimator node: parameters, fallback, track ids on the wire.

The parameter tests check the one mapping of the ``tracking_<field>`` parameters onto
TrackerConfig (every field, descriptors, ranges, refused values). The in-process tests run
the node with the real Estimator (bundled model) on the rendered sequence
``data/demo_sequence`` and with a double that has no tracking steps. The ``ros`` tests play
consecutive frames of that sequence over Fast DDS through a pose_estimator process and
check that each object keeps its marker id across frames, that a stamp jump back
(a bag played again) resets the tracks: new ids afterwards (ids are never reused), and one
log line saying why; and, with masks only for some frames: depth frames without a mask are
answered from the tracks with their own stamps, an object lifted off the table (its depth
replaced by the table's, no mask) is no longer published after ``tracking_max_unmasked``,
and a late mask starts a track whose poses appear on the later depth-only frames while the
published stamps never go back.
"""

import dataclasses
from pathlib import Path
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table  # noqa: E402
from cloudaae_ros.inference.estimator import FrameResult, PoseEstimate  # noqa: E402
from cloudaae_ros.inference.tracker import TrackerConfig  # noqa: E402
from cloudaae_ros.ros import parameters  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import PoseEstimatorParams  # noqa: E402
from cloudaae_ros.ros.pose_estimator_params import (  # noqa: E402
    NODE_TRACKER_DEFAULTS, NODE_TRACKING, TRACKING_PREFIX)

REPO = Path(__file__).resolve().parents[1]
TABLE = default_class_table()
#: frames played through the node over DDS (consecutive, 30 Hz camera motion)
DDS_FRAMES = 8


# -- parameters -------------------------------------------------------------------------------
def test_every_tracker_field_is_a_parameter_with_its_default():
    fields = {f.name: f for f in parameters.parameter_fields(PoseEstimatorParams)}
    tracking = {name[len(TRACKING_PREFIX):] for name in fields
                if name.startswith(TRACKING_PREFIX)}
    assert tracking == {f.name for f in dataclasses.fields(TrackerConfig)} | set(NODE_TRACKING)
    assert fields['tracking'].default is True
    assert PoseEstimatorParams().tracker_config() == dataclasses.replace(
        TrackerConfig(), **NODE_TRACKER_DEFAULTS)  # the node runs deferred searches itself
    for name in tracking:
        f = fields[TRACKING_PREFIX + name]
        desc = parameters.descriptor(f)
        assert desc.description and not desc.read_only, name
        if isinstance(f.default, bool):
            continue
        ranges = desc.integer_range if isinstance(f.default, int) else \
            desc.floating_point_range
        assert len(ranges) == 1, name
        assert ranges[0].from_value <= f.default <= ranges[0].to_value, name


def test_tracking_parameters_map_once_and_refuse_bad_values():
    cfg = PoseEstimatorParams(tracking_gate_distance=0.05, tracking_research_period=0,
                              tracking_velocity=False, tracking_max_tracks=3,
                              tracking_reset_gap=0.5).tracker_config()
    assert (cfg.gate_distance, cfg.research_period, cfg.velocity, cfg.max_tracks,
            cfg.reset_gap) == (0.05, 0, False, 3, 0.5)
    assert cfg.max_misses == TrackerConfig.max_misses  # the others keep their defaults
    with pytest.raises(ParameterError, match=r"'tracking_confirm_hits' = 0 is out of range "
                       r'\[1, '):
        PoseEstimatorParams(tracking_confirm_hits=0)
    with pytest.raises(ParameterError, match="'tracking_min_score' = 1.5 is out of range"):
        PoseEstimatorParams(tracking_min_score=1.5)
    with pytest.raises(ParameterError, match="'tracking_reset_gap' = 0.0 is out of range"):
        PoseEstimatorParams(tracking_reset_gap=0.0)
    with pytest.raises(ParameterError, match="'tracking_velocity' must be of type bool"):
        PoseEstimatorParams(tracking_velocity=1)
    with pytest.raises(ParameterError, match="'tracking_max_misses' must be of type int"):
        PoseEstimatorParams(tracking_max_misses=2.5)
    new = parameters.apply(PoseEstimatorParams(), [Parameter('tracking_history', value=4)])
    assert new.tracker_config().history == 4
    with pytest.raises(ParameterError, match="'tracking_history' = 0 is out of range"):
        parameters.apply(PoseEstimatorParams(), [Parameter('tracking_history', value=0)])


# -- in process ---------------------------------------------------------------------------------
def _stamped(frame, sec):
    """Return the three messages of a sequence frame stamped ``sec`` seconds."""
    msgs = frame[:3]
    for msg in msgs:
        msg.header.stamp = Time(sec=int(sec), nanosec=int(round(sec % 1 * 1e9)) % 10**9)
    return msgs


def _labels(array):
    """Return {class name: marker id} of a MarkerArray's text markers; check the pairing."""
    models = {m.id for m in array.markers if m.ns == 'models'}
    labels = {m.text.split(' ')[0]: m.id for m in array.markers if m.ns == 'labels'}
    assert set(labels.values()) == models  # model points and label share the object's id
    for m in array.markers:
        if m.ns == 'labels':
            assert f' #{m.id} ' in m.text
    return labels


@needs_model
def test_node_tracks_a_sequence_in_process(make_node, capfd):
    frames = node_driver.sequence_frames()
    node = make_node()
    arrays = []
    node.pub_markers.publish = arrays.append
    ids = []
    for k in range(4):
        result = node.process(*_stamped(frames[k], 20.0 + k / 30))
        assert len(result.estimates) == frames[k][3] == 5
        ids.append(_labels(arrays[-1]))
    assert ids[0] == ids[1] == ids[2] == ids[3]
    assert sorted(ids[0].values()) == [e.track_id for e in result.estimates] == [1, 2, 3, 4, 5]
    assert result.tracked >= 1  # the cheap path answered someone
    values = {kv.key: kv.value for kv in node.diagnostics().values}
    assert values['tracking'] == 'on' and values['tracks'] == '5'
    assert int(values['searched_segments']) + int(values['tracked_segments']) == 20
    assert float(values['tracked_object_ms']) > 0 and float(values['search_object_ms']) > 0
    assert 'tracks reset' not in capfd.readouterr().err
    # a gap longer than tracking_reset_gap: new ids, one line saying why
    node.process(*_stamped(frames[4], 25.0))
    after_gap = _labels(arrays[-1])
    assert set(after_gap) == set(ids[0]) and min(after_gap.values()) > 5
    err = capfd.readouterr().err
    assert err.count('tracks reset') == 1 and 'gap of 4.9 s' in err
    # changing a tracker parameter rebuilds the tracker: its ids continue, never reused
    assert node._on_set_parameters([Parameter('tracking_research_period', value=0)]).successful
    node.process(*_stamped(frames[5], 25.1))
    rebuilt = _labels(arrays[-1])
    assert min(rebuilt.values()) > max(after_gap.values())
    assert node.tracker.config.research_period == 0
    assert values['tracker_resets'] == '0'
    assert {kv.key: kv.value for kv in node.diagnostics().values}['tracker_resets'] == '1'
    # another camera's frame_id, 0.1 s later: its tracks are not the old camera's
    capfd.readouterr()
    other = _stamped(frames[6], 25.2)
    for msg in other:
        msg.header.frame_id = 'another_camera'
    result = node.process(*other)
    switched = _labels(arrays[-1])
    assert len(result.estimates) == 5 and min(switched.values()) > max(rebuilt.values())
    err = capfd.readouterr().err
    assert err.count('tracks reset') == 1 and "frame_id changed from 'sequence_cam' to " \
        "'another_camera'" in err, err
    assert {kv.key: kv.value for kv in node.diagnostics().values}['tracker_resets'] == '2'
    # a depth frame without its mask is answered from the tracks of its own camera only
    answers = node._tracking.answers_without_mask
    next_ns = 25_233_000_000
    assert answers(next_ns, 'another_camera') and not answers(next_ns, 'sequence_cam')


class _UntrackableEstimator:
    """A double without the tracker's steps: one pose at 1 m per segment."""

    def __init__(self, config):
        self.config = config
        self.class_table = TABLE
        self.device = 'cpu'

    def model_points(self, class_id):
        return np.zeros((10, 3), np.float32)

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        est = [PoseEstimate(c, TABLE.names[c], np.eye(3), np.array([0.0, 0.0, 1.0]), 0.9,
                            0.9, 0.0, np.eye(3), np.zeros(3), i)
               for i, (c, _) in enumerate(segments)]
        return FrameResult(est, [], {'backprojection': 0.001, 'total': 0.003})


class _IcpOnlyEstimator(_UntrackableEstimator):
    """As the double, with the tracker's steps present (never called)."""

    search = prepare_frame = None


def test_tracking_falls_back_to_frame_by_frame_with_one_line(make_node, capfd):
    frames = node_driver.sequence_frames()
    node = make_node(_IcpOnlyEstimator, refinement='icp')
    assert node.tracker is None
    arrays = []
    node.pub_markers.publish = arrays.append
    for k in range(2):
        result = node.process(*_stamped(frames[k], 30.0 + k))
        assert [e.track_id for e in result.estimates] == [-1] * 5
    labels = [m for m in arrays[-1].markers if m.ns == 'labels']
    assert [m.id for m in labels] == list(range(5))  # untracked: the estimate's position
    assert all('#' not in m.text for m in labels)
    err = capfd.readouterr().err
    assert err.count('tracking off') == 1
    assert 'refinement icp; tracking applies only with refinement hypotheses' in err
    values = {kv.key: kv.value for kv in node.diagnostics().values}
    assert values['tracking'].startswith('off (refinement icp')
    assert values['searched_segments'] == '10' and values['tracked_segments'] == '0'
    assert float(values['search_object_ms']) == pytest.approx(0.4)  # 2 ms per 5 segments
    # no tracking steps: frame by frame; tracking false: no line at all
    assert make_node(_UntrackableEstimator).tracker is None
    assert 'has no tracking steps' in capfd.readouterr().err
    assert make_node(_IcpOnlyEstimator, refinement='icp', tracking=False).tracker is None
    assert 'tracking off' not in capfd.readouterr().err


def test_worker_slots_hold_complete_and_keep_masks(make_node):
    node = make_node(_UntrackableEstimator)
    node._stop = False  # its worker has ended: the test takes the jobs itself
    d1, d2, info, m1, m2 = (object() for _ in range(5))

    def take():
        with node._cv:
            return node._take_job()
    # a depth-only frame held for its mask: the mask completes it in the mailbox
    node._offer((d1, info, None), wait=5.0)
    node._offer_mask((d1, info, m1))
    assert take() == ('frame', (d1, info, m1))
    assert node.stats.tracking['mask_wait_hits'] == 1
    # not completed: taken once its wait is over, depth-only
    t0 = time.monotonic()
    node._offer((d1, info, None), wait=0.2)
    assert take() == ('frame', (d1, info, None)) and time.monotonic() - t0 >= 0.19
    assert node.stats.tracking['mask_waits'] == 2
    # a masked frame displaced by a newer depth-only one is kept as a late mask, taken first
    node._offer((d1, info, m1))
    node._offer((d2, info, None))
    assert node.stats.counts['frames_dropped'] == 0
    assert take() == ('late', (d1, info, m1)) and take() == ('frame', (d2, info, None))
    # the mask of a frame answered already: late; a newer late mask replaces it (counted)
    node._offer_mask((d1, info, m1))
    node._offer_mask((d2, info, m2))
    assert take() == ('late', (d2, info, m2))
    assert node.stats.tracking['late_masks_ignored'] == 1 and node._late is None
    # two masked frames: the newest wins, the older is dropped (as without tracking)
    node._offer((d1, info, m1))
    node._offer((d2, info, m2))
    assert node.stats.counts['frames_dropped'] == 1 and take() == ('frame', (d2, info, m2))


# -- over DDS, a separate process -------------------------------------------------------------
@pytest.fixture(scope='module')
def dds_node(tmp_path_factory):
    """A pose_estimator process on a private domain (bundled large-image profile)."""
    with node_driver.pose_estimator_process(
            tmp_path_factory.mktemp('tracking'),
            lambda: node_driver.MarkerDriver('tracking_driver')) as run:
        yield run


def _play(driver, frame, stamp, timeout=60.0):
    """Send one frame stamped ``stamp`` ns (resent if lost); return its {class: marker id}."""
    assert driver.send_until(frame, 'markers', timeout, stamp) is not None, \
        'no markers for the frame'
    with driver.lock:
        return {text.split(' ')[0]: i for ns, i, text in driver.markers[stamp]
                if ns == 'labels'}


@pytest.mark.ros
@needs_model
def test_marker_ids_follow_the_objects_over_dds(dds_node):
    driver = dds_node['driver']
    assert driver.wait_for_estimator(), dds_node['log'].read_text()
    frames = node_driver.sequence_frames()
    base = 1000 * 10**9
    seen = [_play(driver, frames[k], base + k * 10**9 // 30) for k in range(DDS_FRAMES)]
    assert len(seen[0]) == 5
    for k, ids in enumerate(seen):
        assert ids == seen[0], f'frame {k}: {ids} != {seen[0]}'
    # the bag plays again from its start: 10 s back in stamps, the same first frame
    again = _play(driver, frames[0], base - 10 * 10**9)
    assert set(again) == set(seen[0])
    assert min(again.values()) > max(seen[0].values())  # new tracks, ids never reused
    again_next = _play(driver, frames[1], base - 10 * 10**9 + 10**9 // 30)
    assert again_next == again
    stamp_back = driver.now_ns()
    assert driver.wait(lambda: any(arrival > stamp_back for arrival, _ in driver.diagnostics),
                       10)
    values = driver.last_diagnostics(stamp_back)
    assert values['tracking'] == 'on' and values['tracker_resets'] == '1'
    assert int(values['tracked_segments']) > 0 and int(values['tracks_max']) == 5
    log = dds_node['log'].read_text()
    assert log.count('tracks reset') == 1, log
    assert 'tracks reset: stamp went back 10.2 s (bag looped?)' in log, log


# -- depth-only frames and late masks, over DDS ------------------------------------------------
#: BOP obj_id of the object lifted away, or left out of the first masks: the cracker box
#: (fully visible in every frame of the sequence)
LIFTED = 2
#: stamp step of the depth-only tests, ns (10 Hz: the frames' motion is a 30 Hz camera's)
STEP = 10**8


@pytest.fixture(scope='module')
def depth_only_node(tmp_path_factory):
    """A pose_estimator process as :func:`dds_node`, no mask wait (the test orders masks)."""
    with node_driver.pose_estimator_process(
            tmp_path_factory.mktemp('depth_only'),
            lambda: node_driver.MarkerDriver('depth_only_driver'),
            node_driver.NODE_ARGS + ('-p', 'tracking_mask_wait:=0.0')) as run:
        assert run['driver'].wait_for_estimator(), run['log'].read_text()
        yield run


def _names(driver, stamp):
    """Return {class name: marker id} of the answer to ``stamp``."""
    with driver.lock:
        return {text.split(' ')[0]: i for ns, i, text in driver.markers[stamp]
                if ns == 'labels'}


def _send(driver, frame, stamp, mask=True):
    """Send a frame (depth-only with ``mask`` False); return {class: id} of its answer."""
    assert driver.send_until(frame, 'markers', 45.0, stamp, mask=mask) == stamp, \
        f'no answer to the frame stamped {stamp}'
    return _names(driver, stamp)


def _diagnostics_after(driver, key, minimum, timeout=10.0):
    """Wait for a pose_estimator report with ``key`` >= ``minimum``; return it."""
    def ready():
        return driver.diagnostics and int(driver.diagnostics[-1][1].get(key, 0)) >= minimum
    driver.wait(ready, timeout)
    return driver.last_diagnostics()


@pytest.mark.ros
@needs_model
def test_depth_frames_are_answered_and_a_lifted_object_goes(depth_only_node):
    driver = depth_only_node['driver']
    max_unmasked = TrackerConfig.max_unmasked
    lifted_at = range(4, 4 + int(round(max_unmasked * 1e9 / STEP)) + 3)
    frames = node_driver.sequence_frames()
    lifted = node_driver.sequence_without(LIFTED, lifted_at)
    base = 2000 * 10**9
    masked = [_send(driver, frames[k], base + k * STEP) for k in range(2)]
    assert len(masked[0]) == 5 and masked[1] == masked[0]
    box = TABLE.names[LIFTED - 1]
    # depth frames without masks: answered at once from the tracks, each with its own stamp
    for k in range(2, 4):
        assert _send(driver, frames[k], base + k * STEP, mask=False) == masked[0], k
    # the box is lifted away (the table's depth where it stood, no mask)
    after = {}
    for k in lifted_at:
        after[k] = _send(driver, lifted[k], base + k * STEP, mask=False)
    for k, names in after.items():
        others = {n: i for n, i in masked[0].items() if n != box}
        assert {n: i for n, i in names.items() if n != box} == others, (k, names)
        if (k - 4) * STEP > max_unmasked * 1e9:
            assert box not in names, f'{box} still published {(k - 4) * STEP / 1e9} s after'
    values = _diagnostics_after(driver, 'frames_processed', 4 + len(after))  # all counted
    assert int(values['depth_only_frames']) >= len(after) + 2, values
    assert int(values['tracks_dropped']) >= 1 and values['tracks'] == '4', values
    assert int(values['depth_only_verified']) >= 4 * len(after), values
    assert float(values['depth_only_object_ms']) > 0
    with driver.lock:
        order = list(driver.order)
    assert order == sorted(order), order


@pytest.mark.ros
@needs_model
def test_a_late_mask_starts_a_track_and_stamps_never_go_back(depth_only_node):
    driver = depth_only_node['driver']
    frames = node_driver.sequence_frames()
    base = 3000 * 10**9  # a gap of more than reset_gap after the other test: fresh tracks
    box = TABLE.names[LIFTED - 1]
    with driver.lock:
        first = len(driver.order)
    start = [_send(driver, node_driver.without_label(frames[k], LIFTED), base + k * STEP)
             for k in range(2)]
    assert len(start[0]) == 4 and box not in start[0] and start[1] == start[0]
    for k in range(2, 4):  # depth-only: the four tracks, no box
        assert _send(driver, frames[k], base + k * STEP, mask=False) == start[0]
    before = int(driver.last_diagnostics().get('late_masks_used', 0))
    driver.send_mask(frames[2], base + 2 * STEP)  # frame 2's full mask, after frame 3
    values = _diagnostics_after(driver, 'late_masks_used', before + 1, 30.0)
    assert int(values.get('late_masks_used', 0)) == before + 1, values
    later = [_send(driver, frames[k], base + k * STEP, mask=False) for k in range(4, 7)]
    for names in later:
        assert {n: i for n, i in names.items() if n != box} == start[0]
    assert all(box in names for names in later), later  # the late mask started it
    assert later[-1][box] > max(start[0].values())  # a new id
    with driver.lock:
        order = driver.order[first:]
    assert order == sorted(order) and order.count(base + 2 * STEP) == 1, order
