# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mesh-only objects in the pose_estimator node: parameters, labels, live changes.

The parameter tests check ``objects`` / ``objects_dir`` / ``network_off`` parsing, the mesh
checks and the label rules of :mod:`cloudaae_ros.ros.object_params`. The in-process tests run
the node with the real Estimator (bundled model) on frame 20 of data/demo_sequence (its
label image gives the drill its whole visible mask; in frame 0 another object's label covers
236 of its pixels):
the power drill (obj 15) relabelled to a value no network class has is posed as 'my_drill'
(its YCB-V mesh, subdivided to over 50k triangles) once a parameter change adds it; a bad
mesh is refused and the objects stay; removal takes the object and its publisher away. A
BOP models folder at start-up labels its objects by obj_id: an object whose mesh is a
network class's model (the drill as obj 40) answers with that class, another (the drill
moved 30 mm in its frame, as obj 1) with itself, mesh-only, though 1 is a network label.
"""

import json
import os
from pathlib import Path
import random
import shutil
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from node_driver import needs_model  # noqa: E402
from cloudaae_ros.data.bop_dataset import BopDataset  # noqa: E402
from cloudaae_ros.data.mesh_objects import MeshObject  # noqa: E402
from cloudaae_ros.evaluation.metrics import adds  # noqa: E402
from cloudaae_ros.resources import data_path  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402
from cloudaae_ros.ros import object_params as op  # noqa: E402
from cloudaae_ros.ros.parameters import ParameterError  # noqa: E402
from cloudaae_ros.ros.pose_estimator_node import (PoseEstimatorParams,  # noqa: E402
                                                  StartupError)

REPO = Path(__file__).resolve().parents[1]
DRILL = str(data_path('ycbv', 'meshes', '035_power_drill.ply'))
MODELS = data_path('demo_sequence', 'models')
NETWORK = tuple(f'class_{i}' for i in range(21))
#: the drill's label in the relabelled mask: no network class has it
MY_LABEL = 40


# -- parameters -------------------------------------------------------------------------------
def test_object_entries_parse_and_refuse():
    objects = op.parse_object_entries(['bracket:/data/bracket.stl:mm',
                                       ' part : /mnt/c:/x/part.OBJ : cm '])
    assert objects == (MeshObject('bracket', '/data/bracket.stl', 'mm'),
                       MeshObject('part', '/mnt/c:/x/part.OBJ', 'cm'))
    for bad in ('bracket', 'bracket:/a.stl', ':/a.stl:mm', 'b::mm'):
        with pytest.raises(ParameterError, match="'objects' entry .* must be 'name:path:unit'"):
            op.parse_object_entries([bad])
    with pytest.raises(ParameterError, match="name 'my part' must be letters"):
        op.parse_object_entries(['my part:/a.stl:mm'])
    with pytest.raises(ParameterError, match="unit must be one of m, cm, mm, got 'inch'"):
        op.parse_object_entries(['b:/a.stl:inch'])
    with pytest.raises(ParameterError, match='mesh must be one of .ply, .obj, .stl'):
        op.parse_object_entries(['b:/a.fbx:mm'])
    with pytest.raises(ParameterError, match="'objects' names 'b' twice"):
        op.parse_object_entries(['b:/a.stl:mm', 'b:/c.stl:mm'])
    with pytest.raises(ParameterError, match="'objects' entry 'nope'"):
        PoseEstimatorParams(objects=('nope',))
    with pytest.raises(ParameterError, match="'network_off' lists a class twice"):
        PoseEstimatorParams(network_off=('power_drill', 'power_drill'))
    with pytest.raises(ParameterError, match="'network_off' entry '' is not a class name"):
        PoseEstimatorParams(network_off=('',))
    params = PoseEstimatorParams(network_off=(' power_drill',))
    assert params.estimator_config().network_off == ('power_drill',)


def test_object_symmetries_parse_apply_and_refuse():
    sym = op.parse_object_symmetries([' pipe : continuous_z, half_turn_x ', 'plate:half_turn_x'])
    assert sorted(sym) == ['pipe', 'plate']
    assert sym['pipe'][0][0]['axis'] == [0.0, 0.0, 1.0] and len(sym['pipe'][1]) == 1
    objects, _ = op.mesh_objects(str(MODELS), [f'pipe:{DRILL}:m', f'bare:{DRILL}:m'],
                                 ['pipe:continuous_z,half_turn_x'])
    pipe, bare = objects[-2:]
    assert pipe.symmetric and pipe.symmetries_continuous == sym['pipe'][0]
    assert pipe.symmetries_discrete == sym['pipe'][1]
    assert not bare.symmetric and bare.symmetries_discrete == ()
    for bad in ('pipe', 'pipe:', ':half_turn_x', 'my pipe:half_turn_x'):
        with pytest.raises(ParameterError, match="'object_symmetries' entry .* must be "
                           "'name:spec"):
            op.parse_object_symmetries([bad])
    with pytest.raises(ParameterError, match="entry 'pipe:spin_z': unknown symmetry 'spin_z'"):
        op.parse_object_symmetries(['pipe:spin_z'])
    with pytest.raises(ParameterError, match='at most one continuous symmetry axis'):
        op.parse_object_symmetries(['pipe:continuous_x,continuous_y'])
    with pytest.raises(ParameterError, match="'object_symmetries' names 'pipe' twice"):
        op.parse_object_symmetries(['pipe:half_turn_x', 'pipe:half_turn_y'])
    with pytest.raises(ParameterError, match="'nope' is not an 'objects' entry; entries: pipe"):
        op.mesh_objects('', [f'pipe:{DRILL}:m'], ['nope:half_turn_x'])
    with pytest.raises(ParameterError, match="'obj_000015' is an objects_dir object; its "
                       'symmetries come from its models_info.json'):
        op.mesh_objects(str(MODELS), [], ['obj_000015:half_turn_x'])
    with pytest.raises(ParameterError, match="'object_symmetries' entry 'x:spin'"):
        PoseEstimatorParams(object_symmetries=('x:spin',))
    assert PoseEstimatorParams(object_symmetries=('x:half_turn_y',)).object_symmetries == (
        'x:half_turn_y',)


def test_objects_dir_and_entries_give_the_object_set(tmp_path):
    objects, bop_ids = op.mesh_objects(str(MODELS), [f'my_drill:{DRILL}:m'])
    assert [o.name for o in objects] == ['obj_000001', 'obj_000002', 'obj_000005',
                                         'obj_000013', 'obj_000015', 'my_drill']
    assert bop_ids == {'obj_000001': 1, 'obj_000002': 2, 'obj_000005': 5, 'obj_000013': 13,
                       'obj_000015': 15}
    assert objects[0].unit == 'mm' and objects[-1].unit == 'm'
    with pytest.raises(ParameterError, match="'objects_dir': .* is not a folder"):
        op.mesh_objects(str(tmp_path / 'gone'), [])
    with pytest.raises(ParameterError, match="'objects_dir': models_info.json not found"):
        op.mesh_objects(str(tmp_path), [])
    with pytest.raises(ParameterError, match="'objects' names obj_000015, an object of "
                       'objects_dir'):
        op.mesh_objects(str(MODELS), [f'obj_000015:{DRILL}:m'])
    assert op.mesh_objects('', []) == ((), {})


def test_bad_meshes_are_refused_naming_the_parameter(tmp_path):
    junk = tmp_path / 'junk.ply'
    junk.write_bytes(b'not a mesh')
    cases = [
        (MeshObject('gone', str(tmp_path / 'gone.stl')), "'objects': object gone: mesh file "
         'not found'),
        (MeshObject('junk', str(junk)), 'unreadable or has no triangles'),
        (MeshObject('drill_mm', DRILL, 'mm'), 'outside 0.01..3.0 m: wrong unit'),
        (MeshObject('class_3', DRILL, 'm'), "object 'class_3' has the name of a network class"),
    ]
    for obj, match in cases:
        with pytest.raises(ParameterError, match=match):
            op.check_objects((obj,), NETWORK)
    missing = MeshObject('obj_000007', str(tmp_path / 'obj_000007.ply'))
    with pytest.raises(ParameterError, match="'objects_dir': object obj_000007"):
        op.check_objects((missing,), NETWORK, folder_names={'obj_000007': 7})
    op.check_objects((missing,), NETWORK, known=(missing,))  # posed already: not read again
    op.check_objects((MeshObject('my_drill', DRILL, 'm'),), NETWORK)
    with pytest.raises(ParameterError, match="'network_off': 'nope' is not a network class"):
        op.check_network_off(('nope',), NETWORK)
    with pytest.raises(ParameterError, match="'my_drill' is a mesh-only object"):
        op.check_network_off(('my_drill',), NETWORK, (MeshObject('my_drill', DRILL, 'm'),))
    op.check_network_off(('class_0',), NETWORK)


def test_labels_network_first_then_obj_id_then_label_map():
    names = NETWORK + ('obj_000015', 'obj_000040', 'bracket')
    # objects_dir: obj 15 and 40 are mesh-only, obj 3's mesh is network class 7's model
    folder = {15: 'obj_000015', 40: 'obj_000040', 3: 'class_7'}
    default = {k: k - 1 for k in range(1, 22)}
    assert op.resolve_labels({}, NETWORK, 21) is None  # today's default: label L = class L-1
    assert op.resolve_labels({}, NETWORK, 21, {4: 'class_3'}) is None  # the default again
    assert op.resolve_labels({}, NETWORK, 21, {3: 'class_7'}) == {**default, 3: 7}
    labels = op.resolve_labels({}, names, 21, folder)
    # obj 15 takes label 15 from network class 14 (a mesh-only object, whatever its number),
    # obj 3 answers with network class 7; 'bracket' has no label until label_map gives one
    assert labels == {**default, 3: 7, 15: 21, 40: 22}
    assert op.unlabelled(labels, names, 21) == ['bracket']
    labels = op.resolve_labels({15: 'class_0', 50: 'bracket', 40: 'obj_000015'}, names, 21,
                               folder)
    assert labels == {3: 7, 15: 0, 50: 23, 40: 21}  # label_map wins; unlisted network labels go
    assert op.resolve_labels({7: 'bracket'}, names, 21, {}) == {7: 23}
    with pytest.raises(ParameterError, match="'label_map': unknown class 'nope'"):
        op.resolve_labels({1: 'nope'}, names, 21, folder)
    line = op.describe(names, 21, ('class_2',), labels)
    assert line == ('objects posed: 20 network classes, from their meshes: class_2 (by label: '
                    '3 -> class_7, 15 -> class_0); mesh only: obj_000015 (label 40), '
                    "obj_000040 (no label: add 'L:obj_000040' to label_map), bracket (label 50)")


class _ClassesOnly:
    """The parts of an Estimator that wanted_objects reads: the bundled classes' models."""

    def __init__(self):
        from cloudaae_ros.data.object_models import default_class_table, load_object_models
        self.class_table = default_class_table()
        self.network_classes = len(self.class_table)
        self.mesh_objects = ()
        self._points = [m.points for m in load_object_models(self.class_table)]

    def model_points(self, class_id):
        return self._points[class_id]

    def set_objects(self, objects):
        raise AssertionError('not called here')


