# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Rotation sets, batched coarse ICP, verification and the ``hypotheses`` refinement."""

from dataclasses import replace
import subprocess
import sys

import numpy as np
import pytest
import torch

from cloudaae_ros.data.bop_dataset import frame_segments, obj_id_to_class_id
from cloudaae_ros.data.object_models import model_diameter
from cloudaae_ros.evaluation.metrics import add, adds
from cloudaae_ros.geometry.batched_icp import (
    coarse_icp, GridStack, kabsch_batched, nearest_model_points, NearestPointGrid)
from cloudaae_ros.geometry.icp import kabsch
from cloudaae_ros.geometry.rotation_sets import (
    align_principal_axes, covering_radius, half_turns, principal_axes,
    super_fibonacci_rotations)
from cloudaae_ros.geometry.rotations import (
    axis_angle_to_matrix, geodesic_angle, random_rotations)
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.inference.hypotheses import HypothesisConfig
from reference_ops import coarse_icp_naive


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_fixed_set_covers_so3(dtype):
    probes = random_rotations(6000, np.random.default_rng(3)).astype(dtype)
    fixed = super_fibonacci_rotations(64)
    np.testing.assert_allclose(fixed @ fixed.transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), fixed.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(fixed), 1.0, atol=1e-12)
    gap = covering_radius(fixed.astype(dtype), probes)
    # 64 balls of radius r cover SO(3) only if 64 (r - sin r) / pi >= 1, i.e. r >= 38 deg.
    assert np.radians(38) < gap < np.radians(62)
    assert gap < covering_radius(random_rotations(64, np.random.default_rng(4)), probes)
    assert covering_radius(super_fibonacci_rotations(128), probes) < np.radians(48)
    np.testing.assert_array_equal(super_fibonacci_rotations(64), fixed)


def test_rotation_set_errors():
    with pytest.raises(ValueError, match='count must be an int >= 1'):
        super_fibonacci_rotations(0)
    with pytest.raises(ValueError, match=r'rotations must have shape \(K, 3, 3\)'):
        covering_radius(np.eye(3), np.eye(3)[None])
    with pytest.raises(ValueError, match='N >= 3'):
        principal_axes(np.zeros((2, 3)))
    with pytest.raises(ValueError, match='axes must have shape'):
        half_turns(np.eye(2))


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_principal_axes_alignment_contains_the_true_rotation(dtype, rng):
    pts = (rng.normal(size=(500, 3)) * [0.05, 0.03, 0.01]).astype(dtype)
    R = axis_angle_to_matrix(np.array([0.3, -1.2, 0.7]))
    _c, model_axes = principal_axes(pts)
    _c, seg_axes = principal_axes(pts @ R.T)
    cands = align_principal_axes(model_axes, seg_axes)
    np.testing.assert_allclose(np.linalg.det(cands), 1.0, atol=1e-9)
    assert geodesic_angle(cands, np.broadcast_to(R, cands.shape)).min() < 1e-4


def test_symmetry_equivalents_are_equivalent(estimator, ycbv_points):
    """The half turns of the network's pose: equal under ADD-S for the symmetric boxes."""
    R_net = axis_angle_to_matrix(np.array([0.2, 0.5, -0.4]))
    t_net = np.array([0.05, -0.02, 0.8])
    for name, equivalent in (('wood_block', [1, 2, 3]), ('foam_brick', [1, 2, 3]),
                             ('bowl', [3]), ('large_clamp', [1])):
        c = estimator.class_table.id_of(name)
        pts, diameter = ycbv_points[c], model_diameter(ycbv_points[c])
        segment = pts[:300] @ R_net.T + t_net
        R, t = estimator.search.hypotheses(c, segment, R_net, t_net)
        assert R.shape == (2 * 64 + 15, 3, 3)
        np.testing.assert_allclose(R[0], R_net)
        for h in equivalent:
            assert adds(R[h], t[h], R_net, t_net, pts) < 0.045 * diameter, (name, h)
            assert add(R[h], t[h], R_net, t_net, pts) > 0.2 * diameter, (name, h)


def test_kabsch_batched_equals_kabsch(rng):
    src = rng.normal(size=(5, 40, 3))
    R_true = random_rotations(5, rng)
    dst = np.einsum('bij,bpj->bpi', R_true, src) + rng.normal(size=(5, 1, 3))
    w = (rng.random((5, 40)) < 0.7).astype(np.float64)
    R, t = kabsch_batched(torch.from_numpy(src), torch.from_numpy(dst), torch.from_numpy(w))
    for b in range(5):
        Rb, tb = kabsch(src[b][w[b] > 0], dst[b][w[b] > 0])
        np.testing.assert_allclose(R[b].numpy(), Rb, atol=1e-9)
        np.testing.assert_allclose(t[b].numpy(), tb, atol=1e-9)
    R0, t0 = kabsch_batched(torch.from_numpy(src), torch.from_numpy(dst),
                            torch.zeros(5, 40, dtype=torch.float64))
    np.testing.assert_array_equal(R0.numpy(), np.broadcast_to(np.eye(3), (5, 3, 3)))


