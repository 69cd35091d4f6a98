# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Which mesh objects are a network's classes: matched by the object's surface, not its number.

Every BOP dataset numbers its objects from 1, so an obj_id says nothing about which network
class (if any) an object is. :func:`match_network_classes` gives an object a network class
only when its mesh is that class's own model: the diameters agree within
:data:`DIAMETER_TOLERANCE` and the symmetric 95th-percentile nearest-point gap
(:func:`surface_gap`) between :data:`MATCH_POINTS` surface samples of the mesh and the class's
model points, both in their object frames, is at most :data:`MATCH_TOLERANCE` of the
diameter. Any class may match (not only obj_id - 1); a mesh in another frame, at another
scale or of another shape is mesh-only.

Measured on the repository's data (``test/test_class_matching.py`` checks the bundled four):
the 21 simplified YCB-V meshes of ``../shared/data/ycbv_real_video/models`` (those of
``data/real_video/models`` among them) against the bundled classes' points are 0.92-2.41 %
of the diameter from their own class (diameters within 0.64 %) and at least 9.46 % from any
other class (12.3 % from one whose diameter agrees); the six composite shapes of
``data.composite_shapes`` are at least 17.9 % from every class. The 5 % tolerance is 2.1
times the worst own gap, 1.9 times below the nearest other class and 3.6 times below the
nearest shape. Matching 21 meshes takes about 2 s the first time (reading and sampling
them), a few milliseconds again (results are kept per mesh file and class points).

