# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""vision_msgs outputs of the pose_estimator node: detections, label_info, detection_info.

The conversion tests check :mod:`cloudaae_ros.ros.detection_conversions` on its own (box,
covariance, ids, refusals). The in-process tests run the node with a double whose scores
are known, for ``min_score`` (dropped from every output, counted) and the empty array. The
``ros`` test plays two consecutive frames of ``data/demo_sequence`` over Fast DDS through a
pose_estimator process (real model, tracking on) and checks every field a consumer reads,
the latched info topics from a late subscriber, and ``min_score`` set at run time.
"""

from pathlib import Path
import random

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('vision_msgs.msg')

from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from vision_msgs.msg import LabelInfo, VisionInfo  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.object_models import default_class_table  # noqa: E402
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix  # noqa: E402
from cloudaae_ros.inference.estimator import FrameResult, PoseEstimate  # noqa: E402
from cloudaae_ros.resources import default_checkpoint  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros import detection_conversions as det  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import PoseEstimatorNode  # noqa: E402
from cloudaae_ros.ros.publishing import marker_ids  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TABLE = default_class_table()


def _estimate(class_id=1, score=0.8, track_id=-1, covariance=None, t=(0.1, -0.05, 0.9)):
    R = axis_angle_to_matrix(np.array([0.3, -0.2, 0.5]))
    return PoseEstimate(class_id, TABLE.names[class_id], R, np.array(t), score, 1.0, 0.0,
                        R, np.zeros(3), 0, track_id, covariance)


# -- conversions ------------------------------------------------------------------------------
def test_box_of_points_and_refusals():
    pts = np.array([[-0.1, 0.0, 0.2], [0.3, 0.1, 0.2], [0.0, -0.2, 0.6]], np.float32)
    centre, size = det.points_to_box(pts)
    np.testing.assert_allclose(centre, [0.1, -0.05, 0.4], atol=1e-7)
    np.testing.assert_allclose(size, [0.4, 0.3, 0.4], atol=1e-7)
    with pytest.raises(ValueError, match=r'\(N, 3\) with N >= 1'):
        det.points_to_box(np.zeros((0, 3)))
    with pytest.raises(ValueError, match='finite'):
        det.points_to_box(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r'must be \(6, 6\)'):
        det.covariance_to_list(np.eye(3))
    with pytest.raises(ValueError, match='finite'):
        det.covariance_to_list(np.full((6, 6), np.inf))
    with pytest.raises(ValueError, match='uint16'):
        det.class_names_to_label_info(['a'] * 70000, 0.0, Header())


def test_detection_carries_every_field():
    cov = np.diag([1e-6, 2e-6, 3e-6, 1e-3, 2e-3, 3e-3])
    cov[0, 1] = cov[1, 0] = 5e-7
    e = _estimate(track_id=7, covariance=cov)
    header = Header(stamp=Time(sec=12, nanosec=34), frame_id='cam')
    box = (np.array([0.01, -0.02, 0.03]), np.array([0.1, 0.2, 0.3]))
    array = det.estimates_to_detections([e, _estimate(score=0.5)], header, lambda c: box)
    assert array.header == header and len(array.detections) == 2
    d = array.detections[0]
    assert d.header == header and len(d.results) == 1
    got = det.detection_to_arrays(d)
    assert got['class_id'] == TABLE.names[1] and got['score'] == pytest.approx(0.8)
    np.testing.assert_allclose(got['R'], e.R, atol=1e-12)
    np.testing.assert_allclose(got['t'], e.t)
    np.testing.assert_array_equal(got['covariance'], cov)  # row-major, exact
    np.testing.assert_allclose(got['box_centre'], e.R @ box[0] + e.t, atol=1e-12)
    np.testing.assert_allclose(got['box_size'], box[1])
    np.testing.assert_allclose(conv.msg_to_pose(d.bbox.center)[0], e.R, atol=1e-12)
    assert got['id'] == '7'
    # no track id: an empty id (an index would name another object in the next frame); no
    # covariance: the documented large diagonal
    other = det.detection_to_arrays(array.detections[1])
    assert other['id'] == ''
    np.testing.assert_array_equal(other['covariance'], det.unknown_covariance())
    assert np.all(np.diag(other['covariance']) >= 1.0)
    assert not det.estimates_to_detections([], header, lambda c: box).detections


def test_detection_and_marker_ids():
    """Detection ids name objects across messages; marker ids are unique per message."""
    assert det.detection_id(_estimate(track_id=0)) == '0'
    assert det.detection_id(_estimate(track_id=12)) == '12'
    assert det.detection_id(_estimate(track_id=-1)) == ''
    untracked = [_estimate(track_id=-1) for _ in range(3)]
    assert marker_ids(untracked) == [0, 1, 2]  # the index in the frame
    assert marker_ids([_estimate(track_id=i) for i in (5, 1, 3)]) == [5, 1, 3]
    # an estimate without a track beside tracked ones takes an id no track holds
    mixed = [_estimate(track_id=0), _estimate(track_id=-1), _estimate(track_id=1),
             _estimate(track_id=-1)]
    assert marker_ids(mixed) == [0, 2, 1, 3]
    assert marker_ids([]) == []


def test_label_info_and_vision_info():
    label = det.class_names_to_label_info(TABLE.names, 0.25, Header())
    assert [(c.class_id, c.class_name) for c in label.class_map] == list(enumerate(TABLE.names))
    assert label.threshold == pytest.approx(0.25)
    info = det.vision_info('cloudaae_ros hypotheses', '/models/x', 3, Header())
    assert (info.method, info.database_location, info.database_version) == (
        'cloudaae_ros hypotheses', '/models/x', 3)


# -- in process: min_score ---------------------------------------------------------------------
class _ScoredDouble:
    """Answers every segment at 1 m with score 0.1 * its label (message-handling only)."""

    def __init__(self, config):
        self.config = config
        self.class_table = TABLE
        self.device = 'cpu'

    def model_points(self, class_id):
        return np.array([[-0.01, -0.02, -0.03], [0.01, 0.02, 0.05]], np.float32)

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        est = [PoseEstimate(c, TABLE.names[c], np.eye(3), np.array([0.0, 0.0, 1.0]),
                            0.1 * (c + 1), 1.0, 0.0, np.eye(3), np.zeros(3), i)
               for i, (c, _) in enumerate(segments)]
        return FrameResult(est, [], {'total': 0.0})


def _frame(labels_at=((1, 2),)):
    header = Header(stamp=Time(sec=5, nanosec=0), frame_id='cam')
    depth = conv.depth_to_image(np.full((8, 12), 1.0, np.float32), header, '16UC1')
    K = np.array([[100.0, 0, 6], [0, 100.0, 4], [0, 0, 1]])
    info = conv.matrix_to_camera_info(K, 12, 8, header)
    labels = np.zeros((8, 12), np.int32)
    for col, label in labels_at:
        labels[1:7, 3 * col:3 * col + 3] = label
    return depth, info, conv.labels_to_image(labels, header, '16UC1')


def test_min_score_drops_estimates_from_every_output(monkeypatch):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    node = PoseEstimatorNode(_ScoredDouble, context=ctx, parameter_overrides=[
        Parameter('min_segment_points', value=10), Parameter('min_score', value=0.25)])
    try:
        sent = {name: [] for name in ('poses', 'detections', 'markers')}
        for name in sent:
            pub = getattr(node.outputs, name)
            monkeypatch.setattr(pub, 'publish', sent[name].append)
        # labels 1, 2 and 3: scores 0.1, 0.2 and 0.3; only the third reaches 0.25
        result = node.process(*_frame(((0, 1), (1, 2), (2, 3))))
        assert [e.name for e in result.estimates] == [TABLE.names[2]]
        assert len(sent['poses'][-1].poses) == 1
        (d,) = sent['detections'][-1].detections
        # the double cannot track: no track id, so the id is empty (the marker's is 0)
        assert d.results[0].hypothesis.class_id == TABLE.names[2] and d.id == ''
        np.testing.assert_allclose([d.bbox.size.x, d.bbox.size.y, d.bbox.size.z],
                                   [0.02, 0.04, 0.08], atol=1e-7)
        assert d.bbox.center.position.z == pytest.approx(1.01)
        assert [m.id for m in sent['markers'][-1].markers if m.ns == 'models'] == [0]
        values = {kv.key: kv.value for kv in node.diagnostics().values}
        assert values['rejected_low_score'] == '2' and values['estimates'] == '1'
        # two estimates: both detection ids empty, the marker ids unique in the frame
        assert node._on_set_parameters([Parameter('min_score', value=0.15)]).successful
        assert len(node.process(*_frame(((0, 1), (1, 2), (2, 3)))).estimates) == 2
        assert [d.id for d in sent['detections'][-1].detections] == ['', '']
        for ns in ('models', 'labels'):
            assert [m.id for m in sent['markers'][-1].markers if m.ns == ns] == [0, 1]
        # every estimate below: the frame still gets an (empty) array
        assert node._on_set_parameters([Parameter('min_score', value=1.0)]).successful
        assert not node._on_set_parameters([Parameter('min_score', value=1.5)]).successful
        assert not node.process(*_frame()).estimates
        assert sent['detections'][-1].detections == [] and not sent['poses'][-1].poses
        assert sent['detections'][-1].header.frame_id == 'cam'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- over DDS, a separate process -------------------------------------------------------------
@pytest.fixture(scope='module')
def dds_node(tmp_path_factory):
    """A pose_estimator process (real model, tracking on) on a private domain."""
    with node_driver.pose_estimator_process(
            tmp_path_factory.mktemp('detections'),
            lambda: node_driver.DetectionDriver('detections_driver')) as run:
        yield run


def _play(driver, frame, stamp, timeout=60.0):
    """Send one frame stamped ``stamp`` ns (resent if lost); return its Detection3DArray."""
    assert driver.send_until(frame, 'detections', timeout, stamp) is not None, \
        'no detections for the frame'
    with driver.lock:
        return driver.detections[stamp]


@pytest.mark.ros
@needs_model
def test_detections_over_dds(dds_node, estimator):
    driver = dds_node['driver']
    assert driver.wait_for_estimator(), dds_node['log'].read_text()
    frames = node_driver.sequence_frames()
    base = 2000 * 10**9
    arrays = [_play(driver, frames[k], base + k * 10**9 // 30) for k in range(2)]
    ids = []
    for k, array in enumerate(arrays):
        assert array.header.frame_id == 'sequence_cam' and len(array.detections) == 5
        assert node_driver.stamp_ns(array.header) == base + k * 10**9 // 30
        for d in array.detections:
            assert d.header == array.header
            got = det.detection_to_arrays(d)
            class_id = TABLE.id_of(got['class_id'])
            assert 0.0 < got['score'] <= 1.0
            assert 0.2 < got['t'][2] < 3.0 and np.allclose(got['R'].T @ got['R'], np.eye(3))
            cov = got['covariance']
            assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)
            assert np.all(np.diag(cov)[:3] < 0.01)  # a fitted pose: centimetres at most
            centre, size = det.points_to_box(estimator.model_points(class_id))
            np.testing.assert_allclose(got['box_size'], size, rtol=1e-6)
            np.testing.assert_allclose(got['box_centre'], got['R'] @ centre + got['t'],
                                       atol=1e-6)
        ids.append({d.results[0].hypothesis.class_id: d.id for d in array.detections})
    assert ids[0] == ids[1] and len(set(ids[0].values())) == 5  # track ids, stable
    assert all(int(i) >= 1 for i in ids[0].values())
    # latched: a subscriber that joins now gets the class table and the model
    label = driver.latched(LabelInfo, 'label_info')
    assert label is not None and [c.class_name for c in label.class_map] == list(TABLE.names)
    assert [c.class_id for c in label.class_map] == list(range(len(TABLE)))
    assert label.threshold == 0.0
    info = driver.latched(VisionInfo, 'detection_info')
    assert info is not None and info.method == 'cloudaae_ros hypotheses'
    assert Path(info.database_location) == default_checkpoint()
    # min_score at run time: every estimate is below 1.0; the array comes, empty
    (result,) = driver.set_parameters('pose_estimator', min_score=1.0)
    assert result.successful, result.reason
    label = driver.latched(LabelInfo, 'label_info')
    assert label.threshold == 1.0  # republished with the new threshold
    empty = _play(driver, frames[2], base + 2 * 10**9 // 30)
    assert empty.detections == [] and empty.header.frame_id == 'sequence_cam'
    with driver.lock:
        assert driver.answers[base + 2 * 10**9 // 30][1] == 0  # poses: empty too
    after = driver.now_ns()
    assert driver.wait(lambda: any(a > after for a, _ in driver.diagnostics), 10)
    assert int(driver.last_diagnostics(after)['rejected_low_score']) == 5
