# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Segments from 2D boxes (inference.box_segments) and the evaluation's box schedule.

Synthetic scenes rendered by ray casting (objects on a table seen from above, touching
neighbours in each other's boxes) check the cut against the exact visible masks; small
hand-made depth images check the support plane, the depth steps, the size bound and the
refusals; the box schedule and ``evaluate --boxes`` run on the bundled real frames.
"""

import json

import numpy as np
import pytest

from cloudaae_ros import cli
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.data.scene_rendering import load_meshes
from cloudaae_ros.evaluation.box_schedule import BoxSchedule, jitter_box, mask_to_box
from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
from cloudaae_ros.evaluation.mask_schedule import MaskSchedule
from cloudaae_ros.geometry.depth_regions import concave_pixels, depth_regions, support_plane
from cloudaae_ros.inference.box_segments import (box_class, BoxSegmentConfig, box_to_mask,
                                                 boxes_to_masks, boxes_to_segments,
                                                 centre_size_to_box, check_box)
from cloudaae_ros.resources import data_path
from table_scene import TableScene

K = np.array([[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]])
CRACKER, SUGAR, SOUP, MUSTARD = 1, 2, 3, 4  # class ids


@pytest.fixture(scope='module')
def scene():
    return TableScene(load_meshes())


def _diameter(meshes, c):
    v = meshes[c][0]
    return float(np.linalg.norm(v.max(0) - v.min(0)))


def _scores(mask, truth):
    inter = np.count_nonzero(mask & truth)
    return inter / max(np.count_nonzero(mask | truth), 1), inter / max(mask.sum(), 1)


def test_config_and_input_refusals():
    with pytest.raises(ValueError, match='depth_step must be a finite number >= 0'):
        BoxSegmentConfig(depth_step=-0.01)
    with pytest.raises(ValueError, match=r'support_min_fraction must be in \(0, 1\]'):
        BoxSegmentConfig(support_min_fraction=0.0)
    with pytest.raises(ValueError, match='min_pixels must be an int >= 0'):
        BoxSegmentConfig(min_pixels=2.5)
    with pytest.raises(ValueError, match='centre_sigma and diameter_margin must be > 0'):
        BoxSegmentConfig(centre_sigma=0.0)
    depth = np.full((40, 60), 1.0, np.float32)
    with pytest.raises(ValueError, match='x1 > x0 and y1 > y0'):
        box_to_mask(depth, K, (10, 10, 5, 20))
    with pytest.raises(ValueError, match='four finite numbers'):
        box_to_mask(depth, K, (0, 0, np.nan, 5))
    with pytest.raises(ValueError, match='four numbers'):
        check_box('box')
    with pytest.raises(ValueError, match='diameter must be None or a finite number > 0'):
        box_to_mask(depth, K, (0, 0, 10, 10), diameter=0.0)
    with pytest.raises(ValueError, match=r'K must have shape \(3, 3\)'):
        box_to_mask(depth, np.eye(2), (0, 0, 10, 10))
    with pytest.raises(ValueError, match='depth_scale'):
        box_to_mask(depth.astype(np.uint16), K, (0, 0, 10, 10))
    with pytest.raises(TypeError, match='must be a BoxSegmentConfig'):
        box_to_mask(depth, K, (0, 0, 10, 10), config={})
    with pytest.raises(ValueError, match='2 boxes but 1 diameters'):
        boxes_to_masks(depth, K, [(0, 0, 10, 10), (5, 5, 20, 20)], [0.1])
    with pytest.raises(ValueError, match='box size must be >= 0'):
        centre_size_to_box(10, 10, -1, 5)


def _fold(sign):
    """Depth of two planes meeting at column 80: a valley (1) or a ridge (-1).

    In a valley the fold is the farthest from the camera, on a ridge the nearest.
    """
    cols = np.arange(160, dtype=np.float64)
    z = 1.0 - sign * 0.002 * np.abs(cols - 80)  # 2 mm a pixel (0.5 m wide at 1 m): ~45 deg
    return np.repeat(z[None, :], 120, axis=0).astype(np.float32)


def test_valleys_are_creases_and_ridges_are_not():
    valid = np.ones((120, 160), bool)
    valley = concave_pixels(_fold(1), K, valid, 0.3, 3, 4)
    cols = np.flatnonzero(valley.any(0))
    assert valley[7:-7, 78:83].all() and cols.min() >= 70 and cols.max() <= 90
    assert not valley[:7].any()  # no judgement within smooth + span of the edge
    assert not concave_pixels(_fold(-1), K, valid, 0.3, 3, 4).any()  # an object's edge
    assert not concave_pixels(_fold(1), K, valid, 0.0, 3, 4).any()  # disabled
    labels = depth_regions(_fold(1)[7:-7], ~valley[7:-7], 0.01, 0.01)
    assert len(np.unique(labels)) == 3 and labels[0, 0] != labels[0, -1]  # cut in two


def test_support_plane_skips_the_objects_own_face():
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.2, 0.2, (400, 2)), np.full(400, 1.0)]
    face = np.c_[rng.uniform(-0.05, 0.05, (100, 2)), np.full(100, 1.0)]
    plane = support_plane(table, np.zeros((0, 3)), 0.01, 0.3)
    np.testing.assert_allclose(plane, [0, 0, 1, -1], atol=1e-9)  # normal away from the camera
    assert support_plane(table, face, 0.01, 0.3) is None  # the middle lies on it: a face
    assert support_plane(table[:2], face, 0.01, 0.3) is None


def test_centre_and_size_convert_to_corners():
    np.testing.assert_allclose(centre_size_to_box(50.0, 40.0, 20.0, 10.0), [40, 35, 60, 45])


def _bar_on_plane():
    """Depth: a plane at 1 m, a 40 x 100 px bar at 0.8 m, a block at 0.9 m beside it."""
    depth = np.full((120, 160), 1.0, np.float32)
    depth[40:80, 30:130] = 0.8
    depth[40:80, 130:150] = 0.9  # touches the bar, 10 cm behind it: a depth step
    return depth


def test_plane_and_depth_steps_are_cut_off():
    depth = _bar_on_plane()
    mask = box_to_mask(depth, K, (20, 30, 140, 90))  # the box holds plane, bar and block
    truth = np.zeros(depth.shape, bool)
    truth[40:80, 30:130] = True
    assert np.array_equal(mask, truth)


def test_the_diameter_bounds_a_neighbour_at_the_same_depth():
    depth = _bar_on_plane()  # the bar is 100 px = 16 cm long at 0.8 m
    box = (60, 35, 100, 85)  # 40 px wide about the bar's middle, the bar runs through it
    without = box_to_mask(depth, K, box)
    assert without[40:80, 60:100].all() and without.sum() == 40 * 40  # clipped to the box
    small = box_to_mask(depth, K, box, diameter=0.02)  # 2 cm: about 12 px at 0.8 m
    cols = np.flatnonzero(small.any(0))
    assert 0 < small.sum() < without.sum() and cols.min() >= 66 and cols.max() <= 93


def test_nothing_in_the_box_gives_an_empty_mask():
    depth = _bar_on_plane()
    depth[:, :60] = 0  # no reading left of column 60
    assert not box_to_mask(depth, K, (5, 40, 55, 80)).any()
    assert not box_to_mask(depth, K, (500, 500, 600, 600)).any()  # outside the image
    clipped = box_to_mask(_bar_on_plane(), K, (100, 30, 400, 90))  # clipped to the image
    assert clipped.any() and not clipped[:, :100].any()


def test_touching_objects_on_a_table(scene):
    meshes = scene.meshes
    objects = [(CRACKER, (0.0, 0.02)), (SUGAR, (0.11, 0.0)), (SOUP, (-0.1, -0.03)),
               (MUSTARD, (0.06, -0.1))]
    depth, truth, _poses = scene.render(objects)
    boxes = [mask_to_box(m) for m in truth]
    masks = boxes_to_masks(depth, scene.K, boxes, [_diameter(meshes, c) for c, _ in objects])
    claims = np.sum(masks, axis=0)
    assert claims.max() == 1  # disjoint
    for (c, _), mask, gt in zip(objects, masks, truth):
        iou, precision = _scores(mask, gt & (depth > 0))
        assert iou > 0.8 and precision > 0.95, (c, iou, precision)
    # the table around them is nobody's
    table = (depth > 0) & ~np.any(truth, axis=0)
    assert not (claims.astype(bool) & table).sum() > 0.01 * claims.sum()


def test_jittered_boxes_still_find_their_objects(scene):
    meshes = scene.meshes
    objects = [(SUGAR, (0.0, 0.0)), (SOUP, (0.09, 0.02)), (MUSTARD, (-0.09, 0.03))]
    depth, truth, _poses = scene.render(objects, seed=3)
    rng = np.random.default_rng(7)
    for trial in range(3):
        boxes = [jitter_box(mask_to_box(m), 0.2, rng) for m in truth]
        masks = boxes_to_masks(depth, scene.K, boxes, [_diameter(meshes, c) for c, _ in objects])
        for (c, _), mask, gt in zip(objects, masks, truth):
            iou, precision = _scores(mask, gt & (depth > 0))
            assert iou > 0.7 and precision > 0.9, (trial, c, iou, precision)


def test_one_box_alone_is_its_own_object(scene):
    depth, truth, _poses = scene.render([(SUGAR, (0.0, 0.0)), (SOUP, (0.09, 0.02))],
                                        seed=1)
    mask = box_to_mask(depth, scene.K, mask_to_box(truth[0]) + [-6, -6, 6, 6],
                       diameter=_diameter(scene.meshes, SUGAR))
    iou, precision = _scores(mask, truth[0] & (depth > 0))
    assert iou > 0.8 and precision > 0.95


def test_mask_to_box_and_jitter():
    mask = np.zeros((50, 80), bool)
    mask[10:20, 30:70] = True
    np.testing.assert_array_equal(mask_to_box(mask), [30, 10, 70, 20])
    rng = np.random.default_rng(0)
    boxes = np.array([jitter_box([30, 10, 70, 20], 0.1, rng) for _ in range(500)])
    moves = boxes - [30, 10, 70, 20]
    assert np.abs(moves[:, [0, 2]]).max() <= 2.0 and np.abs(moves[:, [1, 3]]).max() <= 0.5
    assert np.abs(moves[:, [0, 2]]).max() > 1.8  # up to half of 10 % of 40 px
    sizes = boxes[:, 2] - boxes[:, 0]
    assert sizes.min() < 37 and sizes.max() > 43  # grown and shrunk
    assert np.array_equal(jitter_box([30, 10, 70, 20], 0.0, rng), [30, 10, 70, 20])
    with pytest.raises(ValueError, match='mask is empty'):
        mask_to_box(np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match=r'jitter must be in \[0, 1\)'):
        jitter_box([0, 0, 5, 5], 1.0, rng)
    with pytest.raises(TypeError, match='rng must be a numpy.random.Generator'):
        jitter_box([0, 0, 5, 5], 0.1, 3)
    with pytest.raises(ValueError, match=r'BoxSchedule.jitter must be in \[0, 1\)'):
        BoxSchedule(jitter=-0.1)
    with pytest.raises(TypeError, match='MaskSchedule.boxes must be a BoxSchedule'):
        MaskSchedule(boxes='yes')


@pytest.fixture(scope='module')
def real_frames():
    return list(BopDataset(data_path('real_video'), 'test').frames())


def test_box_schedule_replaces_the_masks(real_frames):
    frame = real_frames[0]
    masks = [(g.obj_id - 1, g.mask_visib) for g in frame.gts]
    diameters = [0.2] * len(masks)
    schedule = MaskSchedule(boxes=BoxSchedule(0.1))
    assert not schedule.trivial
    with pytest.raises(ValueError, match='needs the depth, K and diameters'):
        schedule.segments(masks, 0, np.random.default_rng(0))
    segments, rows = schedule.segments(masks, 0, np.random.default_rng(0), frame.depth,
                                       frame.K, diameters)
    assert rows == list(range(len(masks)))
    for (c, mask), (c_gt, gt) in zip(segments, masks):
        assert c == c_gt and not np.array_equal(mask, gt)
        assert _scores(mask, gt & (frame.depth > 0))[0] > 0.6
    again = schedule.segments(masks, 0, np.random.default_rng(0), frame.depth, frame.K,
                              diameters)
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(segments, again[0]))  # seeded
    assert MaskSchedule(every=2, boxes=BoxSchedule()).segments(masks, 1, None) == (None, [])


def test_boxes_pose_the_real_frames(estimator):
    dataset = BopDataset(data_path('real_video'), 'test')
    result = evaluate_dataset(dataset, estimator, max_frames=2,
                              masks=MaskSchedule(boxes=BoxSchedule(0.1)))
    assert len(result.records) == 8 and all(r.estimated for r in result.records)
    assert max(r.adds for r in result.records) < 0.02  # 2 cm


def test_cli_boxes(tmp_path, capsys):
    out = tmp_path / 'boxes.csv'
    argv = ['evaluate', '--dataset', str(data_path('real_video')), '--device', 'cpu',
            '--max-frames', '1', '--boxes', '--box-jitter', '0.1', '--seed', '3', '--quiet',
            '--output', str(out)]
    assert cli.main(argv) == 0
    summary = json.loads(out.with_suffix('.json').read_text())
    assert (summary['boxes'], summary['box_jitter'], summary['seed']) == (True, 0.1, 3)
    assert (summary['erode_px'], summary['min_component']) == (-1, -1.0)
    assert summary['segments_used'] == {'erode_px': 0, 'min_component': 0.0}  # boxes, search
    assert summary['all']['instances'] == 4
    for extra, message in ((['--box-jitter', '1.5'], r'--box-jitter must be in \[0, 1\)'),
                           (['--box-jitter', '0.1'], '--box-jitter needs --boxes'),
                           (['--erode-px', '-2'], r'--erode-px must be >= 0, or -1'),
                           (['--min-component', '-0.5'],
                            r'--min-component must be in \[0, 1\], or -1')):
        base = [a for a in argv if a not in ('--boxes', '--box-jitter', '0.1')]
        assert cli.main(base + extra) == 2
        assert message.replace('\\', '') in capsys.readouterr().err


def test_detector_classes_resolve_as_labels():
    names = ['can', 'box', 'mug']
    assert [box_class(k, names) for k in ('box', ' mug', '1', '3', '4', '0', 'cup', '')] == \
        [1, 2, 0, 2, None, None, None, None]
    assert box_class('7', names, {7: 2}) == 2 and box_class('1', names, {7: 2}) is None


def test_boxes_to_segments_on_a_real_frame(real_frames):
    frame = real_frames[0]
    names = [f'class_{k}' for k in range(21)]
    detections = [(str(g.obj_id), mask_to_box(g.mask_visib)) for g in frame.gts]
    detections += [('no_such_class', (0, 0, 50, 50)), ('1', (0, 0, 3, 3))]  # unknown, tiny
    segments, skipped = boxes_to_segments(frame.depth, frame.K, detections, names,
                                          diameter=lambda c: 0.3)
    assert [c for c, _ in segments] == [g.obj_id - 1 for g in frame.gts]
    assert skipped == {'unknown_label': 1, 'empty_box': 1}
    for (_, mask), g in zip(segments, frame.gts):
        assert _scores(mask, g.mask_visib & (frame.depth > 0))[0] > 0.6
    few, skipped = boxes_to_segments(frame.depth, frame.K, detections[:3], names,
                                     max_segments=2)
    assert len(few) == 2 and skipped == {'too_many_segments': 1}
