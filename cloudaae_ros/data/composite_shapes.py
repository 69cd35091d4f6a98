# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Composite asymmetric test shapes: unions of boxes, cylinders and wedges (no network data).

Each shape of :data:`SHAPES` (an L-bracket with a peg, a T with an off-centre cylinder, a
stepped block with a ramp, a hook, a wedge block with a post, a handle) is 2-4 primitives
placed so that no proper rotation maps the shape onto itself. :func:`shape_mesh` tessellates
the primitives' faces into triangles of at most ``cell`` metres and drops the faces hidden
inside the union (a triangle whose vertices and centroid, pushed out along its normal, all lie
inside another primitive), so the mesh is the union's surface with outward winding; it is
not welded (primitives keep their own vertices). Everything is deterministic: the same
arguments give the same arrays. :func:`perturb_mask` gives a mask a seeded 1..n px error.
"""

from dataclasses import dataclass

import cv2
import numpy as np

CM = 0.01  # the shape table below is in centimetres


@dataclass(frozen=True)
class Primitive:
    """A solid in its own frame, placed by a translation (and a quarter-turn axis swap).

    Attributes:
        kind: 'box' (``size`` = x, y, z extents from ``origin``), 'cylinder' (``size`` =
            radius, -, height along ``axis`` from ``origin`` at the centre of one cap) or
            'wedge' (right-triangle prism: corners (0, 0), (sx, 0), (0, sz) in x-z from
            ``origin``, extruded over y = 0 .. sy).
        origin: (3,) float, centimetres, shape frame.
        size: (3,) float, centimetres.
        axis: cylinder axis, 'x', 'y' or 'z'.

    """

    kind: str
    origin: tuple
    size: tuple
    axis: str = 'z'

    def __post_init__(self):
        """Validate the kind, the axis and the sizes."""
        if self.kind not in ('box', 'cylinder', 'wedge'):
            raise ValueError(f"kind must be 'box', 'cylinder' or 'wedge', got {self.kind!r}")
        if self.axis not in ('x', 'y', 'z'):
            raise ValueError(f"axis must be 'x', 'y' or 'z', got {self.axis!r}")
        if len(self.origin) != 3 or len(self.size) != 3:
            raise ValueError('origin and size must have 3 values')
        needed = (0, 2) if self.kind == 'cylinder' else (0, 1, 2)
        if not all(float(self.size[k]) > 0 for k in needed):
            raise ValueError(f'{self.kind} sizes must be > 0, got {self.size!r}')


# Shapes in centimetres; the mesh is centred on its bounding box and given in metres.
SHAPES = {
    'l_bracket_peg': (Primitive('box', (0, 0, 0), (14, 5, 1.5)),
                      Primitive('box', (0, 0, 1.5), (1.5, 5, 9.5)),
                      Primitive('cylinder', (9, 3.4, 1.5), (1, 0, 4.5))),
    't_offset_cylinder': (Primitive('box', (-7, 0, 9), (14, 3, 3)),
                          Primitive('box', (-3, 0, 0), (3, 3, 9)),
                          Primitive('cylinder', (4.5, 3, 10.5), (1.2, 0, 4), 'y')),
    'stepped_block': (Primitive('box', (0, 0, 0), (5, 8, 8)),
                      Primitive('box', (5, 0, 0), (6, 5, 4)),
                      Primitive('box', (11, 0, 0), (6, 2.5, 1.5)),
                      Primitive('wedge', (5, 5, 0), (4, 3, 6))),
    'hook': (Primitive('box', (0, 0, 0), (2, 2, 15)),
             Primitive('box', (2, 0, 0), (8, 2, 2)),
             Primitive('box', (8, 0, 2), (2, 2, 6)),
             Primitive('cylinder', (1, -0.3, 13.5), (1.6, 0, 2.6), 'y')),
    'wedge_post': (Primitive('box', (0, 0, 0), (10, 6, 3)),
                   Primitive('wedge', (0, 0, 3), (6, 6, 5)),
                   Primitive('cylinder', (8, 1.6, 3), (1.1, 0, 6.5))),
    'handle': (Primitive('cylinder', (0, 0, 0), (1.3, 0, 13), 'x'),
               Primitive('box', (-4, -1, -2), (4, 6, 4)),
               Primitive('box', (9, 1.0, -1.5), (3, 6, 3))),
}
_AXES = {'x': (1, 2, 0), 'y': (2, 0, 1), 'z': (0, 1, 2)}  # local (u, v, axis) -> frame axes


def _grid_quad(origin, u, v, cell):
    """Parallelogram origin + s u + t v (s, t in 0..1) as triangles with normal u x v."""
    nu = max(1, int(np.ceil(np.linalg.norm(u) / cell)))
    nv = max(1, int(np.ceil(np.linalg.norm(v) / cell)))
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing='ij')
    verts = origin + s.reshape(-1, 1) * u + t.reshape(-1, 1) * v  # ((nu+1)(nv+1), 3)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, tris


def _grid_triangle(a, b, c, cell):
    """Triangle a, b, c split into n^2 similar triangles (edges <= cell); normal (b-a)x(c-a)."""
    longest = max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b))
    n = max(1, int(np.ceil(longest / cell)))
    ij = [(i, j) for i in range(n + 1) for j in range(n + 1 - i)]
    index = {p: k for k, p in enumerate(ij)}
    verts = np.array([a + (b - a) * i / n + (c - a) * j / n for i, j in ij])
    tris = [(index[i, j], index[i + 1, j], index[i, j + 1])
            for i in range(n) for j in range(n - i)]
    tris += [(index[i + 1, j], index[i + 1, j + 1], index[i, j + 1])
             for i in range(n) for j in range(n - i - 1)]
    return verts, np.array(tris, dtype=np.int64)


def _box_faces(p, cell):
    o, (sx, sy, sz) = np.asarray(p.origin, float) * CM, np.asarray(p.size, float) * CM
    ex, ey, ez = np.diag([sx, sy, sz])
    return [_grid_quad(o, ey, ex, cell), _grid_quad(o + ez, ex, ey, cell),  # bottom, top
            _grid_quad(o, ex, ez, cell), _grid_quad(o + ey, ez, ex, cell),  # y = 0, y = sy
            _grid_quad(o, ez, ey, cell), _grid_quad(o + ex, ey, ez, cell)]  # x = 0, x = sx


def _wedge_faces(p, cell):
    o, (sx, sy, sz) = np.asarray(p.origin, float) * CM, np.asarray(p.size, float) * CM
    ex, ey, ez = np.diag([sx, sy, sz])
    return [_grid_quad(o, ey, ex, cell), _grid_quad(o, ez, ey, cell),  # bottom, x = 0
            _grid_quad(o + ex, ey, ez - ex, cell),  # the slope
            _grid_triangle(o, o + ex, o + ez, cell),  # y = 0 end
            _grid_triangle(o + ey, o + ey + ez, o + ey + ex, cell)]  # y = sy end


def _cylinder_faces(p, cell):
    r, h = float(p.size[0]) * CM, float(p.size[2]) * CM
    iu, iv, ia = _AXES[p.axis]
    basis = np.eye(3)[[iu, iv, ia]]  # rows: local u, v, axis directions in the shape frame
    o = np.asarray(p.origin, float) * CM
    n = max(24, int(np.ceil(2 * np.pi * r / cell)))
    ang = np.linspace(0, 2 * np.pi, n + 1)
    ring = o + r * (np.cos(ang)[:, None] * basis[0] + np.sin(ang)[:, None] * basis[1])
    axis = h * basis[2]
    faces = []
    for k in range(n):
        faces.append(_grid_quad(ring[k], ring[k + 1] - ring[k], axis, cell))  # side
        faces.append(_grid_triangle(o, ring[k + 1], ring[k], cell))  # cap at the origin
        faces.append(_grid_triangle(o + axis, ring[k] + axis, ring[k + 1] + axis, cell))
    return faces


def inside_primitive(p, points, tol=1e-6):
    """Whether points lie inside (or within ``tol`` of) a primitive.

    Args:
        p: Primitive.
        points: (N, 3) float, metres, shape frame (before centring).
        tol: tolerance, metres.

    Returns:
        (N,) bool.

    """
    q = np.asarray(points, dtype=np.float64) - np.asarray(p.origin, float) * CM  # (N, 3)
    size = np.asarray(p.size, float) * CM
    if p.kind == 'cylinder':
        iu, iv, ia = _AXES[p.axis]
        radial = np.hypot(q[:, iu], q[:, iv])  # (N,)
        return (radial <= size[0] + tol) & (q[:, ia] >= -tol) & (q[:, ia] <= size[2] + tol)
    inbox = np.all((q >= -tol) & (q <= size + tol), axis=1)  # (N,)
    if p.kind == 'box':
        return inbox
    return inbox & (q[:, 0] / size[0] + q[:, 2] / size[2] <= 1 + tol / min(size[0], size[2]))


def _triangle_normals(verts, tris):
    n = np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)  # (T, 3) unit


def _hidden(verts, tris, others):
    """(T,) int: how many of 4 probes (vertices, centroid, 0.2 mm out) lie in ``others``."""
    probe = np.concatenate([verts[tris], verts[tris].mean(1, keepdims=True)], 1)
    probe = probe + 2e-4 * _triangle_normals(verts, tris)[:, None, :]  # (T, 4, 3)
    flat = probe.reshape(-1, 3)
    inside = np.zeros(len(flat), dtype=bool)
    for q in others:
        inside |= inside_primitive(q, flat)
    return inside.reshape(-1, 4).sum(axis=1)


def _drop_hidden(verts, tris, others, levels=3):
    """Drop the triangles inside ``others``; split those across a seam ``levels`` times first.

    Returns:
        (vertices (V', 3), triangles (T', 3)) of the kept part.

    """
    for level in range(levels + 1):
        count = _hidden(verts, tris, others)  # (T,)
        seam = (count > 0) & (count < 4)
        if level == levels or not seam.any():
            break
        a, b, c = (tris[seam, i] for i in range(3))
        mids = np.concatenate([(verts[a] + verts[b]) / 2, (verts[b] + verts[c]) / 2,
                               (verts[c] + verts[a]) / 2])  # (3S, 3)
        s = int(seam.sum())
        ab, bc, ca = (len(verts) + np.arange(s) + k * s for k in range(3))
        split = np.concatenate([np.stack(x, 1) for x in ((a, ab, ca), (ab, b, bc),
                                                         (ca, bc, c), (ab, bc, ca))])
        verts, tris = np.concatenate([verts, mids]), np.concatenate([tris[~seam], split])
    return verts, tris[count < 4]


def shape_mesh(name, cell=0.005):
    """Triangle mesh of a composite shape of :data:`SHAPES`, centred on its bounding box.

    Args:
        name: a key of :data:`SHAPES`.
        cell: largest triangle edge, metres (> 0).

    Returns:
        (vertices (V, 3) float64 metres, triangles (T, 3) int64), outward winding.

    """
    if name not in SHAPES:
        raise KeyError(f'unknown shape {name!r}; known: {", ".join(SHAPES)}')
    return primitives_mesh(SHAPES[name], cell)


def primitives_mesh(prims, cell=0.005):
    """Surface of the union of primitives, centred on its bounding box (see the module).

    Args:
        prims: sequence of Primitive.
        cell: largest triangle edge, metres (> 0).

    Returns:
        (vertices (V, 3) float64 metres, triangles (T, 3) int64), outward winding.

    """
    if not prims or not all(isinstance(p, Primitive) for p in prims):
        raise TypeError('prims must be a non-empty sequence of Primitive')
    if not float(cell) > 0:
        raise ValueError(f'cell must be > 0 metres, got {cell!r}')
    build = {'box': _box_faces, 'wedge': _wedge_faces, 'cylinder': _cylinder_faces}
    all_v, all_t, offset = [], [], 0
    for k, p in enumerate(prims):
        others = [q for j, q in enumerate(prims) if j != k]
        for verts, tris in build[p.kind](p, float(cell)):
            verts, tris = _drop_hidden(verts, tris, others)
            all_v.append(verts)
            all_t.append(tris + offset)
            offset += len(verts)
    verts, tris = np.concatenate(all_v), np.concatenate(all_t)
    used, tris = np.unique(tris, return_inverse=True)
    verts = verts[used]
    return verts - _bounds_centre(prims), tris.reshape(-1, 3).astype(np.int64)


def _bounds_centre(prims):
    """Return the (3,) metres centre of the primitives' bounding box."""
    corners = []
    for p in prims:
        o, s = np.asarray(p.origin, float) * CM, np.asarray(p.size, float) * CM
        if p.kind == 'cylinder':
            iu, iv, ia = _AXES[p.axis]
            lo, hi = o.copy(), o.copy()
            lo[[iu, iv]] -= s[0]
            hi[[iu, iv]] += s[0]
            hi[ia] += s[2]
            corners += [lo, hi]
        else:
            corners += [o, o + s]
    corners = np.array(corners)  # (2P, 3)
    return (corners.min(0) + corners.max(0)) / 2


