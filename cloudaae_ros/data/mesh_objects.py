# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mesh-only objects: objects known by a mesh file alone, posed without a trained network.

A :class:`MeshObject` names a mesh (PLY, OBJ or STL), its unit and its symmetries (BOP
``models_info.json`` form); :func:`load_mesh_object` checks it and samples its surface.
:func:`bop_mesh_objects` reads every object of a BOP ``models/`` folder
(``obj_XXXXXX.ply`` in millimetres, ``models_info.json`` with its ``symmetries_*``);
:func:`axis_symmetries` writes that form for symmetries about the mesh frame's axes.
Nothing is written beside the mesh.
"""

from dataclasses import dataclass
import json
from pathlib import Path

import numpy as np

from cloudaae_ros.data.object_models import ClassInfo, model_diameter, sample_mesh_surface

MESH_SUFFIXES = ('.ply', '.obj', '.stl')
DIAMETER_RANGE = (0.01, 3.0)  # metres: outside it the unit is probably wrong
UNITS = {'m': 1.0, 'cm': 0.01, 'mm': 0.001}
#: symmetries about the mesh frame's axes through its origin: a continuous turn, a half turn
AXIS_SYMMETRIES = tuple(f'{kind}_{axis}' for kind in ('continuous', 'half_turn')
                        for axis in 'xyz')
_AXES = {'x': (1.0, 0.0, 0.0), 'y': (0.0, 1.0, 0.0), 'z': (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class MeshObject:
    """An object given by its mesh.

    Attributes:
        name: object name (a ROS topic token: letters, digits, underscores).
        path: mesh file (.ply, .obj or .stl).
        unit: 'm', 'cm' or 'mm', the mesh's length unit.
        symmetries_continuous: BOP form, tuple of dicts with ``axis`` and ``offset`` (mm).
        symmetries_discrete: BOP form, tuple of 16-float 4x4 transforms (mm).
        symmetric: scored with ADD-S (default: whether any symmetry is listed).

    """

    name: str
    path: str
    unit: str = 'mm'
    symmetries_continuous: tuple = ()
    symmetries_discrete: tuple = ()
    symmetric: bool = None

    def __post_init__(self):
        """Validate the unit and the file type."""
        if self.unit not in UNITS:
            raise ValueError(f'object {self.name}: unit must be one of {", ".join(UNITS)}, '
                             f'got {self.unit!r}')
        if Path(self.path).suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f'object {self.name}: mesh must be one of '
                             f'{", ".join(MESH_SUFFIXES)}, got {Path(self.path).name!r}')
        if self.symmetric is None:
            object.__setattr__(self, 'symmetric', bool(self.symmetries_continuous or
                                                       self.symmetries_discrete))

    def class_info(self, class_id):
        """Return the ClassInfo row of this object as class ``class_id``."""
        return ClassInfo(int(class_id), self.name, str(self.path), bool(self.symmetric),
                         tuple(self.symmetries_continuous), tuple(self.symmetries_discrete))


_CACHE_SIZE = 64  # meshes whose sampled points are kept (24 KB each at 2048 points)
_cache = {}


def load_mesh_object(obj, count=2048, rng=None):
    """Read and check a mesh; sample its surface.

    Args:
        obj: MeshObject.
        count: points to sample.
        rng: numpy.random.Generator (default seeded with 0: the same points every time,
            kept in a small cache keyed by the file's path, size and modification time, so
            checking a mesh and then posing it reads it once).

    Returns:
        (count, 3) float32 surface points, metres, object frame.

    Raises:
        FileNotFoundError: the mesh file is missing.
        ValueError: unreadable, empty or flat mesh, or a diameter outside 1 cm .. 3 m
            (the wrong unit, most likely).

    """
    if not isinstance(obj, MeshObject):
        raise TypeError(f'obj must be a MeshObject, got {type(obj).__name__}')
    path = Path(obj.path)
    if not path.is_file():
        raise FileNotFoundError(f'object {obj.name}: mesh file not found: {path}')
    stat = path.stat()
    key = (str(path.resolve()), obj.unit, stat.st_mtime_ns, stat.st_size, int(count))
    if rng is None and key in _cache:  # the same file, unchanged: the same points
        return _cache[key].copy()
    points = _read_and_check(obj, path, count, rng)
    if rng is None:
        if len(_cache) >= _CACHE_SIZE:
            del _cache[next(iter(_cache))]  # the oldest entry
        _cache[key] = points.copy()
    return points


def _read_and_check(obj, path, count, rng):
    """Read the mesh at ``path``, sample it and check it (see :func:`load_mesh_object`)."""
    import open3d as o3d
    mesh = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * UNITS[obj.unit]  # (V, 3) m
    triangles = np.asarray(mesh.triangles, dtype=np.int64)  # (T, 3)
    if len(triangles) == 0 or len(vertices) == 0:
        raise ValueError(f'object {obj.name}: {path.name} is unreadable or has no triangles')
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f'object {obj.name}: {path.name} has non-finite vertices')
    try:
        points = sample_mesh_surface(vertices, triangles, count,
                                     np.random.default_rng(0) if rng is None else rng)
    except ValueError as exc:
        raise ValueError(f'object {obj.name}: {path.name}: {exc}') from exc
    diameter = model_diameter(points)
    lo, hi = DIAMETER_RANGE
    if not lo <= diameter <= hi:
        raise ValueError(f'object {obj.name}: diameter {diameter:.4g} m with unit '
                         f'{obj.unit!r} is outside {lo}..{hi} m: wrong unit?')
    spread = np.linalg.svd(points - points.mean(0), compute_uv=False)  # (3,) descending
    if spread[2] < 1e-3 * spread[0]:
        raise ValueError(f'object {obj.name}: {path.name} is flat or degenerate (no extent '
                         'across its thinnest axis)')
    return points


def bop_mesh_objects(models_dir, prefix='obj'):
    """Every object of a BOP models folder as a MeshObject (millimetres, symmetries kept).

    Args:
        models_dir: folder with ``models_info.json`` and ``obj_XXXXXX.ply``.
        prefix: object names are ``<prefix>_<obj_id>``.

    Returns:
        dict obj_id -> MeshObject, sorted by obj_id.

    """
    folder = Path(models_dir)
    info_path = folder / 'models_info.json'
    if not info_path.is_file():
        raise FileNotFoundError(f'models_info.json not found in {folder}')
    try:
        info = {int(k): v for k, v in json.loads(info_path.read_text()).items()}
    except (ValueError, AttributeError) as exc:
        raise ValueError(f'{info_path}: not a models_info.json ({exc})') from exc
    return {obj_id: MeshObject(f'{prefix}_{obj_id:06d}', str(folder / f'obj_{obj_id:06d}.ply'),
                               'mm', tuple(entry.get('symmetries_continuous') or ()),
                               tuple(entry.get('symmetries_discrete') or ()))
            for obj_id, entry in sorted(info.items())}


def _half_turn(axis):
    """(3, 3) float64 rotation by pi about a unit axis: 2 a a^T - I."""
    a = np.asarray(axis, dtype=np.float64)
    return 2.0 * np.outer(a, a) - np.eye(3)


def axis_symmetries(specs):
    """BOP-form symmetries about the mesh frame's axes through its origin.

    The discrete group is closed (half turns about x and y give the one about z too); with a
    continuous axis it keeps one transform per twin the turns about that axis do not give
    (a can's half turns about x and y are one twin).

    Args:
        specs: iterable of str from :data:`AXIS_SYMMETRIES`, e.g. ('continuous_z',
            'half_turn_x') for a can, ('half_turn_x', 'half_turn_y') for a box; at most one
            continuous axis.

    Returns:
        (symmetries_continuous, symmetries_discrete): tuple of dict ``axis`` / ``offset``
        (mm, zero) and tuple of 16-float row-major 4x4 transforms (mm, no translation),
        the identity left out, as ``models_info.json`` holds them.

    Raises:
        ValueError: an unknown spec, or two continuous axes.

    """
    specs = tuple(specs)
    unknown = [s for s in specs if s not in AXIS_SYMMETRIES]
    if unknown:
        raise ValueError(f'unknown symmetry {unknown[0]!r}; known: {", ".join(AXIS_SYMMETRIES)}')
    continuous = sorted({s[-1] for s in specs if s.startswith('continuous_')})
    if len(continuous) > 1:
        raise ValueError(f'at most one continuous symmetry axis, got {", ".join(continuous)}')
    group = [np.eye(3)]
    for axis in sorted({s[-1] for s in specs if s.startswith('half_turn_')}):
        step = _half_turn(_AXES[axis])
        for g in list(group):  # half turns about orthogonal axes commute: one pass closes
            if not any(np.allclose(step @ g, h) for h in group):
                group.append(step @ g)
    if continuous:  # one rotation per left coset g C of the turns C about the axis
        a, kept = np.asarray(_AXES[continuous[0]]), [np.eye(3)]
        for g in group:  # twins are R g turn (inference.symmetry): g C = h C iff g a = h a
            if not any(np.allclose(g @ a, h @ a) for h in kept):
                kept.append(g)
        group = kept
    discrete = tuple(tuple(np.block([[g, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
                           .ravel().tolist()) for g in group if not np.allclose(g, np.eye(3)))
    cont = tuple({'axis': list(_AXES[c]), 'offset': [0.0, 0.0, 0.0]} for c in continuous)
    return cont, discrete