def _hypothesis_batch(ycbv_points, rng, classes=(1, 13)):
    """Two partial segments at known poses, 6 starting poses each (float64 tensors)."""
    observed, models, R0, t0 = [], [], [], []
    for c in classes:
        R, t = random_rotations(1, rng)[0], np.array([0.0, 0.0, 0.8])
        pts = ycbv_points[c]
        front = pts @ R.T + t
        observed.append(front[front[:, 2] < np.median(front[:, 2])][:150])
        models.append(pts)
        R0.append(np.einsum('hij,jk->hik', axis_angle_to_matrix(
            rng.normal(0, 0.3, (6, 3))), R))
        t0.append(t + rng.normal(0, 0.01, (6, 3)))
    return observed, models, np.stack(R0), np.stack(t0)


def test_batched_coarse_icp_equals_the_loop(ycbv_points, rng):
    observed, models, R0, t0 = _hypothesis_batch(ycbv_points, rng)
    radii = [0.03 * 0.75 ** k for k in range(5)]
    R_ref, t_ref, d_ref = coarse_icp_naive(observed, models, R0, t0, radii)
    obs = torch.from_numpy(np.stack(observed))
    R, t, dist = coarse_icp(obs, torch.ones(obs.shape[:2], dtype=torch.bool),
                            torch.from_numpy(np.stack(models)), torch.from_numpy(R0),
                            torch.from_numpy(t0), radii)
    np.testing.assert_allclose(R.numpy(), R_ref, atol=1e-8)
    np.testing.assert_allclose(t.numpy(), t_ref, atol=1e-8)
    np.testing.assert_allclose(dist.numpy(), np.stack(d_ref), atol=1e-8)


def test_padding_does_not_change_the_coarse_icp(ycbv_points, rng):
    observed, models, R0, t0 = _hypothesis_batch(ycbv_points, rng)
    radii = [0.03 * 0.75 ** k for k in range(4)]
    obs = torch.from_numpy(np.stack(observed))
    args = (torch.from_numpy(np.stack(models)), torch.from_numpy(R0), torch.from_numpy(t0))
    R, t, dist = coarse_icp(obs, torch.ones(obs.shape[:2], dtype=torch.bool), *args, radii)
    padded = torch.cat([obs, torch.full((2, 20, 3), 0.8, dtype=obs.dtype)], 1)
    valid = torch.arange(170)[None].expand(2, -1) < 150
    Rp, tp, dp = coarse_icp(padded, valid, *args, radii)
    np.testing.assert_allclose(Rp.numpy(), R.numpy(), atol=1e-10)
    np.testing.assert_allclose(tp.numpy(), t.numpy(), atol=1e-10)
    assert torch.all(torch.isinf(dp[..., 150:])) and torch.allclose(dp[..., :150], dist)


def test_grid_nearest_points_are_near_exact(ycbv_points, rng):
    models = np.stack([ycbv_points[1], ycbv_points[13]]).astype(np.float32)
    grids = GridStack.of([NearestPointGrid(m, 0.004, 0.03) for m in models])
    local = torch.from_numpy(models[:, None, :300] + rng.normal(
        0, 0.01, (2, 4, 300, 3)).astype(np.float32))
    _m, d_grid = nearest_model_points(local, torch.from_numpy(models), grids)
    _m, d_exact = nearest_model_points(local, torch.from_numpy(models), None)
    assert torch.all(d_grid >= d_exact - 1e-6)
    assert torch.all(d_grid <= d_exact + 0.004 * 3 ** 0.5 + 1e-6)
    with pytest.raises(ValueError, match='voxel must be > 0'):
        NearestPointGrid(models[0], 0.0)


def _frame_tensors(estimator, frame, indices):
    masks = [frame.gts[i].mask_visib for i in indices]
    return estimator._frame_tensors(frame.depth_raw, frame.K, masks, frame.depth_scale)


def test_true_pose_scores_above_flipped_and_shifted(estimator, frame):
    """Verification on a rendered frame: the ground truth beats every wrong pose."""
    cfg = replace(estimator.config.segment, n=estimator.num_points)
    from cloudaae_ros.geometry.backprojection import prepare_segment
    flips = 0
    for i, gt in enumerate(frame.gts):
        c = obj_id_to_class_id(gt.obj_id)
        seg = prepare_segment(frame.depth_raw, frame.K, gt.mask_visib, cfg,
                              np.random.default_rng(0), depth_scale=frame.depth_scale)
        cm = estimator.search.class_model(c)
        poses = [(gt.R, gt.t)]
        poses += [(gt.R, gt.t + d) for d in ([0.02, 0, 0], [0, 0, -0.02], [0, 0, 0.02])]
        poses += [(axis_angle_to_matrix(np.array([0.0, 0.0, 0.5])) @ gt.R, gt.t)]
        for S in cm.turns:  # flips that change the shape (not the cans' and boxes' ones)
            flip = (gt.R @ S, gt.t + gt.R @ (cm.centroid - S @ cm.centroid))
            if adds(*flip, gt.R, gt.t, cm.points) > 0.04 * cm.diameter:
                poses.append(flip)
                flips += 1
        R, t = np.stack([p[0] for p in poses]), np.stack([p[1] for p in poses])
        explained = [estimator.score(c, seg.cleaned, R[k], t[k]) for k in range(len(R))]
        scores = estimator.search.score_poses([(c, seg.cleaned)] * len(R), R, t, _frame_tensors(
            estimator, frame, [i] * len(R)), explained)
        assert np.all((0 <= scores) & (scores <= 1))
        assert scores[0] > 0.5 and scores[0] > scores[1:].max(), (gt.obj_id, scores)
    assert flips >= 3


