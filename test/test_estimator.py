# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Estimator: checkpoint loading, batched network pass, ICP refinement, frame API, errors."""

from dataclasses import replace
import shutil

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import frame_segments, obj_id_to_class_id
from cloudaae_ros.model.checkpoint import CheckpointError
from cloudaae_ros.geometry.icp import IcpConfig
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.inference.hypotheses import HypothesisConfig
from cloudaae_ros.resources import default_checkpoint
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle


def test_bundled_model_loads(estimator):
    assert len(estimator.class_table) == 21
    assert estimator.num_points == 256
    assert estimator.model_points(4).shape == (2048, 3)
    assert str(estimator.device) == 'cpu'


def test_batched_predict_equals_one_by_one(estimator, ycbv_points, rng):
    pts = np.stack([ycbv_points[c][rng.choice(2048, 256, replace=False)] + [0, 0, 0.8]
                    for c in (1, 4, 13)])
    R, t = estimator.predict(pts, [1, 4, 13])
    assert R.shape == (3, 3, 3) and t.shape == (3, 3)
    for i, c in enumerate((1, 4, 13)):
        R1, t1 = estimator.predict(pts[i:i + 1], [c])
        np.testing.assert_allclose(R1[0], R[i], atol=1e-5)
        np.testing.assert_allclose(t1[0], t[i], atol=1e-5)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-6)


def test_refine_improves_a_perturbed_pose(estimator, ycbv_points, rng):
    pts = ycbv_points[1]
    R = axis_angle_to_matrix(np.array([0.4, -0.3, 0.2]))
    t = np.array([0.02, 0.05, 0.9])
    observed = pts[:1000] @ R.T + t + rng.normal(0, 0.0013, (1000, 3))
    R0 = axis_angle_to_matrix(np.array([0.45, -0.25, 0.25]))
    t0 = t + np.array([0.005, -0.004, 0.006])
    est = estimator.refine(1, observed, R0, t0)
    assert np.linalg.norm(est.t - t) < 0.5 * np.linalg.norm(t0 - t)
    assert geodesic_angle(est.R, R) < geodesic_angle(R0, R)
    assert est.score > estimator.score(1, observed, R0, t0)
    assert 0.0 <= est.score <= 1.0 and est.fitness > 0.5


def test_estimate_frame_answers_every_segment(estimator, frame):
    segments = frame_segments(frame)
    segments.append((0, np.zeros_like(frame.gts[0].mask_visib)))  # an empty mask
    res = estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                   depth_scale=frame.depth_scale)
    assert [e.segment_index for e in res.estimates] == list(range(len(frame.gts)))
    assert [i for i, _ in res.rejected] == [len(frame.gts)]
    assert res.rejected[0][1].reason == 'empty_mask'
    assert set(res.timings) == {'backprojection', 'network', 'hypotheses', 'icp', 'total'}
    for est, gt in zip(res.estimates, frame.gts):
        assert est.class_id == obj_id_to_class_id(gt.obj_id)
        assert 0.0 <= est.score <= 1.0
        assert np.linalg.norm(est.t - gt.t) < 0.1  # weak bound: the segment is found


def test_estimate_frame_float_depth_matches_uint16(estimator, frame):
    segments = frame_segments(frame)[:2]
    a = estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                 depth_scale=frame.depth_scale)
    b = estimator.estimate_frame(frame.depth, frame.K, segments)
    for x, y in zip(a.estimates, b.estimates):
        np.testing.assert_allclose(x.t, y.t, atol=1e-6)


def test_no_icp_returns_network_pose(frame):
    est = Estimator(EstimatorConfig(device='cpu', refinement='none'))
    res = est.estimate_frame(frame.depth_raw, frame.K, frame_segments(frame)[:1],
                             depth_scale=frame.depth_scale)
    e = res.estimates[0]
    np.testing.assert_array_equal(e.R, e.R_network)
    assert e.fitness == 0.0


def test_cuda_request_falls_back_to_cpu():
    import torch
    if torch.cuda.is_available():
        pytest.skip('CUDA present: no fallback to test')
    with pytest.warns(RuntimeWarning, match='using the CPU'):
        assert str(Estimator(EstimatorConfig(device='cuda')).device) == 'cpu'


@pytest.mark.skipif(not __import__('torch').cuda.is_available(), reason='needs CUDA')
def test_cuda_matches_cpu(estimator, ycbv_points):
    gpu = Estimator(EstimatorConfig(device='cuda'))
    pts = ycbv_points[1][None, :256] + [0, 0, 0.8]
    (R_gpu, t_gpu), (R_cpu, t_cpu) = gpu.predict(pts, [1]), estimator.predict(pts, [1])
    # The CPU's fused layers sum in another order than the GPU's: rotations agree to 1e-3.
    np.testing.assert_allclose(R_gpu, R_cpu, atol=1e-3)
    np.testing.assert_allclose(t_gpu, t_cpu, atol=1e-4)