def inside_shape(prims, points, tol=1e-6):
    """Whether points lie in the union of primitives.

    Args:
        prims: a key of :data:`SHAPES` or a sequence of Primitive.
        points: (N, 3) float, metres, the centred frame of ``primitives_mesh``.
        tol: tolerance, metres.

    Returns:
        (N,) bool.

    """
    prims = SHAPES[prims] if isinstance(prims, str) else tuple(prims)
    q = np.asarray(points, dtype=np.float64) + _bounds_centre(prims)
    inside = np.zeros(len(q), dtype=bool)
    for p in prims:
        inside |= inside_primitive(p, q, tol)
    return inside


def shape_meshes(names=None, cell=0.005):
    """Meshes of several shapes (default: all of :data:`SHAPES`, in table order).

    Args:
        names: keys of :data:`SHAPES`, or None.
        cell: largest triangle edge, metres.

    Returns:
        list of (vertices (V, 3) float64 metres, triangles (T, 3) int64).

    """
    return [shape_mesh(n, cell) for n in (list(SHAPES) if names is None else names)]


def perturb_mask(mask, rng, max_px=2):
    """Give a mask a 1..``max_px`` px error: a random erosion or dilation (disc kernel).

    An erosion that would remove more than half of the mask (thin parts) is a dilation
    instead, so the mask never vanishes. Every changed pixel lies within ``max_px`` px
    (Chebyshev) of the mask's boundary.

    Args:
        mask: (H, W) bool.
        rng: numpy.random.Generator.
        max_px: largest error, px (0 returns the mask unchanged).

    Returns:
        (H, W) bool.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f'mask must have shape (H, W), got {mask.shape}')
    if isinstance(max_px, bool) or not isinstance(max_px, (int, np.integer)) or max_px < 0:
        raise ValueError(f'max_px must be an int >= 0, got {max_px!r}')
    if max_px == 0:
        return mask.astype(bool)
    r = int(rng.integers(1, int(max_px) + 1))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    m = mask.astype(np.uint8)
    out = cv2.erode(m, kernel) if rng.random() < 0.5 else cv2.dilate(m, kernel)
    if out.sum() * 2 < m.sum():
        out = cv2.dilate(m, kernel)
    return out.astype(bool)
