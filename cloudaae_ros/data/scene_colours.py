# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Colour images of rendered depth scenes, from the model colours at the ground-truth poses.

The rendered BOP sets (``data/demo_scenes``, ``data/demo_sequence``) have depth and masks
but no camera colour. :func:`frame_colour_image` makes a colour image registered to a
frame's depth image (same size and intrinsics), so the colour path of the estimator can be
run on them:

* object pixels: each valid-depth pixel of an object's visible mask (grown by
  ``grow_px``: the rendered masks are jittered by up to 2 px) whose measured point lies
  within ``tolerance`` of the object's coloured model points at its ground-truth pose gets
  the colour of the nearest of those points (where two objects claim a pixel, the nearer
  surface wins);
* background pixels (the table): one plain colour drawn from the Generator with a faint
  smooth texture;
* shading: Lambertian, ``ambient + diffuse * max(0, n . l)`` with the normals of the
  smoothed depth image and one directional light; then one gain per channel (white
  balance, exposure), a slight blur (the lens) and Gaussian pixel noise; everything random
  comes from the explicit Generator;
* invalid depth (0): black, but for the holes of the depth image (random and edge dropout
  within ``fill_px`` of valid depth, where a camera's colour image still sees the
  surface): they take the mean colour of their valid neighbours.

It is easier than a camera's colour: perfectly registered, no reflections, no blur. Colours
are 0..1 sRGB values as stored by ``model_colours`` (not linearised).
"""

from dataclasses import dataclass
from typing import Tuple

import cv2
import numpy as np
from scipy.spatial import cKDTree

from cloudaae_ros.data.bop_dataset import BopFrame, obj_id_to_class_id
from cloudaae_ros.geometry.backprojection import check_intrinsics


@dataclass(frozen=True)
class SceneColourConfig:
    """How a frame's colour image is made.

    Attributes:
        tolerance: metres; a pixel's measured point farther than this from the posed model
            points is not coloured as that object (a mask pixel on the table).
        grow_px: pixels each visible mask is grown by before the tolerance test.
        light: (3,) direction towards the light, camera frame (x right, y down, z forward):
            the default comes from above the camera and a little to its right.
        ambient: shading of a surface turned away from the light, fraction.
        diffuse: shading added for a surface facing the light, fraction.
        gain: each channel's gain is drawn from [1 - gain, 1 + gain].
        noise: standard deviation of the pixel noise, 0..255 grey levels.
        smooth_px: Gaussian smoothing of the depth image before its normals, pixels.
        edge_threshold: metres; a depth jump larger than this between neighbours is an
            edge, where the normal faces the camera.
        texture: amplitude of the background's smooth texture, fraction of its colour.
        fill_px: pixels of invalid depth within this many pixels of valid depth take
            their valid neighbours' mean colour (depth dropout); 0 = every one black.
        blur_px: Gaussian blur of the image before the noise (the lens), pixels.

    """

    tolerance: float = 0.015
    grow_px: int = 3
    light: Tuple[float, float, float] = (0.35, -0.6, -0.72)
    ambient: float = 0.45
    diffuse: float = 0.6
    gain: float = 0.06
    noise: float = 1.5
    smooth_px: float = 2.0
    edge_threshold: float = 0.02
    texture: float = 0.05
    fill_px: int = 1
    blur_px: float = 0.7

    def __post_init__(self):
        """Validate ranges."""
        for name in ('grow_px', 'fill_px'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f'{name} must be an int >= 0, got {value!r}')
        light = np.asarray(self.light, np.float64)
        if light.shape != (3,) or not np.all(np.isfinite(light)) or \
                not np.linalg.norm(light) > 0:
            raise ValueError(f'light must be 3 finite numbers, not all 0, got {self.light!r}')
        if not (self.tolerance > 0 and self.edge_threshold > 0):
            raise ValueError(f'tolerance and edge_threshold must be > 0 m, got '
                             f'{self.tolerance}, {self.edge_threshold}')
        if not (0 <= self.gain < 1 and 0 <= self.texture < 1):
            raise ValueError(f'gain and texture must be in [0, 1), got {self.gain}, '
                             f'{self.texture}')
        if not (self.ambient >= 0 and self.diffuse >= 0 and self.ambient + self.diffuse > 0):
            raise ValueError(f'ambient and diffuse must be >= 0 with a positive sum, got '
                             f'{self.ambient}, {self.diffuse}')
        if not (self.noise >= 0 and self.smooth_px >= 0 and self.blur_px >= 0):
            raise ValueError(f'noise, smooth_px and blur_px must be >= 0, got {self.noise}, '
                             f'{self.smooth_px}, {self.blur_px}')


@dataclass(frozen=True, eq=False)
class ColouredInstance:
    """One object of a frame with its colour.

    Attributes:
        mask: (H, W) bool, its visible mask.
        R: (3, 3) float, rotation object -> camera.
        t: (3,) float, translation object -> camera, metres.
        points: (N, 3) float, coloured model points, metres, object frame.
        colours: (N, 3) float, their RGB colours in [0, 1].

    """

    mask: np.ndarray
    R: np.ndarray
    t: np.ndarray
    points: np.ndarray
    colours: np.ndarray


def _check_depth(depth, K):
    """(depth (H, W) float64 metres, K (3, 3) float64) checked."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise ValueError(f'depth must be a non-empty (H, W) image, got shape {depth.shape}')
    if not np.issubdtype(depth.dtype, np.floating):
        raise TypeError(f'depth must be float metres, got dtype {depth.dtype}')
    depth = depth.astype(np.float64)
    if not np.all(np.isfinite(depth)) or depth.min() < 0:
        raise ValueError('depth must be finite and >= 0 metres (0 = invalid)')
    return depth, check_intrinsics(K)