def _write_shape(path, name='hook'):
    """Write composite shape ``name`` as a PLY in millimetres (a BOP model); return path."""
    import open3d as o3d
    from cloudaae_ros.data.composite_shapes import shape_mesh
    vertices, triangles = shape_mesh(name)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices * 1000.0),
                                     o3d.utility.Vector3iVector(triangles))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return str(path)


def test_objects_dir_objects_are_network_classes_by_their_mesh_not_their_obj_id(
        tmp_path, monkeypatch):
    info = json.loads((MODELS / 'models_info.json').read_text())
    models = tmp_path / 'models'
    models.mkdir()
    _write_shape(models / 'obj_000001.ply')  # not a YCB-V object, numbered 1
    shutil.copy(MODELS / 'obj_000015.ply', models / 'obj_000002.ply')  # the drill as obj 2
    shutil.copy(MODELS / 'obj_000013.ply', models / 'obj_000003.ply')  # the bowl as obj 3
    (models / 'models_info.json').write_text(json.dumps({'1': info['1'], '2': info['15'],
                                                         '3': info['13']}))
    monkeypatch.setattr(op, '_warned', set())
    warnings, estimator = [], _ClassesOnly()
    params = PoseEstimatorParams(objects_dir=str(models), objects=(f'my_drill:{DRILL}:m',))
    objects, folder = op.wanted_objects(estimator, params, warn=warnings.append)
    assert [o.name for o in objects] == ['obj_000001', 'my_drill']  # the entry stays mesh-only
    assert folder == {1: 'obj_000001', 2: 'power_drill', 3: 'bowl'}
    labels = op.estimator_labels(estimator, {}, folder, objects)
    assert labels == {**{k: k - 1 for k in range(1, 22)}, 1: 21, 2: 14, 3: 12}
    # the bowl's models_info.json lists no symmetry, the class a continuous one: warned once
    (text,) = warnings
    assert text == ('obj_000003 is network class bowl by its mesh, but its symmetries (none) '
                    "differ from the class's (continuous about (0, 0, 1)); using the class "
                    "bowl's")
    op.wanted_objects(estimator, params, check=False, warn=warnings.append)
    assert len(warnings) == 1
    labels = op.estimator_labels(estimator, {2: 'obj_000001'}, folder, objects)
    assert labels == {1: 21, 2: 21, 3: 12}  # label_map still overrides
    shutil.copy(DRILL, models / 'obj_000003.ply')  # a metre mesh in a millimetre folder
    with pytest.raises(ParameterError, match="'objects_dir': object obj_000003: .* wrong unit"):
        op.wanted_objects(estimator, params, check=False)


