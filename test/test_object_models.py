# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.data.object_models: class table, model loading, sampling, diameter."""

import itertools

import numpy as np
import pytest

from cloudaae_ros.data.object_models import (ClassTable, default_class_table, load_class_table,
                                             load_model_points, load_object_models, model_diameter,
                                             ObjectModel, sample_mesh_surface, stack_model_points)

SYMMETRIC = {12, 15, 18, 19, 20}
YCBV_NAMES = [
    'master_chef_can', 'cracker_box', 'sugar_box', 'tomato_soup_can', 'mustard_bottle',
    'tuna_fish_can', 'pudding_box', 'gelatin_box', 'potted_meat_can', 'banana',
    'pitcher_base', 'bleach_cleanser', 'bowl', 'mug', 'power_drill', 'wood_block',
    'scissors', 'large_marker', 'large_clamp', 'extra_large_clamp', 'foam_brick']


def _box_mesh(size=(0.1, 0.2, 0.3)):
    """Axis-aligned box centred at the origin: 8 vertices, 12 triangles."""
    half = np.asarray(size) / 2.0
    vertices = np.array(list(itertools.product(*[(-h, h) for h in half])))
    faces = []
    for axis in range(3):
        for sign in (0, 1):
            quad = [i for i, v in enumerate(vertices) if (v[axis] > 0) == bool(sign)]
            a, b, c, d = quad  # product order: a quad's corners as (0,0),(0,1),(1,0),(1,1)
            faces += [[a, b, d], [a, d, c]]
    return vertices, np.array(faces)


def test_ycbv_class_table(repo_root):
    table = load_class_table(repo_root / 'config' / 'ycbv_classes.yaml')
    assert len(table) == 21
    assert table.names == YCBV_NAMES
    assert [c.class_id for c in table.classes] == list(range(21))
    assert {c.class_id for c in table.classes if c.symmetric} == SYMMETRIC
    assert table.points_file.endswith('data/ycbv/object_models.npz')
    for info in table.classes:
        assert info.model.endswith('.ply') and (repo_root / info.model).is_file()
    assert table.id_of('bowl') == 12
    assert default_class_table() == table


def test_class_table_round_trip(repo_root):
    table = default_class_table()
    again = ClassTable.from_dict(table.to_dict(), base_dir=repo_root)
    assert again == table


def test_unknown_class_names_the_known_ones():
    with pytest.raises(KeyError, match="unknown class 'teapot'; known: master_chef_can"):
        default_class_table().id_of('teapot')


def test_missing_class_table(tmp_path):
    with pytest.raises(FileNotFoundError, match='class table not found: .*nope.yaml'):
        load_class_table(tmp_path / 'nope.yaml')


@pytest.mark.parametrize('text, match', [
    ('classes: [unclosed', 'bad YAML in .*table.yaml'),
    ('dataset: x\n', 'class table needs a "classes" list'),
    ('- 1\n- 2\n', 'class table needs a "classes" list'),
    ('classes: []\n', 'class table is empty'),
    ('classes:\n  - {name: a}\n', r"bad class table row \{'name': 'a'\}"),
    ('classes:\n  - {id: 1, name: a}\n', 'class ids must be 0..C-1 in order; row 0 has id 1'),
    ('classes:\n  - {id: 0, name: 2bad}\n', "class name '2bad' is not a valid ROS topic"),
    ('classes:\n  - {id: 0, name: a}\n  - {id: 1, name: a}\n', 'class names must be unique'),
])
def test_bad_class_tables(tmp_path, text, match):
    path = tmp_path / 'table.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_class_table(path)


def test_load_npz_and_mesh(repo_root, ycbv_points):
    npz = repo_root / 'data' / 'ycbv' / 'object_models.npz'
    pts = load_model_points(npz, index=12)
    assert pts.dtype == np.float32 and pts.shape == (2048, 3)
    np.testing.assert_array_equal(pts, ycbv_points[12].astype(np.float32))
    np.testing.assert_allclose(load_model_points(npz, index=12, scale=1000.0), pts * 1000.0,
                               rtol=1e-6)
    mesh = repo_root / 'data' / 'ycbv' / 'meshes' / '024_bowl.ply'
    sampled = load_model_points(mesh, count=500, rng=np.random.default_rng(0))
    assert sampled.dtype == np.float32 and sampled.shape == (500, 3)
    # Samples of the mesh and the bundled point set describe the same object.
    assert abs(model_diameter(sampled) - model_diameter(pts)) < 0.01
    np.testing.assert_allclose(sampled.mean(0), pts.mean(0), atol=0.01)
    np.testing.assert_array_equal(load_model_points(mesh, count=500), load_model_points(
        mesh, count=500))


def test_load_model_errors(tmp_path, repo_root):
    npz = repo_root / 'data' / 'ycbv' / 'object_models.npz'
    with pytest.raises(ValueError, match=r"unsupported model file type '\.stl'"):
        load_model_points(tmp_path / 'm.stl')
    with pytest.raises(FileNotFoundError, match='model file not found: .*m.ply'):
        load_model_points(tmp_path / 'm.ply')
    with pytest.raises(ValueError, match=r'object index 21 out of range 0\.\.20'):
        load_model_points(npz, index=21)
    np.savez(tmp_path / 'other.npz', xyz=np.zeros((2, 3)))
    with pytest.raises(ValueError, match='has no "points" array'):
        load_model_points(tmp_path / 'other.npz')
    np.savez(tmp_path / 'flat.npz', points=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r'"points" must be \(K, N, >=3\)'):
        load_model_points(tmp_path / 'flat.npz')
    np.savez(tmp_path / 'nan.npz', points=np.full((1, 4, 3), np.nan))
    with pytest.raises(ValueError, match='holds no finite points'):
        load_model_points(tmp_path / 'nan.npz')


