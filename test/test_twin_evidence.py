# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A track's colour evidence about its twins (inference.twin_evidence) and the tracker's use."""

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle
from cloudaae_ros.inference import colour_check as cc
from cloudaae_ros.inference.symmetry import SymmetryTwins
from cloudaae_ros.inference.tracker import Tracker
from cloudaae_ros.inference.tracks import TrackerConfig
from cloudaae_ros.inference.twin_evidence import EvidenceConfig, twin_leads, TwinEvidence
from cloudaae_ros.resources import data_path
from test_colour_check import _box_model, _front_face, K, TRUE_T

HALF_TURNS = np.stack([np.eye(3)] + [axis_angle_to_matrix(np.pi * a) for a in np.eye(3)])


def _box_twins():
    """The four twins of a box: identity and the half turns about x, y, z."""
    return SymmetryTwins(HALF_TURNS, np.zeros((4, 3)))


def test_config_and_update_are_checked():
    with pytest.raises(ValueError, match='decay must be in'):
        EvidenceConfig(decay=1.0)
    with pytest.raises(ValueError, match='threshold > 0'):
        EvidenceConfig(threshold=0.0)
    with pytest.raises(TypeError, match='EvidenceConfig'):
        TwinEvidence({'decay': 0.5})
    with pytest.raises(ValueError, match=r'R_twins must be \(C, 3, 3\)'):
        TwinEvidence().update(HALF_TURNS, np.zeros(3))
    with pytest.raises(ValueError, match='colour_'):
        TrackerConfig(colour_decay=-0.1)
    assert TrackerConfig(colour_threshold=0.2).evidence == EvidenceConfig(0.7, 0.2)


def test_one_misleading_frame_is_outvoted_and_agreeing_small_leads_add_up():
    twins = HALF_TURNS[:2]  # a pose and its half turn
    ev = TwinEvidence(EvidenceConfig(decay=0.7, threshold=0.06))
    for _ in range(4):  # the pose leads its twin on four frames
        assert ev.update(twins, np.array([0.0, -0.05])) == 0
    assert ev.update(twins, np.array([0.0, 0.08])) == 0  # one frame says the twin: stay
    small = TwinEvidence(EvidenceConfig(decay=0.7, threshold=0.06))
    moves = [small.update(twins, np.array([0.0, 0.025])) for _ in range(4)]
    assert moves[:2] == [0, 0] and 1 in moves  # below any one frame's margin, but agreeing
    assert small.lead[0] == 0.0 and small.lead[1] < -0.05  # the way back starts behind
    assert small.update(twins, np.array([0.0, 0.0])) == 0  # no new lead: it stays


def test_a_move_reexpresses_the_sums_from_the_new_pose():
    ev = TwinEvidence(EvidenceConfig(decay=0.5, threshold=0.1))
    lead = np.array([0.0, 0.02, 0.3, -0.1])  # half turn about y wins
    assert ev.update(HALF_TURNS, lead) == 2
    # from the new pose (the y half turn) its twins are I, Rx Ry = Rz, Ry Ry = I... as rows:
    # row m of the new twins is old row k with R_k = Ry R_m: 0 -> 2, 1 -> 3, 2 -> 0, 3 -> 1
    np.testing.assert_allclose(ev.lead, lead[[2, 3, 0, 1]] - 0.3)
    assert ev.lead[0] == 0.0


def test_twin_leads_favour_the_print_and_ignore_a_flat_model(rng):
    image, points = _front_face()
    img = cc.ColourImage(image, K, image.shape[:2], sigma=0.0)
    twins = SymmetryTwins(HALF_TURNS[[0, 3]], np.zeros((2, 3)))  # half turn about z
    R_twin = HALF_TURNS[3]
    R_c, t_c, lead = twin_leads(img, points, _box_model(rng), twins, R_twin, TRUE_T)
    assert R_c.shape == (2, 3, 3) and t_c.shape == (2, 3)
    assert lead[0] == 0.0 and lead[1] > 0.2  # from the twin, the true pose leads
    assert geodesic_angle(R_c[1], np.eye(3)) < 1e-9
    _R, _t, flat = twin_leads(img, points, _box_model(rng, flat=True), twins, R_twin, TRUE_T)
    np.testing.assert_array_equal(flat, 0.0)  # twins that look the same: no evidence


