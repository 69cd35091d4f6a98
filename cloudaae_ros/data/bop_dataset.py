# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Reader for datasets in the BOP format (https://github.com/thodan/bop_toolkit).

Layout read here (lengths in the files are millimetres, everything returned is metres)::

    <root>/models/models_info.json        {obj_id: {diameter (mm), symmetries_*...}}
    <root>/models/obj_XXXXXX.ply          model vertices, mm
    <root>/<split>/<scene_id:06d>/scene_camera.json   {im_id: {cam_K (9, row-major),
                                                       depth_scale (mm per unit)}}
    <root>/<split>/<scene_id:06d>/scene_gt.json       {im_id: [{obj_id, cam_R_m2c (9),
                                                        cam_t_m2c (3, mm)}, ...]}
    <root>/<split>/<scene_id:06d>/scene_gt_info.json  optional, per-gt dicts
    <root>/<split>/<scene_id:06d>/depth/<im_id:06d>.png           uint16
    <root>/<split>/<scene_id:06d>/mask_visib/<im_id:06d>_<gt:06d>.png
    <root>/<split>/<scene_id:06d>/rgb/<im_id:06d>.png (or .jpg)   optional

Poses map model points into the camera frame (OpenCV): ``x_cam = R @ x_model + t``.
Object ids map to network classes by the YCB-V numbering: ``obj_id`` k is class k - 1
(:func:`obj_id_to_class_id`, the one place that rule is written).
"""

import json
import os
from dataclasses import dataclass, field
from typing import Mapping, Optional, Tuple

import cv2
import numpy as np

_PLY_TYPES = {'char': 'i1', 'int8': 'i1', 'uchar': 'u1', 'uint8': 'u1', 'short': 'i2',
              'int16': 'i2', 'ushort': 'u2', 'uint16': 'u2', 'int': 'i4', 'int32': 'i4',
              'uint': 'u4', 'uint32': 'u4', 'float': 'f4', 'float32': 'f4', 'double': 'f8',
              'float64': 'f8'}


def obj_id_to_class_id(obj_id, num_classes=None):
    """Return the network class of a BOP ``obj_id`` (obj_id k is class k - 1).

    Args:
        obj_id: int >= 1, BOP object id (also the label-image value of that object).
        num_classes: None, or the number of classes the class id must be below.

    Raises:
        ValueError: obj_id < 1, or the class is not below ``num_classes``.

    """
    if isinstance(obj_id, bool) or not isinstance(obj_id, (int, np.integer)) or obj_id < 1:
        raise ValueError(f'BOP obj_id must be an int >= 1, got {obj_id!r}')
    class_id = int(obj_id) - 1
    if num_classes is not None and class_id >= num_classes:
        raise ValueError(f'BOP obj_id {obj_id} maps to class {class_id}, but the model has '
                         f'classes 0..{num_classes - 1}')
    return class_id


def class_id_to_obj_id(class_id):
    """Return the BOP ``obj_id`` of a network class (the inverse of obj_id_to_class_id)."""
    if isinstance(class_id, bool) or not isinstance(class_id, (int, np.integer)) or class_id < 0:
        raise ValueError(f'class id must be an int >= 0, got {class_id!r}')
    return int(class_id) + 1


def frame_segments(frame):
    """Return the estimator's segments of a frame: [(class id, mask_visib (H, W) bool)]."""
    return [(obj_id_to_class_id(g.obj_id), g.mask_visib) for g in frame.gts]