def test_load_object_models(repo_root):
    models = load_object_models(default_class_table())
    assert len(models) == 21
    assert [m.name for m in models] == YCBV_NAMES
    assert all(m.points.shape == (2048, 3) for m in models)
    assert [m.symmetric for m in models] == [i in SYMMETRIC for i in range(21)]
    with pytest.raises(TypeError, match='table must be a ClassTable'):
        load_object_models({'classes': []})


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_sample_mesh_surface_lies_on_the_box(dtype, rng):
    size = np.array([0.1, 0.2, 0.3])
    vertices, faces = _box_mesh(size)
    pts = sample_mesh_surface(vertices.astype(dtype), faces, 4000, rng)
    assert pts.shape == (4000, 3) and pts.dtype == np.float32
    # Distance to the box surface: on (or within float error of) some face, never inside.
    rel = np.abs(pts) - size / 2
    dist = np.abs(rel.max(1))
    assert dist.max() < 1e-6
    assert np.all(rel <= 1e-6)
    # Area-uniform: faces are hit in proportion to their area (xy faces: 0.02 of 0.22 m^2).
    on_z = np.abs(rel[:, 2]) < 1e-6
    area = 2 * (size[0] * size[1] + size[0] * size[2] + size[1] * size[2])
    assert abs(on_z.mean() - 2 * size[0] * size[1] / area) < 0.03


def test_sample_mesh_surface_errors(rng):
    vertices, faces = _box_mesh()
    with pytest.raises(ValueError, match='mesh has no triangles to sample'):
        sample_mesh_surface(vertices, np.zeros((0, 3)), 10, rng)
    with pytest.raises(ValueError, match='count must be positive, got 0'):
        sample_mesh_surface(vertices, faces, 0, rng)
    with pytest.raises(ValueError, match='mesh has zero surface area'):
        sample_mesh_surface(np.zeros((8, 3)), faces, 10, rng)
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        sample_mesh_surface(vertices, faces, 10, 0)


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_diameter_of_unit_cube(dtype, rng):
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=3)), dtype=dtype)
    assert model_diameter(corners) == pytest.approx(np.sqrt(3.0), rel=1e-7)
    # Many points (convex hull path) inside the cube plus its corners.
    cloud = np.vstack([rng.random((500, 3)), corners]).astype(dtype)
    assert model_diameter(cloud) == pytest.approx(np.sqrt(3.0), rel=1e-7)
    flat = np.c_[rng.random((100, 2)), np.zeros(100)]  # coplanar: hull fails, all points used
    d = np.sqrt(((flat[:, None] - flat[None]) ** 2).sum(-1)).max()
    assert model_diameter(flat) == pytest.approx(d)
    model = ObjectModel('cube', 0, corners, False)
    assert model.diameter == pytest.approx(np.sqrt(3.0), rel=1e-7)


def test_diameter_errors():
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\) with N > 0'):
        model_diameter(np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\)'):
        model_diameter(np.zeros((4, 2)))


def test_stack_model_points():
    a = ObjectModel('a', 0, np.arange(30, dtype=np.float32).reshape(10, 3), False)
    b = ObjectModel('b', 1, np.arange(12, dtype=np.float32).reshape(4, 3), True)
    out = stack_model_points([a, b])
    assert out.shape == (2, 4, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out[1], b.points)
    np.testing.assert_array_equal(out[0], a.points[[0, 3, 6, 9]])  # evenly spaced
    up = stack_model_points([a, b], count=6)
    np.testing.assert_array_equal(up[1], b.points[[0, 1, 2, 3, 0, 1]])  # cycles when short
    np.testing.assert_array_equal(stack_model_points([a, b]), out)  # deterministic


def test_subsample_evenly():
    from cloudaae_ros.data.object_models import subsample_evenly
    pts = np.arange(30, dtype=np.float64).reshape(10, 3)
    out = subsample_evenly(pts, 4)
    assert out.shape == (4, 3)
    np.testing.assert_array_equal(out[[0, -1]], pts[[0, -1]])
    assert subsample_evenly(pts, 0) is pts and subsample_evenly(pts, 10) is pts


def test_points_file_too_small_for_table(tmp_path):
    from cloudaae_ros.data.object_models import ClassTable, load_object_models
    np.savez(tmp_path / 'pts.npz', points=np.zeros((1, 8, 3), dtype=np.float32))
    table = ClassTable.from_dict({'points_file': str(tmp_path / 'pts.npz'), 'classes': [
        {'id': 0, 'name': 'a', 'model': ''}, {'id': 1, 'name': 'b', 'model': ''}]})
    with pytest.raises(ValueError, match=r'"points" must be \(K >= 2'):
        load_object_models(table)
    missing = ClassTable.from_dict({'points_file': str(tmp_path / 'nope.npz'),
                                    'classes': [{'id': 0, 'name': 'a', 'model': ''}]})
    with pytest.raises(FileNotFoundError, match='nope.npz'):
        load_object_models(missing)
