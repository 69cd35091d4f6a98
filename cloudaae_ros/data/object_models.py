# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object models and the class table: loading, surface sampling, diameter, symmetry."""

from dataclasses import dataclass
from pathlib import Path
import re

import numpy as np

from cloudaae_ros.resources import load_yaml, share_directory

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
MODEL_SUFFIXES = ('.ply', '.obj', '.pcd', '.npz')


@dataclass(frozen=True)
class ClassInfo:
    """One row of the class table.

    Attributes:
        class_id: network class index, 0 .. C-1.
        name: class name, usable as a ROS topic token.
        model: path of the model file (mesh, point cloud, or ``object_models.npz``).
        symmetric: whether the object is scored with ADD-S.
        symmetries_continuous: BOP ``models_info.json`` form: tuple of dicts with ``axis``
            (3,) unit vector and ``offset`` (3,) millimetres, object frame.
        symmetries_discrete: BOP form: tuple of 16-float row-major 4x4 transforms
            (translation in millimetres), the identity not listed.

    """

    class_id: int
    name: str
    model: str
    symmetric: bool
    symmetries_continuous: tuple = ()
    symmetries_discrete: tuple = ()

    def __post_init__(self):
        """Validate and normalise the symmetry lists (BOP models_info.json form)."""
        cont = tuple(_continuous_symmetry(s, self.name)
                     for s in (self.symmetries_continuous or ()))
        disc = tuple(_discrete_symmetry(s, self.name)
                     for s in (self.symmetries_discrete or ()))
        object.__setattr__(self, 'symmetries_continuous', cont)
        object.__setattr__(self, 'symmetries_discrete', disc)
        if len(cont) > 1:
            raise ValueError(f'class {self.name}: at most one continuous symmetry axis is '
                             f'supported, got {len(cont)}')

    def symmetry_rotations(self):
        """Rotations of the discrete symmetries, the identity first.

        Returns:
            (K, 3, 3) float64, K = 1 + len(symmetries_discrete).

        """
        return self._symmetry_transforms()[:, :3, :3]

    def symmetry_offsets(self):
        """Translations of the discrete symmetries, the identity's zero first.

        ``x -> S x + s`` maps the model onto itself, so the pose ``(R S, t + R s)`` shows the
        same surface as ``(R, t)``.

        Returns:
            (K, 3) float64, metres (the BOP form stores millimetres), K as
            :meth:`symmetry_rotations`.

        """
        return self._symmetry_transforms()[:, :3, 3] / 1e3

    def _symmetry_transforms(self):
        """(K, 4, 4) float64 BOP-form transforms (millimetres), the identity first."""
        return np.stack([np.eye(4)] + [np.asarray(s, dtype=np.float64).reshape(4, 4)
                                       for s in self.symmetries_discrete])

    def symmetry_axis(self):
        """Unit axis (3,) float64 of the continuous symmetry, or ``None``."""
        if not self.symmetries_continuous:
            return None
        return np.asarray(self.symmetries_continuous[0]['axis'], dtype=np.float64)


def _continuous_symmetry(entry, name):
    """Check one ``symmetries_continuous`` entry; return it with a unit axis, as lists."""
    if not isinstance(entry, dict) or 'axis' not in entry:
        raise ValueError(f'class {name}: a continuous symmetry needs an "axis", got {entry!r}')
    axis = np.asarray(entry['axis'], dtype=np.float64)
    offset = np.asarray(entry.get('offset', (0.0, 0.0, 0.0)), dtype=np.float64)
    if axis.shape != (3,) or offset.shape != (3,) or not np.all(np.isfinite(axis)) \
            or np.linalg.norm(axis) < 1e-9:
        raise ValueError(f'class {name}: continuous symmetry axis and offset must be finite '
                         f'3-vectors, the axis non-zero, got {entry!r}')
    return {'axis': (axis / np.linalg.norm(axis)).tolist(), 'offset': offset.tolist()}


def _discrete_symmetry(entry, name):
    """Check one ``symmetries_discrete`` entry (16 floats, a rigid transform)."""
    mat = np.asarray(entry, dtype=np.float64)
    if mat.shape != (16,) or not np.all(np.isfinite(mat)):
        raise ValueError(f'class {name}: a discrete symmetry must be 16 finite numbers '
                         f'(a row-major 4x4), got {entry!r}')
    m = mat.reshape(4, 4)
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0 \
            or not np.allclose(m[3], (0, 0, 0, 1)):
        raise ValueError(f'class {name}: discrete symmetry {entry!r} is not a rigid transform')
    return tuple(float(v) for v in mat)