def _wrong_predict(estimator, frame, angle):
    """A predict that returns the ground truth turned by ``angle`` about x, t off by 1 cm."""
    by_class = {obj_id_to_class_id(g.obj_id): g for g in frame.gts}
    turn = axis_angle_to_matrix(np.array([angle, 0.0, 0.0]))

    def predict(points, class_ids):
        R = np.stack([by_class[int(c)].R @ turn for c in class_ids])
        t = np.stack([by_class[int(c)].t + [0.01, 0.0, 0.0] for c in class_ids])
        return R, t
    return predict


@pytest.mark.slow
def test_hypotheses_recover_a_wrong_rotation_where_icp_does_not(frame, monkeypatch):
    segments = frame_segments(frame)
    errors = {}
    for refinement in ('icp', 'hypotheses'):
        est = Estimator(EstimatorConfig(device='cpu', refinement=refinement, threads=1))
        monkeypatch.setattr(est, 'predict', _wrong_predict(est, frame, 2.0))
        res = est.estimate_frame(frame.depth_raw, frame.K, segments,
                                 depth_scale=frame.depth_scale)
        errors[refinement] = [
            adds(e.R, e.t, frame.gts[e.segment_index].R, frame.gts[e.segment_index].t,
                 est.model_points(e.class_id)) / model_diameter(est.model_points(e.class_id))
            for e in res.estimates]
        assert len(errors[refinement]) == len(frame.gts)
    # ADD-S within 5 % of the diameter: recovered; the paper's ICP stays near the wrong pose.
    assert max(errors['hypotheses']) < 0.05, errors
    assert min(errors['icp']) > 0.05, errors


def test_config_errors_are_clean():
    with pytest.raises(ValueError, match="refinement must be one of none, icp, hypotheses"):
        EstimatorConfig(refinement='fast')
    with pytest.raises(ValueError, match='num_hypotheses must be >= 0'):
        HypothesisConfig(num_hypotheses=-1)
    with pytest.raises(TypeError, match='num_hypotheses must be an int'):
        HypothesisConfig(num_hypotheses=2.5)
    with pytest.raises(ValueError, match='coarse_iterations must be >= 1'):
        HypothesisConfig(coarse_iterations=0)
    with pytest.raises(ValueError, match='coarse_max_distance must be > 0'):
        HypothesisConfig(coarse_max_distance=0.0)
    with pytest.raises(ValueError, match=r'coarse_decay must be in \(0, 1\]'):
        HypothesisConfig(coarse_decay=1.5)
    with pytest.raises(TypeError, match='hypotheses must be a HypothesisConfig'):
        EstimatorConfig(hypotheses={'num_hypotheses': 3})


def test_evaluate_cli_refuses_a_bad_refinement(tmp_path):
    out = subprocess.run([sys.executable, '-m', 'cloudaae_ros', 'evaluate', '--dataset',
                          str(tmp_path), '--output', str(tmp_path / 'r.csv'), '--refine',
                          'fast'], capture_output=True, text=True)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and '--refine must be one of none, icp, hypotheses' in lines[0], lines


@pytest.mark.skipif(not torch.cuda.is_available(), reason='needs CUDA')
def test_cuda_search_matches_cpu(ycbv_points, rng, frame):
    observed, models, R0, t0 = _hypothesis_batch(ycbv_points, rng)
    radii = [0.03 * 0.75 ** k for k in range(5)]
    args = [torch.from_numpy(np.stack(observed)).float(), None,
            torch.from_numpy(np.stack(models)).float(), torch.from_numpy(R0).float(),
            torch.from_numpy(t0).float()]
    args[1] = torch.ones(args[0].shape[:2], dtype=torch.bool)
    cpu = coarse_icp(*args, radii)
    gpu = coarse_icp(*[a.cuda() for a in args], radii)
    for a, b in zip(cpu, gpu):
        np.testing.assert_allclose(b.cpu().numpy(), a.numpy(), atol=1e-3)
    est = Estimator(EstimatorConfig(device='cuda'))
    segments = frame_segments(frame)
    res = est.estimate_frame(frame.depth_raw, frame.K, segments, depth_scale=frame.depth_scale)
    assert not res.rejected, res.rejected  # a device failure is a search_error, not a pass
    assert [e.segment_index for e in res.estimates] == list(range(len(segments)))
    for e in res.estimates:
        gt = frame.gts[e.segment_index]
        pts = est.model_points(e.class_id)
        assert adds(e.R, e.t, gt.R, gt.t, pts) < 0.1 * model_diameter(pts)
        assert 0.0 <= e.score <= 1.0