def camera_points(depth, K):
    """Back-project every pixel of a depth image.

    Args:
        depth: (H, W) float, metres, 0 = invalid.
        K: (3, 3) float intrinsics, pixels.

    Returns:
        (H, W, 3) float64 camera-frame points, metres (0 where the depth is 0).

    """
    depth, K = _check_depth(depth, K)
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]].astype(np.float64)
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x * depth, y * depth, depth], axis=-1)


def _edge_aware_smooth(depth, valid, sigma, threshold):
    """(H, W) float64 metres: Gaussian mean of the valid neighbours on the same surface.

    A neighbour counts when it lies within ``threshold`` of the guide: the plain Gaussian
    mean of the valid depth at the pixel (a pixel's own noise must not choose its
    neighbours), or the pixel's own depth where that mean is farther than ``threshold``
    from it (at an edge). A hole (not ``valid``) takes the plain mean (0 where no valid
    pixel is near).
    """
    if sigma <= 0:
        return depth
    weight = cv2.GaussianBlur(valid.astype(np.float64), (0, 0), float(sigma))
    guide = cv2.GaussianBlur(np.where(valid, depth, 0.0), (0, 0), float(sigma))
    guide = np.where(weight > 1e-3, guide / np.maximum(weight, 1e-12), 0.0)
    hole_fill = guide
    guide = np.where(valid & (np.abs(depth - guide) > threshold), depth, guide)  # at edges
    radius = int(np.ceil(2 * sigma))
    h, w = depth.shape
    pad = np.pad(np.where(valid, depth, -1.0), radius, constant_values=-1.0)
    total, count = np.zeros((h, w)), np.zeros((h, w))
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            nb = pad[radius + dy:radius + dy + h, radius + dx:radius + dx + w]
            near = (nb > 0) & (np.abs(nb - guide) <= threshold)
            g = np.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
            total += g * np.where(near, nb, 0.0)
            count += g * near
    return np.where(valid, total / np.maximum(count, 1e-12), hole_fill)