def test_errors(estimator, tmp_path, ycbv_points):
    with pytest.raises(FileNotFoundError, match='checkpoint not found'):
        Estimator(EstimatorConfig(checkpoint=str(tmp_path / 'nope')))
    bad = tmp_path / 'bad'
    shutil.copytree(default_checkpoint(), bad)
    (bad / 'model.safetensors').write_bytes(b'\x00' * 100)
    with pytest.raises(CheckpointError, match='model.safetensors'):
        Estimator(EstimatorConfig(checkpoint=str(bad)))
    with pytest.raises(ValueError, match='class id 99 out of range'):
        estimator.predict(ycbv_points[0][None, :256], [99])
    with pytest.raises(ValueError, match='device must be'):
        EstimatorConfig(device='tpu')
    with pytest.raises(ValueError, match='inlier_distance'):
        EstimatorConfig(hypotheses=HypothesisConfig(inlier_distance=0.0))
    with pytest.raises(ValueError, match='max_distance'):
        replace(EstimatorConfig(), icp=IcpConfig(max_distance=-1.0))
    with pytest.raises(TypeError, match='icp must be a IcpConfig'):
        EstimatorConfig(icp=True)


def test_threads_do_not_change_results(frame):
    segments = frame_segments(frame)
    one = Estimator(EstimatorConfig(device='cpu', threads=1))
    two = Estimator(EstimatorConfig(device='cpu', threads=2))
    a = one.estimate_frame(frame.depth_raw, frame.K, segments, depth_scale=frame.depth_scale)
    b = two.estimate_frame(frame.depth_raw, frame.K, segments, depth_scale=frame.depth_scale)
    for x, y in zip(a.estimates, b.estimates):
        np.testing.assert_array_equal(x.t, y.t)
        np.testing.assert_array_equal(x.R, y.R)


def test_icp_model_subsampling(frame):
    sub = Estimator(EstimatorConfig(device='cpu', icp_model_points=500))
    assert sub._icp_models[1].shape == (500, 3)
    res = sub.estimate_frame(frame.depth_raw, frame.K, frame_segments(frame)[:1],
                             depth_scale=frame.depth_scale)
    assert len(res.estimates) == 1
    with pytest.raises(ValueError, match='icp_model_points'):
        EstimatorConfig(icp_model_points=-1)
    with pytest.raises(ValueError, match='threads'):
        EstimatorConfig(threads=-1)


def test_reconfigure_keeps_weights_and_close_stops_threads(frame):
    est = Estimator(EstimatorConfig(device='cpu', threads=2))
    net = est.net
    same = est.reconfigure(replace(est.config, icp=IcpConfig(3, 0.02)))
    assert same is est and est.net is net
    assert est.config.icp.iterations == 3 and est.config.icp.max_distance == 0.02
    other = est.reconfigure(replace(est.config, threads=1))
    assert other is not est and other._pool is None
    with other:
        assert other.estimate_frame(frame.depth_raw, frame.K, frame_segments(frame)[:1],
                                    depth_scale=frame.depth_scale).estimates
    with pytest.raises(TypeError, match='EstimatorConfig'):
        est.reconfigure({'refinement': 'none'})


def test_cuda_index_out_of_range_is_refused():
    import torch
    from cloudaae_ros.model.device import resolve_device
    if not torch.cuda.is_available():
        with pytest.warns(RuntimeWarning, match='CUDA is not available'):
            assert str(resolve_device('cuda:3')) == 'cpu'
    else:
        with pytest.raises(ValueError, match='CUDA device'):
            resolve_device(f'cuda:{torch.cuda.device_count()}')


def test_grids_built_at_start_up_and_kept_across_reconfiguration():
    with Estimator(EstimatorConfig(device='cpu', threads=1)) as est:
        grids = [est.search.class_model(c).grid for c in range(len(est.class_table))]
        assert len(est._grids) == len(est.class_table)  # all built by the constructor
        cfg = replace(est.config, hypotheses=replace(est.config.hypotheses,
                                                     inlier_distance=0.004, top_k=2))
        assert est.reconfigure(cfg) is est
        assert all(est.search.class_model(c).grid is g for c, g in enumerate(grids))
        cfg = replace(cfg, hypotheses=replace(cfg.hypotheses, voxel=0.005))
        est.reconfigure(cfg)
        assert est.search.class_model(0).grid is not grids[0]
        assert est.search.class_model(0).grid.voxel == pytest.approx(0.005)


