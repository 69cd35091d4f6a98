# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.ros.conversions, parameters and runtime (no DDS traffic)."""

from dataclasses import dataclass
import os

import numpy as np
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Pose, PoseStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros import marker_conversions as marker_conv  # noqa: E402
from cloudaae_ros.ros import diagnostics  # noqa: E402
from cloudaae_ros.ros import parameters  # noqa: E402
from cloudaae_ros.ros.parameters import param, ParameterError  # noqa: E402
from cloudaae_ros.data.object_models import subsample_evenly  # noqa: E402
from cloudaae_ros.geometry.rotations import random_rotations  # noqa: E402

K = np.array([[500.0, 0.0, 8.0], [0.0, 510.0, 6.0], [0.0, 0.0, 1.0]])
HEADER = Header(stamp=Time(sec=12, nanosec=345), frame_id='cam')


def _raw_image(pixels, encoding, bigendian=False, pad=0):
    """Build an Image by hand with ``pad`` extra bytes per row."""
    dt = pixels.dtype.newbyteorder('>' if bigendian else '<')
    rows = np.ascontiguousarray(pixels.astype(dt)).view(np.uint8).reshape(pixels.shape[0], -1)
    rows = np.hstack([rows, np.full((rows.shape[0], pad), 7, np.uint8)])
    msg = Image(height=pixels.shape[0], width=pixels.shape[1], encoding=encoding,
                is_bigendian=int(bigendian), step=rows.shape[1])
    msg.data = rows.tobytes()
    return msg


def test_depth_16uc1_round_trip():
    depth = np.arange(12 * 16, dtype=np.uint16).reshape(12, 16) * 7
    msg = conv.depth_to_image(depth, HEADER, '16UC1')
    assert msg.encoding == '16UC1' and msg.step == 32 and msg.header.frame_id == 'cam'
    out, scale = conv.image_to_depth(msg)
    assert out.dtype == np.uint16 and scale == 0.001
    np.testing.assert_array_equal(out, depth)


def test_depth_float_metres_to_16uc1_and_32fc1():
    metres = np.array([[0.5, 1.2344, np.nan], [-1.0, 0.0, 70.0]], dtype=np.float32)
    mm, scale = conv.image_to_depth(conv.depth_to_image(metres, HEADER, '16UC1'))
    np.testing.assert_array_equal(mm, [[500, 1234, 0], [0, 0, 0]])
    out, scale = conv.image_to_depth(conv.depth_to_image(metres, HEADER, '32FC1'))
    assert out.dtype == np.float32 and scale is None
    np.testing.assert_allclose(out, [[0.5, 1.2344, 0.0], [0.0, 0.0, 70.0]], rtol=1e-6)


@pytest.mark.parametrize('bigendian', [False, True])
def test_depth_step_padding_and_endianness(bigendian):
    depth = np.array([[1, 2, 3], [400, 500, 60000]], dtype=np.uint16)
    out, _ = conv.image_to_depth(_raw_image(depth, '16UC1', bigendian, pad=5))
    np.testing.assert_array_equal(out, depth)
    metres = np.array([[0.25, np.nan], [1.5, 0.0]], dtype=np.float32)
    out, _ = conv.image_to_depth(_raw_image(metres, '32FC1', bigendian, pad=3))
    np.testing.assert_array_equal(np.isnan(out), np.isnan(metres))
    np.testing.assert_array_equal(np.nan_to_num(out), np.nan_to_num(metres))


