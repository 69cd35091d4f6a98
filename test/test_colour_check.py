# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Colour re-ranking of the poses depth cannot separate (inference.colour_check)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.data.model_colours import load_object_colours
from cloudaae_ros.data.object_models import default_class_table
from cloudaae_ros.evaluation.metrics import add
from cloudaae_ros.geometry.backprojection import backproject
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from cloudaae_ros.inference import class_colours, colour_check as cc
from cloudaae_ros.inference.symmetry import SymmetryTwins
from cloudaae_ros.resources import data_path
from reference_ops import colour_scores_naive

K = np.array([[600.0, 0.0, 160.0], [0.0, 600.0, 120.0], [0.0, 0.0, 1.0]])
HALF = 0.05  # metres, half edge of the synthetic box
TRUE_T = np.array([0.0, 0.0, 0.6 + HALF])  # its front face (z = -HALF) 0.6 m away


def _print(points):
    """(N, 3) RGB of a print that no turn about z maps onto itself (object frame)."""
    x, y = points[:, 0], points[:, 1]
    return np.clip(np.stack([0.5 + 0.4 * np.sin(60 * x + 1.0), 0.45 + 0.4 * np.cos(45 * y),
                             0.3 + 0.4 * (x + 2 * y > 0.01)], 1), 0, 1)


def _box_model(rng, flat=False):
    """A 10 cm box's coloured surface: 6000 points and their print (or one colour)."""
    pts = rng.uniform(-HALF, HALF, (6000, 3))
    axis = rng.integers(0, 3, 6000)
    pts[np.arange(6000), axis] = np.sign(rng.uniform(-1, 1, 6000)) * HALF
    colours = np.full((6000, 3), 0.6) + rng.normal(0, 0.004, (6000, 3)) if flat \
        else _print(pts)
    return cc.ColourModel(pts, colours, neighbours=4, voxel=0.002)


def _front_face(gain=(1.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0), noise=0.0, rng=None):
    """The box's front face seen at the true pose: an image and its measured points."""
    image = np.zeros((240, 320, 3), np.uint8)
    v, u = np.mgrid[0:240, 0:320]
    z = 0.6
    x, y = (u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1]
    face = (np.abs(x) < HALF * 0.95) & (np.abs(y) < HALF * 0.95)
    points = np.stack([x[face], y[face], np.full(face.sum(), z)], 1)  # camera frame
    local = points - TRUE_T
    colour = _print(local) * np.asarray(gain) + np.asarray(offset)
    if noise:
        colour = colour + rng.normal(0, noise, colour.shape)
    image[face] = np.clip(np.round(colour * 255), 0, 255).astype(np.uint8)
    return image, points


def _twin():
    """The half turn about the box's z axis: the same surface as the true pose."""
    return axis_angle_to_matrix(np.array([0.0, 0.0, np.pi])), TRUE_T.copy()


def test_config_and_image_are_checked():
    with pytest.raises(ValueError, match='min_difference and depth_margin must be >= 0'):
        cc.ColourConfig(margin=-0.1)
    with pytest.raises(ValueError, match='turn_step in'):
        cc.ColourConfig(turn_step=0.0)
    with pytest.raises(ValueError, match='points must be an int >= 0'):
        cc.ColourConfig(points=1.5)
    with pytest.raises(TypeError, match='must be uint8 RGB'):
        cc.ColourImage(np.zeros((4, 4, 3), np.float32), K)
    with pytest.raises(ValueError, match=r'must be \(H, W, 3\) RGB'):
        cc.ColourImage(np.zeros((4, 4), np.uint8), K)
    with pytest.raises(ValueError, match='must be registered'):
        cc.ColourImage(np.zeros((4, 4, 3), np.uint8), K, (5, 4))
    with pytest.raises(ValueError, match='points and colours must both be'):
        cc.ColourModel(np.zeros((3, 3)), np.zeros((2, 3)))
    assert class_colours.colour_image(None, K, (4, 4)) is None


