# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mesh objects matched to the network's classes by their surface, not their BOP obj_id.

The YCB-V meshes of ``data/ycbv_real_video/models`` (BOP, mm) match their own classes with a
gap under half the tolerance and no other class; the composite shapes numbered 1..6, a
moved or scaled drill are mesh-only. ``evaluate --objects`` keeps the network only for
matched objects, and a rendered set of shapes numbered from 1 scores the same with and
without ``--no-network``. The docs/objects.md folder recipe runs as written.
"""

import argparse
import json
from pathlib import Path
import re
import shutil

import numpy as np
import pytest

from node_driver import needs_model
from reference_ops import nearest_distances_naive, surface_gap_naive
from cloudaae_ros.data.class_matching import (_diameter, ClassMatch, describe_symmetries,
                                              match_network_classes, MATCH_TOLERANCE,
                                              nearest_distances, surface_gap,
                                              symmetries_agree, symmetry_warning)
from cloudaae_ros.data.mesh_objects import axis_symmetries, bop_mesh_objects, MeshObject
from cloudaae_ros.data.object_models import (default_class_table, load_object_models,
                                             model_diameter)
from cloudaae_ros.resources import data_path

REPO = Path(__file__).resolve().parents[1]
YCBV_MODELS = data_path('ycbv_real_video', 'models')
DEMO_MODELS = data_path('demo_sequence', 'models')


@pytest.fixture(scope='module')
def classes():
    """(ClassInfo rows, (2048, 3) model points) of the bundled YCB-V classes."""
    table = default_class_table()
    return table.classes, [m.points for m in load_object_models(table)]


def _write_mesh(path, vertices, triangles):
    import open3d as o3d
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, float)),
                                     o3d.utility.Vector3iVector(np.asarray(triangles)))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return str(path)


def _shapes_folder(folder, count=6, extra=None):
    """A BOP models folder of the composite shapes as obj 1..count (mm, no symmetries)."""
    from cloudaae_ros.data.composite_shapes import shape_meshes
    folder.mkdir(parents=True, exist_ok=True)
    info = {}
    for obj_id, (vertices, triangles) in enumerate(shape_meshes()[:count], 1):
        _write_mesh(folder / f'obj_{obj_id:06d}.ply', vertices * 1000.0, triangles)
        info[str(obj_id)] = {'diameter': 1000.0 * model_diameter(vertices)}
    info.update(extra or {})
    (folder / 'models_info.json').write_text(json.dumps(info))
    return folder


# -- the distances and their references ---------------------------------------------------
def test_nearest_distances_and_surface_gap_equal_their_references():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(60, 3)), rng.normal(size=(45, 3)) + [0.3, 0.0, 0.0]
    np.testing.assert_allclose(nearest_distances(a, b), nearest_distances_naive(a, b))
    for q in (50.0, 95.0, 100):
        assert surface_gap(a, b, q) == pytest.approx(surface_gap_naive(a, b, q), rel=1e-12)
    assert surface_gap(a, a) == 0.0
    pts = rng.normal(size=(300, 3))
    assert _diameter(pts) == pytest.approx(model_diameter(pts), rel=1e-12)
    with pytest.raises(ValueError, match=r'points must have shape \(N, 3\)'):
        nearest_distances(np.zeros((4, 2)), b)
    with pytest.raises(ValueError, match='reference must be finite'):
        nearest_distances(a, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match=r'percentile must be in \(0, 100\]'):
        surface_gap(a, b, 0)


# -- matching -----------------------------------------------------------------------------
def test_ycbv_meshes_match_their_own_class_and_no_other(classes):
    rows, points = classes
    objects = bop_mesh_objects(YCBV_MODELS)
    assert sorted(objects) == list(range(1, 22))
    matches = match_network_classes(objects, rows, points)
    assert {k: m.class_id for k, m in matches.items()} == {k: k - 1 for k in objects}
    assert all(isinstance(m, ClassMatch) and m.gap < MATCH_TOLERANCE / 2
               for m in matches.values())
    assert max(m.gap for m in matches.values()) == pytest.approx(0.0241, abs=5e-4)
    for obj_id in (1, 13, 16):  # without its own class: no other class is close
        rest = [i for i in range(len(rows)) if i != obj_id - 1]
        (match,) = match_network_classes({obj_id: objects[obj_id]}, [rows[i] for i in rest],
                                         [points[i] for i in rest]).values()
        assert match.info is None and match.gap > 2 * MATCH_TOLERANCE
    # the bundled four are the same meshes
    small = match_network_classes(bop_mesh_objects(data_path('real_video', 'models')),
                                  rows, points)
    assert {k: m.info.name for k, m in small.items()} == {
        1: 'master_chef_can', 2: 'cracker_box', 3: 'sugar_box', 5: 'mustard_bottle'}


def test_other_shapes_numbered_from_1_are_mesh_only_by_a_wide_margin(classes, tmp_path):
    rows, points = classes
    objects = bop_mesh_objects(_shapes_folder(tmp_path / 'models'))
    assert sorted(objects) == [1, 2, 3, 4, 5, 6]
    assert all(m.info is None for m in match_network_classes(objects, rows, points).values())
    # even with any diameter allowed, the nearest class is over 3.5 times the tolerance away
    anyone = match_network_classes(objects, rows, points, diameter_tolerance=0.999)
    assert all(m.info is None and m.gap > 3.5 * MATCH_TOLERANCE for m in anyone.values())
    assert min(m.gap for m in anyone.values()) == pytest.approx(0.179, abs=0.003)


def test_the_drill_moved_or_scaled_is_not_the_network_class(classes, tmp_path):
    import open3d as o3d
    rows, points = classes
    drill = o3d.io.read_triangle_mesh(str(DEMO_MODELS / 'obj_000015.ply'))
    v, t = np.asarray(drill.vertices), np.asarray(drill.triangles)
    objects = {name: MeshObject(name, _write_mesh(tmp_path / f'{name}.ply', verts, t))
               for name, verts in (('same', v), ('moved', v + [30.0, 0.0, 0.0]),
                                   ('scaled', v * 1.05))}
    matches = match_network_classes(objects, rows, points)
    assert matches['same'].info.name == 'power_drill'
    assert matches['moved'].info is None and matches['moved'].nearest == 'power_drill'
    assert matches['scaled'].info is None  # diameters 5 % apart


def test_match_refuses_bad_arguments(classes):
    rows, points = classes
    obj = MeshObject('drill', str(DEMO_MODELS / 'obj_000015.ply'))
    with pytest.raises(TypeError, match='objects must be a dict key -> MeshObject, got list'):
        match_network_classes([obj], rows, points)
    with pytest.raises(TypeError, match='objects must hold MeshObjects, got str'):
        match_network_classes({1: 'drill'}, rows, points)
    with pytest.raises(TypeError, match='classes must be ClassInfo rows, got str'):
        match_network_classes({1: obj}, ['power_drill'], points[:1])
    with pytest.raises(ValueError, match='one .* array per class: 21 classes, 20 arrays'):
        match_network_classes({1: obj}, rows, points[:20])
    with pytest.raises(ValueError, match=r'class_points\[0\] must have shape'):
        match_network_classes({1: obj}, rows[:1], [np.zeros((5, 2))])
    with pytest.raises(ValueError, match=r'tolerance must be a fraction in \(0, 1\), got 0'):
        match_network_classes({1: obj}, rows, points, tolerance=0)
    with pytest.raises(ValueError, match='diameter_tolerance must be a fraction'):
        match_network_classes({1: obj}, rows, points, diameter_tolerance=1.5)
    with pytest.raises(ValueError, match='count must be an int >= 64, got 10'):
        match_network_classes({1: obj}, rows, points, count=10)
    with pytest.raises(FileNotFoundError, match='mesh file not found'):
        match_network_classes({1: MeshObject('gone', '/nonexistent/gone.ply')}, rows, points)


# -- symmetries ---------------------------------------------------------------------------
def test_symmetries_agree_modulo_the_form_they_are_written_in(classes):
    rows, _ = classes
    by_name = {r.name: r for r in rows}
    bowl, box, can = by_name['bowl'], by_name['cracker_box'], by_name['master_chef_can']
    path = str(DEMO_MODELS / 'obj_000013.ply')
    flipped = ({'axis': [0, 0, -1], 'offset': [0, 0, 0]},)
    assert symmetries_agree(MeshObject('b', path, 'mm', flipped), bowl, 0.16)
    assert not symmetries_agree(MeshObject('b', path), bowl, 0.16)
    assert not symmetries_agree(MeshObject('b', path, 'mm', *axis_symmetries(
        ['continuous_x'])), bowl, 0.16)
    # the box's three half turns in another order agree; two of them do not
    turns = box.symmetries_discrete
    assert symmetries_agree(MeshObject('c', path, 'mm', (), turns[::-1]), box, 0.27)
    assert not symmetries_agree(MeshObject('c', path, 'mm', (), turns[:2]), box, 0.27)
    moved = []
    for turn in turns:  # 5 mm more along x: other twins
        m = np.array(turn).reshape(4, 4)
        m[0, 3] += 5.0
        moved.append(tuple(m.ravel()))
    assert not symmetries_agree(MeshObject('c', path, 'mm', (), tuple(moved)), box, 0.27)
    # the can's half turn about x is the same twin as one about y (a turn about z between)
    cont, half_y = can.symmetries_continuous, np.array(can.symmetries_discrete[0]).reshape(4, 4)
    half_y[:3, :3] = np.diag([-1.0, 1.0, -1.0])
    assert symmetries_agree(MeshObject('k', path, 'mm', cont, (tuple(half_y.ravel()),)), can,
                            0.17)
    with pytest.raises(TypeError, match='obj must be a MeshObject'):
        symmetries_agree('bowl', bowl)
    with pytest.raises(TypeError, match='info must be a ClassInfo'):
        symmetries_agree(MeshObject('b', path), 'bowl')


def test_symmetry_warning_names_object_class_both_sets_and_which_is_used(classes):
    rows, points = classes
    objects = bop_mesh_objects(DEMO_MODELS)  # models_info.json lists no symmetries
    matches = match_network_classes(objects, rows, points)
    assert matches[13].info.name == 'bowl' and not matches[13].symmetries_agree
    assert symmetry_warning(matches[13], 'class') == (
        "obj_000013 is network class bowl by its mesh, but its symmetries (none) differ from "
        "the class's (continuous about (0, 0, 1)); using the class bowl's")
    assert symmetry_warning(matches[13], 'object').endswith("; using obj_000013's own")
    assert symmetry_warning(matches[15], 'class') is None  # the drill: none on either side
    assert symmetry_warning(ClassMatch(objects[15]), 'class') is None  # mesh-only
    assert describe_symmetries(*axis_symmetries(['continuous_z', 'half_turn_x'])) == \
        'continuous about (0, 0, 1); 180 deg about (1, 0, 0)'
    with pytest.raises(ValueError, match="used must be 'class' or 'object', got 'both'"):
        symmetry_warning(matches[13], 'both')
    with pytest.raises(TypeError, match='match must be a ClassMatch'):
        symmetry_warning(None, 'class')


# -- evaluate and the docs recipe (the bundled model) ---------------------------------------
@pytest.fixture(scope='module')
def own_estimator():
    """A bundled-model Estimator of this module's own (set_objects / network_off change it)."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    with Estimator(EstimatorConfig(device='cpu', threads=1)) as est:
        yield est