def test_estimates_carry_a_pose_covariance(estimator, frame):
    res = estimator.estimate_frame(frame.depth_raw, frame.K, frame_segments(frame),
                                   depth_scale=frame.depth_scale)
    names = estimator.class_table.names
    assert any(estimator.twins(e.class_id).axis is not None for e in res.estimates)
    for e in res.estimates:
        cov = e.covariance
        assert cov.shape == (6, 6) and np.allclose(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > 0
        twins = estimator.twins(e.class_id)
        if twins.axis is not None:  # a can: its turn about the axis is unknown
            axis = e.R @ twins.axis  # camera frame
            assert axis @ cov[3:, 3:] @ axis > 1.0, names[e.class_id]
    off = Estimator(replace(estimator.config, covariance=False, threads=1))
    with off:
        seg = frame_segments(frame)[:1]
        assert off.estimate_frame(frame.depth_raw, frame.K, seg,
                                  depth_scale=frame.depth_scale).estimates[0].covariance is None


def test_the_small_components_follow_the_refinement(frame):
    """COMPONENT_AUTO: 0.1 for the network's pose and ICP, none for the search."""
    from cloudaae_ros.geometry.backprojection import SegmentConfig
    from cloudaae_ros.inference.frame_estimation import min_component
    assert [min_component(SegmentConfig(), r) for r in ('none', 'icp', 'hypotheses')] == \
        [0.1, 0.1, 0.0]
    assert min_component(SegmentConfig(min_component=0.5), 'hypotheses') == 0.5
    with pytest.raises(ValueError, match="unknown refinement 'fast'"):
        min_component(SegmentConfig(), 'fast')
    depth = frame.depth.copy()
    mask = np.zeros(depth.shape, bool)
    mask[100:160, 100:160] = True
    depth[100:160, 100:160] = 0.8
    depth[157:160, 100:160] = 1.0  # the mask's last 3 rows show the wall 20 cm behind
    config = EstimatorConfig(device='cpu', refinement='none',
                             segment=SegmentConfig(outlier_k=0, max_points=0, erode_px=0))

    def cleaned_z(estimator):
        prepared = estimator.prepare_frame(depth, frame.K, [(0, mask)])
        return prepared.segments[0][2][:, 2]
    with Estimator(config) as est:
        assert np.allclose(cleaned_z(est), 0.8) and len(cleaned_z(est)) == 57 * 60
        est.reconfigure(replace(config, refinement='hypotheses'))
        assert len(cleaned_z(est)) == 60 * 60
        est.reconfigure(replace(config, refinement='hypotheses', segment=replace(
            config.segment, min_component=0.1)))
        assert len(cleaned_z(est)) == 57 * 60  # an explicit fraction holds for the search
        est.reconfigure(replace(config, segment=replace(config.segment, min_component=0.0)))
        assert len(cleaned_z(est)) == 60 * 60  # and 0 for the network's pose


def test_the_mask_erosion_follows_the_refinement(frame):
    """ERODE_AUTO: 1 px for the network's pose and ICP, none for the search; tracks' cuts never."""
    from cloudaae_ros.geometry.backprojection import erode_mask, SegmentConfig
    from cloudaae_ros.inference.frame_estimation import erode_px
    assert [erode_px(SegmentConfig(), r) for r in ('none', 'icp', 'hypotheses')] == [1, 1, 0]
    assert erode_px(SegmentConfig(erode_px=3), 'hypotheses') == 3
    with pytest.raises(ValueError, match="unknown refinement 'fast'"):
        erode_px(SegmentConfig(), 'fast')
    segments = frame_segments(frame)[:2]
    valid = frame.depth > 0

    def cleaned_of(estimator, **kwargs):
        prepared = estimator.prepare_frame(frame.depth_raw, frame.K, segments,
                                           frame.depth_scale, **kwargs)
        return [len(cleaned) for _c, _p, cleaned in prepared.segments]

    config = EstimatorConfig(device='cpu', refinement='none',
                             segment=SegmentConfig(outlier_k=0, max_points=0,
                                                   min_component=0.0))
    with Estimator(config) as est:
        eroded, whole = cleaned_of(est), cleaned_of(est, erode=False)
        assert eroded == [int((erode_mask(m, 1) & valid).sum()) for _c, m in segments]
        assert whole == [int((m & valid).sum()) for _c, m in segments]
        assert all(e < w for e, w in zip(eroded, whole))
        est.reconfigure(replace(config, refinement='hypotheses'))
        assert cleaned_of(est) == whole