def test_image_colours_at_projected_points():
    image = np.zeros((240, 320, 3), np.uint8)
    image[100, 200] = (10, 20, 30)
    img = cc.ColourImage(image, K, (240, 320), sigma=0)
    point = np.array([[(200 - K[0, 2]) * 0.5 / K[0, 0], (100 - K[1, 2]) * 0.5 / K[1, 1], 0.5]])
    np.testing.assert_allclose(img.colours_at(point), [[10 / 255, 20 / 255, 30 / 255]],
                               atol=1e-6)


def test_the_print_beats_the_twin_whatever_the_gain_and_white_balance(rng):
    model = _box_model(rng)
    image, points = _front_face(gain=(0.55, 0.8, 1.2), offset=(0.1, -0.05, 0.02), noise=0.02,
                                rng=rng)
    twins = SymmetryTwins(np.stack([np.eye(3), _twin()[0]]), np.zeros((2, 3)))
    R_twin, t_twin = _twin()
    img = cc.ColourImage(image, K, image.shape[:2], sigma=1.0)
    R, t, choice = cc.rerank_pose(img, points, model, twins, R_twin, t_twin)
    assert choice.reason == 'colour' and choice.index == 1
    assert geodesic_angle(R, np.eye(3)) < 1e-6 and np.allclose(t, TRUE_T)
    assert choice.scores[1] > 0.8 > 0.3 > choice.scores[0]
    R, t, choice = cc.rerank_pose(img, points, model, twins, np.eye(3), TRUE_T)
    assert choice.reason == 'kept' and choice.index == 0 and np.allclose(R, np.eye(3))


def test_flat_model_weak_evidence_and_few_points_keep_the_depth_choice(rng):
    image, points = _front_face(noise=0.02, rng=rng)
    img = cc.ColourImage(image, K, image.shape[:2], sigma=1.0)
    twins = SymmetryTwins(np.stack([np.eye(3), _twin()[0]]), np.zeros((2, 3)))
    flat = _box_model(rng, flat=True)
    loose = cc.ColourConfig(margin=0.0)  # so the flat test decides
    _R, _t, choice = cc.rerank_pose(img, points, flat, twins, *_twin(), config=loose)
    assert choice.index == 0 and choice.reason in ('flat', 'kept')
    assert choice.reason == 'kept' or choice.difference < loose.min_difference
    strict = cc.ColourConfig(margin=2.0)  # no score gains 2
    assert cc.rerank_pose(img, points, _box_model(rng), twins, *_twin(),
                          config=strict)[2].reason == 'kept'
    far = cc.ColourConfig(min_points=10 ** 6)
    assert cc.rerank_pose(img, points, _box_model(rng), twins, *_twin(),
                          config=far)[2].reason == 'few_points'
    single = SymmetryTwins(np.eye(3)[None], np.zeros((1, 3)))
    assert cc.rerank_pose(img, points, _box_model(rng), single, *_twin())[2].reason == 'single'


def test_scores_match_the_reference(rng):
    model = _box_model(rng)
    image, points = _front_face(noise=0.03, rng=rng)
    img = cc.ColourImage(image, K, image.shape[:2])
    pts, colours = cc.segment_colours(img, points, 300)
    R = np.stack([np.eye(3), _twin()[0]] + [axis_angle_to_matrix(rng.normal(0, 0.05, 3))
                                            for _ in range(4)])
    t = TRUE_T + rng.normal(0, 0.002, (6, 3))
    scores, counts, predicted, valid = cc.colour_scores(pts, colours, model, R, t, 0.006)
    ref_scores, ref_counts = colour_scores_naive(pts, colours, model, R, t, 0.006)
    np.testing.assert_array_equal(counts, ref_counts)
    np.testing.assert_allclose(scores, ref_scores, atol=2e-4)
    assert predicted.shape == (6, 300, 3) and valid.sum() == counts.sum()
    assert counts.min() > 50  # every candidate scored on many points