# -- in process ---------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def drill_frame():
    """(frame, drill gt): frame 20 of data/demo_sequence and the drill's (obj 15)."""
    frame = list(BopDataset(data_path('demo_sequence'), 'test').frames())[20]
    (gt,) = [g for g in frame.gts if g.obj_id == 15]
    return frame, gt


@pytest.fixture(scope='module')
def dense_drill(tmp_path_factory):
    """The drill's mesh subdivided to over 50k triangles (metres), as a PLY path."""
    import open3d as o3d
    mesh = o3d.io.read_triangle_mesh(DRILL).subdivide_midpoint(number_of_iterations=2)
    mesh.compute_triangle_normals()
    assert len(mesh.triangles) >= 50000
    path = tmp_path_factory.mktemp('mesh') / 'dense_drill.ply'
    o3d.io.write_triangle_mesh(str(path), mesh)
    return str(path)


def _messages(frame, sec, relabel=None):
    """Return the frame's three messages stamped ``sec`` s, mask labels mapped by relabel."""
    header = Header(frame_id='cam', stamp=Time(sec=int(sec),
                                               nanosec=int(round(sec % 1 * 1e9)) % 10**9))
    depth, info, mask = conv.frame_to_messages(frame, header)
    labels = conv.image_to_labels(mask)
    out = labels.copy()
    for old, new in (relabel or {}).items():
        out[labels == old] = new
    return depth, info, conv.labels_to_image(out.astype(np.uint16), header, '16UC1')