:func:`symmetries_agree` and :func:`symmetry_warning` say when a matched object's
``models_info.json`` symmetries differ from the class's.
"""

from dataclasses import dataclass
import hashlib
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree, ConvexHull
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from cloudaae_ros.data.mesh_objects import load_mesh_object, MeshObject
from cloudaae_ros.data.object_models import ClassInfo, model_diameter

#: the largest symmetric 95th-percentile nearest-point gap of a match, fraction of diameter
MATCH_TOLERANCE = 0.05
#: the largest relative difference of the two diameters of a match
DIAMETER_TOLERANCE = 0.02
#: surface points sampled from an object's mesh to match it
MATCH_POINTS = 8192
GAP_PERCENTILE = 95.0
_ROTATION_ATOL = 1e-2  # symmetry rotations: entries of R this close are the same turn
_MEMO_SIZE = 256  # (mesh file, classes) -> (class index or None, gap): a node re-checks often
_memo = {}


@dataclass(frozen=True)
class ClassMatch:
    """The network class a mesh object is, or None.

    Attributes:
        obj: the MeshObject.
        info: ClassInfo of the network class whose model the mesh is, or None (mesh-only).
        gap: float, :func:`surface_gap` to ``nearest`` as a fraction of the larger diameter
            (``inf`` when no class's diameter agrees).
        nearest: str, the name of the class with the smallest gap among those whose
            diameter agrees, or None.
        symmetries_agree: with a class, whether the object's symmetries are the class's
            (:func:`symmetries_agree`); True without one.

    """

    obj: MeshObject
    info: ClassInfo = None
    gap: float = math.inf
    nearest: str = None
    symmetries_agree: bool = True

    @property
    def class_id(self):
        """The matched class id, or None (mesh-only)."""
        return None if self.info is None else self.info.class_id


def _points(name, points):
    """(N, 3) float64 finite points, or ValueError naming ``name``."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f'{name} must have shape (N, 3) with N > 0, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be finite')
    return arr


def nearest_distances(points, reference, tree=None):
    """Distance from each point to its nearest reference point.

    Args:
        points: (N, 3) float, metres.
        reference: (M, 3) float, metres.
        tree: optional scipy cKDTree of ``reference`` (built when None).

    Returns:
        (N,) float64, metres.

    """
    pts, ref = _points('points', points), _points('reference', reference)
    tree = cKDTree(ref) if tree is None else tree
    return tree.query(pts)[0].astype(np.float64)


def surface_gap(a, b, percentile=GAP_PERCENTILE, trees=(None, None)):
    """Symmetric percentile nearest-point gap of two point sets.

    Args:
        a: (N, 3) float, metres.
        b: (M, 3) float, metres, the same frame as ``a``.
        percentile: float in (0, 100].
        trees: optional (cKDTree of a, cKDTree of b).

    Returns:
        float, metres: the larger of the ``percentile``-th percentiles of the a -> b and
        b -> a nearest-point distances.

    """
    if isinstance(percentile, bool) or not isinstance(percentile, (int, float)) or \
            not 0 < percentile <= 100:
        raise ValueError(f'percentile must be in (0, 100], got {percentile!r}')
    return float(max(np.percentile(nearest_distances(a, b, trees[1]), percentile),
                     np.percentile(nearest_distances(b, a, trees[0]), percentile)))


def _diameter(points):
    """Diameter (metres) of (N, 3) float64 points: their hull's farthest pair.

    The same value as ``object_models.model_diameter``, several times faster on the hull's
    hundreds of vertices (``scipy.spatial.distance.pdist``).
    """
    try:
        points = points[ConvexHull(points).vertices]
    except Exception:  # noqa: BLE001 - degenerate (flat) sets: all points
        return model_diameter(points)
    return float(pdist(points).max())


def _check_tolerance(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
        raise ValueError(f'{name} must be a fraction in (0, 1), got {value!r}')


def _check_classes(classes, class_points):
    """Return (classes tuple, class points list (C, N_c, 3) float64) checked."""
    classes = tuple(classes)
    for info in classes:
        if not isinstance(info, ClassInfo):
            raise TypeError(f'classes must be ClassInfo rows, got {type(info).__name__}')
    points = [_points(f'class_points[{i}]', p) for i, p in enumerate(class_points)]
    if len(points) != len(classes):
        raise ValueError(f'class_points must hold one (N, 3) array per class: {len(classes)} '
                         f'classes, {len(points)} arrays')
    return classes, points


def match_network_classes(objects, classes, class_points, tolerance=MATCH_TOLERANCE,
                          diameter_tolerance=DIAMETER_TOLERANCE, count=MATCH_POINTS):
    """Match mesh objects to the network classes whose own model their mesh is.

    Args:
        objects: dict key -> MeshObject (e.g. obj_id -> MeshObject of
            :func:`cloudaae_ros.data.mesh_objects.bop_mesh_objects`).
        classes: sequence of ClassInfo, the network's classes.
        class_points: sequence of (N_c, 3) float model points per class, metres, object
            frame (e.g. ``Estimator.model_points(c)``).
        tolerance: the largest :func:`surface_gap` of a match, fraction of the diameter.
        diameter_tolerance: the largest relative difference of the diameters of a match.
        count: surface points sampled from each mesh (seeded: the same every time).

    Returns:
        dict key -> ClassMatch, in the order of ``objects``; a class may match several
        objects, and an object matches the class of the smallest gap.

    Raises:
        TypeError: ``objects`` is not a dict of MeshObject, or a class is not a ClassInfo.
        ValueError: bad points or tolerances; a bad mesh (see ``load_mesh_object``).
        FileNotFoundError: a missing mesh.

    """
    if not isinstance(objects, dict):
        raise TypeError(f'objects must be a dict key -> MeshObject, got '
                        f'{type(objects).__name__}')
    for obj in objects.values():
        if not isinstance(obj, MeshObject):
            raise TypeError(f'objects must hold MeshObjects, got {type(obj).__name__}')
    _check_tolerance('tolerance', tolerance)
    _check_tolerance('diameter_tolerance', diameter_tolerance)
    if isinstance(count, bool) or not isinstance(count, int) or count < 64:
        raise ValueError(f'count must be an int >= 64, got {count!r}')
    classes, points = _check_classes(classes, class_points)
    digest = hashlib.sha1(repr((tolerance, diameter_tolerance, count)).encode())
    for p in points:
        digest.update(np.ascontiguousarray(p).tobytes())
    state = {'points': points, 'diameters': None, 'trees': {}}
    out = {}
    for key, obj in objects.items():
        pts = load_mesh_object(obj, count=count).astype(np.float64)  # checks the mesh
        stat = Path(obj.path).stat()
        memo_key = (str(Path(obj.path).resolve()), obj.unit, stat.st_mtime_ns, stat.st_size,
                    digest.hexdigest())
        if memo_key not in _memo:
            if len(_memo) >= _MEMO_SIZE:
                del _memo[next(iter(_memo))]  # the oldest entry
            _memo[memo_key] = _nearest_class(pts, state, diameter_tolerance)
        best, gap, diameter = _memo[memo_key]
        out[key] = _match(obj, classes, best, gap, diameter, tolerance)
    return out


def _nearest_class(pts, state, diameter_tolerance):
    """(class index or None, gap, diameter m) of an object's (count, 3) surface points.

    ``state`` holds the class points and, built on first use, their diameters and trees.
    """
    points = state['points']
    if state['diameters'] is None:
        state['diameters'] = [_diameter(p) for p in points]
    diameter, own = _diameter(pts), cKDTree(pts)
    best, best_gap = None, math.inf
    for c, class_diameter in enumerate(state['diameters']):
        scale = max(diameter, class_diameter)
        if abs(diameter - class_diameter) > diameter_tolerance * scale:
            continue
        if c not in state['trees']:
            state['trees'][c] = cKDTree(points[c])
        gap = surface_gap(pts, points[c], trees=(own, state['trees'][c])) / scale
        if gap < best_gap:
            best, best_gap = c, gap
    return best, best_gap, diameter


def _match(obj, classes, best, gap, diameter, tolerance):
    """The ClassMatch of ``obj`` given its nearest class index ``best`` and its gap."""
    if best is None or gap > tolerance:
        return ClassMatch(obj, None, gap, None if best is None else classes[best].name)
    info = classes[best]
    return ClassMatch(obj, info, gap, info.name, symmetries_agree(obj, info, diameter))


def _continuous(entries):
    """[(axis (3,) unit, offset (3,) mm)] of BOP continuous symmetries."""
    out = []
    for e in entries:
        axis = np.asarray(e['axis'], dtype=np.float64)
        out.append((axis / np.linalg.norm(axis),
                    np.asarray(e.get('offset', (0.0, 0.0, 0.0)), dtype=np.float64)))
    return out


def _same_axis(a, b, tol_mm):
    """Whether two continuous symmetries turn about the same line (either direction)."""
    (axis_a, off_a), (axis_b, off_b) = a, b
    return abs(float(axis_a @ axis_b)) > 1 - 1e-4 and \
        float(np.linalg.norm(np.cross(off_a - off_b, axis_a))) <= tol_mm


def _twins(discrete, axes):
    """(K, 4, 4) transforms of ``discrete``, the ones a turn about ``axes`` gives dropped."""
    out = [np.asarray(s, dtype=np.float64).reshape(4, 4) for s in discrete]
    return [g for g in out if not _same_twin(g, np.eye(4), axes, math.inf)]


def _same_twin(g, h, axes, tol_mm):
    """Whether transforms g and h (4x4, mm) give the same twin (modulo turns about axes)."""
    if float(np.abs(g[:3, 3] - h[:3, 3]).max()) > tol_mm:
        return False
    rel = g[:3, :3].T @ h[:3, :3]
    if axes:  # with a continuous axis a, g C = h C iff g^T h a = a
        return all(np.allclose(rel @ a, a, atol=_ROTATION_ATOL) for a, _ in axes)
    return bool(np.allclose(rel, np.eye(3), atol=_ROTATION_ATOL))


def symmetries_agree(obj, info, diameter=0.0):
    """Whether a mesh object lists the same symmetries as a class.

    Continuous symmetries agree when they turn about the same lines (either direction,
    offsets within the translation tolerance); discrete ones when each transform of one
    has a partner in the other giving the same twin (rotations within 0.01 per entry,
    modulo a turn about a shared continuous axis; translations within 1 % of the diameter,
    at least 1 mm).

    Args:
        obj: MeshObject (BOP form, mm).
        info: ClassInfo (BOP form, mm).
        diameter: float, metres (sets the translation tolerance).

    Returns:
        bool.

    """
    if not isinstance(obj, MeshObject):
        raise TypeError(f'obj must be a MeshObject, got {type(obj).__name__}')
    if not isinstance(info, ClassInfo):
        raise TypeError(f'info must be a ClassInfo, got {type(info).__name__}')
    tol_mm = max(1.0, 10.0 * float(diameter))  # 1 % of the diameter in mm
    axes_a, axes_b = _continuous(obj.symmetries_continuous), \
        _continuous(info.symmetries_continuous)
    if len(axes_a) != len(axes_b) or not all(any(_same_axis(a, b, tol_mm) for b in axes_b)
                                             for a in axes_a):
        return False
    twins_a, twins_b = _twins(obj.symmetries_discrete, axes_a), \
        _twins(info.symmetries_discrete, axes_b)
    covered = all(any(_same_twin(g, h, axes_a, tol_mm) for h in twins_b) for g in twins_a)
    return covered and all(any(_same_twin(h, g, axes_a, tol_mm) for g in twins_a)
                           for h in twins_b)


def describe_symmetries(continuous, discrete):
    """Return a short text of BOP-form symmetries, e.g. 'continuous about (0, 0, 1)'.

    Args:
        continuous: tuple of dict ``axis`` / ``offset`` (mm).
        discrete: tuple of 16-float 4x4 transforms (mm).

    Returns:
        str ('none' without any).

    """
    parts = [f'continuous about {_vector(axis)}' for axis, _ in _continuous(continuous)]
    for s in discrete:
        rotvec = Rotation.from_matrix(np.asarray(s, dtype=np.float64).reshape(4, 4)[:3, :3]) \
            .as_rotvec()
        angle = float(np.linalg.norm(rotvec))
        if angle > 1e-6:
            parts.append(f'{math.degrees(angle):.0f} deg about {_vector(rotvec / angle)}')
    return '; '.join(parts) or 'none'


def _vector(v):
    """'(x, y, z)' with up to two decimals (no negative zero)."""
    return '(' + ', '.join(f'{round(float(x), 2) + 0.0:g}' for x in v) + ')'


def symmetry_warning(match, used):
    """Return the warning for a matched object whose symmetries differ, or None.

    Args:
        match: ClassMatch.
        used: 'class' (the network class's symmetries are used) or 'object' (the
            object's own, from its models_info.json).

    Returns:
        str naming the object, the class, both symmetry sets and which is used; None when
        the object has no class or its symmetries agree.

    """
    if not isinstance(match, ClassMatch):
        raise TypeError(f'match must be a ClassMatch, got {type(match).__name__}')
    if used not in ('class', 'object'):
        raise ValueError(f"used must be 'class' or 'object', got {used!r}")
    if match.info is None or match.symmetries_agree:
        return None
    obj, info = match.obj, match.info
    which = f"the class {info.name}'s" if used == 'class' else f"{obj.name}'s own"
    return (f'{obj.name} is network class {info.name} by its mesh, but its symmetries ('
            f'{describe_symmetries(obj.symmetries_continuous, obj.symmetries_discrete)}) '
            f'differ from the class\'s ('
            f'{describe_symmetries(info.symmetries_continuous, info.symmetries_discrete)}); '
            f'using {which}')