def test_depth_errors():
    depth = np.ones((4, 5), np.uint16)
    bad = conv.depth_to_image(depth, HEADER)
    bad.encoding = 'rgb8'
    with pytest.raises(ValueError, match="unsupported depth encoding 'rgb8'"):
        conv.image_to_depth(bad)
    short = conv.depth_to_image(depth, HEADER)
    short.data = bytes(short.data)[:-1]
    with pytest.raises(ValueError, match='truncated'):
        conv.image_to_depth(short)
    narrow = conv.depth_to_image(depth, HEADER)
    narrow.step = 9
    with pytest.raises(ValueError, match='step 9 is smaller than width'):
        conv.image_to_depth(narrow)
    with pytest.raises(ValueError, match='empty'):
        conv.image_to_depth(Image(encoding='16UC1'))
    with pytest.raises(ValueError, match='shape'):
        conv.depth_to_image(np.ones(3), HEADER)
    with pytest.raises(ValueError, match='only be encoded as 16UC1'):
        conv.depth_to_image(depth, HEADER, '32FC1')
    with pytest.raises(ValueError, match='unsupported depth encoding'):
        conv.depth_to_image(depth, HEADER, 'mono8')
    with pytest.raises(TypeError, match='float metres or uint16'):
        conv.depth_to_image(depth.astype(np.int64), HEADER)


@pytest.mark.parametrize('encoding,top', [('mono8', 255), ('8UC1', 200), ('mono16', 65535),
                                          ('16UC1', 21), ('32SC1', 2 ** 31 - 1)])
def test_labels_round_trip(encoding, top):
    labels = np.array([[0, 1, top], [3, 0, 2]])
    msg = conv.labels_to_image(labels, HEADER, encoding)
    assert msg.encoding == encoding
    out = conv.image_to_labels(msg)
    assert out.dtype == np.int32
    np.testing.assert_array_equal(out, labels)
    padded = _raw_image(labels.astype(conv.LABEL_ENCODINGS[encoding]), encoding, True, pad=2)
    np.testing.assert_array_equal(conv.image_to_labels(padded), labels)


def test_label_errors():
    with pytest.raises(ValueError, match='outside the mono8 range'):
        conv.labels_to_image(np.array([[256]]), HEADER, 'mono8')
    with pytest.raises(ValueError, match='outside the 16UC1 range'):
        conv.labels_to_image(np.array([[-1]]), HEADER, '16UC1')
    with pytest.raises(ValueError, match="unsupported label image encoding '32FC1'"):
        conv.labels_to_image(np.zeros((2, 2), int), HEADER, '32FC1')
    with pytest.raises(TypeError, match='integer'):
        conv.labels_to_image(np.zeros((2, 2)), HEADER)
    with pytest.raises(ValueError, match='shape'):
        conv.labels_to_image(np.zeros(4, int), HEADER)
    msg = conv.labels_to_image(np.zeros((2, 3), int), HEADER, '16UC1')
    msg.encoding = 'bgr8'
    with pytest.raises(ValueError, match="unsupported label image encoding 'bgr8'"):
        conv.image_to_labels(msg)
    msg.encoding = '16UC1'
    msg.height = 3
    with pytest.raises(ValueError, match='label image data is truncated'):
        conv.image_to_labels(msg)


def test_camera_info_round_trip_and_errors():
    msg = conv.matrix_to_camera_info(K, 16, 12, HEADER)
    assert (msg.width, msg.height, msg.header.frame_id) == (16, 12, 'cam')
    np.testing.assert_array_equal(conv.camera_info_to_matrix(msg), K)
    assert list(msg.p[:3]) == [500.0, 0.0, 8.0] and msg.p[3] == 0.0
    with pytest.raises(ValueError, match='all zeros'):
        conv.camera_info_to_matrix(CameraInfo())
    nan = conv.matrix_to_camera_info(K, 16, 12, HEADER)
    nan.k[4] = float('nan')
    with pytest.raises(ValueError, match='NaN'):
        conv.camera_info_to_matrix(nan)
    neg = conv.matrix_to_camera_info(K, 16, 12, HEADER)
    neg.k[0] = -1.0
    with pytest.raises(ValueError, match='not a pinhole matrix'):
        conv.camera_info_to_matrix(neg)
    with pytest.raises(ValueError, match='camera size'):
        conv.matrix_to_camera_info(K, 0, 12, HEADER)


def _rectified_info(d=(0.1, -0.05, 0.0, 0.0, 0.0)):
    """A CameraInfo of a distorted camera: raw K, rectified P (new focal and centre)."""
    msg = conv.matrix_to_camera_info(K, 16, 12, HEADER)
    msg.d = list(d)
    P = np.array([[450.0, 0, 7.5, 0], [0, 455.0, 6.25, 0], [0, 0, 1, 0]])
    msg.p = P.reshape(12).tolist()
    return msg, P[:, :3]


