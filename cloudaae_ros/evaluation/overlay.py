# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pictures of pose estimates: the depth image as a colour map with the posed models on it.

:func:`draw_overlay` is shared by the pose estimator node's ``overlay`` topic and the
``visualize`` / ``evaluate --overlays`` commands: each estimate's model points, moved by
its pose and projected with K, are drawn in the class colour (:func:`class_bgr`, the same
palette as the node's RViz markers) with 'name score' written beside them; a ground-truth
pose, where given, is drawn as the white outline of its projected model. Images are BGR
uint8 (OpenCV order, ``bgr8`` on ROS).
"""

from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from cloudaae_ros.data.bop_dataset import obj_id_to_class_id
from cloudaae_ros.data.object_models import subsample_evenly
from cloudaae_ros.geometry.backprojection import check_intrinsics, depth_to_metres, project

#: distinct RGB colours in 0..1, picked by class id (cycled)
PALETTE = ((0.90, 0.10, 0.10), (0.10, 0.70, 0.10), (0.10, 0.30, 0.95), (0.95, 0.75, 0.05),
           (0.80, 0.10, 0.80), (0.05, 0.80, 0.80), (0.95, 0.50, 0.05), (0.50, 0.30, 0.10),
           (0.55, 0.55, 0.95), (0.40, 0.90, 0.40), (0.95, 0.45, 0.65), (0.60, 0.60, 0.60))
#: BGR of the ground-truth outlines
OUTLINE_BGR = (255, 255, 255)


class OverlayPose(NamedTuple):
    """One posed object to draw.

    Attributes:
        class_id: int >= 0, picks the colour.
        points: (N, 3) float model points, metres, object frame.
        R: (3, 3) float rotation object -> camera.
        t: (3,) float translation, metres, camera frame.
        label: str written beside the object ('' = none), e.g. 'mug 0.87'.

    """

    class_id: int
    points: np.ndarray
    R: np.ndarray
    t: np.ndarray
    label: str = ''


def _check_class_id(class_id):
    if isinstance(class_id, bool) or not isinstance(class_id, (int, np.integer)) or \
            class_id < 0:
        raise ValueError(f'class_id must be an integer >= 0, got {class_id!r}')
    return int(class_id)


def class_rgb(class_id):
    """Return the colour of a class id.

    Args:
        class_id: int >= 0.

    Returns:
        (r, g, b) floats in 0..1.

    """
    return PALETTE[_check_class_id(class_id) % len(PALETTE)]


def class_bgr(class_id):
    """Return the colour of a class id as OpenCV BGR.

    Args:
        class_id: int >= 0.

    Returns:
        (b, g, r) ints in 0..255.

    """
    r, g, b = class_rgb(class_id)
    return tuple(int(round(255 * c)) for c in (b, g, r))


def depth_colormap(depth, depth_scale=None, depth_range=None):
    """Draw a depth image as a colour map (near bright, far dark; invalid black).

    Args:
        depth: (H, W) uint16 (times ``depth_scale`` metres) or float metres; 0, NaN and
            infinity are invalid.
        depth_scale: metres per unit of an integer ``depth``, or None for float metres.
        depth_range: (near, far) metres mapped to the ends of the colour map, or None:
            the nearest and farthest valid pixel.

    Returns:
        (H, W, 3) uint8 BGR image.

    """
    metres = depth_to_metres(depth, depth_scale)  # (H, W) float32, 0 = invalid
    valid = metres > 0  # (H, W)
    if depth_range is None:
        near, far = (float(metres[valid].min()), float(metres[valid].max())) if valid.any() \
            else (0.0, 1.0)
    else:
        near, far = (float(v) for v in depth_range)
        if not near < far:
            raise ValueError(f'depth_range must be (near, far) with near < far, got '
                             f'{depth_range}')
    span = max(far - near, 1e-6)
    scaled = np.where(valid, (far - metres) / span, 0.0)  # (H, W) 1 = near
    gray = np.clip(scaled * 200.0 + 40.0, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(gray, cv2.COLORMAP_BONE)  # (H, W, 3) BGR
    image[~valid] = 0
    return image


def _model_points(points, count):
    """Return at most ``count`` of the (N, 3) ``points`` (metres), evenly spaced."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f'points must have shape (N, 3), got {pts.shape}')
    return subsample_evenly(pts, count)


def _project_posed(points, R, t, K, shape):
    """Return the (M, 2) int pixels (u, v) inside ``shape`` of the posed points in front."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    cam = pts @ R.T + t  # (N, 3) metres, camera frame
    cam = cam[np.isfinite(cam).all(axis=1) & (cam[:, 2] > 1e-6)]
    uv = np.round(project(cam, K))  # (M, 2)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])
    return uv[inside].astype(np.int64)


def _draw_outline(image, uv, radius):
    """Draw the white outline of the region the projected points ``uv`` (M, 2) cover."""
    mask = np.zeros(image.shape[:2], np.uint8)
    mask[uv[:, 1], uv[:, 0]] = 255
    size = 2 * radius + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    mask = cv2.morphologyEx(cv2.dilate(mask, kernel), cv2.MORPH_CLOSE, kernel)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(image, contours, -1, OUTLINE_BGR, 1, lineType=cv2.LINE_8)


def _draw_label(image, text, uv, color):
    """Write ``text`` on black beside the points ``uv`` (M, 2): right of them, else left."""
    (width, height), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    u = int(uv[:, 0].max()) + 6
    if u + width + 2 >= image.shape[1]:  # no room on the right
        u = int(uv[:, 0].min()) - 6 - width
    u = int(np.clip(u, 2, max(image.shape[1] - width - 3, 2)))
    v = int(np.clip(uv[:, 1].mean(), height + 3, image.shape[0] - base - 1))
    cv2.rectangle(image, (u - 2, v - height - 3), (u + width + 2, v + base), (0, 0, 0),
                  cv2.FILLED)
    cv2.putText(image, text, (u, v), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)


def draw_overlay(depth, K, estimates=(), depth_scale=None, ground_truth=(), depth_range=None,
                 max_points=1000, outline_radius=3, color=None):
    """Draw estimates (and ground-truth outlines) on the colour image or the depth colour map.

    Args:
        depth: (H, W) uint16 (times ``depth_scale`` metres) or float metres depth.
        K: (3, 3) float intrinsics of the depth image, pixels.
        estimates: iterable of :class:`OverlayPose`: each drawn as its projected model
            points (2 x 2 pixels from the projected pixel on, exactly the class
            colour) and its label beside them (right, or left where the right has no room;
            labels are drawn last, over points).
        depth_scale: metres per unit of an integer ``depth``, or None for float metres.
        ground_truth: iterable of :class:`OverlayPose`, drawn first as white outlines (the
            label is not written).
        depth_range: (near, far) metres of the colour map, or None (see
            :func:`depth_colormap`).
        max_points: int >= 1, model points drawn per object at most (evenly subsampled).
        outline_radius: int >= 1, pixels a ground-truth point covers when its outline is
            traced.
        color: (H, W, 3) uint8 RGB image registered to ``depth`` (same size), drawn on
            instead of the depth colour map; or None.

    Returns:
        (H, W, 3) uint8 BGR image; with no estimate and no ground truth, the plain colour
        map (or the colour image).

    Raises:
        ValueError: bad ``max_points``, or ``color`` not (H, W, 3) uint8 of the depth's size.

    """
    K = check_intrinsics(K)
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or \
            max_points < 1:
        raise ValueError(f'max_points must be an integer >= 1, got {max_points!r}')
    image = depth_colormap(depth, depth_scale, depth_range)
    if color is not None:
        color = np.asarray(color)
        if color.dtype != np.uint8 or color.shape != image.shape:
            raise ValueError(f'color must be (H, W, 3) uint8 RGB of the depth image size '
                             f'{image.shape[:2]}, got {color.dtype} {color.shape}')
        image = np.ascontiguousarray(color[..., ::-1])  # RGB -> BGR
    for pose in ground_truth:
        uv = _project_posed(_model_points(pose.points, max_points), pose.R, pose.t, K,
                            image.shape)
        if len(uv):
            _draw_outline(image, uv, int(outline_radius))
    drawn = []  # (projected pixels (M, 2), BGR, label) of the estimates in front
    for pose in estimates:
        uv = _project_posed(_model_points(pose.points, max_points), pose.R, pose.t, K,
                            image.shape)
        if len(uv):
            drawn.append((uv, class_bgr(pose.class_id), pose.label))
    for uv, color, _ in drawn:
        for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):  # 2 x 2 pixels a point
            image[np.minimum(uv[:, 1] + dv, image.shape[0] - 1),
                  np.minimum(uv[:, 0] + du, image.shape[1] - 1)] = color
    for uv, color, label in drawn:  # labels last, readable over other objects' points
        if label:
            _draw_label(image, label, uv, color)
    return image


class FrameEstimate(NamedTuple):
    """One estimate of a BOP frame, as a results CSV holds it.

    Attributes:
        obj_id: int, BOP object id (its class id picks the colour).
        score: float.
        R: (3, 3) float rotation model -> camera.
        t: (3,) float translation, metres.

    """

    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray


def estimates_by_frame(rows):
    """Group results CSV rows by frame.

    Args:
        rows: iterable of cloudaae_ros.evaluation.dataset_evaluation.BopCsvRow.

    Returns:
        dict (scene_id, im_id) -> list of :class:`FrameEstimate` (t in metres), sorted by
        frame.

    """
    out = {}
    for row in rows:
        out.setdefault((int(row.scene_id), int(row.im_id)), []).append(FrameEstimate(
            int(row.obj_id), float(row.score), np.asarray(row.R, np.float64).reshape(3, 3),
            np.asarray(row.t_mm, np.float64).reshape(3) * 0.001))
    return dict(sorted(out.items()))


def check_frames_in_dataset(frames, dataset):
    """Refuse estimates that do not belong to ``dataset``.

    Args:
        frames: dict (scene_id, im_id) -> list of :class:`FrameEstimate`.
        dataset: cloudaae_ros.data.bop_dataset.BopDataset.

    Raises:
        ValueError: one line naming the first frame or obj_id the dataset does not have.

    """
    scenes = set(dataset.scene_ids())
    known = set(dataset.obj_ids())
    where = f'{dataset.root}/{dataset.split}'
    for (scene_id, im_id), estimates in frames.items():
        if scene_id not in scenes or im_id not in dataset.image_ids(scene_id):
            raise ValueError(f'does not match the dataset: scene {scene_id} image '
                             f'{im_id} is not in {where}')
        for e in estimates:
            if e.obj_id not in known:
                raise ValueError(f'does not match the dataset: obj_id {e.obj_id} '
                                 f'(scene {scene_id} image {im_id}) is not in {dataset.root}'
                                 '/models/models_info.json')


def frame_overlay(frame, estimates, model_points, names=None, use_color=False):
    """Draw one BOP frame with its estimates and its ground truth's outlines.

    Args:
        frame: cloudaae_ros.data.bop_dataset.BopFrame.
        estimates: iterable of :class:`FrameEstimate`.
        model_points: callable obj_id -> (N, 3) float model points, metres.
        names: sequence of class names by class id, or None (obj_XXXXXX).
        use_color: draw on the frame's ``rgb/`` colour image where it has one (else on the
            depth colour map).

    Returns:
        (H, W, 3) uint8 BGR image (see :func:`draw_overlay`).

    """
    def name(obj_id):
        class_id = obj_id_to_class_id(obj_id)
        return names[class_id] if names and class_id < len(names) else f'obj_{obj_id:06d}'
    poses = [OverlayPose(obj_id_to_class_id(e.obj_id), model_points(e.obj_id), e.R, e.t,
                         f'{name(e.obj_id)} {e.score:.2f}') for e in estimates]
    truth = [OverlayPose(obj_id_to_class_id(g.obj_id), model_points(g.obj_id), g.R, g.t)
             for g in frame.gts]
    return draw_overlay(frame.depth_raw, frame.K, poses, frame.depth_scale, truth,
                        color=frame.color() if use_color else None)


def write_overlays(dataset, frames, output, limit=None, names=None, use_color=False):
    """Write the overlay PNG of each frame, ``<scene_id>_<im_id>.png`` (6 digits each).

    Args:
        dataset: cloudaae_ros.data.bop_dataset.BopDataset holding the frames.
        frames: dict (scene_id, im_id) -> list of :class:`FrameEstimate` (a frame with an
            empty list gets its plain colour map and ground-truth outlines).
        output: directory (created).
        limit: int >= 1, write only the first ``limit`` frames; None = all.
        names: class names by class id, or None.
        use_color: draw on each frame's colour image where it has one.

    Returns:
        list of pathlib.Path written, in frame order.

    Raises:
        ValueError: bad ``limit`` or a frame / obj_id not in the dataset.

    """
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or
                              limit < 1):
        raise ValueError(f'limit must be None or an integer >= 1, got {limit!r}')
    check_frames_in_dataset(frames, dataset)
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    written = []
    for (scene_id, im_id), estimates in list(frames.items())[:limit]:
        frame = dataset.load_frame(scene_id, im_id)
        image = frame_overlay(frame, estimates, dataset.model_points, names, use_color)
        path = output / f'{scene_id:06d}_{im_id:06d}.png'
        if not cv2.imwrite(str(path), image):
            raise ValueError(f'cannot write {path}')
        written.append(path)
    return written