@dataclass(frozen=True)
class ClassTable:
    """Ordered class table; ``classes[i].class_id == i``."""

    classes: tuple
    points_file: str = ''

    def __post_init__(self):
        """Validate ids (0..C-1 in order) and names (unique topic tokens)."""
        if not self.classes:
            raise ValueError('class table is empty')
        for i, info in enumerate(self.classes):
            if info.class_id != i:
                raise ValueError(f'class ids must be 0..C-1 in order; row {i} has id '
                                 f'{info.class_id}')
            if not _NAME_RE.match(info.name):
                raise ValueError(f'class name {info.name!r} is not a valid ROS topic token')
        names = [c.name for c in self.classes]
        if len(set(names)) != len(names):
            raise ValueError('class names must be unique')

    @property
    def names(self):
        """Class names in id order."""
        return [c.name for c in self.classes]

    def __len__(self):
        """Return the number of classes."""
        return len(self.classes)

    def id_of(self, name):
        """Return the class id of ``name``; raise ``KeyError`` naming the known classes."""
        for info in self.classes:
            if info.name == name:
                return info.class_id
        raise KeyError(f'unknown class {name!r}; known: {", ".join(self.names)}')

    def to_dict(self):
        """Return a JSON/YAML-serialisable dict."""
        rows = []
        for c in self.classes:
            row = {'id': c.class_id, 'name': c.name, 'model': c.model,
                   'symmetric': c.symmetric}
            if c.symmetries_continuous:
                row['symmetries_continuous'] = [dict(s) for s in c.symmetries_continuous]
            if c.symmetries_discrete:
                row['symmetries_discrete'] = [list(s) for s in c.symmetries_discrete]
            rows.append(row)
        return {'points_file': self.points_file, 'classes': rows}

    @classmethod
    def from_dict(cls, data, base_dir=None):
        """Build a table from a dict as written by :meth:`to_dict` or the YAML file.

        Relative model paths are resolved against ``base_dir`` (default: share directory).
        """
        if not isinstance(data, dict) or not isinstance(data.get('classes'), list):
            raise ValueError('class table needs a "classes" list')
        base = Path(base_dir) if base_dir is not None else share_directory()

        def resolve(p):
            return str(p if Path(p).is_absolute() else base / p) if p else ''
        rows = []
        for row in data['classes']:
            try:
                rows.append(ClassInfo(int(row['id']), str(row['name']),
                                      resolve(str(row.get('model', ''))),
                                      bool(row.get('symmetric', False)),
                                      tuple(row.get('symmetries_continuous') or ()),
                                      tuple(row.get('symmetries_discrete') or ())))
            except (KeyError, TypeError) as exc:
                raise ValueError(f'bad class table row {row!r}: {exc}') from exc
        rows.sort(key=lambda r: r.class_id)
        return cls(tuple(rows), resolve(data.get('points_file', '')))


def load_class_table(path):
    """Read a class table YAML file (see ``config/ycbv_classes.yaml``).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the YAML is malformed or the table invalid.

    """
    return ClassTable.from_dict(load_yaml(path, 'class table'))


def default_class_table():
    """Return the bundled YCB-Video class table."""
    return load_class_table(share_directory() / 'config' / 'ycbv_classes.yaml')


@dataclass(frozen=True)
class ObjectModel:
    """An object model as a point set in the object frame.

    Attributes:
        name: class name.
        class_id: class index.
        points: (N, 3) float32, metres, object frame.
        symmetric: scored with ADD-S.

    """

    name: str
    class_id: int
    points: np.ndarray
    symmetric: bool

    @property
    def diameter(self):
        """Largest distance between two model points, metres."""
        return model_diameter(self.points)


