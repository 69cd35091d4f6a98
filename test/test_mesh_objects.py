# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mesh-only objects: checked meshes, posed without training, beside the network's classes."""

from dataclasses import replace

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.data.mesh_objects import (axis_symmetries, bop_mesh_objects, load_mesh_object,
                                            MeshObject)
from cloudaae_ros.evaluation.metrics import adds
from cloudaae_ros.geometry.rotations import geodesic_angle
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.resources import data_path

DRILL = str(data_path('ycbv', 'meshes', '035_power_drill.ply'))


def _write_mesh(path, vertices, triangles):
    import open3d as o3d
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, float)),
                                     o3d.utility.Vector3iVector(np.asarray(triangles)))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return str(path)


def test_load_mesh_object_checks_the_mesh(tmp_path):
    pts = load_mesh_object(MeshObject('drill', DRILL, 'm'))
    assert pts.shape == (2048, 3) and pts.dtype == np.float32
    with pytest.raises(FileNotFoundError, match='mesh file not found'):
        load_mesh_object(MeshObject('gone', str(tmp_path / 'gone.ply')))
    junk = tmp_path / 'junk.ply'
    junk.write_bytes(b'not a mesh at all')
    with pytest.raises(ValueError, match='unreadable or has no triangles'):
        load_mesh_object(MeshObject('junk', str(junk)))
    flat = _write_mesh(tmp_path / 'flat.ply', [[0, 0, 0], [100, 0, 0], [0, 100, 0]],
                       [[0, 1, 2]])
    with pytest.raises(ValueError, match='flat or degenerate'):
        load_mesh_object(MeshObject('flat', flat))
    with pytest.raises(ValueError, match='outside 0.01..3.0 m: wrong unit'):
        load_mesh_object(MeshObject('drill_mm', DRILL, 'mm'))  # a metre mesh read as mm
    with pytest.raises(ValueError, match='unit must be one of'):
        MeshObject('x', DRILL, 'inch')
    with pytest.raises(ValueError, match='mesh must be one of'):
        MeshObject('x', 'model.fbx')


def test_bop_mesh_objects_keep_symmetries():
    objects = bop_mesh_objects(data_path('real_video', 'models'))
    assert sorted(objects) == [1, 2, 3, 5]
    assert objects[1].name == 'obj_000001' and objects[1].unit == 'mm'
    assert all(o.symmetric is False for o in objects.values())  # models_info lists none


def _box_corners():
    """(8, 3) float64 corners of a 40 x 60 x 100 mm box centred on the origin, mm."""
    return np.array([[x, y, z] for x in (-20, 20) for y in (-30, 30) for z in (-50, 50)],
                    float)


@pytest.mark.parametrize('specs, turns', [
    (('half_turn_x', 'half_turn_y'), 3),  # closed: the half turn about z comes too
    (('half_turn_z', 'half_turn_y', 'half_turn_x', 'half_turn_x'), 3),
    (('half_turn_z',), 1)])
def test_axis_symmetries_give_a_closed_group_mapping_the_box_onto_itself(specs, turns):
    cont, disc = axis_symmetries(specs)
    assert cont == () and len(disc) == turns
    corners = _box_corners()
    rotations = [np.asarray(d).reshape(4, 4) for d in disc]
    for T in rotations:
        assert np.allclose(T[:3, 3], 0) and np.allclose(T[3], [0, 0, 0, 1])
        moved = corners @ T[:3, :3].T  # (8, 3)
        assert all(np.isclose(moved, c).all(axis=1).any() for c in corners)  # same corners
        assert geodesic_angle(T[:3, :3], np.eye(3)) == pytest.approx(np.pi)
        for U in rotations:  # closed under composition (the identity left out)
            prod = T[:3, :3] @ U[:3, :3]
            assert np.allclose(prod, np.eye(3)) or any(
                np.allclose(prod, V[:3, :3]) for V in rotations)


def test_axis_symmetries_of_a_can_and_the_refusals():
    cont, disc = axis_symmetries(['continuous_z', 'half_turn_x', 'half_turn_z'])
    assert cont == ({'axis': [0.0, 0.0, 1.0], 'offset': [0.0, 0.0, 0.0]},)
    (flip,) = disc  # the turn about z is in the continuous one; x and y flips are one twin
    assert np.allclose(np.asarray(flip).reshape(4, 4)[:3, :3], np.diag([1.0, -1.0, -1.0]))
    assert axis_symmetries([]) == ((), ())
    with pytest.raises(ValueError, match="unknown symmetry 'flip_z'; known: continuous_x"):
        axis_symmetries(['flip_z'])
    with pytest.raises(ValueError, match='at most one continuous symmetry axis, got x, z'):
        axis_symmetries(['continuous_z', 'continuous_x'])
    obj = MeshObject('can', DRILL, 'm', *axis_symmetries(['continuous_z']))
    info = obj.class_info(21)
    assert obj.symmetric and info.symmetric and np.allclose(info.symmetry_axis(), [0, 0, 1])