def test_camera_info_rectified_uses_p():
    """REP 104: a rectified image's intrinsics are P[:3, :3]; K (with D) is the raw image's."""
    msg, P3 = _rectified_info()
    np.testing.assert_array_equal(conv.camera_info_to_matrix(msg), P3)  # default 'P'
    matrix, source = conv.camera_info_to_intrinsics(msg, 'P')
    assert source == 'P' and np.array_equal(matrix, P3)
    matrix, source = conv.camera_info_to_intrinsics(msg, 'K')
    assert source == 'K' and np.array_equal(matrix, K)
    assert conv.camera_info_is_distorted(msg)
    assert not conv.camera_info_is_distorted(conv.matrix_to_camera_info(K, 16, 12, HEADER))
    # P all zero (some drivers leave it unset): K
    msg.p = [0.0] * 12
    assert conv.camera_info_to_intrinsics(msg, 'P')[1] == 'K'
    np.testing.assert_array_equal(conv.camera_info_to_matrix(msg), K)
    # K unset but P set: P; both unset: uncalibrated
    only_p, P3 = _rectified_info()
    only_p.k = [0.0] * 9
    np.testing.assert_array_equal(conv.camera_info_to_matrix(only_p), P3)
    with pytest.raises(conv.MessageError, match='K is all zeros'):
        conv.camera_info_to_matrix(only_p, 'K')
    with pytest.raises(conv.MessageError, match='K is all zeros and so is P'):
        conv.camera_info_to_matrix(CameraInfo())


def test_camera_info_p_errors():
    bad_p, _ = _rectified_info()
    bad_p.p[5] = float('inf')
    with pytest.raises(conv.MessageError, match='camera_info P has NaN or infinite') as info:
        conv.camera_info_to_matrix(bad_p)
    assert info.value.problem == 'intrinsics'
    assert conv.camera_info_to_matrix(bad_p, 'K').shape == (3, 3)  # P not read for 'K'
    neg_p, _ = _rectified_info()
    neg_p.p[0] = -450.0
    with pytest.raises(conv.MessageError, match='camera_info P is not a pinhole matrix'):
        conv.camera_info_to_matrix(neg_p)
    bad_k, _ = _rectified_info()
    bad_k.k[4] = float('nan')  # a malformed K refuses the message even when P is used
    with pytest.raises(conv.MessageError, match='camera_info K has NaN'):
        conv.camera_info_to_matrix(bad_k)
    with pytest.raises(ValueError, match="camera_matrix must be one of P, K, got 'R'"):
        conv.camera_info_to_matrix(bad_k, 'R')


