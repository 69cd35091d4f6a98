# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.data.bop_dataset on a tiny BOP dataset written into tmp_path."""

import json
import os

import cv2
import numpy as np
import pytest

from cloudaae_ros.data import bop_dataset as bop
from cloudaae_ros.geometry.backprojection import backproject
from cloudaae_ros.geometry.rotations import random_rotations

H, W = 12, 16
K = [500.0, 0.0, 8.0, 0.0, 510.0, 6.0, 0.0, 0.0, 1.0]
VERTS_MM = np.array([[0, 0, 0], [10, 0, 0], [0, 20, 0], [0, 0, 30.5]], dtype=np.float64)


def _write_ply_binary(path, verts):
    header = ('ply\nformat binary_little_endian 1.0\ncomment tiny\n'
              f'element vertex {len(verts)}\nproperty float x\nproperty float y\n'
              'property float z\nproperty float nx\nproperty float ny\nproperty float nz\n'
              'property uchar red\nproperty uchar green\nproperty uchar blue\n'
              'element face 1\nproperty list uchar int vertex_indices\nend_header\n')
    dtype = np.dtype([('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('nx', '<f4'), ('ny', '<f4'),
                      ('nz', '<f4'), ('r', 'u1'), ('g', 'u1'), ('b', 'u1')])
    data = np.zeros(len(verts), dtype)
    data['x'], data['y'], data['z'] = verts.T
    face = np.array([3], 'u1').tobytes() + np.array([0, 1, 2], '<i4').tobytes()
    with open(path, 'wb') as f:
        f.write(header.encode('ascii') + data.tobytes() + face)


def _write_ply_ascii(path, verts):
    lines = ['ply', 'format ascii 1.0', f'element vertex {len(verts)}', 'property double x',
             'property double y', 'property double z', 'element face 1',
             'property list uchar int vertex_indices', 'end_header']
    lines += [' '.join(str(c) for c in v) for v in verts] + ['3 0 1 2']
    with open(path, 'w') as f:
        f.write('\n'.join(lines) + '\n')


def _dump(path, obj):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'w') as f:
        json.dump(obj, f)


def _write_scene(split_dir, scene_id, images, depth_scale, rng, with_info):
    folder = os.path.join(split_dir, f'{scene_id:06d}')
    for sub in ('depth', 'mask_visib', 'rgb'):
        os.makedirs(os.path.join(folder, sub), exist_ok=True)
    cams, gts, infos, truth = {}, {}, {}, {}
    for im_id in images:
        cams[str(im_id)] = {'cam_K': K, 'depth_scale': depth_scale}
        raw = rng.integers(1, 20000, (H, W)).astype(np.uint16)
        raw[0, 0] = 0
        cv2.imwrite(os.path.join(folder, 'depth', f'{im_id:06d}.png'), raw)
        cv2.imwrite(os.path.join(folder, 'rgb', f'{im_id:06d}.png'),
                    rng.integers(0, 255, (H, W, 3)).astype(np.uint8))
        entries, masks = [], []
        for gt_idx, obj_id in enumerate((1, 2)):
            R = random_rotations(1, rng)[0]
            t = rng.uniform(-100, 100, 3) + [0, 0, 800]
            entries.append({'obj_id': obj_id, 'cam_R_m2c': R.ravel().tolist(),
                            'cam_t_m2c': t.tolist()})
            mask = (rng.random((H, W)) < 0.5).astype(np.uint8) * 255
            cv2.imwrite(os.path.join(folder, 'mask_visib', f'{im_id:06d}_{gt_idx:06d}.png'),
                        mask)
            masks.append((R, t, mask > 0))
        gts[str(im_id)] = entries
        infos[str(im_id)] = [{'visib_fract': 0.5 + 0.1 * i} for i in range(2)]
        truth[im_id] = (raw, masks)
    _dump(os.path.join(folder, 'scene_camera.json'), cams)
    _dump(os.path.join(folder, 'scene_gt.json'), gts)
    if with_info:
        _dump(os.path.join(folder, 'scene_gt_info.json'), infos)
    return truth