@pytest.mark.slow
def test_tracker_moves_a_track_on_the_wrong_twin_back_by_colour(estimator):
    """A cracker box track forced onto its wrong half turn is turned back by colour at once.

    Both trackers' box tracks are put on the twin away from the truth, whichever twin the
    first search took (that depends on the weights): without colour the track stays there
    (depth cannot tell), with colour it returns on the first colour frame and stays.
    """
    bop = BopDataset(data_path('ycbv_real_video'))
    frames = [bop.load_frame(1, i) for i in (1, 2, 3, 4, 5)]
    config = TrackerConfig(research_period=0)  # no scheduled search: the cheap path alone
    coloured, plain = Tracker(estimator, config), Tracker(estimator, config)
    angles = []
    for n, frame in enumerate(frames):
        segments = frame_segments(frame)
        args = (frame.depth_raw, frame.K, segments, n / 30.0, frame.depth_scale)
        a = plain.update(*args)
        b = coloured.update(*args, color=None if n == 0 else frame.color())
        gt = next(g for g in frame.gts if g.obj_id == 2)
        if n == 0:  # without colour nothing changes; then force the boxes onto the wrong twin
            for x, y in zip(a.estimates, b.estimates):
                np.testing.assert_array_equal(x.R, y.R)
            for tracker in (plain, coloured):
                _force_wrong_twin(estimator, tracker, gt)
            continue
        est = next(e for e in b.estimates if e.class_id == 1)
        angles.append(np.degrees(geodesic_angle(est.R, gt.R)))
        unseen = next(e for e in a.estimates if e.class_id == 1)
        assert np.degrees(geodesic_angle(unseen.R, gt.R)) > 150  # depth alone keeps it there
    assert max(angles) < 15, angles  # colour turned the forced track back at once, and kept it


def _force_wrong_twin(estimator, tracker, gt):
    """Put ``tracker``'s cracker box track on its symmetry twin farthest from ``gt``."""
    box = next(tr for tr in tracker.tracks if tr.class_id == 1)
    R_k, t_k = cc.twin_poses(estimator.twins(1), box.R, box.t)
    flip = int(np.argmax([geodesic_angle(R, gt.R) for R in R_k]))
    box.R, box.t, box.velocity = R_k[flip], t_k[flip], None
    assert np.degrees(geodesic_angle(box.R, gt.R)) > 150
    return box


def test_a_move_that_depth_separates_is_undone_and_its_evidence_restored(estimator, monkeypatch):
    """When the depth choice verifies better than colour's twin, the track stays where it was."""
    from cloudaae_ros.inference import tracked_updates
    bop = BopDataset(data_path('ycbv_real_video'))
    frames = [bop.load_frame(1, i) for i in (1, 2)]
    tracker = Tracker(estimator, TrackerConfig(research_period=0))
    segments = frame_segments(frames[0])
    tracker.update(frames[0].depth_raw, frames[0].K, segments, 0.0, frames[0].depth_scale)
    box = _force_wrong_twin(estimator, tracker, next(g for g in frames[0].gts if g.obj_id == 2))
    separates = tracked_updates.depth_separates
    calls = []

    def depth_wins(est, observed, R_depth, t_depth, frame, moved, margin, icp=None):
        calls.append([e.segment_index for e in moved])
        everything = {e.segment_index: e for e in moved}
        won = separates(est, observed, R_depth, t_depth, frame, moved, -1.0, icp)  # margin -1
        assert set(won) == set(everything)  # a margin below -1 lets every depth choice win
        return won

    monkeypatch.setattr(tracked_updates, 'depth_separates', depth_wins)
    frame = frames[1]
    out = tracker.update(frame.depth_raw, frame.K, frame_segments(frame), 1 / 30.0,
                         frame.depth_scale, color=frame.color())
    assert any(calls), 'colour moved the forced box track'
    est = next(e for e in out.estimates if e.class_id == 1)
    gt = next(g for g in frame.gts if g.obj_id == 2)
    assert np.degrees(geodesic_angle(est.R, gt.R)) > 150  # depth won: the track stayed
    assert est.colour == 'kept' and box.evidence is None  # its evidence as before the frame
