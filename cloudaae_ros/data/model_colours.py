# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Object colour: coloured surface points of the models, for telling symmetry twins apart.

Depth cannot tell a box's half turn or a can's turn about its axis from the right pose;
the object's print can (``inference.colour_check``). This module gives each object a set
of coloured surface points in its object frame:

* the bundled YCB-V classes: ``data/ycbv/object_colours.npz`` beside ``object_models.npz``
  (16384 points per class sampled from the textured YCB-V models, see that folder's
  README; :func:`bake_object_colours` wrote it), read by :func:`load_object_colours`;
* a mesh-only object: its mesh's own colour, :func:`sample_coloured_mesh`: an OBJ with its
  MTL texture map (``map_Kd``) or a PLY with vertex colours; a mesh without either has no
  colour (:func:`load_mesh_colours` warns once per file and the object is posed on depth
  alone).

Colours are linear 0..1 RGB as stored (sRGB texture values, not linearised): the
comparison with the camera image is a normalised correlation, blind to gain and offset.
"""

import logging
from pathlib import Path

import numpy as np

LOGGER = logging.getLogger(__name__)
COLOUR_FILE = 'object_colours.npz'
DEFAULT_COUNT = 16384  # coloured points per object (about 3 mm apart on a cracker box)
_warned = set()
_cache = {}
_CACHE_SIZE = 64


def _barycentric(count, rng):
    """(count,) u, v: uniform points u a + v b + (1 - u - v) c on a triangle."""
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return u, v


def _texture_lookup(texture, uv):
    """Bilinear texture values at texture coordinates.

    Args:
        texture: (h, w, >=3) uint8 image.
        uv: (N, 2) float, u across (0 left .. 1 right), v down (0 top .. 1 bottom), as
            Open3D returns an OBJ's coordinates.

    Returns:
        (N, 3) float32 colours in [0, 1].

    """
    img = np.asarray(texture)[..., :3].astype(np.float32) / 255.0  # (h, w, 3)
    h, w = img.shape[:2]
    x = np.clip(np.asarray(uv[:, 0], np.float64) * (w - 1), 0, w - 1)
    y = np.clip(np.asarray(uv[:, 1], np.float64) * (h - 1), 0, h - 1)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


def sample_coloured_mesh(path, count=DEFAULT_COUNT, rng=None, scale=1.0):
    """Sample a mesh's surface uniformly with its colour.

    Args:
        path: mesh file: OBJ (+ MTL and texture map, read by Open3D), or PLY with vertex
            colours (any file Open3D reads as a triangle mesh).
        count: points to sample, >= 1.
        rng: numpy.random.Generator (default: seeded with 0).
        scale: metres per mesh unit (0.001 for millimetres).

    Returns:
        (points (count, 3) float32 metres object frame, colours (count, 3) float32 in
        [0, 1] RGB), or None when the mesh has neither a texture nor vertex colours.

    Raises:
        FileNotFoundError: no such file. ValueError: no triangles, zero area, bad count.

    """
    import open3d as o3d
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'mesh file not found: {path}')
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f'count must be an int >= 1, got {count!r}')
    rng = np.random.default_rng(0) if rng is None else rng
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    mesh = o3d.io.read_triangle_mesh(str(path), enable_post_processing=True)
    vertices = np.asarray(mesh.vertices, np.float64) * float(scale)  # (V, 3) metres
    triangles = np.asarray(mesh.triangles, np.int64)  # (T, 3)
    if len(triangles) == 0:
        raise ValueError(f'{path.name} is unreadable or has no triangles')
    textures = [np.asarray(t) for t in mesh.textures if np.asarray(t).size]
    uvs = np.asarray(mesh.triangle_uvs, np.float64).reshape(-1, 3, 2)  # (T, 3, 2) or empty
    has_texture = bool(textures) and len(uvs) == len(triangles)
    if not has_texture and not mesh.has_vertex_colors():
        return None
    tri = vertices[triangles]  # (T, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0:
        raise ValueError(f'{path.name} has zero surface area')
    pick = rng.choice(len(tri), size=int(count), p=area / area.sum())  # (count,)
    u, v = _barycentric(int(count), rng)
    weights = np.stack([1 - u - v, u, v], 1)[:, :, None]  # (count, 3, 1): corners 0, 1, 2
    points = (tri[pick] * weights).sum(1)
    if has_texture:
        colours = _textured_colours(mesh, textures, uvs[pick], weights, pick)
    else:
        corner = np.asarray(mesh.vertex_colors, np.float64)[triangles[pick]]  # (count, 3, 3)
        colours = np.clip((corner * weights).sum(1), 0.0, 1.0)
    return points.astype(np.float32), colours.astype(np.float32)


def _textured_colours(mesh, textures, uvs, weights, pick):
    """(count, 3) float32 texture colours of the sampled points (per-triangle material)."""
    uv = (uvs * weights).sum(1)  # (count, 2)
    ids = np.asarray(mesh.triangle_material_ids, np.int64)
    ids = ids[pick] if len(ids) else np.zeros(len(pick), np.int64)
    ids = np.clip(ids, 0, len(textures) - 1)
    out = np.zeros((len(pick), 3), np.float32)
    for k, texture in enumerate(textures):
        rows = ids == k
        if rows.any():
            out[rows] = _texture_lookup(texture, uv[rows])
    return out


def colour_file(points_file):
    """Path of the colour file beside a class table's ``points_file`` (Path)."""
    return Path(points_file).with_name(COLOUR_FILE)