def test_pose_round_trip():
    rng = np.random.default_rng(3)
    for R in random_rotations(20, rng):
        t = rng.normal(size=3)
        msg = conv.pose_to_msg(R, t)
        assert isinstance(msg, Pose) and msg.orientation.w >= 0
        R2, t2 = conv.msg_to_pose(msg)
        np.testing.assert_allclose(R2, R, atol=1e-9)
        np.testing.assert_allclose(t2, t)
        R3, _ = conv.msg_to_pose(PoseStamped(header=HEADER, pose=msg))
        np.testing.assert_allclose(R3, R, atol=1e-9)
    q = conv.pose_to_msg(np.diag([1.0, -1.0, -1.0]), np.zeros(3)).orientation
    assert (q.x, q.y, q.z, q.w) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='pose needs R'):
        conv.pose_to_msg(np.eye(2), np.zeros(3))
    with pytest.raises(ValueError, match='finite'):
        conv.pose_to_msg(np.eye(3), [0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match='non-zero norm'):
        conv.msg_to_pose(Pose(orientation=Pose().orientation.__class__(w=0.0)))


def test_markers():
    pts = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    m = marker_conv.model_marker(pts, np.eye(3), [0.1, 0.2, 0.3], HEADER, 4, class_id=2)
    assert m.type == Marker.POINTS and len(m.points) == 500 and m.id == 4
    assert m.pose.position.z == pytest.approx(0.3) and m.header.frame_id == 'cam'
    assert m.color == marker_conv.class_color(2)
    txt = marker_conv.text_marker('mug 0.87', [0.1, 0.2, 0.3], HEADER, 4)
    assert txt.type == Marker.TEXT_VIEW_FACING and txt.text == 'mug 0.87'
    assert txt.pose.position.y == pytest.approx(0.15)
    assert marker_conv.delete_all_marker(HEADER).action == Marker.DELETEALL
    with pytest.raises(ValueError, match=r'\(N, 3\)'):
        marker_conv.model_marker(pts[:, :2], np.eye(3), [0, 0, 1], HEADER, 0)


def test_marker_points_are_built_once_and_posed_by_the_marker():
    rng = np.random.default_rng(1)
    pts = rng.normal(scale=0.05, size=(2000, 3))
    cached = marker_conv.points_to_msgs(pts)
    assert isinstance(cached, tuple) and len(cached) == 500
    R = random_rotations(1, rng)[0]
    t = np.array([0.1, -0.2, 0.9])
    markers = [marker_conv.model_marker(cached, R, t, HEADER, i) for i in range(2)]
    assert all(m.points is cached for m in markers)  # reused, not rebuilt per estimate
    # what RViz draws: each point mapped by the marker's pose = the posed, subsampled model
    R_m, t_m = conv.msg_to_pose(markers[0].pose)
    drawn = np.array([[p.x, p.y, p.z] for p in markers[0].points]) @ R_m.T + t_m
    np.testing.assert_allclose(drawn, subsample_evenly(pts, 500) @ R.T + t, atol=1e-9)
    # an array is converted as before
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in marker_conv.model_marker(
        pts, R, t, HEADER, 0).points], subsample_evenly(pts, 500))
    with pytest.raises(ValueError, match=r'\(N, 3\)'):
        marker_conv.points_to_msgs(pts[:, :2])


def test_frame_to_messages_one_home_for_bop_frames():
    from cloudaae_ros.data.bop_dataset import BopDataset, label_image
    from cloudaae_ros.resources import data_path
    frame = BopDataset(data_path('demo_scenes')).load_frame(1, 0)
    depth, info, mask = conv.frame_to_messages(frame, HEADER)
    raw, scale = conv.image_to_depth(depth)
    np.testing.assert_array_equal(raw, frame.depth_raw)
    assert scale == 0.001 and depth.header.frame_id == info.header.frame_id == 'cam'
    np.testing.assert_array_equal(conv.image_to_labels(mask), label_image(frame))
    np.testing.assert_allclose(conv.camera_info_to_matrix(info), frame.K)
    depth, info, mask = conv.frame_to_messages(frame, HEADER, '32FC1', step=2)
    metres, scale = conv.image_to_depth(depth)
    assert scale is None and metres.shape == (240, 320) == (info.height, info.width)
    np.testing.assert_allclose(metres, frame.depth[::2, ::2])
    K = conv.camera_info_to_matrix(info)
    np.testing.assert_allclose(K[:2], frame.K[:2] / 2)  # fx, fy, cx, cy halved
    np.testing.assert_array_equal(conv.image_to_labels(mask), label_image(frame)[::2, ::2])
    with pytest.raises(ValueError, match='step must be an integer >= 1'):
        conv.frame_to_messages(frame, HEADER, step=0)
    with pytest.raises(ValueError, match="unsupported depth encoding 'mono8'"):
        conv.frame_to_messages(frame, HEADER, 'mono8')