def depth_normals(depth, K, smooth_px=2.0, edge_threshold=0.02):
    """Unit surface normals of a depth image, turned towards the camera.

    Args:
        depth: (H, W) float, metres, 0 = invalid.
        K: (3, 3) float intrinsics, pixels.
        smooth_px: Gaussian smoothing of the depth before differencing, pixels, over the
            valid neighbours within ``edge_threshold`` of the pixel's depth (no blur
            across edges); a hole takes the mean of its valid neighbours.
        edge_threshold: metres; where a 4-neighbour of the smoothed depth (whose holes
            take their neighbours' depth) is empty or jumps more than this, the normal
            faces the camera (along the viewing ray).

    Returns:
        (H, W, 3) float32 unit normals, camera frame; (0, 0, 0) where the depth is 0.

    Raises:
        TypeError: depth not float. ValueError: bad shape, negative depth, bad K, or a
            negative smooth_px / non-positive edge_threshold.

    """
    depth, K = _check_depth(depth, K)
    if not (smooth_px >= 0 and edge_threshold > 0):
        raise ValueError(f'smooth_px must be >= 0 and edge_threshold > 0, got {smooth_px}, '
                         f'{edge_threshold}')
    valid = depth > 0
    smooth = _edge_aware_smooth(depth, valid, smooth_px, edge_threshold)
    points = camera_points(smooth, K)  # (H, W, 3)
    pad = np.pad(points, ((1, 1), (1, 1), (0, 0)), mode='edge')
    du = pad[1:-1, 2:] - pad[1:-1, :-2]  # (H, W, 3): along u
    dv = pad[2:, 1:-1] - pad[:-2, 1:-1]  # along v
    normals = np.cross(du, dv)
    ray = points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-12)
    ray[smooth <= 0] = (0.0, 0.0, 1.0)
    flip = np.sum(normals * ray, axis=-1, keepdims=True) > 0
    normals = np.where(flip, -normals, normals)
    length = np.linalg.norm(normals, axis=-1, keepdims=True)
    zpad = np.pad(smooth, 1, mode='edge')
    edge = np.zeros(depth.shape, bool)
    for nb in (zpad[1:-1, 2:], zpad[1:-1, :-2], zpad[2:, 1:-1], zpad[:-2, 1:-1]):
        edge |= (nb <= 0) | (np.abs(nb - smooth) > edge_threshold)
    bad = edge | (length[..., 0] < 1e-12)
    normals = np.where(bad[..., None], -ray, normals / np.maximum(length, 1e-12))
    return np.where(valid[..., None], normals, 0.0).astype(np.float32)


def lambert_shading(normals, light, ambient=0.45, diffuse=0.6):
    """Lambertian shading of unit normals under one directional light.

    Args:
        normals: (H, W, 3) float unit normals, camera frame (0 where invalid).
        light: (3,) float direction towards the light, camera frame (normalised here).
        ambient: shading where the surface turns away from the light, >= 0.
        diffuse: shading added where it faces the light, >= 0.

    Returns:
        (H, W) float32 factors ``ambient + diffuse * max(0, n . l)``, in
        [ambient, ambient + diffuse].

    """
    normals = np.asarray(normals, np.float64)
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise ValueError(f'normals must be (H, W, 3), got shape {normals.shape}')
    light = np.asarray(light, np.float64)
    if light.shape != (3,) or not np.linalg.norm(light) > 0:
        raise ValueError(f'light must be a (3,) non-zero direction, got {light!r}')
    if not (ambient >= 0 and diffuse >= 0):
        raise ValueError(f'ambient and diffuse must be >= 0, got {ambient}, {diffuse}')
    cosine = np.clip(normals @ (light / np.linalg.norm(light)), 0.0, 1.0)
    return (ambient + diffuse * cosine).astype(np.float32)