@dataclass(frozen=True, eq=False)
class BopGt:
    """One ground-truth object instance of a frame.

    Attributes:
        gt_index: int, position in the image's ``scene_gt.json`` list.
        obj_id: int, BOP object id.
        R: (3, 3) float64, rotation model -> camera.
        t: (3,) float64, translation model -> camera, metres.
        mask_visib: (H, W) bool, visible part of the object.
        info: dict from ``scene_gt_info.json`` (bbox_obj, visib_fract, ...), empty if absent.

    """

    gt_index: int
    obj_id: int
    R: np.ndarray
    t: np.ndarray
    mask_visib: np.ndarray
    info: Mapping = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class BopFrame:
    """One image of a BOP scene.

    Attributes:
        scene_id: int.
        im_id: int.
        K: (3, 3) float64, intrinsics, pixels.
        depth_raw: (H, W) uint16, depth PNG as stored.
        depth_scale: float, metres per unit of ``depth_raw`` (BOP depth_scale * 0.001).
        depth: (H, W) float32, metres, 0 = invalid.
        gts: tuple of :class:`BopGt`, in ``scene_gt.json`` order.
        rgb: (H, W, 3) uint8 BGR image, or None (not loaded or absent).
        rgb_path: path of the image's ``rgb/<im_id:06d>.png`` (or ``.jpg``), or None
            (absent); :meth:`color` reads it on first use.

    """

    scene_id: int
    im_id: int
    K: np.ndarray
    depth_raw: np.ndarray
    depth_scale: float
    depth: np.ndarray
    gts: Tuple[BopGt, ...]
    rgb: Optional[np.ndarray] = None
    rgb_path: Optional[str] = None

    def color(self):
        """The colour image registered to the depth image, read on first use.

        Returns:
            (H, W, 3) uint8 RGB, or None when the frame has no ``rgb/`` image.

        Raises:
            ValueError: the image cannot be decoded, is not 8-bit colour, or its size is
                not the depth image's.

        """
        if self.rgb_path is None:
            return None
        cached = self.__dict__.get('_color')
        if cached is None:
            cached = _read_color(self.rgb_path, self.depth_raw.shape)
            object.__setattr__(self, '_color', cached)
        return cached


def _read_color(path, shape):
    """(H, W, 3) uint8 RGB of a BOP ``rgb/`` image that must match ``shape`` (H, W)."""
    bgr = read_png(path, np.uint8)
    if bgr.ndim == 2:
        bgr = np.repeat(bgr[..., None], 3, axis=2)
    if bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise ValueError(f'{path} is not a colour image (shape {bgr.shape})')
    if bgr.shape[:2] != tuple(shape):
        raise ValueError(f'{path} is {bgr.shape[1]}x{bgr.shape[0]}, its depth image '
                         f'{shape[1]}x{shape[0]}: colour must be registered to depth')
    return np.ascontiguousarray(bgr[..., 2::-1])  # BGR(A) -> RGB


def label_image(frame):
    """Build the label image of a BOP frame.

    Args:
        frame: :class:`BopFrame`.

    Returns:
        (H, W) uint16 labels: the obj_id of the first ground-truth instance (in
        ``scene_gt.json`` order) whose visible mask covers the pixel, 0 = background.

    Raises:
        TypeError: ``frame`` is not a BopFrame.

    """
    if not isinstance(frame, BopFrame):
        raise TypeError(f'frame must be a BopFrame, got {type(frame).__name__}')
    labels = np.zeros(frame.depth_raw.shape, dtype=np.uint16)  # (H, W)
    for gt in frame.gts:
        labels[gt.mask_visib & (labels == 0)] = gt.obj_id
    return labels