def test_bgr_image_round_trip_and_errors():
    image = np.random.default_rng(3).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = conv.bgr_to_image(image, HEADER)
    assert (msg.encoding, msg.step, msg.width, msg.height) == ('bgr8', 21, 7, 5)
    np.testing.assert_array_equal(conv.image_to_bgr(msg), image)
    msg.encoding = 'rgb8'
    np.testing.assert_array_equal(conv.image_to_bgr(msg), image[:, :, ::-1])
    msg.encoding = 'mono8'
    with pytest.raises(conv.MessageError, match="unsupported colour encoding 'mono8'"):
        conv.image_to_bgr(msg)
    msg.encoding, msg.data = 'bgr8', bytes(msg.data)[:20]
    with pytest.raises(conv.MessageError, match='truncated'):
        conv.image_to_bgr(msg)
    with pytest.raises(ValueError, match=r'\(H, W, 3\) uint8 BGR'):
        conv.bgr_to_image(image[:, :, 0], HEADER)


def _colour_message(rgb, encoding, pad=0):
    """An Image of (H, W, 3) uint8 RGB pixels in ``encoding``, ``pad`` bytes after each row."""
    order = {'rgb8': [0, 1, 2], 'bgr8': [2, 1, 0], 'rgba8': [0, 1, 2], 'bgra8': [2, 1, 0]}
    pixels = rgb[:, :, order[encoding]]
    if encoding.endswith('a8'):  # alpha 200, dropped by the reader
        pixels = np.concatenate([pixels, np.full(rgb.shape[:2] + (1,), 200, np.uint8)], 2)
    rows = pixels.reshape(rgb.shape[0], -1)
    rows = np.hstack([rows, np.full((rows.shape[0], pad), 9, np.uint8)])
    return Image(header=HEADER, height=rgb.shape[0], width=rgb.shape[1], encoding=encoding,
                 step=rows.shape[1], data=rows.tobytes())


@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'rgba8', 'bgra8'])
def test_colour_images_decode_to_rgb(encoding):
    rgb = np.random.default_rng(4).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    rgb[2, 3] = (250, 20, 5)  # a known red pixel
    for pad in (0, 3):  # honours step (row padding)
        out = conv.image_to_rgb(_colour_message(rgb, encoding, pad))
        assert out.shape == (5, 7, 3) and out.dtype == np.uint8
        assert tuple(out[2, 3]) == (250, 20, 5)
        np.testing.assert_array_equal(out, rgb)
        np.testing.assert_array_equal(conv.image_to_bgr(_colour_message(rgb, encoding, pad)),
                                      rgb[:, :, ::-1])


def test_colour_images_refused_with_the_reason():
    rgb = np.zeros((4, 6, 3), np.uint8)
    msg = conv.rgb_to_image(rgb, HEADER)
    assert (msg.encoding, msg.step, msg.width, msg.height) == ('rgb8', 18, 6, 4)
    np.testing.assert_array_equal(conv.image_to_rgb(msg), rgb)
    mono = conv.labels_to_image(np.zeros((4, 6), np.uint8), HEADER, 'mono8')
    with pytest.raises(conv.MessageError, match="unsupported colour encoding 'mono8'; expected "
                       'one of rgb8, bgr8, rgba8, bgra8') as info:
        conv.image_to_rgb(mono)
    assert info.value.problem == 'encoding'
    short = _colour_message(rgb, 'rgba8')
    short.step = 20  # 6 pixels of 4 bytes need 24
    with pytest.raises(conv.MessageError, match=r'step 20 is smaller than width \* bytes per '
                       r'pixel = 6 \* 4 = 24') as info:
        conv.image_to_rgb(short)
    assert info.value.problem == 'step'
    cut = _colour_message(rgb, 'bgr8')
    cut.data = bytes(cut.data)[:50]
    with pytest.raises(conv.MessageError, match='colour image data is truncated: 50 bytes'):
        conv.image_to_rgb(cut)
    with pytest.raises(conv.MessageError, match='more than max_pixels = 10') as info:
        conv.image_to_rgb(msg, max_pixels=10)
    assert info.value.problem == 'too_large'
    with pytest.raises(ValueError, match=r'\(H, W, 3\) uint8 RGB'):
        conv.rgb_to_image(rgb[:, :, :2], HEADER)