@pytest.fixture(scope='module')
def mixed_folder(tmp_path_factory):
    """A BOP models folder: a shape as obj 1, the drill as obj 2, the bowl as obj 3."""
    folder = _shapes_folder(tmp_path_factory.mktemp('mixed') / 'models', count=1, extra={
        '2': {'diameter': 226.0}, '3': {'diameter': 161.0}})
    shutil.copy(DEMO_MODELS / 'obj_000015.ply', folder / 'obj_000002.ply')
    shutil.copy(DEMO_MODELS / 'obj_000013.ply', folder / 'obj_000003.ply')
    return str(folder)


@needs_model
def test_evaluate_keeps_the_network_only_for_matched_objects(own_estimator, mixed_folder,
                                                             capsys):
    from cloudaae_ros.commands.evaluate import _objects
    est = own_estimator
    classes = _objects(est, argparse.Namespace(objects=mixed_folder, no_network=False))
    assert classes == {2: 14, 3: 12, 1: 21}  # drill, bowl: the network's; the shape mesh-only
    assert list(est.class_table.names[21:]) == ['obj_000001'] and est.uses_network(14)
    err = capsys.readouterr().err
    assert f'3 objects of {mixed_folder}: obj_000002 -> power_drill (network), obj_000003 -> ' \
        'bowl (network); mesh only: obj_000001' in err
    assert err.count('warning: obj_000003 is network class bowl') == 1
    assert "using the class bowl's" in err and 'obj_000002 is network' not in err
    classes = _objects(est, argparse.Namespace(objects=mixed_folder, no_network=True))
    assert classes == {1: 21, 2: 22, 3: 23} and not any(est.uses_network(c) for c in range(24))
    err = capsys.readouterr().err
    assert "using obj_000003's own (--no-network)" in err
    assert 'all from their meshes (--no-network): obj_000001, obj_000002 (power_drill\'s ' \
        "model), obj_000003 (bowl's model)" in err


