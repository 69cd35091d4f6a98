# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose_estimator node's colour input (issue 28) and its late masks.

Pure tests of :class:`~cloudaae_ros.ros.sync.StampBuffer` (the colour images by stamp, which
hold no frame back, and its bounded wait for one on its way) and of the ``use_color``
parameter; in-process tests of the node with the real estimator (bundled model, CPU): on a real
frame of ``data/ycbv_real_video`` (video 0001: master chef can, cracker box, sugar box, mustard
bottle; it has ``rgb/`` and ground truth) the colour image of the frame's stamp is used
(counted, what colour decided counted, the boxes right by ADD) and the overlay is drawn on it;
a colour image of another size or encoding is refused with one warning per kind and the frame
is still answered from depth; with no colour image, or ``use_color`` false, the answers are
those of depth alone. The ``ros`` test does the same over Fast DDS with a pose_estimator
process: a frame with its colour image, one with a mono8 image (refused, one log line) and one
without colour are all answered.
Last, on the rendered sequence ``data/demo_sequence``: a mask that comes after its depth frame
was answered from the tracks, while a newer depth frame waits, is taken first and published
again under its stamp (the object it adds is on both answers; stamps never go back).
"""

import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

import node_driver  # noqa: E402
from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.bop_dataset import BopDataset  # noqa: E402
from cloudaae_ros.data.object_models import model_diameter  # noqa: E402
from cloudaae_ros.evaluation.metrics import add  # noqa: E402
from cloudaae_ros.evaluation.overlay import draw_overlay  # noqa: E402
from cloudaae_ros.resources import data_path  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros import parameters  # noqa: E402
from cloudaae_ros.ros.node_help import usage  # noqa: E402
from cloudaae_ros.ros.node_inputs import COLOR_INPUT, input_topics  # noqa: E402
from cloudaae_ros.ros.pose_estimator_params import PoseEstimatorParams  # noqa: E402
from cloudaae_ros.ros.sync import StampBuffer  # noqa: E402

#: the real frame: scene 1 (video 0001), image 1
SCENE, IMAGE = 1, 1
#: class ids of the cracker box and the sugar box (boxes: colour tells their half turns)
BOXES = (1, 2)
#: BOP obj_id of the object left out of the first masks of the late-mask test (cracker box)
LEFT_OUT = 2


def _stamp(sec):
    return Time(sec=int(sec), nanosec=int(round(sec % 1 * 1e9)) % 10**9)


def _msg(sec):
    return Header(stamp=_stamp(sec), frame_id='cam')


# -- pure -----------------------------------------------------------------------------------
def test_stamp_buffer_finds_by_stamp_and_forgets_old_images():
    buffer = StampBuffer(0.01, max_age_sec=1.0, queue_size=4)
    images = {sec: conv.rgb_to_image(np.zeros((2, 2, 3), np.uint8), _msg(sec))
              for sec in (10.0, 10.1, 10.2, 10.3, 10.4, 11.35, 3.0)}
    for sec in (10.0, 10.2, 10.1):  # out of order
        buffer.add(images[sec])
    assert buffer.find(_stamp(10.105)) is images[10.1]  # within the slop
    assert buffer.find(_stamp(10.1)) is images[10.1]  # found twice (a late mask's frame)
    assert buffer.find(_stamp(10.15)) is None and len(buffer) == 3
    buffer.add(images[10.3])
    buffer.add(images[10.4])  # beyond queue_size: the oldest (never found) leaves
    assert len(buffer) == 4 and buffer.dropped == 1 and buffer.find(_stamp(10.0)) is None
    buffer.add(images[11.35])  # 10.1, 10.2 and 10.3 are more than max_age behind it
    assert len(buffer) == 2 and buffer.dropped == 3  # 10.1 was found: not counted
    buffer.add(images[3.0])  # stamps went back (a bag played again): start afresh
    assert len(buffer) == 1 and buffer.find(_stamp(3.0)) is images[3.0]
    buffer.slop_sec, buffer.max_age_sec = 0.0, 0.5
    assert buffer.find(_stamp(3.001)) is None
    with pytest.raises(ValueError, match='slop_sec must be >= 0'):
        buffer.slop_sec = -1.0
    buffer.clear()
    assert len(buffer) == 0


def test_stamp_buffer_waits_a_bounded_time_for_an_image_on_its_way():
    buffer = StampBuffer(0.01)
    image = conv.rgb_to_image(np.zeros((2, 2, 3), np.uint8), _msg(20.0))
    adder = threading.Timer(0.05, buffer.add, (image,))
    adder.start()
    start = time.monotonic()
    assert buffer.find(_stamp(20.0), timeout=5.0) is image  # added by another thread
    assert time.monotonic() - start < 4.0
    adder.join()
    start = time.monotonic()
    assert buffer.find(_stamp(21.0), timeout=0.1) is None  # none comes: gives up
    assert 0.09 <= time.monotonic() - start < 2.0
    with pytest.raises(ValueError, match='timeout must be finite and >= 0'):
        buffer.find(_stamp(21.0), timeout=-1.0)


def test_use_color_is_a_parameter_and_an_input():
    field = {f.name: f for f in parameters.parameter_fields(PoseEstimatorParams)}['use_color']
    desc = parameters.descriptor(field)
    assert field.default is True and not desc.read_only
    assert 'waiting at most color_wait' in desc.description
    assert input_topics('mask', True)[-1] == COLOR_INPUT == ('color', 'color', Image)
    assert [key for key, _, _ in input_topics('boxes', False)] == ['depth', 'camera_info',
                                                                   'mask']
    with pytest.raises(parameters.ParameterError, match="'use_color' must be of type bool"):
        PoseEstimatorParams(use_color=1)
    from cloudaae_ros.ros import pose_estimator_node
    text = usage('pose_estimator', pose_estimator_node.__doc__, PoseEstimatorParams,
                 'config/pose_estimator.yaml', 'cloudaae_ros.ros.pose_estimator_node')
    assert 'use_color (bool, default true)' in text and '``color`` (sensor_msgs/Image' in \
        pose_estimator_node.__doc__


# -- in process, a real frame ---------------------------------------------------------------
@pytest.fixture(scope='module')
def real_frame():
    """The real frame and its messages: (frame, depth, camera_info, mask), to re-stamp."""
    frame = BopDataset(data_path('ycbv_real_video')).load_frame(SCENE, IMAGE)
    assert frame.color() is not None and frame.color().shape == (480, 640, 3)
    return (frame, *conv.frame_to_messages(frame, _msg(0)))


def _restamped(msgs, sec):
    for msg in msgs:
        msg.header.stamp = _stamp(sec)
    return msgs


def _values(node):
    return {kv.key: kv.value for kv in node.diagnostics().values}


def _right_by_add(node, frame, estimates):
    """Class ids of the estimates within 10 % of their model's diameter by ADD."""
    right = set()
    for e in estimates:
        gt = next(g for g in frame.gts if g.obj_id == e.class_id + 1)
        points = node.estimator.model_points(e.class_id)
        if add(e.R, e.t, gt.R, gt.t, points) < 0.1 * model_diameter(points):
            right.add(e.class_id)
    return right