def background_colours(shape, rng, texture=0.05):
    """A plain background (table) colour with a faint smooth texture.

    Args:
        shape: (H, W) of the image.
        rng: numpy.random.Generator (the colour, then the texture).
        texture: amplitude of the texture, fraction of the colour, in [0, 1).

    Returns:
        (H, W, 3) float32 RGB in [0, 1].

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    h, w = (int(s) for s in shape)
    if h < 1 or w < 1:
        raise ValueError(f'shape must be (H, W) with H, W >= 1, got {tuple(shape)}')
    if not 0 <= texture < 1:
        raise ValueError(f'texture must be in [0, 1), got {texture}')
    hue = rng.uniform(0.0, 180.0)  # OpenCV hue degrees / 2
    hsv = np.array([[[hue, rng.uniform(0.05, 0.35) * 255, rng.uniform(0.45, 0.8) * 255]]])
    base = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)[0, 0] / 255.0  # (3,)
    coarse = rng.standard_normal((max(2, h // 32), max(2, w // 32)))
    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), 1.0)
    pattern = np.clip(0.7 * field + 0.3 * fine * 3.0, -3.0, 3.0) / 3.0  # about [-1, 1]
    out = base[None, None, :] * (1.0 + texture * pattern[..., None])
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _check_instance(instance, shape, index):
    """(mask, R, t, points, colours) of one ColouredInstance, checked against (H, W)."""
    if not isinstance(instance, ColouredInstance):
        raise TypeError(f'instance {index} must be a ColouredInstance, got '
                        f'{type(instance).__name__}')
    mask = np.asarray(instance.mask)
    if mask.shape != tuple(shape):
        raise ValueError(f'instance {index}: mask has shape {mask.shape}, the depth image '
                         f'{tuple(shape)}')
    R = np.asarray(instance.R, np.float64)
    t = np.asarray(instance.t, np.float64).reshape(-1)
    finite = np.all(np.isfinite(R)) and np.all(np.isfinite(t))
    if R.shape != (3, 3) or t.shape != (3,) or not finite:
        raise ValueError(f'instance {index}: R must be finite (3, 3) and t finite (3,) '
                         f'metres, got {R.shape} and {t.shape}')
    points = np.asarray(instance.points, np.float64)
    colours = np.asarray(instance.colours, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0 \
            or colours.shape != points.shape:
        raise ValueError(f'instance {index}: points and colours must both be (N, 3) with '
                         f'N > 0, got {points.shape} and {colours.shape}')
    if not (np.all(np.isfinite(points)) and np.all((colours >= 0) & (colours <= 1))):
        raise ValueError(f'instance {index}: points must be finite and colours in [0, 1]')
    return mask.astype(bool), R, t, points, colours


def object_albedo(points, instances, config=SceneColourConfig()):
    """The model colour of each object pixel (before shading), and which object it shows.

    Args:
        points: (H, W, 3) float camera-frame points of the depth image, metres (z = 0:
            invalid), as :func:`camera_points` returns.
        instances: sequence of :class:`ColouredInstance`.
        config: SceneColourConfig (``tolerance``, ``grow_px``).

    Returns:
        (albedo (H, W, 3) float32 RGB in [0, 1], 0 off the objects; owner (H, W) int64,
        the index of the instance a pixel shows, -1 for none).

    """
    points = np.asarray(points, np.float64)
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f'points must be (H, W, 3) metres, got shape {points.shape}')
    shape = points.shape[:2]
    valid = points[..., 2] > 0
    best = np.full(shape, np.inf)
    albedo = np.zeros(shape + (3,), np.float32)
    owner = np.full(shape, -1, np.int64)
    size = 2 * int(config.grow_px) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    for index, instance in enumerate(instances):
        mask, R, t, model, colours = _check_instance(instance, shape, index)
        region = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & valid
        v, u = np.nonzero(region)
        if len(v) == 0:
            continue
        local = (points[v, u] - t) @ R  # (P, 3): R^T (x - t), object frame
        dist, near = cKDTree(model).query(local, distance_upper_bound=config.tolerance)
        take = dist < best[v, u]  # inf (beyond the tolerance) never takes
        v, u = v[take], u[take]
        best[v, u] = dist[take]
        albedo[v, u] = colours[near[take]]
        owner[v, u] = index
    return albedo, owner


def colour_image(depth, K, instances, rng, config=SceneColourConfig()):
    """A colour image registered to a depth image, from the objects' coloured models.

    Args:
        depth: (H, W) float, metres, 0 = invalid.
        K: (3, 3) float intrinsics, pixels (the colour image has the same).
        instances: sequence of :class:`ColouredInstance` (masks (H, W), poses, colours).
        rng: numpy.random.Generator; draws, in order, the channel gains, the background
            colour and texture, and the pixel noise.
        config: SceneColourConfig.

    Returns:
        (H, W, 3) uint8 RGB; black where the depth is 0.

    Raises:
        TypeError: rng not a Generator, depth not float, an instance of another type.
        ValueError: bad shapes or values (the message names the argument).

    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f'rng must be a numpy.random.Generator, got {type(rng).__name__}')
    if not isinstance(config, SceneColourConfig):
        raise TypeError(f'config must be a SceneColourConfig, got {type(config).__name__}')
    depth, K = _check_depth(depth, K)
    instances = list(instances)
    points = camera_points(depth, K)
    albedo, owner = object_albedo(points, instances, config)
    gains = rng.uniform(1.0 - config.gain, 1.0 + config.gain, 3)  # (3,)
    background = background_colours(depth.shape, rng, config.texture)
    noise = rng.standard_normal(depth.shape + (3,)) * config.noise  # grey levels
    albedo = np.where((owner < 0)[..., None], background, albedo)
    normals = depth_normals(depth, K, config.smooth_px, config.edge_threshold)
    shade = lambert_shading(normals, config.light, config.ambient, config.diffuse)
    image, seen = _fill_holes(albedo * shade[..., None] * gains * 255.0, depth > 0,
                              config.fill_px)
    if config.blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), float(config.blur_px))
    image = np.where(seen[..., None], np.clip(np.rint(image + noise), 0, 255), 0)
    return image.astype(np.uint8)