def test_twins_of_a_can_sample_its_axis_and_flip(ycbv_points):
    info = default_class_table().classes[0]  # master chef can: continuous z, a flip
    twins = SymmetryTwins.of_class(info)
    R, t = axis_angle_to_matrix(np.array([0.3, -0.2, 0.1])), np.array([0.02, 0.01, 0.7])
    R_k, t_k = cc.twin_poses(twins, R, t, turn_step=10.0)
    assert R_k.shape == (72, 3, 3) and t_k.shape == (72, 3)
    np.testing.assert_allclose(R_k[0], R, atol=1e-12)
    np.testing.assert_allclose(t_k[0], t, atol=1e-12)
    tree = cKDTree(ycbv_points[0] @ R.T + t)
    for k in range(0, 72, 7):  # every twin shows the same surface
        dist = tree.query(ycbv_points[0] @ R_k[k].T + t_k[k])[0]
        assert np.median(dist) < 0.004
    angles = [np.degrees(geodesic_angle(R_k[k], R)) for k in range(36)]
    assert max(angles) == pytest.approx(180.0, abs=0.01) and angles[1] == pytest.approx(10.0)
    Rc, tc, origin = cc.candidate_poses(twins, R, t, [(R_k[5], t_k[5])], 10.0)
    assert len(Rc) == 144 and list(np.bincount(origin)) == [72, 72]


def test_bundled_colours_are_the_models(ycbv_points):
    colours = load_object_colours(data_path('ycbv', 'object_colours.npz'))
    table = default_class_table()
    assert list(colours) == table.names
    for c, name in enumerate(table.names):
        pts, rgb = colours[name]
        assert pts.shape == (16384, 3) and rgb.shape == (16384, 3)
        assert 0.0 <= rgb.min() and rgb.max() <= 1.0
        dist = cKDTree(ycbv_points[c]).query(pts[::16])[0]
        assert np.median(dist) < 0.004, name  # the texture's frame is the model's
    assert colours['cracker_box'][1].std(0).mean() > 0.15  # printed
    assert colours['foam_brick'][1].std(0).mean() < 0.06  # plain


def _real_frame(scene, im_id):
    return BopDataset(data_path('ycbv_real_video')).load_frame(scene, im_id)


@pytest.mark.slow
def test_real_frames_colour_turns_box_and_can_back_from_their_twins():
    """Started from a wrong twin of the truth, colour finds the truth on real frames."""
    table = default_class_table()
    colours = load_object_colours(data_path('ycbv', 'object_colours.npz'))
    for im_id in (1, 10, 20):
        frame = _real_frame(1, im_id)
        img = cc.ColourImage(frame.color(), frame.K, frame.depth.shape)
        for gt in frame.gts:
            if gt.obj_id not in (1, 2, 3):  # master chef can, cracker box, sugar box
                continue
            info = table.classes[gt.obj_id - 1]
            model = cc.ColourModel(*colours[info.name])
            twins = SymmetryTwins.of_class(info)
            R_k, t_k = cc.twin_poses(twins, gt.R, gt.t)
            wrong = len(R_k) // 2 + 1  # a half turn (box) or a flipped can turned 10 degrees
            observed = backproject(frame.depth_raw, frame.K, gt.mask_visib, frame.depth_scale)
            R, _t, choice = cc.rerank_pose(img, observed, model, twins, R_k[wrong], t_k[wrong])
            assert choice.reason == 'colour', (im_id, info.name)
            assert np.degrees(geodesic_angle(R, gt.R)) < 15.0, (im_id, info.name)


@pytest.mark.slow
def test_estimator_with_colour_poses_the_printed_objects(estimator):
    frame = _real_frame(1, 1)
    segments = frame_segments(frame)
    plain = estimator.estimate_frame(frame.depth_raw, frame.K, segments, frame.depth_scale)
    none = estimator.estimate_frame(frame.depth_raw, frame.K, segments, frame.depth_scale,
                                    color=None)
    for a, b in zip(plain.estimates, none.estimates):  # without colour: nothing changes
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
    coloured = estimator.estimate_frame(frame.depth_raw, frame.K, segments, frame.depth_scale,
                                        color=frame.color())
    bop = BopDataset(data_path('ycbv_real_video'))
    for est in coloured.estimates:
        gt = frame.gts[est.segment_index]
        if gt.obj_id in (1, 2, 3):
            error = add(est.R, est.t, gt.R, gt.t, bop.model_points(gt.obj_id))
            assert error < 0.1 * bop.models_info[gt.obj_id]['diameter_m'], est.name
    with pytest.raises(ValueError, match='must be registered'):
        estimator.estimate_frame(frame.depth_raw, frame.K, segments, frame.depth_scale,
                                 color=frame.color()[:100])