def read_json(path):
    """Read a JSON file with clear errors.

    Args:
        path: str, file path.

    Returns:
        the decoded object.

    Raises:
        FileNotFoundError: the file does not exist (message names it).
        ValueError: the file is not valid JSON (message names it).

    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f'BOP file not found: {path}')
    with open(path, 'r', encoding='utf-8') as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f'malformed JSON in {path}: {exc}') from exc


def _int_keys(obj, path):
    if not isinstance(obj, dict):
        raise ValueError(f'{path} must hold a JSON object keyed by id')
    try:
        return {int(k): v for k, v in obj.items()}
    except ValueError as exc:
        raise ValueError(f'{path} has a non-integer key: {exc}') from exc


def _floats(entry, key, size, path):
    try:
        arr = np.asarray(entry[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'{path}: missing or non-numeric {key!r} ({exc})') from exc
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise ValueError(f'{path}: {key!r} must be {size} finite numbers, got {arr.size}')
    return arr.reshape(size)


def read_png(path, expect_dtype=None):
    """Read a PNG unchanged with OpenCV.

    Args:
        path: str, file path.
        expect_dtype: numpy dtype the image must have, or None.

    Returns:
        (H, W) or (H, W, C) array as stored.

    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f'BOP image not found: {path}')
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f'could not decode image {path}')
    if expect_dtype is not None and img.dtype != expect_dtype:
        raise ValueError(f'{path} must be {np.dtype(expect_dtype)}, got {img.dtype}')
    return img


def _parse_ply_header(f, path):
    if f.readline().strip() != b'ply':
        raise ValueError(f'{path} is not a PLY file')
    fmt, elements = None, []
    while True:
        line = f.readline()
        if not line:
            raise ValueError(f'{path}: PLY header has no end_header')
        words = line.decode('ascii', 'replace').split()
        if not words or words[0] in ('comment', 'obj_info'):
            continue
        if words[0] == 'end_header':
            return fmt, elements
        if words[0] == 'format':
            fmt = words[1]
        elif words[0] == 'element':
            elements.append((words[1], int(words[2]), []))
        elif words[0] == 'property' and elements:
            elements[-1][2].append(words[1:])