def _fill_holes(image, valid, fill_px):
    """Fill the depth image's holes in a colour image.

    Args:
        image: (H, W, 3) float colours, 0..255.
        valid: (H, W) bool, valid depth.
        fill_px: an invalid pixel with a valid pixel within this many pixels (a square
            window) takes their mean colour.

    Returns:
        (image (H, W, 3) float64, 0 where nothing is seen; seen (H, W) bool).

    """
    weight = valid.astype(np.float64)
    image = image * weight[..., None]
    if fill_px <= 0:
        return image, valid
    size = (2 * int(fill_px) + 1,) * 2
    total = cv2.boxFilter(image, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    count = cv2.boxFilter(weight, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    filled = total / np.maximum(count, 1.0)[..., None]
    return np.where(valid[..., None], image, filled), valid | (count > 0)


def frame_colour_image(frame, object_colours, rng, class_names=None,
                       config=SceneColourConfig()):
    """The colour image of a BOP frame: its objects' model colours at the ground truth.

    Args:
        frame: :class:`~cloudaae_ros.data.bop_dataset.BopFrame` (depth, K, gts with
            R, t metres, mask_visib, obj_id).
        object_colours: dict class name -> (points (N, 3) float metres object frame,
            colours (N, 3) float RGB in [0, 1]), as ``model_colours.load_object_colours``
            returns.
        rng: numpy.random.Generator.
        class_names: class names by class id (obj_id k is class k - 1); default the
            bundled YCB-V class table's.
        config: SceneColourConfig.

    Returns:
        (H, W, 3) uint8 RGB of the depth image's size.

    Raises:
        TypeError: frame not a BopFrame. ValueError: an obj_id without a class or a class
            without colours.

    """
    if not isinstance(frame, BopFrame):
        raise TypeError(f'frame must be a BopFrame, got {type(frame).__name__}')
    if not isinstance(object_colours, dict):
        raise TypeError(f'object_colours must be a dict name -> (points, colours), got '
                        f'{type(object_colours).__name__}')
    if class_names is None:
        from cloudaae_ros.data.object_models import default_class_table
        class_names = default_class_table().names
    instances = []
    for gt in frame.gts:
        class_id = obj_id_to_class_id(gt.obj_id)
        if class_id >= len(class_names):
            raise ValueError(f'obj_id {gt.obj_id} is class {class_id}, but there are only '
                             f'{len(class_names)} class names')
        name = class_names[class_id]
        if name not in object_colours:
            raise ValueError(f'no colours for class {name!r} (obj_id {gt.obj_id}) in '
                             f'object_colours')
        points, colours = object_colours[name]
        instances.append(ColouredInstance(gt.mask_visib, gt.R, gt.t, points, colours))
    return colour_image(frame.depth, frame.K, instances, rng, config)