def test_a_colour_image_is_checked_against_its_depth_image():
    from types import SimpleNamespace
    from cloudaae_ros.ros import input_checks
    params, bad = SimpleNamespace(max_pixels=None), []
    report = (lambda kind, text: bad.append((kind, text)))
    rgb = np.full((4, 6, 3), 7, np.uint8)
    depth = conv.depth_to_image(np.ones((4, 6)), HEADER)
    np.testing.assert_array_equal(input_checks.parse_color(
        conv.rgb_to_image(rgb, HEADER), depth, (4, 6), params, report), rgb)
    assert input_checks.parse_color(conv.rgb_to_image(rgb, HEADER), depth, (8, 12), params,
                                    report) is None
    assert bad[-1][0] == 'color_size_mismatch'
    assert 'colour image 6x4 and depth image 12x8 (width x height) must agree' in bad[-1][1]
    assert bad[-1][1].endswith(input_checks.COLOR_IGNORED)
    other = conv.rgb_to_image(rgb, Header(stamp=HEADER.stamp, frame_id='color_optical'))
    assert input_checks.parse_color(other, depth, (4, 6), params, report) is None
    assert bad[-1][0] == 'color_frame_id_mismatch'
    assert "frame_id 'color_optical' and depth image frame_id 'cam' must be one" in bad[-1][1]
    mono = conv.labels_to_image(np.zeros((4, 6), np.uint8), HEADER, 'mono8')
    assert input_checks.parse_color(mono, depth, (4, 6), params, report) is None
    assert bad[-1][0] == 'color_encoding' and "'mono8'" in bad[-1][1]
    assert not input_checks.check_message('color', mono, params, report)
    assert bad[-1][0] == 'color_encoding' and len(bad) == 4
    assert {'color_encoding', 'color_size_mismatch', 'color_frame_id_mismatch',
            'color_step'} <= set(input_checks.BAD_KINDS)


def test_runtime_error_text_and_input_qos():
    from rclpy.qos import ReliabilityPolicy
    from cloudaae_ros.ros import input_qos
    from cloudaae_ros.ros.runtime import rcl_error_text
    assert rcl_error_text(RuntimeError("failed to initialize rcl: Couldn't parse x, at "
                                       '/src/rcl/arguments.c:123')) == "Couldn't parse x"

    class _Endpoint:
        def __init__(self, reliability):
            self.qos_profile = input_qos.input_profile(reliability)
    rel, be = _Endpoint('reliable'), _Endpoint('best_effort')
    assert input_qos.publishers_reliability([]) is None
    assert input_qos.publishers_reliability([rel, rel]) == 'reliable'
    assert input_qos.publishers_reliability([rel, be]) == 'best_effort'
    assert input_qos.wanted_reliability('auto', [], None) == 'best_effort'
    assert input_qos.wanted_reliability('auto', [], 'reliable') == 'reliable'  # kept
    assert input_qos.wanted_reliability('auto', [rel], 'best_effort') == 'reliable'
    assert input_qos.wanted_reliability('sensor_data', [rel], None) == 'best_effort'
    assert input_qos.wanted_reliability('reliable', [be], None) == 'reliable'
    with pytest.raises(ValueError, match='input_qos must be one of auto'):
        input_qos.wanted_reliability('fast', [], None)
    profile = input_qos.input_profile('reliable')
    assert profile.depth == 5 and profile.reliability == ReliabilityPolicy.RELIABLE
    env = {}
    assert input_qos.use_node_transport(env)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'].endswith('fastdds_pose_estimator.xml')
    assert 'fastdds_large_images.xml' in input_qos.profile_hint(env)
    user = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}
    assert not input_qos.use_node_transport(user) and user['FASTRTPS_DEFAULT_PROFILES_FILE'] \
        == '/mine.xml' and input_qos.profile_hint(user) is None
    other = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert not input_qos.use_node_transport(other) and input_qos.profile_hint(other) is None


