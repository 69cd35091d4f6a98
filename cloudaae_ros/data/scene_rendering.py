# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Ray-cast YCB-Video-like depth test scenes (written as BOP datasets by ``bop_writer``).

Scenes: distinct objects (bundled YCB-V meshes, metres) rest on a table quad (world
``z = 0``, ``z`` up) on a random face with random yaw, or (``1 - upright_prob``) in a
uniform orientation touching it; bounding spheres overlap by at most
``max_sphere_overlap`` of the radius sum. Each frame views the static layout from a new
camera pose with every object wholly in view. One Open3D ``RaycastingScene`` cast of all
meshes plus the table gives z-depth (along the optical axis, not ray length) and the
visible masks with exact occlusion; each object cast alone gives its full mask. Depth gets
Kinect-like noise ``sigma(z) = a + b (z - z0)^2``, random and edge dropout, and mm
quantisation; masks get a random 1..n px erosion/dilation and boundary flips.

BOP layout (written by :mod:`cloudaae_ros.data.bop_rendering`): ``models/obj_XXXXXX.ply`` (mm,
``obj_id = class_id + 1``), ``models_info.json``,
``<split>/<scene_id:06d>/scene_{camera,gt,gt_info}.json``, ``depth/<im_id:06d>.png``
(uint16 mm, ``depth_scale`` 1.0), ``mask/`` and ``mask_visib/<im_id:06d>_<gt_idx:06d>.png``
(uint8 0/255), ``test_targets_bop19.json``. Scene and image ids start at 0. Instances with
exact visible fraction below ``min_visib_fract`` are left out of ``scene_gt`` (they still
occlude; 0 keeps all, as BOP). ``scene_gt_info`` counts come from exact masks; the PNG
masks are the jittered ("imperfect segmentation") ones.
"""
from dataclasses import dataclass, replace

import cv2
import numpy as np

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, random_rotations

YCBV_K = (1066.778, 0.0, 312.9869, 0.0, 1067.487, 241.3109, 0.0, 0.0, 1.0)
# Rotations putting each of the six object-frame faces (+-x, +-y, +-z) on the table.
_FACE_ROTVECS = np.array([[0, 0, 0], [np.pi, 0, 0], [np.pi / 2, 0, 0], [-np.pi / 2, 0, 0],
                          [0, np.pi / 2, 0], [0, -np.pi / 2, 0]], dtype=np.float64)


def _check_range(name, value, low=0.0, strict=False):
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a (min, max) pair, got {value!r}') from exc
    if not (lo <= hi and (lo > low if strict else lo >= low)):
        raise ValueError(f'{name} must satisfy {low} {"<" if strict else "<="} min <= max, '
                         f'got {value!r}')


@dataclass(frozen=True)
class RenderConfig:
    """Camera, scene sampling, sensor-noise and output settings (all lengths in metres).

    Attributes:
        width: image width, px.
        height: image height, px.
        K: camera matrix, 9 floats row-major, px (default YCB-V).
        objects_per_scene: (min, max) objects per scene, inclusive.
        class_ids: class ids to draw from (distinct per scene); empty = all in the table.
        z_range: (min, max) camera-frame z of every object origin, metres.
        elevation_deg: (min, max) camera elevation above the table, degrees.
        roll_deg: maximum absolute camera roll, degrees.
        layout_radius: objects are placed within this radius on the table, metres.
        max_sphere_overlap: allowed bounding-sphere overlap, fraction of the radius sum.
        upright_prob: probability an object rests on a face (else uniform orientation).
        table: add the table quad (background depth, excluded from masks).
        table_size: side of the square table, metres.
        noise_sigma_base: depth noise sigma at ``noise_z0``, metres.
        noise_sigma_quad: quadratic growth of sigma, metres per metre squared.
        noise_z0: depth of the minimum sigma, metres.
        dropout_prob: probability of a random invalid (0) depth pixel.
        edge_dropout_prob: probability of dropping a pixel at a depth discontinuity.
        edge_threshold: depth jump between neighbours that makes an edge, metres.
        mask_jitter_px: maximum erosion/dilation radius of each mask, px (0 = exact).
        mask_boundary_noise: probability of flipping a mask boundary pixel.
        min_visib_fract: instances below this visible fraction are not written.
        seed: seed of the single numpy Generator used by ``render_bop_dataset``.

    """

    width: int = 640
    height: int = 480
    K: tuple = YCBV_K
    objects_per_scene: tuple = (3, 6)
    class_ids: tuple = ()
    z_range: tuple = (0.5, 1.3)
    elevation_deg: tuple = (25.0, 65.0)
    roll_deg: float = 10.0
    layout_radius: float = 0.22
    max_sphere_overlap: float = 0.3
    upright_prob: float = 0.75
    table: bool = True
    table_size: float = 1.6
    noise_sigma_base: float = 0.0012
    noise_sigma_quad: float = 0.0019
    noise_z0: float = 0.4
    dropout_prob: float = 0.02
    edge_dropout_prob: float = 0.5
    edge_threshold: float = 0.02
    mask_jitter_px: int = 2
    mask_boundary_noise: float = 0.05
    min_visib_fract: float = 0.1
    seed: int = 0

    def __post_init__(self):
        """Validate every field; raise ``ValueError`` naming the bad one."""
        for name in ('width', 'height'):
            if not isinstance(getattr(self, name), int) or not 8 <= getattr(self, name) <= 8192:
                raise ValueError(f'{name} must be an int in 8..8192, got {getattr(self, name)!r}')
        K = np.asarray(self.K, dtype=np.float64).reshape(-1)
        if K.size != 9 or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
            raise ValueError(f'K must be 9 finite floats (row-major) with fx, fy > 0, got '
                             f'{self.K!r}')
        try:
            lo, hi = (int(v) for v in self.objects_per_scene)
        except (TypeError, ValueError):
            lo, hi = 0, -1
        if not 1 <= lo <= hi:
            raise ValueError(f'objects_per_scene must be (min, max) ints with 1 <= min <= max, '
                             f'got {self.objects_per_scene!r}')
        if self.class_ids and hi > len(set(self.class_ids)):
            raise ValueError(f'objects_per_scene max {hi} exceeds the {len(self.class_ids)} '
                             f'class_ids')
        _check_range('z_range', self.z_range, strict=True)
        _check_range('elevation_deg', self.elevation_deg, low=1.0)
        if self.elevation_deg[1] > 90:
            raise ValueError(f'elevation_deg must lie in 1..90, got {self.elevation_deg!r}')
        for name in ('dropout_prob', 'edge_dropout_prob', 'mask_boundary_noise',
                     'upright_prob', 'min_visib_fract', 'max_sphere_overlap'):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise ValueError(f'{name} must lie in [0, 1], got {getattr(self, name)!r}')
        for name in ('noise_sigma_base', 'noise_sigma_quad', 'edge_threshold', 'roll_deg',
                     'layout_radius', 'table_size', 'mask_jitter_px'):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')

    def camera_matrix(self):
        """Return ``K`` as a (3, 3) float64 array, px."""
        return np.asarray(self.K, dtype=np.float64).reshape(3, 3)

    def scaled(self, factor):
        """Return a copy with width, height (rounded) and ``K`` scaled by ``factor`` > 0."""
        if not float(factor) > 0:
            raise ValueError(f'factor must be > 0, got {factor!r}')
        K = self.camera_matrix()
        K[:2] *= float(factor)
        return replace(self, width=max(8, round(self.width * factor)),
                       height=max(8, round(self.height * factor)),
                       K=tuple(float(v) for v in K.reshape(-1)))


def load_meshes(class_table=None):
    """Load the class table's meshes.

    Args:
        class_table: ``ClassTable`` (default: the bundled YCB-V table).

    Returns:
        list, in class-id order, of (vertices (V, 3) float64 metres object frame,
        triangles (T, 3) int64) pairs.

    """
    import open3d as o3d
    from cloudaae_ros.data.object_models import default_class_table
    table = default_class_table() if class_table is None else class_table
    meshes = []
    for info in table.classes:
        mesh = o3d.io.read_triangle_mesh(str(info.model))
        if len(mesh.triangles) == 0:
            raise ValueError(f'mesh of class {info.name!r} missing or empty: {info.model}')
        meshes.append((np.asarray(mesh.vertices, dtype=np.float64),
                       np.asarray(mesh.triangles, dtype=np.int64)))
    return meshes


def camera_rays(K, width, height):
    """Unit rays through the pixel centres (integer coordinates, OpenCV convention).

    Args:
        K: (3, 3) camera matrix, px.
        width: image width, px.
        height: image height, px.

    Returns:
        (H, W, 6) float32 rays (origin 0, unit direction) in the camera frame, and
        (H, W) float32 z component of each direction (depth = ray length * z).

    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f'K must be a (3, 3) camera matrix with fx, fy > 0, got {K.shape}')
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)  # (H, W, 3)
    d = pix @ np.linalg.inv(K).T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    rays = np.concatenate([np.zeros_like(d), d], axis=-1).astype(np.float32)
    return rays, d[..., 2].astype(np.float32)