def _set(node, **values):
    """Call the node's parameter callback with ``values`` set at once; return the result."""
    return node._on_set_parameters([
        Parameter(k, Parameter.Type.STRING_ARRAY, v) if isinstance(v, list) and not v
        else Parameter(k, value=v) for k, v in values.items()])


@needs_model
def test_live_add_replace_refuse_and_remove(make_node, drill_frame, dense_drill, tmp_path,
                                            capfd):
    frame, gt = drill_frame
    node = make_node()
    relabel = {15: MY_LABEL}
    result = node.process(*_messages(frame, 10.0, relabel))
    assert len(result.estimates) == 4  # label 40 is nobody's yet
    assert 'my_drill' not in node.pub_class and len(node.estimator.class_table) == 21
    tracker = node.tracker
    # add: the change is checked at once, the publisher exists before the first pose
    res = _set(node, objects=[f'my_drill:{dense_drill}:m'], label_map=[f'{MY_LABEL}:my_drill'])
    assert res.successful, res.reason
    assert '/pose/my_drill' in {p.topic_name for p in node.publishers}
    result = node.process(*_messages(frame, 10.1, relabel))
    (e,) = result.estimates
    assert e.name == 'my_drill' and e.class_id == 21
    assert not node.estimator.uses_network(e.class_id)
    assert adds(e.R, e.t, gt.R, gt.t, node.estimator.model_points(21)) < 0.01
    assert node.tracker is not tracker and e.track_id > max(
        t.track_id for t in tracker.tracks)  # rebuilt, ids continue
    err = capfd.readouterr().err
    assert err.count('objects posed:') == 1
    assert 'objects posed: 21 network classes; mesh only: my_drill (label 40)' in err
    # bad meshes are refused with the reason; the node keeps its objects
    junk = tmp_path / 'junk.stl'
    junk.write_bytes(b'solid nothing\nendsolid nothing\n')
    posed = node.estimator.mesh_objects
    for entry, reason in ((f'my_drill:{tmp_path / "gone.ply"}:m', 'mesh file not found'),
                          (f'my_drill:{junk}:mm', 'unreadable or has no triangles'),
                          (f'my_drill:{DRILL}:mm', 'wrong unit'),
                          (f'power_drill:{DRILL}:m', 'has the name of a network class')):
        res = _set(node, objects=[entry])
        assert not res.successful and reason in res.reason, (entry, res.reason)
    res = _set(node, objects=[f'my_drill:{dense_drill}:m', f'junk:{junk}:mm'])
    assert not res.successful and 'object junk' in res.reason
    res = _set(node, objects=[])  # label_map still names it: set both at once
    assert not res.successful and "unknown class 'my_drill'" in res.reason
    assert node.params.objects == (f'my_drill:{dense_drill}:m',)
    (e,) = node.process(*_messages(frame, 10.2, relabel)).estimates
    assert e.name == 'my_drill' and node.estimator.mesh_objects is posed
    # replace: same name, another mesh file
    assert _set(node, objects=[f'my_drill:{DRILL}:m']).successful
    (e,) = node.process(*_messages(frame, 10.3, relabel)).estimates
    assert node.estimator.mesh_objects == (MeshObject('my_drill', DRILL, 'm'),)
    assert adds(e.R, e.t, gt.R, gt.t, node.estimator.model_points(21)) < 0.01
    # symmetries: only for an objects entry; they reach the class table at the next frame
    res = _set(node, object_symmetries=['other:half_turn_z'])
    assert not res.successful and "'other' is not an 'objects' entry" in res.reason
    assert _set(node, object_symmetries=['my_drill:half_turn_z']).successful
    node.process(*_messages(frame, 10.35, relabel))
    assert node.estimator.class_table.classes[21].symmetric
    assert len(node.estimator.mesh_objects[0].symmetries_discrete) == 1
    # remove: the object and its publisher go, the labels are the network's again
    assert _set(node, objects=[], label_map=[], object_symmetries=[]).successful
    result = node.process(*_messages(frame, 10.4, relabel))
    assert len(result.estimates) == 4 and 'my_drill' not in node.estimator.class_table.names
    assert 'my_drill' not in node.pub_class
    assert '/pose/my_drill' not in {p.topic_name for p in node.publishers}
    assert 'mesh only' not in capfd.readouterr().err.splitlines()[-1]


