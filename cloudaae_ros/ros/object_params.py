# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mesh-only objects of the pose estimator node: parameters to MeshObjects, labels to ids.

Parameters ``objects_dir`` (a BOP models folder), ``objects`` (``name:path:unit`` entries),
``object_symmetries`` (``name:spec[,spec]`` entries for the ``objects``) and ``network_off``
(network class names posed from their meshes) give the objects the node poses beside the
network's classes. An ``objects_dir`` object whose mesh is a network class's own model
(:func:`cloudaae_ros.data.class_matching.match_network_classes`: the surface, not the
obj_id, decides; every BOP dataset numbers from 1) is that network class; the others are
mesh-only. The mesh-only objects' class ids follow the network's: first the folder's by
obj_id (named ``obj_XXXXXX``), then the entries in order.

Labels of the mask image (:func:`resolve_labels`): without ``label_map`` label L is network
class L - 1 (L = 1 .. the network's classes). Every ``objects_dir`` object answers to the
label equal to its BOP obj_id unless ``label_map`` lists that label: with its network class
when its mesh matched one, else as the mesh-only object, also when the obj_id is a network
label (that label then no longer means network class L - 1). Labels the folder does not
use keep the default. An ``objects`` entry answers only to the labels ``label_map`` gives
it. A matched object whose ``models_info.json`` symmetries differ from its class's is
warned about once (the class's are used).

Nothing here imports rclpy; every refusal is a ParameterError naming the parameter.
"""

import dataclasses
from pathlib import Path
import re
import sys

from cloudaae_ros.data.class_matching import match_network_classes, symmetry_warning
from cloudaae_ros.data.mesh_objects import (AXIS_SYMMETRIES, axis_symmetries, bop_mesh_objects,
                                            load_mesh_object, MeshObject, UNITS)
from cloudaae_ros.ros.parameters import ParameterError

#: object names are ROS topic tokens (their poses go to ``pose/<name>``)
NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_warned = set()  # warnings given once per process (the node checks its objects often)


def parse_object_entries(entries):
    """Parse ``objects`` entries 'name:path:unit' (no file is read).

    Args:
        entries: iterable of str, e.g. ('bracket:/data/bracket.stl:mm',); the path may hold
            ':' (the name ends at the first, the unit follows the last).

    Returns:
        tuple of MeshObject (no symmetries listed: scored as asymmetric).

    Raises:
        ParameterError: an entry is not 'name:path:unit', a bad name, unit or file type,
            or a name repeats.

    """
    out, seen = [], set()
    for entry in entries:
        name, _, rest = str(entry).partition(':')
        path, sep, unit = rest.rpartition(':')
        name, path, unit = name.strip(), path.strip(), unit.strip()
        if not sep or not name or not path:
            raise ParameterError(f"parameter 'objects' entry {entry!r} must be "
                                 "'name:path:unit', e.g. 'bracket:/data/bracket.stl:mm'")
        if not NAME_RE.match(name):
            raise ParameterError(f"parameter 'objects' entry {entry!r}: name {name!r} must be "
                                 'letters, digits and underscores, starting with a letter')
        if unit not in UNITS:
            raise ParameterError(f"parameter 'objects' entry {entry!r}: unit must be one of "
                                 f'{", ".join(UNITS)}, got {unit!r}')
        if name in seen:
            raise ParameterError(f"parameter 'objects' names {name!r} twice")
        seen.add(name)
        try:
            out.append(MeshObject(name, path, unit))
        except ValueError as exc:
            raise ParameterError(f"parameter 'objects' entry {entry!r}: {exc}") from None
    return tuple(out)


def parse_network_off(entries):
    """Check ``network_off`` entries (class names; which ones exist is checked later).

    Returns:
        tuple of str, stripped.

    Raises:
        ParameterError: an empty or repeated name.

    """
    names = tuple(str(e).strip() for e in entries)
    for name in names:
        if not NAME_RE.match(name):
            raise ParameterError(f"parameter 'network_off' entry {name!r} is not a class name")
    if len(set(names)) != len(names):
        raise ParameterError("parameter 'network_off' lists a class twice")
    return names


def parse_object_symmetries(entries):
    """Parse ``object_symmetries`` entries 'name:spec[,spec...]' (no file is read).

    Args:
        entries: iterable of str, e.g. ('pipe:continuous_z,half_turn_x',
            'plate:half_turn_x,half_turn_y'); specs from
            :data:`cloudaae_ros.data.mesh_objects.AXIS_SYMMETRIES`, about the mesh frame's
            axes through its origin.

    Returns:
        dict name -> (symmetries_continuous, symmetries_discrete) in BOP form.

    Raises:
        ParameterError: an entry is not 'name:spec[,spec]', an unknown spec, two continuous
            axes, or a name that repeats.

    """
    out = {}
    for entry in entries:
        name, sep, rest = str(entry).partition(':')
        name = name.strip()
        specs = tuple(s.strip() for s in rest.split(',') if s.strip())
        if not sep or not NAME_RE.match(name) or not specs:
            raise ParameterError(f"parameter 'object_symmetries' entry {entry!r} must be "
                                 "'name:spec[,spec]', e.g. 'pipe:continuous_z,half_turn_x'; "
                                 f'specs: {", ".join(AXIS_SYMMETRIES)}')
        if name in out:
            raise ParameterError(f"parameter 'object_symmetries' names {name!r} twice")
        try:
            out[name] = axis_symmetries(specs)
        except ValueError as exc:
            raise ParameterError(f"parameter 'object_symmetries' entry {entry!r}: {exc}") \
                from None
    return out


def _with_symmetries(listed, symmetries, folder_names):
    """The ``objects`` entries with their ``object_symmetries`` (checked against the names)."""
    names = {o.name for o in listed}
    for name in symmetries:
        if name in folder_names:
            raise ParameterError(f"parameter 'object_symmetries': {name!r} is an objects_dir "
                                 'object; its symmetries come from its models_info.json')
        if name not in names:
            raise ParameterError(f"parameter 'object_symmetries': {name!r} is not an "
                                 f"'objects' entry; entries: {', '.join(sorted(names)) or '-'}")
    return tuple(dataclasses.replace(o, symmetries_continuous=symmetries[o.name][0],
                                     symmetries_discrete=symmetries[o.name][1], symmetric=None)
                 if o.name in symmetries else o for o in listed)


def mesh_objects(objects_dir, entries, symmetry_entries=()):
    """Return the node's mesh-only objects (reads ``models_info.json``, no mesh yet).

    Args:
        objects_dir: str, a BOP models folder ('' = none).
        entries: ``objects`` entries 'name:path:unit'.
        symmetry_entries: ``object_symmetries`` entries 'name:spec[,spec]' for ``entries``.

    Returns:
        (objects, bop_ids): tuple of MeshObject (the folder's by obj_id, then the
        entries), and dict object name -> BOP obj_id for the folder's objects.

    Raises:
        ParameterError: a missing folder or models_info.json, a bad entry, or a name used
            twice; a symmetry entry for a name that is not an ``objects`` entry.

    """
    folder = {}
    if objects_dir:
        if not Path(objects_dir).is_dir():
            raise ParameterError(f"parameter 'objects_dir': {objects_dir} is not a folder")
        try:
            folder = bop_mesh_objects(objects_dir)
        except (FileNotFoundError, ValueError) as exc:
            raise ParameterError(f"parameter 'objects_dir': {exc}") from None
    folder_names = {o.name for o in folder.values()}
    listed = parse_object_entries(entries)
    clash = sorted(folder_names & {o.name for o in listed})
    if clash:
        raise ParameterError(f"parameter 'objects' names {', '.join(clash)}, an object of "
                             'objects_dir already')
    listed = _with_symmetries(listed, parse_object_symmetries(symmetry_entries), folder_names)
    objects = tuple(folder.values()) + listed
    return objects, {o.name: obj_id for obj_id, o in folder.items()}


def check_objects(objects, network_names, known=(), folder_names=()):
    """Read and check every mesh not in ``known`` (as the estimator will).

    Args:
        objects: tuple of MeshObject.
        network_names: sequence of str, the network's class names (class ids 0..C-1).
        known: MeshObjects already checked (and posed): not read again.
        folder_names: names of the objects_dir objects (their errors name that
            parameter), e.g. the dict name -> obj_id of :func:`mesh_objects`.

    Raises:
        ParameterError: a name taken by a network class, or a missing, unreadable, empty,
            flat or wrongly scaled mesh (the message names the parameter and the object).

    """
    network = set(network_names)
    for obj in objects:
        where = 'objects_dir' if obj.name in folder_names else 'objects'
        if obj.name in network:
            raise ParameterError(f"parameter {where!r}: object {obj.name!r} has the name of a "
                                 'network class')
        if obj in known:
            continue
        try:
            load_mesh_object(obj)
        except (FileNotFoundError, ValueError) as exc:
            raise ParameterError(f'parameter {where!r}: {exc}') from None


def check_network_off(names, network_names, objects=()):
    """Check that every ``network_off`` name is a network class.

    Args:
        names: tuple of str (from :func:`parse_network_off`).
        network_names: sequence of str, the network's class names.
        objects: the mesh-only objects (named in the message when listed by mistake).

    Raises:
        ParameterError: a name that is not a network class.

    """
    mesh = {o.name for o in objects}
    for name in names:
        if name in mesh:
            raise ParameterError(f"parameter 'network_off': {name!r} is a mesh-only object; "
                                 'it is posed without the network already')
        if name not in network_names:
            raise ParameterError(f"parameter 'network_off': {name!r} is not a network class; "
                                 f'known: {", ".join(network_names)}')


def resolve_labels(label_map, class_names, network_classes, folder_labels=None):
    """Map label values to class ids (see the module docstring for the rules).

    Args:
        label_map: dict label -> class name (``label_map`` parsed).
        class_names: sequence of str, every class in class id order (network, then mesh).
        network_classes: int, the network's classes (ids 0 .. network_classes - 1).
        folder_labels: dict BOP obj_id -> class name of the objects_dir objects (a network
            class's name for those whose mesh is its model, see :func:`wanted_objects`),
            or None.

    Returns:
        dict label -> class id; or None when the labels are the default (no label map,
        no mesh-only object, no folder label other than L -> class L - 1).

    Raises:
        ParameterError: ``label_map`` names an unknown class.

    """
    names = list(class_names)
    ids = {name: i for i, name in enumerate(names)}
    default = {label: label - 1 for label in range(1, network_classes + 1)}
    out = {} if label_map else dict(default)
    for obj_id, name in sorted((folder_labels or {}).items()):
        if name in ids and obj_id not in (label_map or {}):
            out[obj_id] = ids[name]
    for label, name in (label_map or {}).items():
        if name not in ids:
            raise ParameterError(f"parameter 'label_map': unknown class {name!r}; known: "
                                 f'{", ".join(names)}')
        out[label] = ids[name]
    if not label_map and len(names) == network_classes and out == default:
        return None
    return out


def unlabelled(labels, class_names, network_classes):
    """Return the names of mesh-only objects no label maps to (never posed)."""
    taken = set((labels or {}).values())
    return [name for i, name in enumerate(class_names)
            if i >= network_classes and i not in taken]


def describe(class_names, network_classes, network_off, labels):
    """Return the one log line listing the objects posed now.

    Args:
        class_names: sequence of str, class id order.
        network_classes: int.
        network_off: tuple of str.
        labels: dict label -> class id, or None (label L is class L - 1).

    Returns:
        str: the network classes (and labels other than L -> class L - 1 that reach them,
        e.g. an objects_dir object matched to one), then the mesh-only objects and their
        labels.

    """
    names = list(class_names)
    by_id = {}
    for label, class_id in sorted((labels or {}).items()):
        by_id.setdefault(class_id, []).append(str(label))
    mesh = [f'{name} (label {"/".join(by_id[i])})' if i in by_id else
            f"{name} (no label: add 'L:{name}' to label_map)"
            for i, name in enumerate(names) if i >= network_classes]
    moved = [f'{label} -> {names[i]}' for label, i in sorted((labels or {}).items())
             if i < network_classes and label != i + 1]
    text = f'objects posed: {network_classes - len(network_off)} network classes'
    if network_off:
        text += f', from their meshes: {", ".join(network_off)}'
    if moved:
        text += f' (by label: {", ".join(moved)})'
    return text + (f'; mesh only: {", ".join(mesh)}' if mesh else '; no mesh-only objects')


# -- the node's estimator and these parameters --------------------------------------------
def network_names(estimator):
    """Return the network's class names of an estimator (class ids 0 .. network - 1)."""
    table = estimator.class_table
    return table.names[:getattr(estimator, 'network_classes', len(table))]


def wanted_objects(estimator, params, check=True, warn=None):
    """Return the mesh-only objects ``params`` ask of ``estimator``, checked.

    Args:
        estimator: the node's estimator (its network classes and mesh objects now).
        params: PoseEstimatorParams (objects_dir, objects, object_symmetries,
            network_off).
        check: read every mesh the estimator does not pose yet (as it will); the
            objects_dir meshes are read anyway (to match them to the network classes).
        warn: callable(str) for the symmetry warnings (e.g. the node logger's
            ``warning``; default: a line on stderr); each text is given once per process.

    Returns:
        (objects, folder_labels): tuple of MeshObject to pose from their meshes (the
        folder's whose mesh is no network class's model, by obj_id, then the entries), and
        dict BOP obj_id -> class name of every objects_dir object (the network class's
        name where its mesh is that class's model), for :func:`estimator_labels`.

    Raises:
        ParameterError: a bad folder, entry or mesh, a network_off name that is not a
            network class, or an estimator that cannot pose mesh-only objects.

    """
    objects, bop_ids = mesh_objects(params.objects_dir, params.objects,
                                    params.object_symmetries)
    network = network_names(estimator)
    check_network_off(params.network_off, network, objects)
    matched = network_matches(estimator, [o for o in objects if o.name in bop_ids], warn)
    objects = tuple(o for o in objects if o.name not in matched)
    if objects and not hasattr(estimator, 'set_objects'):
        raise ParameterError(f"parameters 'objects_dir' / 'objects': "
                             f'{type(estimator).__name__} cannot pose mesh-only objects')
    if check:
        check_objects(objects, network, getattr(estimator, 'mesh_objects', ()), bop_ids)
    return objects, {obj_id: matched.get(name, name) for name, obj_id in bop_ids.items()}


def network_matches(estimator, objects, warn=None):
    """Return name -> network class name of the objects whose mesh is that class's model.

    Args:
        estimator: has ``class_table``, ``network_classes`` and ``model_points(c)`` (an
            estimator without ``model_points`` matches nothing).
        objects: sequence of MeshObject (the objects_dir ones).
        warn: callable(str), see :func:`wanted_objects`.

    Raises:
        ParameterError: a missing or bad mesh (naming ``objects_dir``).

    """
    count = getattr(estimator, 'network_classes', len(estimator.class_table))
    if not objects or not hasattr(estimator, 'model_points'):
        return {}
    try:
        matches = match_network_classes({o.name: o for o in objects},
                                        estimator.class_table.classes[:count],
                                        [estimator.model_points(c) for c in range(count)])
    except (FileNotFoundError, ValueError) as exc:
        raise ParameterError(f"parameter 'objects_dir': {exc}") from None
    for match in matches.values():
        text = symmetry_warning(match, 'class')
        if text and text not in _warned:
            _warned.add(text)
            (warn or _stderr)(text)
    return {name: m.info.name for name, m in matches.items() if m.info is not None}


def _stderr(text):
    """Print a warning line on stderr."""
    print(f'warning: {text}', file=sys.stderr, flush=True)


def estimator_labels(estimator, label_map, folder_labels, objects=None):
    """Return label -> class id for ``estimator`` (None: label L is class L - 1).

    Args:
        estimator: the node's estimator.
        label_map: dict label -> class name (``label_map`` parsed).
        folder_labels: dict BOP obj_id -> class name of the objects_dir objects (from
            :func:`wanted_objects`).
        objects: the mesh-only objects to resolve against (default: the estimator's now).

    Raises:
        ParameterError: ``label_map`` names an unknown class.

    """
    names = list(estimator.class_table.names) if objects is None else \
        list(network_names(estimator)) + [o.name for o in objects]
    network = getattr(estimator, 'network_classes', len(estimator.class_table))
    return resolve_labels(label_map, names, network, folder_labels)


def describe_estimator(estimator, network_off, labels):
    """Return the 'objects posed:' line of ``estimator`` (see :func:`describe`)."""
    table = estimator.class_table
    if labels is None:
        labels = {label: label - 1 for label in range(1, len(table) + 1)}
    return describe(table.names, getattr(estimator, 'network_classes', len(table)),
                    network_off, labels)