def load_object_colours(path):
    """Read a baked colour file (see :func:`bake_object_colours`).

    Args:
        path: ``object_colours.npz``.

    Returns:
        dict class name -> (points (N, 3) float32 metres, colours (N, 3) float32 in [0, 1]).

    Raises:
        FileNotFoundError: no such file. ValueError: arrays missing or of the wrong shape.

    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'colour file not found: {path}')
    with np.load(path) as data:
        missing = {'names', 'points', 'colours'} - set(data.files)
        if missing:
            raise ValueError(f'{path} lacks {", ".join(sorted(missing))}')
        names, points, colours = data['names'], data['points'], data['colours']
    if points.ndim != 3 or points.shape[2] != 3 or colours.shape != points.shape \
            or len(names) != len(points):
        raise ValueError(f'{path}: points and colours must both be (K, N, 3) with K names, '
                         f'got {points.shape}, {colours.shape}, {len(names)} names')
    return {str(n): (p.astype(np.float32), c.astype(np.float32) / 255.0)
            for n, p, c in zip(names, points, colours)}


def bake_object_colours(meshes, output, count=DEFAULT_COUNT, seed=0):
    """Sample coloured meshes into one small colour file (the bundled classes' colour).

    Args:
        meshes: dict class name -> textured mesh path (metres), in class order.
        output: path of the ``.npz`` to write: ``names`` (K,) str, ``points`` (K, count,
            3) float16 metres (0.1 mm steps at 15 cm), ``colours`` (K, count, 3) uint8 RGB.
        count: points per object.
        seed: seed of the sampling (one stream per object).

    Returns:
        Path of the written file.

    Raises:
        ValueError: a mesh without colour.

    """
    rngs = np.random.default_rng(seed).spawn(len(meshes))
    points, colours = [], []
    for (name, mesh), rng in zip(meshes.items(), rngs):
        sampled = sample_coloured_mesh(mesh, count, rng)
        if sampled is None:
            raise ValueError(f'{name}: {mesh} has no texture and no vertex colours')
        points.append(sampled[0].astype(np.float16))
        colours.append(np.round(sampled[1] * 255).astype(np.uint8))
    np.savez_compressed(output, names=np.array(list(meshes)), points=np.stack(points),
                        colours=np.stack(colours))
    return Path(output)


def load_mesh_colours(path, scale=1.0, count=DEFAULT_COUNT):
    """Coloured points of a mesh file, cached; None (warned once per file) without colour.

    Args:
        path: mesh file (see :func:`sample_coloured_mesh`).
        scale: metres per mesh unit.
        count: points to sample.

    Returns:
        (points (count, 3) float32 metres, colours (count, 3) float32 in [0, 1]) or None.

    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'mesh file not found: {path}')
    stat = path.stat()
    key = (str(path.resolve()), float(scale), stat.st_mtime_ns, stat.st_size, int(count))
    if key not in _cache:
        if len(_cache) >= _CACHE_SIZE:
            del _cache[next(iter(_cache))]
        _cache[key] = sample_coloured_mesh(path, count, np.random.default_rng(0), scale)
    if _cache[key] is None and key[0] not in _warned:
        _warned.add(key[0])
        LOGGER.warning('mesh %s has no texture and no vertex colours: its object is posed on '
                       'depth alone (a colour image cannot tell its twins apart)', path)
    return _cache[key]