def read_ply_vertices(path):
    """Read the vertex positions of a PLY file (ascii or binary).

    Args:
        path: str, file path.

    Returns:
        (N, 3) float64, in the file's units.

    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f'BOP model not found: {path}')
    with open(path, 'rb') as f:
        fmt, elements = _parse_ply_header(f, path)
        body = f.read()
    names = [e[0] for e in elements]
    if 'vertex' not in names:
        raise ValueError(f'{path}: PLY has no vertex element')
    index = names.index('vertex')
    _, count, props = elements[index]
    prop_names = [p[-1] for p in props]
    if not {'x', 'y', 'z'} <= set(prop_names) or any(p[0] == 'list' for p in props):
        raise ValueError(f'{path}: vertex element needs scalar x, y, z properties')
    cols = [prop_names.index(c) for c in 'xyz']
    if fmt == 'ascii':
        skip = sum(e[1] for e in elements[:index])
        lines = body.decode('ascii', 'replace').splitlines()[skip:skip + count]
        rows = np.array([line.split() for line in lines], dtype=np.float64).reshape(-1, len(props))
        verts = rows[:, cols]
    elif fmt in ('binary_little_endian', 'binary_big_endian'):
        order = '<' if fmt == 'binary_little_endian' else '>'
        offset = 0
        for _, n_prev, prev_props in elements[:index]:
            if any(p[0] == 'list' for p in prev_props):
                raise ValueError(f'{path}: list element before vertex is not supported')
            offset += n_prev * np.dtype([(p[-1], order + _PLY_TYPES[p[0]])
                                         for p in prev_props]).itemsize
        try:
            dtype = np.dtype([(p[-1], order + _PLY_TYPES[p[0]]) for p in props])
        except KeyError as exc:
            raise ValueError(f'{path}: unknown PLY property type {exc}') from exc
        data = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        verts = np.stack([data[c].astype(np.float64) for c in 'xyz'], axis=1)
    else:
        raise ValueError(f'{path}: unknown PLY format {fmt!r}')
    if len(verts) != count:
        raise ValueError(f'{path}: expected {count} vertices, read {len(verts)}')
    return verts


def _scene_dir_name(scene_id):
    return f'{int(scene_id):06d}'


class BopDataset:
    """Read-only access to one split of a BOP dataset.

    JSON files are read once and cached; images are read on every :meth:`load_frame`.

    Args:
        root: str, dataset root (holding ``models/`` and the split folders).
        split: str, split folder name ('test', 'train_pbr', ...).
        load_rgb: bool, also read ``rgb/`` images (BGR uint8) when present.

    Raises:
        FileNotFoundError: ``root`` or ``root/split`` does not exist.

    """

    def __init__(self, root, split='test', load_rgb=False):
        """Open the dataset (see the class docstring)."""
        self.root = os.fspath(root)
        self.split = str(split)
        self.load_rgb = bool(load_rgb)
        if not os.path.isdir(self.root):
            raise FileNotFoundError(f'BOP dataset root not found: {self.root}')
        self.split_dir = os.path.join(self.root, self.split)
        if not os.path.isdir(self.split_dir):
            raise FileNotFoundError(f'BOP split not found: {self.split_dir}')
        self._scenes = {}
        self._models_info = None
        self._points = {}

    def scene_ids(self):
        """Return the sorted scene ids of the split (all-digit folder names)."""
        return sorted(int(n) for n in os.listdir(self.split_dir)
                      if n.isdigit() and os.path.isdir(os.path.join(self.split_dir, n)))

    def scene_dir(self, scene_id):
        """Return the folder of ``scene_id``, raising FileNotFoundError if absent."""
        path = os.path.join(self.split_dir, _scene_dir_name(scene_id))
        if not os.path.isdir(path):
            raise FileNotFoundError(f'BOP scene not found: {path}')
        return path

    def _scene(self, scene_id):
        scene_id = int(scene_id)
        if scene_id not in self._scenes:
            folder = self.scene_dir(scene_id)
            cam_path = os.path.join(folder, 'scene_camera.json')
            gt_path = os.path.join(folder, 'scene_gt.json')
            info_path = os.path.join(folder, 'scene_gt_info.json')
            info = (_int_keys(read_json(info_path), info_path)
                    if os.path.isfile(info_path) else {})
            self._scenes[scene_id] = (_int_keys(read_json(cam_path), cam_path),
                                      _int_keys(read_json(gt_path), gt_path), info)
        return self._scenes[scene_id]

    def image_ids(self, scene_id):
        """Return the sorted image ids of a scene (keys of ``scene_camera.json``)."""
        return sorted(self._scene(scene_id)[0])

    def _camera(self, scene_id, im_id):
        cameras = self._scene(scene_id)[0]
        path = os.path.join(self.scene_dir(scene_id), 'scene_camera.json')
        if im_id not in cameras:
            raise ValueError(f'image {im_id} is not in {path}')
        cam = cameras[im_id]
        K = _floats(cam, 'cam_K', 9, path).reshape(3, 3)
        scale_mm = float(cam.get('depth_scale', 1.0)) if isinstance(cam, dict) else 1.0
        if not (np.isfinite(scale_mm) and scale_mm > 0):
            raise ValueError(f'{path}: depth_scale of image {im_id} must be > 0')
        return K, scale_mm * 0.001

    def _gts(self, scene_id, im_id, shape):
        _, gts, infos = self._scene(scene_id)
        folder = self.scene_dir(scene_id)
        path = os.path.join(folder, 'scene_gt.json')
        entries = gts.get(im_id, [])
        if not isinstance(entries, list):
            raise ValueError(f'{path}: image {im_id} must map to a list of instances')
        out = []
        for idx, entry in enumerate(entries):
            R = _floats(entry, 'cam_R_m2c', 9, path).reshape(3, 3)
            t = _floats(entry, 'cam_t_m2c', 3, path) * 0.001
            try:
                obj_id = int(entry['obj_id'])
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f'{path}: image {im_id} gt {idx} has no obj_id') from exc
            mask_path = os.path.join(folder, 'mask_visib', f'{im_id:06d}_{idx:06d}.png')
            mask = read_png(mask_path)
            if mask.shape[:2] != shape:
                raise ValueError(f'{mask_path} has shape {mask.shape}, depth has {shape}')
            mask = mask if mask.ndim == 2 else mask[..., 0]
            info = infos.get(im_id, [])
            info = dict(info[idx]) if isinstance(info, list) and idx < len(info) else {}
            out.append(BopGt(idx, obj_id, R, t, mask != 0, info))
        return tuple(out)

    def _rgb(self, folder, im_id):
        path = self._rgb_path(folder, im_id)
        return None if path is None else read_png(path, np.uint8)

    @staticmethod
    def _rgb_path(folder, im_id):
        """Path of ``rgb/<im_id:06d>.png`` or ``.jpg`` (the first that exists), or None."""
        for ext in ('png', 'jpg', 'jpeg'):
            path = os.path.join(folder, 'rgb', f'{im_id:06d}.{ext}')
            if os.path.isfile(path):
                return path
        return None

    def load_frame(self, scene_id, im_id):
        """Load one image with its camera, depth and ground truth.

        Args:
            scene_id: int.
            im_id: int.

        Returns:
            :class:`BopFrame` (depth in metres, translations in metres).

        Raises:
            FileNotFoundError: a scene folder, JSON file or PNG is missing.
            ValueError: malformed JSON, unknown ``im_id`` or inconsistent images.

        """
        scene_id, im_id = int(scene_id), int(im_id)
        K, scale = self._camera(scene_id, im_id)
        folder = self.scene_dir(scene_id)
        raw = read_png(os.path.join(folder, 'depth', f'{im_id:06d}.png'), np.uint16)
        if raw.ndim != 2:
            raise ValueError(f'depth image of scene {scene_id} image {im_id} is not (H, W)')
        depth = (raw.astype(np.float64) * scale).astype(np.float32)  # (H, W) metres
        gts = self._gts(scene_id, im_id, raw.shape)
        rgb = self._rgb(folder, im_id) if self.load_rgb else None
        return BopFrame(scene_id, im_id, K, raw, scale, depth, gts, rgb,
                        self._rgb_path(folder, im_id))

    def frames(self):
        """Iterate over every frame of the split, by scene id then image id.

        Returns:
            iterator of :class:`BopFrame`.

        """
        for scene_id in self.scene_ids():
            for im_id in self.image_ids(scene_id):
                yield self.load_frame(scene_id, im_id)

    @property
    def models_info(self):
        """Dict obj_id -> models_info.json entry, plus 'diameter_m' and 'symmetric'."""
        if self._models_info is None:
            path = os.path.join(self.root, 'models', 'models_info.json')
            info = _int_keys(read_json(path), path)
            out = {}
            for obj_id, entry in info.items():
                diameter = _floats(entry, 'diameter', 1, path)[0]
                entry = dict(entry)
                entry['diameter_m'] = float(diameter) * 0.001
                entry['symmetric'] = bool(entry.get('symmetries_discrete') or
                                          entry.get('symmetries_continuous'))
                out[obj_id] = entry
            self._models_info = out
        return self._models_info

    def obj_ids(self):
        """Return the sorted object ids listed in ``models_info.json``."""
        return sorted(self.models_info)

    def model_path(self, obj_id):
        """Return the path of ``models/obj_XXXXXX.ply`` for ``obj_id``."""
        return os.path.join(self.root, 'models', f'obj_{int(obj_id):06d}.ply')

    def model_points(self, obj_id):
        """Return the model vertices of ``obj_id``.

        Args:
            obj_id: int.

        Returns:
            (N, 3) float32, metres, model frame (a fresh copy on every call).

        """
        obj_id = int(obj_id)
        if obj_id not in self._points:
            verts = read_ply_vertices(self.model_path(obj_id))  # (N, 3) mm
            self._points[obj_id] = (verts * 0.001).astype(np.float32)
        return self._points[obj_id].copy()