@pytest.fixture
def dataset(tmp_path):
    rng = np.random.default_rng(0)
    root = str(tmp_path / 'tiny')
    os.makedirs(os.path.join(root, 'models'))
    _write_ply_binary(os.path.join(root, 'models', 'obj_000001.ply'), VERTS_MM)
    _write_ply_ascii(os.path.join(root, 'models', 'obj_000002.ply'), VERTS_MM * 2)
    _dump(os.path.join(root, 'models', 'models_info.json'), {
        '1': {'diameter': 37.0},
        '2': {'diameter': 74.0, 'symmetries_continuous': [{'axis': [0, 0, 1],
                                                           'offset': [0, 0, 0]}]}})
    split = os.path.join(root, 'test')
    truth = {1: _write_scene(split, 1, (0, 3), 1.0, rng, True),
             4: _write_scene(split, 4, (2,), 0.1, rng, False)}
    os.makedirs(os.path.join(split, 'not_a_scene'))
    return root, truth


def test_ids(dataset):
    root, _ = dataset
    ds = bop.BopDataset(root)
    assert ds.scene_ids() == [1, 4]
    assert ds.image_ids(1) == [0, 3] and ds.image_ids(4) == [2]
    assert ds.obj_ids() == [1, 2]
    assert [(f.scene_id, f.im_id) for f in ds.frames()] == [(1, 0), (1, 3), (4, 2)]


@pytest.mark.parametrize('scene_id, im_id, scale_mm', [(1, 3, 1.0), (4, 2, 0.1)])
def test_frame_fields(dataset, scene_id, im_id, scale_mm):
    root, truth = dataset
    frame = bop.BopDataset(root).load_frame(scene_id, im_id)
    raw, gts = truth[scene_id][im_id]
    assert (frame.scene_id, frame.im_id) == (scene_id, im_id)
    assert frame.K.dtype == np.float64
    np.testing.assert_array_equal(frame.K, np.reshape(K, (3, 3)))
    assert frame.depth_raw.dtype == np.uint16
    np.testing.assert_array_equal(frame.depth_raw, raw)
    assert frame.depth_scale == pytest.approx(scale_mm * 0.001)
    assert frame.depth.dtype == np.float32 and frame.depth[0, 0] == 0.0
    np.testing.assert_allclose(frame.depth, raw * scale_mm * 0.001, rtol=1e-6)
    assert frame.rgb is None
    assert [g.gt_index for g in frame.gts] == [0, 1]
    assert [g.obj_id for g in frame.gts] == [1, 2]
    for gt, (R, t, mask) in zip(frame.gts, gts):
        np.testing.assert_allclose(gt.R, R)
        assert gt.t.shape == (3,)
        np.testing.assert_allclose(gt.t, t * 0.001)
        assert gt.mask_visib.dtype == np.bool_
        np.testing.assert_array_equal(gt.mask_visib, mask)
    if scene_id == 1:
        assert frame.gts[1].info['visib_fract'] == pytest.approx(0.6)
    else:
        assert frame.gts[0].info == {}
    pts = backproject(frame.depth, frame.K, frame.gts[0].mask_visib, depth_range=(0.0, 100.0))
    assert len(pts) == np.count_nonzero(frame.gts[0].mask_visib & (frame.depth > 0))


def test_rgb_loaded_on_request(dataset):
    root, _ = dataset
    frame = bop.BopDataset(root, load_rgb=True).load_frame(1, 0)
    assert frame.rgb.shape == (H, W, 3) and frame.rgb.dtype == np.uint8


def test_models(dataset):
    root, _ = dataset
    ds = bop.BopDataset(root)
    info = ds.models_info
    assert info[1]['diameter_m'] == pytest.approx(0.037)
    assert info[1]['symmetric'] is False and info[2]['symmetric'] is True
    for obj_id, factor in ((1, 1.0), (2, 2.0)):
        pts = ds.model_points(obj_id)
        assert pts.dtype == np.float32 and pts.shape == (4, 3)
        np.testing.assert_allclose(pts, VERTS_MM * factor * 0.001, rtol=1e-6)
    ds.model_points(1)[:] = 0.0  # a copy: the cache is not modified
    assert ds.model_points(1).max() > 0


