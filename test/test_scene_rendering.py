# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.data.scene_rendering: ray-cast depth, occlusion, noise, BOP output."""

from dataclasses import replace
import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cloudaae_ros.data.object_models import model_diameter
from cloudaae_ros.data.bop_rendering import render_bop_dataset
from cloudaae_ros.data.scene_rendering import camera_rays, load_meshes, render_frame, RenderConfig

ROOT = Path(__file__).resolve().parents[1]
SMALL = RenderConfig().scaled(0.25)  # 160 x 120
EXACT = replace(SMALL, noise_sigma_base=0.0, noise_sigma_quad=0.0, dropout_prob=0.0,
                edge_dropout_prob=0.0, mask_jitter_px=0, mask_boundary_noise=0.0)
FAST = replace(SMALL, objects_per_scene=(3, 4), class_ids=(1, 2, 3, 5, 6, 7, 8))


@pytest.fixture(scope='module')
def meshes():
    return load_meshes()


def _box(size):
    """Axis-aligned cube centred at the origin: (8, 3) vertices metres, (12, 3) triangles."""
    v = (np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing='ij')).reshape(3, -1).T - 0.5)
    tris = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
            [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return v * size, np.array(tris)


def _pose(t):
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _plane(z, half=5.0):
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_rays_are_unit_and_through_principal_point():
    rays, dz = camera_rays(SMALL.camera_matrix(), 160, 120)
    assert rays.shape == (120, 160, 6) and dz.shape == (120, 160)
    np.testing.assert_allclose(np.linalg.norm(rays[..., 3:], axis=-1), 1.0, atol=1e-6)
    assert np.all(rays[..., :3] == 0) and np.all(dz <= 1.0)


def test_plane_depth_is_z_not_ray_length():
    out = render_frame([], [], EXACT.camera_matrix(), EXACT, np.random.default_rng(0),
                       background=[_plane(0.8)])
    np.testing.assert_allclose(out['depth_clean_m'], 0.8, atol=1e-5)
    assert np.all(out['depth_mm'] == 800) and out['depth_m'].dtype == np.float32


def test_box_depth_and_area_match_geometry():
    K = EXACT.camera_matrix()
    out = render_frame([_box(0.1)], [_pose([0, 0, 0.7])], K, EXACT, np.random.default_rng(0))
    front = out['depth_clean_m'][out['masks'][0]]
    np.testing.assert_allclose(front, 0.65, atol=1e-5)
    side = 0.1 / 0.65
    assert out['px_count_visib'][0] == pytest.approx(K[0, 0] * side * K[1, 1] * side, rel=0.1)
    assert out['visib_fract'][0] == 1.0
    assert np.all(out['depth_m'][~out['masks'][0]] == 0)


def test_mutual_occlusion():
    meshes, poses = [_box(0.1), _box(0.1)], [_pose([0, 0, 0.6]), _pose([0.05, 0, 0.9])]
    out = render_frame(meshes, poses, EXACT.camera_matrix(), EXACT, np.random.default_rng(0))
    front, back = out['masks_exact']
    assert not np.any(front & back)
    assert out['visib_fract'][0] == 1.0 and 0.05 < out['visib_fract'][1] < 0.9
    assert back.sum() < out['masks_full'][1].sum()
    np.testing.assert_allclose(out['depth_clean_m'][out['masks_full'][1] & front], 0.55,
                               atol=1e-5)


def test_noise_and_dropout_statistics():
    config = replace(SMALL, edge_dropout_prob=0.0)
    out = render_frame([], [], config.camera_matrix(), config, np.random.default_rng(3),
                       background=[_plane(1.0)])
    valid = out['depth_mm'] > 0
    assert 1 - valid.mean() == pytest.approx(0.02, abs=0.006)
    sigma = 0.0012 + 0.0019 * 0.6 ** 2
    err = out['depth_m'][valid] - 1.0
    assert abs(err.mean()) < 1e-4 and err.std() == pytest.approx(sigma, rel=0.1)


def test_edge_dropout_and_mask_jitter():
    config = replace(EXACT, edge_dropout_prob=1.0, mask_jitter_px=2)
    out = render_frame([_box(0.1)], [_pose([0, 0, 0.6])], config.camera_matrix(), config,
                       np.random.default_rng(0), background=[_plane(0.9)])
    exact = out['masks_exact'][0].astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    ring = cv2.dilate(exact, cross) != cv2.erode(exact, cross)  # 4-neighbour edges
    assert np.all(out['depth_mm'][ring] == 0)
    assert (out['depth_mm'] == 0).mean() < 0.1
    k5 = np.ones((5, 5), np.uint8)
    jit = out['masks'][0]
    assert np.any(jit != out['masks_exact'][0])
    assert np.all(jit <= cv2.dilate(exact, k5).astype(bool))
    assert np.all(jit >= cv2.erode(exact, k5).astype(bool))


def _read_json(path):
    return json.loads(Path(path).read_text())


def test_dataset_is_deterministic(tmp_path, meshes):
    for name, seed in (('a', 5), ('b', 5), ('c', 6)):
        render_bop_dataset(tmp_path / name, 1, 2, replace(FAST, seed=seed), meshes=meshes)
    depth = [(tmp_path / n / 'test/000000/depth/000001.png').read_bytes() for n in 'abc']
    gt = [(tmp_path / n / 'test/000000/scene_gt.json').read_bytes() for n in 'abc']
    assert depth[0] == depth[1] and gt[0] == gt[1]
    assert depth[0] != depth[2]


def test_layout_is_complete_and_consistent(tmp_path, meshes):
    summary = render_bop_dataset(tmp_path, 2, 2, FAST, meshes=meshes)
    assert summary['scenes'] == 2 and summary['frames'] == 4 and summary['instances'] >= 8
    info = _read_json(tmp_path / 'models/models_info.json')
    assert sorted(int(k) for k in info) == summary['obj_ids']
    for obj_id, entry in info.items():
        verts_mm = meshes[int(obj_id) - 1][0] * 1000.0
        assert entry['diameter'] == pytest.approx(model_diameter(verts_mm), rel=1e-6)
        assert entry['size_x'] == pytest.approx(np.ptp(verts_mm[:, 0]), rel=1e-6)
    count = 0
    for scene in sorted((tmp_path / 'test').iterdir()):
        cams, gts = _read_json(scene / 'scene_camera.json'), _read_json(scene / 'scene_gt.json')
        infos = _read_json(scene / 'scene_gt_info.json')
        assert set(cams) == set(gts) == set(infos) == {'0', '1'}
        for im_id, gt in gts.items():
            assert len(cams[im_id]['cam_K']) == 9 and cams[im_id]['depth_scale'] == 1.0
            depth = cv2.imread(str(scene / f'depth/{int(im_id):06d}.png'), cv2.IMREAD_UNCHANGED)
            assert depth.dtype == np.uint16 and depth.shape == (120, 160)
            assert len(gt) == len(infos[im_id])
            _check_poses(tmp_path, scene, int(im_id), gt, depth, cams[im_id])
            count += len(gt)
            assert all(i['visib_fract'] >= FAST.min_visib_fract for i in infos[im_id])
    assert count == summary['instances']
    assert len(_read_json(tmp_path / 'test_targets_bop19.json')) == count


def _check_poses(root, scene, im_id, gt, depth, cam):
    """Re-render the written models at the written poses; depth must agree in the masks."""
    import open3d as o3d
    meshes, poses = [], []
    for g in gt:
        mesh = o3d.io.read_triangle_mesh(str(root / f'models/obj_{g["obj_id"]:06d}.ply'))
        meshes.append((np.asarray(mesh.vertices) / 1000.0, np.asarray(mesh.triangles)))
        T = np.eye(4)
        T[:3, :3] = np.reshape(g['cam_R_m2c'], (3, 3))
        T[:3, 3] = np.asarray(g['cam_t_m2c']) / 1000.0
        poses.append(T)
    K = np.reshape(cam['cam_K'], (3, 3))
    again = render_frame(meshes, poses, K, EXACT, np.random.default_rng(0))
    for gt_idx, exact in enumerate(again['masks_exact']):
        mask = cv2.imread(str(scene / f'mask_visib/{im_id:06d}_{gt_idx:06d}.png'), 0)
        assert set(np.unique(mask)) <= {0, 255} and mask.shape == depth.shape
        sel = (mask > 0) & (again['depth_mm'] > 0) & (depth > 0)
        assert sel.sum() > 10
        diff = np.abs(depth[sel].astype(float) - again['depth_mm'][sel])
        assert np.median(diff) < 4.0  # mm: noise sigma is ~1-3 mm
        assert (cv2.imread(str(scene / f'mask/{im_id:06d}_{gt_idx:06d}.png'), 0) > 0).any()


def test_bop_reader_reads_output(tmp_path, meshes):
    bop = pytest.importorskip('cloudaae_ros.data.bop_dataset')
    render_bop_dataset(tmp_path, 1, 1, FAST, meshes=meshes)
    data = bop.BopDataset(tmp_path, 'test')
    frame = data.load_frame(0, 0)
    depth = cv2.imread(str(tmp_path / 'test/000000/depth/000000.png'), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(frame.depth, depth / 1000.0, atol=1e-6)
    np.testing.assert_allclose(frame.K, FAST.camera_matrix())
    gt = _read_json(tmp_path / 'test/000000/scene_gt.json')['0']
    assert [g.obj_id for g in frame.gts] == [g['obj_id'] for g in gt]
    for g, entry in zip(frame.gts, gt):
        np.testing.assert_allclose(g.t * 1000.0, entry['cam_t_m2c'], atol=1e-6)
        assert abs(np.linalg.det(g.R) - 1.0) < 1e-6 and g.mask_visib.any()
        assert g.info['visib_fract'] >= FAST.min_visib_fract
        pts = data.model_points(g.obj_id)
        np.testing.assert_allclose(pts, meshes[g.obj_id - 1][0], atol=1e-5)


def test_bad_config_and_arguments(meshes):
    with pytest.raises(ValueError, match='width'):
        RenderConfig(width=0)
    with pytest.raises(ValueError, match='K must be 9'):
        RenderConfig(K=(1.0, 2.0))
    with pytest.raises(ValueError, match='objects_per_scene'):
        RenderConfig(objects_per_scene=(5, 3))
    with pytest.raises(ValueError, match='z_range'):
        RenderConfig(z_range=(1.0, 0.5))
    with pytest.raises(ValueError, match='dropout_prob'):
        RenderConfig(dropout_prob=1.5)
    with pytest.raises(ValueError, match='exceeds'):
        RenderConfig(objects_per_scene=(2, 3), class_ids=(1, 2))
    with pytest.raises(ValueError, match='2 poses'):
        render_frame([_box(0.1)], [np.eye(4)] * 2, SMALL.camera_matrix(), SMALL,
                     np.random.default_rng(0))
    with pytest.raises(ValueError, match='4, 4'):
        render_frame([_box(0.1)], [np.eye(3)], SMALL.camera_matrix(), SMALL,
                     np.random.default_rng(0))
    with pytest.raises(TypeError, match='Generator'):
        render_frame([], [], SMALL.camera_matrix(), SMALL, 0)
    with pytest.raises(ValueError, match='num_scenes'):
        render_bop_dataset('/nonexistent', 0, 1, SMALL, meshes=meshes)


def test_script_cli(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location('render_ycbv_bop',
                                                  ROOT / 'scripts' / 'render_ycbv_bop.py')
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    args = ['--output', str(tmp_path), '--scenes', '1', '--frames-per-scene', '1',
            '--seed', '2', '--scale', '0.2', '--objects', '3', '3']
    assert script.main(args) == 0
    assert '1 frames' in capsys.readouterr().out
    assert (tmp_path / 'test/000000/depth/000000.png').is_file()
    assert script.main(['--output', str(tmp_path), '--scenes', '0']) == 2