def test_class_colour_models_of_the_estimator(estimator, caplog):
    model = class_colours.class_colour_model(estimator, 1)  # cracker box, from object_colours.npz
    assert isinstance(model, cc.ColourModel) and len(model.points) == 16384
    assert class_colours.class_colour_model(estimator, 1) is model  # cached


def _estimate(index, score, R):
    from cloudaae_ros.inference.results import PoseEstimate
    return PoseEstimate(0, 'box', R, np.zeros(3), score, 1.0, 0.0, R, np.zeros(3), index)


class _Refiner:
    """An estimator whose depth choices verify with given scores (segment i's ``observed``
    is i), and that records which it refines."""

    def __init__(self, scores):
        self.scores, self.rows, self.scored = scores, None, []
        self.search = self

    def score(self, class_id, observed, R, t):
        self.scored.append(observed)
        return self.scores[observed]

    def score_poses(self, segments, R, t, frame, explained):
        return np.asarray(explained, np.float64)

    def finish_poses(self, observed, R0, t0, frame, rows, icp=None):
        self.rows = list(rows)
        return [_estimate(i, self.scores[i] + 0.01, R0[i]) for i in rows], {}


def test_a_colour_choice_that_depth_separates_is_undone():
    twin = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))
    depth_choice = (np.stack([np.eye(3)] * 3), np.zeros((3, 3)))
    choices = {0: cc.ColourChoice(1, 'colour', np.zeros(2), np.zeros(2, int)),
               1: cc.ColourChoice(1, 'colour', np.zeros(2), np.zeros(2, int)),
               2: cc.ColourChoice(0, 'kept', np.zeros(2), np.zeros(2, int))}
    coloured = [_estimate(0, 0.80, twin), _estimate(1, 0.62, twin), _estimate(2, 0.9, np.eye(3))]
    refiner = _Refiner({0: 0.85, 1: 0.80})  # the depth choices of 0 and 1, as searched
    out = class_colours.keep_depth_choice(refiner, [(0, 0), (0, 1), (0, 2)], depth_choice,
                                          None, choices, coloured)
    assert refiner.scored == [0, 1]  # only the rows colour replaced are scored again
    assert refiner.rows == [1]  # and only the one depth wins is refined
    assert out[0] is coloured[0] and choices[0].reason == 'colour'  # within 0.1: a twin
    assert out[1].score == 0.81 and np.array_equal(out[1].R, np.eye(3))  # 0.18 worse: undone
    assert choices[1].reason == 'separable' and out[2] is coloured[2]
    assert class_colours.keep_depth_choice(refiner, [], None, None, choices, coloured) \
        is coloured  # without colour nothing is undone
    refiner.rows = None
    assert class_colours.depth_separates(refiner, [(0, 0)], *depth_choice, None,
                                         [_estimate(0, 0.80, twin)], 0.1) == {}
    assert refiner.rows is None  # nothing won: no ICP at all


def test_colour_points_are_checked_against_the_sparse_model_points(estimator):
    pitcher = estimator.class_table.names.index('pitcher_base')
    colours = load_object_colours(data_path('ycbv', 'object_colours.npz'))['pitcher_base']
    sparse = estimator.model_points(pitcher)  # 2048 points of a 24 cm model
    assert class_colours._model_points_agree(colours[0], sparse)  # dense colour, sparse model
    assert not class_colours._model_points_agree(colours[0] + [0.006, 0.0, 0.0], sparse)
    assert class_colours.class_colour_model(estimator, pitcher) is not None
