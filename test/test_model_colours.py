# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object colour from meshes (texture, vertex colours), BOP colour images, evaluate --color."""

import logging
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cloudaae_ros.data import model_colours as mc
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.data.mesh_objects import MeshObject
from cloudaae_ros.data.object_models import ClassTable
from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
from cloudaae_ros.inference import class_colours, colour_check as cc
from cloudaae_ros.inference.tracker import TrackerConfig
from cloudaae_ros.resources import data_path


def _square_mesh(path, colours=None):
    """Two triangles of a 10 cm square (z = 0), written as PLY (vertex colours optional)."""
    import open3d as o3d
    verts = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], float)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts),
                                     o3d.utility.Vector3iVector(np.array([[0, 1, 2],
                                                                          [0, 2, 3]])))
    if colours is not None:
        mesh.vertex_colors = o3d.utility.Vector3dVector(np.asarray(colours, float))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return path


def test_vertex_colours_are_interpolated(tmp_path):
    path = _square_mesh(tmp_path / 'sq.ply', [[1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, 1]])
    pts, rgb = mc.sample_coloured_mesh(path, 2000, np.random.default_rng(0))
    assert pts.shape == rgb.shape == (2000, 3)
    np.testing.assert_allclose(rgb[:, 0] + rgb[:, 2], 1.0, atol=1e-5)  # red to blue in y
    assert np.corrcoef(pts[:, 1], rgb[:, 2])[0, 1] > 0.99
    assert mc.sample_coloured_mesh(_square_mesh(tmp_path / 'bare.ply'), 10) is None


def test_obj_texture_is_read_through_its_mtl(tmp_path):
    texture = np.zeros((64, 64, 3), np.uint8)
    texture[:, :32] = (0, 0, 255)  # BGR: red on the left half of the texture
    texture[:, 32:] = (0, 255, 0)  # green on the right half
    cv2.imwrite(str(tmp_path / 'tex.png'), texture)
    (tmp_path / 'm.mtl').write_text('newmtl mat\nKd 1 1 1\nmap_Kd tex.png\n')
    (tmp_path / 'm.obj').write_text(
        'mtllib m.mtl\nv 0 0 0\nv 0.1 0 0\nv 0.1 0.1 0\nv 0 0.1 0\n'
        'vt 0.1 0.5\nvt 0.4 0.5\nvt 0.6 0.5\nvt 0.9 0.5\nusemtl mat\n'
        'f 1/1 2/2 4/1\nf 2/3 3/4 4/3\n')  # triangle 1 in the left half, 2 in the right
    pts, rgb = mc.sample_coloured_mesh(tmp_path / 'm.obj', 1000, np.random.default_rng(1))
    left = pts[:, 0] + pts[:, 1] < 0.1 - 1e-6  # triangle 1 (vertices 1, 2, 4)
    assert left.sum() > 300 and (~left).sum() > 300
    assert np.abs(rgb[left] - [1, 0, 0]).max() < 0.02
    assert np.abs(rgb[~left] - [0, 1, 0]).max() < 0.02
    out = mc.bake_object_colours({'square': tmp_path / 'm.obj'}, tmp_path / 'c.npz', 100)
    loaded = mc.load_object_colours(out)
    assert list(loaded) == ['square'] and loaded['square'][0].shape == (100, 3)
    inside = loaded['square'][0]
    assert inside.min() >= -1e-4 and inside.max() <= 0.1 + 1e-4  # float16: 0.1 mm steps
    assert set(map(tuple, np.round(loaded['square'][1]).astype(int))) <= {(1, 0, 0), (0, 1, 0)}


def test_files_are_checked(tmp_path):
    with pytest.raises(FileNotFoundError, match='mesh file not found'):
        mc.sample_coloured_mesh(tmp_path / 'none.ply')
    with pytest.raises(ValueError, match='count must be an int >= 1'):
        mc.sample_coloured_mesh(_square_mesh(tmp_path / 's.ply'), 0)
    np.savez(tmp_path / 'bad.npz', names=np.array(['a']), points=np.zeros((1, 4, 3)))
    with pytest.raises(ValueError, match='lacks colours'):
        mc.load_object_colours(tmp_path / 'bad.npz')
    with pytest.raises(FileNotFoundError, match='colour file not found'):
        mc.load_object_colours(tmp_path / 'none.npz')


def test_mesh_objects_take_their_colour_or_go_depth_only_said_once(tmp_path, caplog):
    painted = MeshObject('painted', str(_square_mesh(tmp_path / 'p.ply', [[1, 0, 0]] * 4)),
                         'm')
    plain = MeshObject('plain', str(_square_mesh(tmp_path / 'q.ply')), 'm')
    # what class_colour_model reads of an Estimator: two mesh-only objects, no network class
    est = SimpleNamespace(class_table=ClassTable((
        painted.class_info(0), plain.class_info(1)), ''), network_classes=0,
        mesh_objects=(painted, plain), model_points=lambda c: mc.sample_coloured_mesh(
            painted.path, 500)[0])
    model = class_colours.class_colour_model(est, 0)
    assert isinstance(model, cc.ColourModel)
    assert np.abs(model.colours - [1, 0, 0]).max() < 1e-5
    with caplog.at_level(logging.WARNING):
        assert class_colours.class_colour_model(est, 1) is None
        assert class_colours.class_colour_model(est, 1) is None
    said = [r.getMessage() for r in caplog.records if 'no texture and no vertex' in
            r.getMessage()]
    assert len(said) == 1 and 'q.ply' in said[0]
    assert sum('class plain has no colour model' in r.getMessage()
               for r in caplog.records) == 1


def test_bop_frames_read_their_colour_lazily():
    frame = BopDataset(data_path('ycbv_real_video')).load_frame(1, 3)
    assert frame.rgb is None and frame.rgb_path.endswith('000003.jpg')
    rgb = frame.color()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    bgr = cv2.imread(frame.rgb_path)
    np.testing.assert_array_equal(rgb, bgr[..., ::-1])
    assert frame.color() is rgb  # read once
    plain = BopDataset(data_path('real_video')).load_frame(1, 1)
    assert plain.rgb_path is None and plain.color() is None


def test_evaluate_with_colour_needs_colour_images(estimator):
    for tracking in (None, TrackerConfig()):
        with pytest.raises(FileNotFoundError, match='has no rgb/000001.png or .jpg'):
            evaluate_dataset(BopDataset(data_path('real_video')), estimator, 1, color=True,
                             tracking=tracking)


def test_evaluate_command_passes_color():
    from cloudaae_ros.commands.evaluate import build_parser
    args = build_parser().parse_args(['--dataset', 'x', '--output', 'y.csv', '--color'])
    assert args.color is True
    assert build_parser().parse_args(['--dataset', 'x', '--output', 'y.csv']).color is False
    assert Path(data_path('ycbv', 'object_colours.npz')).stat().st_size < 4e6  # small