@needs_model
def test_a_real_frame_takes_its_colour_image(make_node, real_frame):
    frame, depth, info, mask = real_frame
    node = make_node(tracking=False)
    assert 'color' in node._inputs  # use_color true: subscribed
    plain = node.process(*_restamped([depth, info, mask], 50.0))
    assert len(plain.estimates) == 4 and {e.colour for e in plain.estimates} == {''}
    color = conv.rgb_to_image(frame.color(), _msg(51.0))
    node.receive('color', color)
    coloured = node.process(*_restamped([depth, info, mask], 51.0))
    assert len(coloured.estimates) == 4
    decided = [e.colour for e in coloured.estimates]
    assert all(d in ('colour', 'kept', 'flat', 'few_points', 'single', 'separable')
               for d in decided)
    values = _values(node)
    assert values['color_frames_used'] == '1' and values['color_frames_without'] == '1'
    assert values['messages_color'] == '1' and values['color_images_held'] == '1'
    assert int(values['color_replaced']) == decided.count('colour') >= 1
    assert int(values['color_kept']) == decided.count('kept')
    assert int(values.get('color_separable', 0)) == decided.count('separable')
    assert set(BOXES) <= _right_by_add(node, frame, coloured.estimates)
    assert len(_right_by_add(node, frame, coloured.estimates)) >= \
        len(_right_by_add(node, frame, plain.estimates))
    # the overlay is drawn on the colour image (BGR out), not on the depth colour map
    image = node.overlay_image(coloured, frame.depth, None, frame.K, frame.color())
    background = draw_overlay(frame.depth, frame.K, [], color=frame.color())
    np.testing.assert_array_equal(background, frame.color()[:, :, ::-1])
    assert image.shape == (480, 640, 3) and (image != background).any()
    assert (image == background).mean() > 0.5  # mostly the colour image