def test_diagnostics():
    status = diagnostics.diagnostic_status('x: pipeline', {'frames': 3, 'latency_ms': 1.23456789},
                                           level=DiagnosticStatus.WARN, message='bad input')
    assert status.level == DiagnosticStatus.WARN and status.message == 'bad input'
    assert [(kv.key, kv.value) for kv in status.values] == [
        ('frames', '3'), ('latency_ms', '1.23457')]
    assert diagnostics.diagnostic_status('y', {}, level=2).level == DiagnosticStatus.ERROR
    arr = diagnostics.diagnostic_array(HEADER.stamp, [status])
    assert arr.header.stamp.sec == 12 and arr.status[0].name == 'x: pipeline'


@dataclass(frozen=True)
class _Params:
    rate: float = param(2.0, 'Rate, Hz.', range=(0.5, 10.0))
    count: int = param(3, 'Count.', range=(1, 5), read_only=True)
    mode: str = param('a', 'Mode.', choices=('a', 'b'))
    flag: bool = param(True, 'Flag.')
    names: tuple = param((), 'Names.')

    def __post_init__(self):
        parameters.check_fields(self)


def test_parameters_descriptor_and_mapping():
    fields = {f.name: f for f in parameters.parameter_fields(_Params)}
    d = parameters.descriptor(fields['rate'])
    assert d.floating_point_range[0].from_value == 0.5 and not d.read_only
    d = parameters.descriptor(fields['count'])
    assert d.integer_range[0].to_value == 5 and d.read_only
    assert 'One of: a, b' in parameters.descriptor(fields['mode']).description
    p = parameters.from_values(_Params, {'rate': 3, 'names': ['x', 'y']})
    assert p.rate == 3.0 and isinstance(p.rate, float) and p.names == ('x', 'y')
    assert parameters.to_dict(p)['names'] == ['x', 'y']
    assert parameters.from_values(_Params, {'names': None}).names == ()
    p2 = parameters.apply(p, [Parameter('mode', Parameter.Type.STRING, 'b')])
    assert p2.mode == 'b' and p.mode == 'a'


@pytest.mark.parametrize('values,match', [
    ({'rate': 20.0}, r"'rate' = 20.0 is out of range \[0.5, 10.0\]"),
    ({'count': 2.5}, "'count' must be of type int"),
    ({'flag': 1}, "'flag' must be of type bool"),
    ({'mode': 'c'}, "'mode' = 'c' is not one of a, b"),
    ({'names': 'x'}, "'names' must be a list of strings"),
    ({'rate': float('nan')}, "'rate' must be finite"),
    ({'bogus': 1}, 'unknown parameter'),
])
def test_parameters_refused(values, match):
    with pytest.raises(ParameterError, match=match):
        parameters.from_values(_Params, values)


def test_parameters_apply_read_only_and_unknown():
    p = _Params()
    with pytest.raises(ParameterError, match="'count' is read-only"):
        parameters.apply(p, [Parameter('count', Parameter.Type.INTEGER, 2)])
    with pytest.raises(ParameterError, match="unknown parameter 'zz'"):
        parameters.apply(p, [Parameter('zz', Parameter.Type.INTEGER, 2)])
    with pytest.raises(TypeError, match='tuple'):
        param([], 'list default')


_SPIN_SCRIPT = '''
import sys
import rclpy
from rclpy.node import Node
from cloudaae_ros.ros.runtime import run_node


def spin(node):
    if sys.argv[1] == 'shutdown':
        rclpy.shutdown()  # as rclpy's SIGINT handler does, while the executor waits
    raise RuntimeError('failed to initialize wait set: the given context is not valid')


print('exit', run_node('spin_test', lambda: Node('spin_test'), spin=spin, args=[]))
'''


@pytest.mark.parametrize('how', ['shutdown', 'error'])
def test_a_shutdown_during_the_wait_ends_the_node_quietly(how):
    """rclpy's RCLError after a shutdown is the shutdown; before one it is an error."""
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, '-c', _SPIN_SCRIPT, how], capture_output=True,
                          text=True, timeout=60, cwd=root,
                          env={**os.environ, 'PYTHONPATH': str(root)})
    if how == 'shutdown':
        assert done.returncode == 0 and 'exit 0' in done.stdout, done.stderr
        assert 'Traceback' not in done.stderr
    else:
        assert done.returncode == 1 and 'context is not valid' in done.stderr