@needs_model
def test_network_off_live(make_node, drill_frame, capfd):
    frame, gt = drill_frame
    node = make_node(label_map=['15:power_drill'])
    res = _set(node, network_off=['nope'])
    assert not res.successful and "'network_off': 'nope' is not a network class" in res.reason
    assert _set(node, network_off=['power_drill']).successful
    calls = []
    predict = node.estimator.predict
    node.estimator.predict = lambda *a: calls.append(1) or predict(*a)
    (e,) = node.process(*_messages(frame, 3.0)).estimates
    assert not calls and node.estimator.config.network_off == ('power_drill',)
    assert e.name == 'power_drill'
    assert adds(e.R, e.t, gt.R, gt.t, node.estimator.model_points(e.class_id)) < 0.01
    assert 'from their meshes: power_drill' in capfd.readouterr().err


#: the drill moved by this in its own frame (mm): the same shape, not the network's model
SHIFT_MM = np.array([30.0, 0.0, 0.0])


@pytest.fixture
def drill_folder(tmp_path):
    """A BOP models folder: the drill as obj 40, the moved drill as obj 1, the mustard as 5."""
    import open3d as o3d
    models = tmp_path / 'models'
    models.mkdir()
    info = json.loads((MODELS / 'models_info.json').read_text())
    (models / 'models_info.json').write_text(json.dumps({'40': info['15'], '1': info['15'],
                                                         '5': info['5']}))
    shutil.copy(MODELS / 'obj_000015.ply', models / 'obj_000040.ply')
    shutil.copy(MODELS / 'obj_000005.ply', models / 'obj_000005.ply')
    mesh = o3d.io.read_triangle_mesh(str(MODELS / 'obj_000015.ply')).translate(SHIFT_MM)
    o3d.io.write_triangle_mesh(str(models / 'obj_000001.ply'), mesh)
    return str(models)