@needs_model
def test_bad_colour_images_are_refused_and_depth_still_answers(make_node, real_frame,
                                                               capfd):
    frame, depth, info, mask = real_frame
    labels = conv.image_to_labels(mask)
    labels[labels != 2] = 0  # the cracker box alone: a quicker frame
    one = conv.labels_to_image(labels, mask.header, mask.encoding)
    node = make_node(tracking=False)
    small = conv.rgb_to_image(np.ascontiguousarray(frame.color()[::2, ::2]), _msg(60.0))
    mono = conv.labels_to_image(np.zeros((480, 640), np.uint8), _msg(61.0), 'mono8')
    for _ in range(3):
        node.receive('color', mono)  # refused at once (its encoding), never kept
    node.receive('color', small)  # kept: its size is checked against the depth image
    answers = [node.process(*_restamped([depth, info, one], sec)) for sec in (60.0, 61.0)]
    assert [len(a.estimates) for a in answers] == [1, 1]
    assert {e.colour for a in answers for e in a.estimates} == {''}  # depth alone
    values = _values(node)
    assert values['bad_color_size_mismatch'] == '1' and values['bad_color_encoding'] == '3'
    assert values['color_images_refused'] == '4' and values['color_frames_used'] == '0'
    assert values['color_frames_without'] == '2'
    err = capfd.readouterr().err
    assert err.count('bad input (color_encoding)') == 1  # one line per kind (throttled)
    assert err.count('bad input (color_size_mismatch): colour image 320x240 and depth image '
                     '640x480 (width x height) must agree') == 1
    assert 'colour image ignored, posing on depth alone' in err


@needs_model
def test_a_live_colour_stream_is_waited_for_and_a_stopped_one_is_not(make_node, real_frame):
    frame, depth, info, mask = real_frame
    labels = conv.image_to_labels(mask)
    labels[labels != 2] = 0  # the cracker box alone: a quicker frame
    one = conv.labels_to_image(labels, mask.header, mask.encoding)
    node = make_node(tracking=False, color_wait=1.0)
    find, late = node.colors.find, []

    def find_then_deliver(stamp, timeout=0.0):
        if late and timeout == 0.0:  # the first look misses; the image comes 0.2 s later
            threading.Timer(0.2, node.receive, ('color', late.pop())).start()
        return find(stamp, timeout)
    node.colors.find = find_then_deliver

    def answer(sec, color_after=False):
        if color_after:
            late.append(conv.rgb_to_image(frame.color(), _msg(sec)))
        return node.process(*_restamped([depth, info, one], sec))
    answer(80.0)  # no colour publisher, no frame with colour yet: not waited for
    assert _values(node).get('color_waits', '0') == '0'
    node.receive('color', conv.rgb_to_image(frame.color(), _msg(81.0)))
    answer(81.0)  # found at once: the stream is live
    assert answer(82.0, color_after=True).estimates[0].colour != ''  # waited for: used
    values = _values(node)
    assert (values['color_waits'], values['color_wait_hits']) == ('1', '1'), values
    assert values['color_frames_used'] == '2'
    answer(83.0)  # the stream stops: one wait in vain ...
    answer(84.0)  # ... then none
    values = _values(node)
    assert (values['color_waits'], values['color_wait_hits']) == ('2', '1'), values
    assert values['color_frames_without'] == '3'
    with pytest.raises(parameters.ParameterError, match='color_wait'):
        PoseEstimatorParams(color_wait=-0.1)