def test_missing_paths(dataset, tmp_path):
    root, _ = dataset
    with pytest.raises(FileNotFoundError, match='root not found: .*nowhere'):
        bop.BopDataset(str(tmp_path / 'nowhere'))
    with pytest.raises(FileNotFoundError, match='split not found: .*train_pbr'):
        bop.BopDataset(root, 'train_pbr')
    ds = bop.BopDataset(root)
    with pytest.raises(FileNotFoundError, match='scene not found: .*000007'):
        ds.load_frame(7, 0)
    with pytest.raises(FileNotFoundError, match='model not found: .*obj_000009.ply'):
        ds.model_points(9)
    os.remove(os.path.join(root, 'test', '000001', 'depth', '000003.png'))
    with pytest.raises(FileNotFoundError, match='image not found: .*000003.png'):
        ds.load_frame(1, 3)
    os.remove(os.path.join(root, 'test', '000004', 'scene_gt.json'))
    with pytest.raises(FileNotFoundError, match='file not found: .*scene_gt.json'):
        ds.load_frame(4, 2)
    with pytest.raises(ValueError, match='image 5 is not in .*scene_camera.json'):
        ds.load_frame(1, 5)


def test_malformed_files(dataset):
    root, _ = dataset
    with open(os.path.join(root, 'models', 'models_info.json'), 'w') as f:
        f.write('{"1": {"diameter": 3')
    with pytest.raises(ValueError, match='malformed JSON in .*models_info.json'):
        bop.BopDataset(root).obj_ids()
    cam_path = os.path.join(root, 'test', '000001', 'scene_camera.json')
    _dump(cam_path, {'0': {'cam_K': [1.0, 2.0]}})
    with pytest.raises(ValueError, match="scene_camera.json: 'cam_K' must be 9"):
        bop.BopDataset(root).load_frame(1, 0)
    ply = os.path.join(root, 'models', 'obj_000001.ply')
    with open(ply, 'w') as f:
        f.write('not a ply\n')
    with pytest.raises(ValueError, match='is not a PLY file'):
        bop.BopDataset(root).model_points(1)
    depth = os.path.join(root, 'test', '000004', 'depth', '000002.png')
    cv2.imwrite(depth, np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match='must be uint16, got uint8'):
        bop.BopDataset(root).load_frame(4, 2)


def test_ply_parser_agrees_with_open3d(dataset):
    o3d = pytest.importorskip('open3d')
    root, _ = dataset
    for name in ('obj_000001.ply', 'obj_000002.ply'):
        path = os.path.join(root, 'models', name)
        ref = np.asarray(o3d.io.read_point_cloud(path).points)
        np.testing.assert_allclose(bop.read_ply_vertices(path), ref, rtol=1e-6)


def test_obj_id_class_id_rule():
    assert bop.obj_id_to_class_id(1) == 0
    assert bop.obj_id_to_class_id(np.uint16(21), num_classes=21) == 20
    assert bop.class_id_to_obj_id(bop.obj_id_to_class_id(7)) == 7
    with pytest.raises(ValueError, match='maps to class 21, but the model has classes 0..20'):
        bop.obj_id_to_class_id(22, num_classes=21)
    with pytest.raises(ValueError, match='obj_id must be an int >= 1'):
        bop.obj_id_to_class_id(0)
    with pytest.raises(ValueError, match='class id must be an int >= 0'):
        bop.class_id_to_obj_id(-1)


def test_label_image_first_gt_wins():
    from cloudaae_ros.resources import data_path
    frame = bop.BopDataset(data_path('demo_scenes')).load_frame(0, 0)
    labels = bop.label_image(frame)
    assert labels.dtype == np.uint16 and labels.shape == frame.depth_raw.shape
    first = frame.gts[0]
    assert np.all(labels[first.mask_visib] == first.obj_id)
    assert set(np.unique(labels)) == {0} | {g.obj_id for g in frame.gts}
    overlap = frame.gts[1].mask_visib & first.mask_visib
    assert np.all(labels[overlap] == first.obj_id)
    with pytest.raises(TypeError, match='frame must be a BopFrame'):
        bop.label_image(frame.depth_raw)