def model_diameter(points):
    """Return the diameter (largest pairwise distance) of ``points``.

    Args:
        points: (N, 3) float, metres.

    Returns:
        float, metres. Exact: computed over the convex hull vertices.

    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f'points must have shape (N, 3) with N > 0, got {points.shape}')
    if len(points) > 64:
        from scipy.spatial import ConvexHull
        try:
            points = points[ConvexHull(points).vertices]
        except Exception:  # noqa: BLE001 - degenerate (flat) sets: use all points
            pass
    best = 0.0
    for start in range(0, len(points), 256):  # (256, V) blocks: bounded memory
        block = points[start:start + 256]
        d2 = ((block[:, None, :] - points[None, :, :]) ** 2).sum(-1)  # (b, V)
        best = max(best, float(d2.max()))
    return float(np.sqrt(best))


def sample_mesh_surface(vertices, triangles, count, rng):
    """Sample points uniformly on a triangle mesh surface.

    Args:
        vertices: (V, 3) float, metres.
        triangles: (T, 3) int vertex indices.
        count: number of points.
        rng: numpy.random.Generator.

    Returns:
        (count, 3) float32, metres.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise ValueError('mesh has no triangles to sample')
    if count <= 0:
        raise ValueError(f'count must be positive, got {count}')
    tri = vertices[triangles]  # (T, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if area.sum() <= 0:
        raise ValueError('mesh has zero surface area')
    idx = rng.choice(len(tri), size=count, p=area / area.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts.astype(np.float32)


def load_model_points(path, count=2048, rng=None, index=0, scale=1.0):
    """Load a model file as an object-frame point set.

    Args:
        path: ``.ply``/``.obj`` mesh (surface-sampled), ``.ply``/``.pcd`` point cloud, or an
            ``object_models.npz`` file (``index`` picks the object).
        count: points to sample from a mesh.
        rng: numpy.random.Generator for mesh sampling (default: seeded with 0).
        index: object index into an ``.npz`` file.
        scale: multiply coordinates (e.g. 0.001 for BOP models in millimetres).

    Returns:
        (N, 3) float32, metres, object frame.

    """
    path = Path(path)
    if path.suffix.lower() not in MODEL_SUFFIXES:
        raise ValueError(f'unsupported model file type {path.suffix!r} ({path}); '
                         f'use one of {", ".join(MODEL_SUFFIXES)}')
    if not path.is_file():
        raise FileNotFoundError(f'model file not found: {path}')
    rng = np.random.default_rng(0) if rng is None else rng
    if path.suffix.lower() == '.npz':
        pts = _load_npz_points(path, index)
    else:
        pts = _load_open3d_points(path, count, rng)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError(f'model file {path} holds no finite points')
    return (pts * float(scale)).astype(np.float32)


def _load_npz_points(path, index):
    with np.load(path) as data:
        if 'points' not in data:
            raise ValueError(f'{path} has no "points" array')
        pts = data['points']
    if pts.ndim != 3 or pts.shape[2] < 3:
        raise ValueError(f'{path}: "points" must be (K, N, >=3), got {pts.shape}')
    if not 0 <= index < len(pts):
        raise ValueError(f'{path}: object index {index} out of range 0..{len(pts) - 1}')
    return pts[index, :, :3].astype(np.float32)


def _load_open3d_points(path, count, rng):
    import open3d as o3d
    if path.suffix.lower() in ('.ply', '.obj'):
        mesh = o3d.io.read_triangle_mesh(str(path))
        if len(mesh.triangles) > 0:
            return sample_mesh_surface(np.asarray(mesh.vertices), np.asarray(mesh.triangles),
                                       count, rng)
    cloud = o3d.io.read_point_cloud(str(path))
    return np.asarray(cloud.points, dtype=np.float32)


def _existing(path):
    if not Path(path).is_file():
        raise FileNotFoundError(f'model file not found: {path}')
    return path


def load_object_models(table, count=2048, rng=None):
    """Load every class's model points.

    Uses the table's ``points_file`` (an ``object_models.npz``) where set, else each row's
    model file.

    Args:
        table: ClassTable.
        count: points per mesh-sampled model.
        rng: numpy.random.Generator for mesh sampling.

    Returns:
        list of ObjectModel in class-id order.

    """
    if not isinstance(table, ClassTable):
        raise TypeError('table must be a ClassTable')
    rng = np.random.default_rng(0) if rng is None else rng
    models = []
    if table.points_file:
        with np.load(_existing(table.points_file)) as data:
            if 'points' not in data:
                raise ValueError(f'{table.points_file} has no "points" array')
            stacked = data['points']
        if stacked.ndim != 3 or stacked.shape[0] < len(table) or stacked.shape[2] < 3:
            raise ValueError(f'{table.points_file}: "points" must be (K >= {len(table)}, N, '
                             f'>=3), got {stacked.shape}')
    for info in table.classes:
        if table.points_file:
            pts = stacked[info.class_id, :, :3].astype(np.float32)
            if not np.all(np.isfinite(pts)):
                raise ValueError(f'{table.points_file}: object {info.class_id} has '
                                 'non-finite points')
        else:
            pts = load_model_points(info.model, count=count, rng=rng)
        models.append(ObjectModel(info.name, info.class_id, pts, info.symmetric))
    return models


def subsample_evenly(points, count):
    """Evenly spaced rows of ``points``: deterministic subsampling.

    Args:
        points: (N, ...) array.
        count: rows to keep; 0 or >= N keeps all.

    Returns:
        (min(count, N), ...) array (``points`` itself when nothing is dropped).

    """
    if count <= 0 or count >= len(points):
        return points
    return points[np.linspace(0, len(points) - 1, count).round().astype(np.int64)]


def stack_model_points(models, count=None):
    """Stack model points to one array, resampling each to ``count`` points.

    Args:
        models: list of ObjectModel.
        count: points per model (default: the smallest model's count).

    Returns:
        (C, count, 3) float32, metres. Subsampling is deterministic (evenly spaced).

    """
    count = min(len(m.points) for m in models) if count is None else int(count)
    out = np.empty((len(models), count, 3), dtype=np.float32)
    for i, m in enumerate(models):
        out[i] = subsample_evenly(m.points, count) if len(m.points) >= count \
            else m.points[np.arange(count) % len(m.points)]
    return out