@needs_model
def test_without_colour_the_answers_are_those_of_depth(make_node, real_frame):
    frame, depth, info, mask = real_frame
    off = make_node(tracking=False, use_color=False)
    assert 'color' not in off._inputs  # use_color false: no subscription
    off.receive('color', conv.rgb_to_image(frame.color(), _msg(70.0)))  # as if it came
    ignored = off.process(*_restamped([depth, info, mask], 70.0))
    values = _values(off)
    assert values['color_frames_used'] == values['color_frames_without'] == '0'
    on = make_node(tracking=False)
    plain = on.process(*_restamped([depth, info, mask], 70.0))
    assert len(plain.estimates) == len(ignored.estimates) == 4
    for a, b in zip(plain.estimates, ignored.estimates):
        assert (a.class_id, a.colour, b.colour) == (b.class_id, '', '')
        np.testing.assert_allclose(a.R, b.R, atol=1e-9)
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    # turned on at run time: subscribed again by the next look at the publishers
    assert off._on_set_parameters([Parameter('use_color', value=True)]).successful
    off.follow_publishers()
    assert 'color' in off._inputs
    assert on._on_set_parameters([Parameter('use_color', value=False)]).successful
    on.follow_publishers()
    assert 'color' not in on._inputs


# -- in process: a late mask while its depth frame is still the newest answer -------------------
@needs_model
def test_a_late_mask_is_published_before_the_newer_frame(make_node):
    frames = node_driver.sequence_frames()
    node = make_node(tracking_mask_wait=0.0)
    node._stop = False  # its worker has ended: the test takes the jobs itself
    published, frames_on_tf = [], []
    node.pub_poses.publish = lambda msg: published.append(
        (node_driver.stamp_ns(msg.header), len(msg.poses)))
    node.outputs.tf.publish = lambda msg: frames_on_tf.extend(
        (node_driver.stamp_ns(t.header), t.child_frame_id) for t in msg.transforms)

    def run():
        with node._cv:
            kind, frame = node._take_job()
        return kind, (node.process if kind == 'frame' else node.correct)(*frame)
    base = 90.0
    for k in range(2):  # four tracks: the cracker box is out of the masks
        node.process(*_restamped(list(node_driver.without_label(frames[k], LEFT_OUT)[:3]),
                                 base + k / 30))
    d2, i2, m2 = _restamped(list(frames[2][:3]), base + 2 / 30)
    assert len(node.process(d2, i2, None).estimates) == 4  # depth-only, from the tracks
    d3, i3, _ = _restamped(list(frames[3][:3]), base + 3 / 30)
    node._offer((d3, i3, None))  # the next depth frame waits in the mailbox
    node._offer_mask((d2, i2, m2))  # frame 2's full mask comes: late
    kind, result = run()
    assert kind == 'late' and not result.late and len(result.estimates) == 5
    kind, result = run()
    assert kind == 'frame' and len(result.estimates) == 5  # the new track is followed
    stamps = [s for s, _ in published]
    assert stamps == sorted(stamps) and stamps.count(stamps[2]) == 2
    assert [n for _, n in published] == [4, 4, 4, 5, 5]
    # /tf: each child frame once per stamp (tf2 warns of a repeated one); the box's is new
    assert len(frames_on_tf) == len(set(frames_on_tf)) == 4 + 4 + 5 + 5
    assert [s for s, _ in frames_on_tf].count(stamps[2]) == 5