def _render_shapes_from_1(root, seed=4):
    """A tiny BOP set of three composite shapes numbered 1..3 (quarter-size images)."""
    from cloudaae_ros.data.bop_rendering import render_bop_dataset
    from cloudaae_ros.data.composite_shapes import shape_meshes
    from cloudaae_ros.data.scene_rendering import RenderConfig
    config = RenderConfig(objects_per_scene=(3, 3), seed=seed, class_ids=(0, 1, 2)).scaled(0.25)
    return render_bop_dataset(root, 1, 1, config, meshes=shape_meshes()[:3])


@needs_model
def test_shapes_numbered_from_1_score_as_with_no_network(own_estimator, tmp_path):
    from dataclasses import replace
    from cloudaae_ros.commands.evaluate import _objects
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    est = own_estimator
    summary = _render_shapes_from_1(tmp_path / 'shapes')
    assert summary['obj_ids'] == [1, 2, 3] and summary['instances'] >= 2
    dataset, poses = BopDataset(tmp_path / 'shapes', 'test'), []
    for no_network in (False, True):
        est.reconfigure(replace(est.config, network_off=()))
        args = argparse.Namespace(objects=str(tmp_path / 'shapes' / 'models'),
                                  no_network=no_network)
        classes = _objects(est, args)
        assert classes == {1: 21, 2: 22, 3: 23}  # none is the YCB-V class numbered alike
        result = evaluate_dataset(dataset, est, classes=classes)
        poses.append([(r.obj_id, r.R_est, r.t_est) for r in result.records])
    est.reconfigure(replace(est.config, network_off=()))
    for (k, R, t), (k2, R2, t2) in zip(*poses):
        assert k == k2 and np.allclose(R, R2) and np.allclose(t, t2)


@needs_model
def test_the_docs_folder_recipe_runs_as_written(monkeypatch):
    text = (REPO / 'docs' / 'objects.md').read_text()
    (code,) = [c for c in re.findall(r'```python\n(.*?)```', text, re.S)
               if 'bop_mesh_objects(' in c]
    monkeypatch.chdir(REPO)
    scope = {}
    exec(compile(code, 'docs/objects.md', 'exec'), scope)  # noqa: S102 - the docs' own code
    assert scope['classes'] == {1: 0, 2: 1, 3: 2, 5: 4} and scope['ids'] == []