@needs_model
def test_objects_dir_labels_by_obj_id_at_start_up(make_node, drill_frame, drill_folder):
    frame, gt = drill_frame
    node = make_node(objects_dir=drill_folder)
    # obj 40 is the drill's network class, obj 5 the mustard's; the moved drill is mesh-only
    assert list(node.estimator.class_table.names[21:]) == ['obj_000001']
    assert 'obj_000001' in node.pub_class and 'obj_000040' not in node.pub_class
    assert node._label_ids == {**{k: k - 1 for k in range(1, 22)}, 1: 21, 40: 14}
    only_drill = {g.obj_id: 0 for g in frame.gts if g.obj_id != 15}
    (e,) = node.process(*_messages(frame, 5.0, {**only_drill, 15: 40})).estimates
    assert e.name == 'power_drill' and node.estimator.uses_network(e.class_id)
    assert adds(e.R, e.t, gt.R, gt.t, node.estimator.model_points(e.class_id)) < 0.01
    (e,) = node.process(*_messages(frame, 5.1, {**only_drill, 15: 1})).estimates
    assert e.name == 'obj_000001' and not node.estimator.uses_network(e.class_id)
    t_moved = gt.t - gt.R @ SHIFT_MM / 1000.0  # the moved mesh's frame in the camera
    assert adds(e.R, e.t, gt.R, t_moved, node.estimator.model_points(e.class_id)) < 0.01


@needs_model
def test_network_classes_posed_beside_mesh_objects(make_node, drill_frame, drill_folder):
    frame, _gt = drill_frame
    node = make_node(objects_dir=drill_folder)
    node._bad = lambda kind, text: (_ for _ in ()).throw(ValueError(text))  # fail loudly
    result = node.process(*_messages(frame, 5.0, {1: 0, 15: 1}))  # no can; the drill as 1
    network = node.estimator.class_table.names
    assert sorted(e.name for e in result.estimates) == sorted(
        ['obj_000001'] + [network[g.obj_id - 1] for g in frame.gts if g.obj_id not in (1, 15)])


def test_a_bad_mesh_stops_start_up(make_node, tmp_path):
    with pytest.raises(StartupError, match="'objects': object gone: mesh file not found"):
        make_node(objects=[f'gone:{tmp_path / "gone.ply"}:mm'])
    with pytest.raises(StartupError, match="'network_off': 'nope' is not a network class"):
        make_node(network_off=['nope'])
    with pytest.raises(StartupError, match="'objects_dir': .* is not a folder"):
        make_node(objects_dir=str(tmp_path / 'none'))


def test_a_bad_mesh_at_start_up_exits_1_with_one_line(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(100, 200)),
               RCUTILS_COLORIZED_OUTPUT='0', OMP_NUM_THREADS='1')
    proc = subprocess.run(
        [sys.executable, '-m', 'cloudaae_ros.ros.pose_estimator_node', '--ros-args', '-p',
         'device:=cpu', '-p', f"objects:=['my_drill:{DRILL}:mm']"], cwd=REPO, env=env,
        capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1 and 'Traceback' not in text, text
    lines = [line for line in text.splitlines() if 'cannot start:' in line]
    assert len(lines) == 1 and 'my_drill' in lines[0] and 'wrong unit' in lines[0], text