# -- over DDS, a separate process -------------------------------------------------------------
@pytest.fixture(scope='module')
def dds_node(tmp_path_factory):
    """A pose_estimator process (bundled parameter file, CPU) and a driver with a colour topic."""
    with node_driver.pose_estimator_process(tmp_path_factory.mktemp('colour'),
                                            lambda: node_driver.Driver('colour_driver')) as run:
        driver = run['driver']
        run['color'] = driver.node.create_publisher(Image, 'color', 10)
        assert driver.wait_for_estimator(), run['log'].read_text()
        # input_qos auto replaces its best-effort subscriptions once it sees these reliable
        # publishers: an image sent before that can fall into the one about to go
        assert driver.wait(lambda: run['color'].get_subscription_count() > 0 and all(
            driver.diagnostics[-1][1].get(f'input_qos_{key}') == 'reliable'
            for key in ('depth', 'camera_info', 'mask', 'color')), 30.0), \
            run['log'].read_text()
        yield run


def _received(driver, key, count, timeout=20.0):
    """Wait until the estimator reports at least ``count`` for ``key``; return the report."""
    driver.wait(lambda: driver.diagnostics and int(driver.diagnostics[-1][1].get(key, 0))
                >= count, timeout)
    return driver.last_diagnostics()


@pytest.mark.ros
@needs_model
def test_colour_over_dds_is_used_refused_or_missed(dds_node):
    driver, pub = dds_node['driver'], dds_node['color']
    dataset = BopDataset(data_path('ycbv_real_video'))
    frames = [dataset.load_frame(SCENE, k) for k in (1, 2, 3)]
    msgs = [conv.frame_to_messages(f, Header(frame_id='cam')) for f in frames]
    base = driver.now_ns()
    stamps = [base + k * 10**8 for k in range(3)]
    # frame 1 with its colour image (sent first and received before the depth image)
    color = conv.rgb_to_image(frames[0].color(), Header(frame_id='cam'))
    color.header.stamp.sec, color.header.stamp.nanosec = divmod(stamps[0], 10**9)
    pub.publish(color)
    assert int(_received(driver, 'messages_color', 1).get('messages_color', 0)) == 1
    assert driver.send_until(msgs[0], stamp_ns=stamps[0], tries=1, timeout=60.0)
    values = _received(driver, 'frames_processed', 1)  # counted after the answer
    assert values['color_frames_used'] == '1', values
    weighed = ('color_replaced', 'color_kept', 'color_flat', 'color_few_points',
               'color_single', 'color_separable')
    assert sum(int(values.get(k, 0)) for k in weighed) >= 4, values  # its 4 objects
    # frame 2 with a mono8 'colour' image: refused, answered on depth
    mono = conv.labels_to_image(np.zeros((480, 640), np.uint8), Header(frame_id='cam'), 'mono8')
    mono.header.stamp.sec, mono.header.stamp.nanosec = divmod(stamps[1], 10**9)
    pub.publish(mono)
    assert _received(driver, 'bad_color_encoding', 1).get('bad_color_encoding') == '1'
    assert driver.send_until(msgs[1], stamp_ns=stamps[1], tries=1, timeout=60.0)
    # frame 3 without any colour image: answered at once from depth and its mask
    assert driver.send_until(msgs[2], stamp_ns=stamps[2], tries=1, timeout=60.0)
    values = _received(driver, 'frames_processed', 3)
    assert values['color_frames_without'] == '2' and values['color_frames_used'] == '1'
    with driver.lock:
        answered = [driver.answers[s][1] for s in stamps]
    assert answered == [4, 4, 4], answered
    log = dds_node['log'].read_text()
    assert log.count('bad input (color_encoding)') == 1, log