def _cast(triangle_sets, rays, dz):
    """Cast ``rays`` at the meshes; return (H, W) z-depth (0 = miss) and geometry ids."""
    import open3d as o3d
    scene = o3d.t.geometry.RaycastingScene()
    for verts, tris in triangle_sets:
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, dtype=np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(tris, dtype=np.uint32)))
    hit = scene.cast_rays(o3d.core.Tensor(rays), nthreads=0)
    t = hit['t_hit'].numpy()
    ids = hit['geometry_ids'].numpy().astype(np.int64)
    finite = np.isfinite(t)
    depth = np.where(finite, t * dz, 0.0).astype(np.float32)
    ids[~finite] = -1
    return depth, ids


def add_depth_noise(depth, config, rng):
    """Apply Gaussian z-dependent noise, random and edge dropout, and mm quantisation.

    Args:
        depth: (H, W) float clean z-depth, metres, 0 = invalid.
        config: RenderConfig (noise and dropout fields).
        rng: numpy.random.Generator.

    Returns:
        (H, W) uint16 depth, millimetres, 0 = invalid.

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f'depth must have shape (H, W), got {depth.shape}')
    valid = depth > 0
    sigma = config.noise_sigma_base + config.noise_sigma_quad * (depth - config.noise_z0) ** 2
    noisy = depth + sigma * rng.standard_normal(depth.shape)
    drop = rng.random(depth.shape) < config.dropout_prob
    edges = _depth_edges(depth, config.edge_threshold)
    drop |= edges & (rng.random(depth.shape) < config.edge_dropout_prob)
    mm = np.clip(np.rint(noisy * 1000.0), 1, 65535)
    return np.where(valid & ~drop, mm, 0).astype(np.uint16)


def _depth_edges(depth, threshold):
    """Return (H, W) bool: a 4-neighbour of (H, W) depth (m) jumps > threshold or is invalid."""
    pad = np.pad(depth, 1, mode='edge')
    edges = np.zeros(depth.shape, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        nb = pad[dy:dy + depth.shape[0], dx:dx + depth.shape[1]]
        edges |= (np.abs(nb - depth) > threshold) | ((nb > 0) != (depth > 0))
    return edges


def jitter_mask(mask, config, rng):
    """Make a mask slightly imperfect: erode or dilate 1..n px, flip boundary pixels.

    Args:
        mask: (H, W) bool exact mask.
        config: RenderConfig (``mask_jitter_px``, ``mask_boundary_noise``).
        rng: numpy.random.Generator.

    Returns:
        (H, W) bool mask.

    """
    out = np.asarray(mask, dtype=np.uint8)
    if config.mask_jitter_px > 0:
        r = int(rng.integers(1, int(config.mask_jitter_px) + 1))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        out = (cv2.dilate if rng.random() < 0.5 else cv2.erode)(out, kernel)
    if config.mask_boundary_noise > 0:
        k3 = np.ones((3, 3), np.uint8)
        boundary = cv2.dilate(out, k3) != cv2.erode(out, k3)
        out = out ^ (boundary & (rng.random(out.shape) < config.mask_boundary_noise))
    return out.astype(bool)


def _bbox(mask):
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, 0, 0]
    return [int(xs.min()), int(ys.min()), int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)]


def render_frame(meshes, poses, K, config, rng, background=()):
    """Ray-cast one depth frame with mutual occlusion, sensor noise and imperfect masks.

    Args:
        meshes: list of (vertices (V, 3) float metres object frame, triangles (T, 3) int).
        poses: list, one per mesh, of (4, 4) float model-to-camera transforms, metres.
        K: (3, 3) camera matrix, px; the image size is ``config.width`` x ``config.height``.
        config: RenderConfig.
        rng: numpy.random.Generator (noise, dropout, mask jitter).
        background: list of (vertices (V, 3) camera frame metres, triangles) pairs, e.g.
            the table; they add depth but no mask.

    Returns:
        dict with ``depth_m`` (H, W) float32 noisy quantised z-depth, metres, 0 = invalid;
        ``depth_mm`` (H, W) uint16 the same in millimetres; ``depth_clean_m`` (H, W)
        float32 noiseless z-depth, metres; ``masks`` list of (H, W) bool jittered visible
        masks; ``masks_exact`` list of (H, W) bool exact visible masks; ``masks_full``
        list of (H, W) bool unoccluded masks; ``px_count_visib``, ``px_count_all``,
        ``px_count_valid`` lists of int; ``visib_fract`` list of float in [0, 1];
        ``bbox_visib``, ``bbox_obj`` lists of [x, y, w, h] px ([-1, -1, 0, 0] if empty).

    """
    if not isinstance(config, RenderConfig):
        raise TypeError('config must be a RenderConfig')
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    if len(meshes) != len(poses):
        raise ValueError(f'got {len(meshes)} meshes but {len(poses)} poses')
    rays, dz = camera_rays(K, config.width, config.height)
    posed = []
    for (verts, tris), pose in zip(meshes, poses):
        T = np.asarray(pose, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f'each pose must be a finite (4, 4) model-to-camera matrix, '
                             f'got shape {T.shape}')
        posed.append((np.asarray(verts, dtype=np.float64) @ T[:3, :3].T + T[:3, 3], tris))
    depth, ids = _cast(posed + list(background), rays, dz)
    masks_exact = [ids == i for i in range(len(posed))]
    masks_full = [_cast([p], rays, dz)[1] == 0 for p in posed]
    depth_mm = add_depth_noise(depth, config, rng)
    out = {'depth_mm': depth_mm, 'depth_m': depth_mm.astype(np.float32) / 1000.0,
           'depth_clean_m': depth, 'masks_exact': masks_exact, 'masks_full': masks_full,
           'masks': [jitter_mask(m, config, rng) for m in masks_exact]}
    out['px_count_visib'] = [int(m.sum()) for m in masks_exact]
    out['px_count_all'] = [int(m.sum()) for m in masks_full]
    out['px_count_valid'] = [int((m & (depth_mm > 0)).sum()) for m in masks_exact]
    out['visib_fract'] = [v / a if a > 0 else 0.0
                          for v, a in zip(out['px_count_visib'], out['px_count_all'])]
    out['bbox_visib'] = [_bbox(m) for m in masks_exact]
    out['bbox_obj'] = [_bbox(m) for m in masks_full]
    return out


def _random_orientation(config, rng):
    if rng.random() < config.upright_prob:
        face = axis_angle_to_matrix(_FACE_ROTVECS[rng.integers(len(_FACE_ROTVECS))])
        yaw = axis_angle_to_matrix(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
        return yaw @ face
    return random_rotations(1, rng)[0]


def sample_table_layout(meshes, config, rng, max_tries=200):
    """Place distinct objects on the table (world ``z = 0``, ``z`` up).

    Args:
        meshes: list of (vertices (V, 3) metres, triangles) pairs, indexed by class id.
        config: RenderConfig (scene sampling fields).
        rng: numpy.random.Generator.
        max_tries: placement attempts per object.

    Returns:
        list of (class_id int, (4, 4) float64 model-to-world transform, metres).

    """
    ids = np.array(config.class_ids or range(len(meshes)), dtype=np.int64)
    if ids.min() < 0 or ids.max() >= len(meshes):
        raise ValueError(f'class_ids must lie in 0..{len(meshes) - 1}, got {config.class_ids}')
    lo, hi = (int(v) for v in config.objects_per_scene)
    if hi > len(np.unique(ids)):
        raise ValueError(f'objects_per_scene max {hi} exceeds the {len(np.unique(ids))} '
                         f'available classes')
    chosen = rng.choice(np.unique(ids), size=int(rng.integers(lo, hi + 1)), replace=False)
    placed, spheres = [], []
    for cid in chosen:
        verts = meshes[int(cid)][0]
        radius = float(np.linalg.norm(verts, axis=1).max())
        for _ in range(max_tries):
            R = _random_orientation(config, rng)
            rad, ang = config.layout_radius * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
            c = np.array([rad * np.cos(ang), rad * np.sin(ang), -(verts @ R.T)[:, 2].min()])
            if all(np.linalg.norm(c - c2) >= (1 - config.max_sphere_overlap) * (radius + r2)
                   for c2, r2 in spheres):
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R, c
                placed.append((int(cid), T))
                spheres.append((c, radius))
                break
    if len(placed) < lo:
        raise RuntimeError(f'could place only {len(placed)} of {lo} objects; increase '
                           f'layout_radius or max_sphere_overlap')
    return placed


def sample_camera(layout, meshes, config, rng, max_tries=200):
    """Draw a world-to-camera pose that sees every object whole, origins within ``z_range``.

    Args:
        layout: list of (class_id, (4, 4) model-to-world) as from ``sample_table_layout``.
        meshes: list of (vertices (V, 3) metres, triangles) pairs indexed by class id.
        config: RenderConfig (camera fields).
        rng: numpy.random.Generator.
        max_tries: camera draws before giving up.

    Returns:
        (4, 4) float64 world-to-camera transform, metres (OpenCV camera axes).

    """
    centres = np.array([T[:3, 3] for _, T in layout])  # (N, 3) world, metres
    verts = np.concatenate([meshes[c][0] @ T[:3, :3].T + T[:3, 3] for c, T in layout])
    target = centres.mean(axis=0)
    zmin, zmax = config.z_range
    spread = float(np.linalg.norm(centres - target, axis=1).max())
    for _ in range(max_tries):
        dist = rng.uniform(zmin + spread, max(zmin + spread, zmax - spread))
        elev = np.deg2rad(rng.uniform(*config.elevation_deg))
        azim, roll = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(-1, 1) * config.roll_deg)
        eye = target + dist * np.array([np.cos(elev) * np.cos(azim),
                                        np.cos(elev) * np.sin(azim), np.sin(elev)])
        z = (target - eye) / dist
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = axis_angle_to_matrix(np.array([0.0, 0.0, roll])) @ np.stack([x, np.cross(z, x), z])
        if sees_layout(R, eye, centres, verts, config):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, -R @ eye
            return T
    raise RuntimeError('no camera pose sees every object whole within z_range; widen '
                       'z_range or shrink layout_radius')


def sees_layout(R, eye, centres, verts, config):
    """Whether every vertex projects into the image and every origin lies in ``z_range``.

    Args:
        R: (3, 3) world-to-camera rotation; eye: (3,) camera centre, world metres.
        centres: (N, 3) object origins, world metres.
        verts: (V, 3) the points that must project into the image, world metres.
        config: RenderConfig (``z_range``, image size, intrinsics).

    Returns:
        bool.
    """
    zmin, zmax = config.z_range
    cam = centres @ R.T - R @ eye  # (N, 3) camera frame
    uvw = (verts @ R.T - R @ eye) @ config.camera_matrix().T  # (V, 3) homogeneous pixels
    uv = uvw[:, :2] / np.maximum(uvw[:, 2:], 1e-6)
    return bool(np.all((cam[:, 2] >= zmin) & (cam[:, 2] <= zmax)) and np.all(uvw[:, 2] > 0)
                and np.all((uv >= 0) & (uv <= [config.width - 1, config.height - 1])))