@pytest.fixture(scope='module')
def mesh_estimator():
    """The bundled model plus the drill's mesh as a mesh-only object."""
    with Estimator(EstimatorConfig(device='cpu', threads=1)) as est:
        est.set_objects([MeshObject('my_drill', DRILL, 'm')])
        yield est


def test_a_mesh_only_object_is_posed_without_the_network(mesh_estimator):
    est = mesh_estimator
    frame = next(iter(BopDataset(data_path('demo_sequence'), 'test').frames()))
    drill_class = est.class_table.id_of('power_drill')
    mine = est.class_table.id_of('my_drill')
    assert mine == est.network_classes == 21 and not est.uses_network(mine)
    (k,) = [i for i, (c, _m) in enumerate(frame_segments(frame)) if c == drill_class]
    gt = frame.gts[k]
    res = est.estimate_frame(frame.depth_raw, frame.K, [(mine, gt.mask_visib)],
                             depth_scale=frame.depth_scale)
    (e,) = res.estimates
    assert e.name == 'my_drill' and e.class_id == mine
    assert adds(e.R, e.t, gt.R, gt.t, est.model_points(mine)) < 0.01


def test_network_classes_still_use_the_network_beside_mesh_objects(mesh_estimator, frame):
    est = mesh_estimator
    res = est.estimate_frame(frame.depth_raw, frame.K, frame_segments(frame),
                             depth_scale=frame.depth_scale)
    assert len(res.estimates) == len(frame.gts)
    with pytest.raises(ValueError, match='is a mesh-only object'):
        est.predict(np.zeros((1, 256, 3)) + [0, 0, 0.8], [est.class_table.id_of('my_drill')])


def test_network_off_poses_a_class_from_its_mesh(mesh_estimator, frame):
    est = mesh_estimator
    segments = frame_segments(frame)
    off = est.reconfigure(replace(est.config, network_off=tuple(est.class_table.names[:21])))
    try:
        calls = []
        predict = off.predict
        off.predict = lambda *a: calls.append(1) or predict(*a)
        res = off.estimate_frame(frame.depth_raw, frame.K, segments,
                                 depth_scale=frame.depth_scale)
        assert not calls and len(res.estimates) == len(segments)
        errors = [adds(e.R, e.t, frame.gts[e.segment_index].R, frame.gts[e.segment_index].t,
                       off.model_points(e.class_id)) for e in res.estimates]
        assert np.median(errors) < 0.01
    finally:
        del off.predict
        off.reconfigure(replace(off.config, network_off=()))
    with pytest.raises(KeyError, match='unknown class'):
        est.reconfigure(replace(est.config, network_off=('no_such_class',)))


def test_a_bad_mesh_leaves_the_objects_in_place(mesh_estimator, tmp_path):
    est = mesh_estimator
    before = (est.class_table, est.mesh_objects)
    with pytest.raises(FileNotFoundError):
        est.set_objects([MeshObject('other', str(tmp_path / 'missing.obj'))])
    with pytest.raises(ValueError, match='unique'):
        est.set_objects([MeshObject('power_drill', DRILL, 'm')])  # a network class's name
    assert (est.class_table, est.mesh_objects) == before


def test_new_symmetries_of_the_same_object_replace_its_twins(mesh_estimator):
    est = mesh_estimator
    mine = est.class_table.id_of('my_drill')
    assert est.twins(mine).trivial  # cached for the asymmetric drill
    try:
        est.set_objects([MeshObject('my_drill', DRILL, 'm',
                                    *axis_symmetries(['half_turn_z']))])
        twins = est.twins(mine)
        assert not twins.trivial and len(twins.rotations) == 2
        assert est.class_table.classes[mine].symmetric
    finally:
        est.set_objects([MeshObject('my_drill', DRILL, 'm')])
    assert est.twins(mine).trivial


def test_an_unchanged_mesh_is_read_once(tmp_path, monkeypatch):
    import shutil
    import cloudaae_ros.data.mesh_objects as mo
    path = tmp_path / 'drill.ply'
    shutil.copy(DRILL, path)
    reads = []
    read = mo._read_and_check
    monkeypatch.setattr(mo, '_read_and_check', lambda *a: reads.append(1) or read(*a))
    first = load_mesh_object(MeshObject('a', str(path), 'm'))
    again = load_mesh_object(MeshObject('b', str(path), 'm'))
    np.testing.assert_array_equal(first, again)
    assert len(reads) == 1
    again[0] = 0.0  # a copy: the cache is not changed through it
    assert np.array_equal(load_mesh_object(MeshObject('c', str(path), 'm')), first)
    path.write_bytes(path.read_bytes())  # touched: read again
    import os
    os.utime(path, ns=(1, 1))
    load_mesh_object(MeshObject('d', str(path), 'm'))
    assert len(reads) == 2
