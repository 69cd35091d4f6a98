# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The one module converting ROS messages to numpy arrays and back.

Images follow REP 118 for depth: ``16UC1`` is millimetres (uint16), ``32FC1`` is metres
(float32); 0 or NaN is invalid. Label (segmentation) images hold one integer label per pixel
(0 = background) in ``mono8``, ``8UC1``, ``mono16``, ``16UC1`` or ``32SC1``. Every reader
honours ``step`` (row padding) and ``is_bigendian`` and raises :class:`MessageError` (a
``ValueError``) naming the problem for an unknown encoding, an empty, too large or
truncated image or a too-small ``step``; :func:`check_image` runs the same checks on the
message fields alone, before any pixel is copied.

Colour images (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``) decode to RGB
(:func:`image_to_rgb`). Poses (``pose_to_msg``, ``msg_to_pose``) live in
:mod:`cloudaae_ros.ros.pose_conversions` and are re-exported here.
"""

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from cloudaae_ros.data.bop_dataset import label_image
from cloudaae_ros.geometry.backprojection import check_intrinsics
from cloudaae_ros.ros.pose_conversions import msg_to_pose, pose_to_msg  # noqa: F401

#: depth encoding -> (numpy dtype, metres per unit or None for metres)
DEPTH_ENCODINGS = {'16UC1': (np.dtype(np.uint16), 0.001), '32FC1': (np.dtype(np.float32), None)}
#: label encoding -> numpy dtype of the pixels
LABEL_ENCODINGS = {'mono8': np.dtype(np.uint8), '8UC1': np.dtype(np.uint8),
                   'mono16': np.dtype(np.uint16), '16UC1': np.dtype(np.uint16),
                   '32SC1': np.dtype(np.int32)}

#: colour encoding -> (numpy dtype of one pixel, the byte of R, G and B in a pixel)
COLOR_ENCODINGS = {'rgb8': (np.dtype('V3'), (0, 1, 2)), 'bgr8': (np.dtype('V3'), (2, 1, 0)),
                   'rgba8': (np.dtype('V4'), (0, 1, 2)), 'bgra8': (np.dtype('V4'), (2, 1, 0))}

#: the ``problem`` of a :class:`MessageError`
PROBLEMS = ('encoding', 'empty', 'too_large', 'step', 'truncated', 'intrinsics')


class MessageError(ValueError):
    """A message that cannot be decoded.

    Attributes:
        problem: machine-readable problem, one of :data:`PROBLEMS`.

    """

    def __init__(self, problem, message):
        """Create the exception.

        Args:
            problem: str, one of :data:`PROBLEMS`.
            message: str, human-readable explanation.

        """
        assert problem in PROBLEMS, problem
        super().__init__(message)
        self.problem = problem


def check_image(msg, encodings, what, max_pixels=None):
    """Check the fields of a single-channel image message without copying its pixels.

    The size limit is checked first, so an image claiming a huge size is refused before
    anything is allocated for it.

    Args:
        msg: sensor_msgs/Image.
        encodings: dict encoding -> numpy dtype (or (dtype, ...) tuple) of the accepted
            encodings, e.g. :data:`LABEL_ENCODINGS`.
        what: str, image kind for error messages ('depth', 'label').
        max_pixels: int, largest accepted width * height, or None for no limit.

    Returns:
        numpy dtype of one pixel.

    Raises:
        MessageError: too large, unknown encoding, empty, step too small or data truncated.

    """
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if max_pixels is not None and height * width > max_pixels:
        raise MessageError('too_large', f'{what} image {width} x {height} has more than '
                           f'max_pixels = {max_pixels} pixels')
    if msg.encoding not in encodings:
        name = 'label image' if what == 'label' else what
        raise MessageError('encoding', f'unsupported {name} encoding {msg.encoding!r}; '
                           f'expected one of {", ".join(encodings)}')
    dtype = encodings[msg.encoding]
    dtype = np.dtype(dtype[0] if isinstance(dtype, tuple) else dtype)
    if height <= 0 or width <= 0:
        raise MessageError('empty', f'{what} image is empty ({height} x {width})')
    row_bytes = width * dtype.itemsize
    if step < row_bytes:
        raise MessageError('step', f'{what} image step {step} is smaller than width * bytes '
                           f'per pixel = {width} * {dtype.itemsize} = {row_bytes}')
    size = len(msg.data)
    if size < step * height:
        raise MessageError('truncated', f'{what} image data is truncated: {size} bytes, step '
                           f'* height = {step} * {height} = {step * height} expected')
    return dtype


def _image_pixels(msg, encodings, what, max_pixels=None):
    """Read the pixel rows of a single-channel image message.

    Args:
        msg: sensor_msgs/Image.
        encodings: accepted encodings (see :func:`check_image`).
        what: str, image kind for error messages ('depth', 'label').
        max_pixels: int, largest accepted width * height, or None.

    Returns:
        (H, W) array of the encoding's dtype (a copy, native byte order).

    """
    dtype = check_image(msg, encodings, what, max_pixels)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * dtype.itemsize
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    rows = buf[:step * height].reshape(height, step)[:, :row_bytes]
    order = '>' if msg.is_bigendian else '<'
    pixels = np.ascontiguousarray(rows).view(dtype.newbyteorder(order)).reshape(height, width)
    return pixels.astype(dtype)


def _fill_image(msg, pixels, encoding, header):
    """Fill ``msg`` with a tightly packed little-endian image."""
    pixels = np.ascontiguousarray(pixels, dtype=pixels.dtype.newbyteorder('<'))
    msg.header = header
    msg.height, msg.width = pixels.shape
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = pixels.shape[1] * pixels.dtype.itemsize
    msg.data = pixels.tobytes()
    return msg


def image_to_depth(msg, max_pixels=None):
    """Decode a depth image (REP 118).

    Args:
        msg: sensor_msgs/Image, encoding '16UC1' (millimetres) or '32FC1' (metres).
        max_pixels: int, largest accepted width * height, or None for no limit.

    Returns:
        (depth, depth_scale): depth is (H, W) uint16 with depth_scale 0.001 metres per unit
        for '16UC1', or (H, W) float32 metres with depth_scale None for '32FC1'.
        0 (and NaN for 32FC1) marks invalid pixels.

    Raises:
        MessageError: too large, unknown encoding, empty image, step too small or data
            truncated.

    """
    pixels = _image_pixels(msg, DEPTH_ENCODINGS, 'depth', max_pixels)
    return pixels, DEPTH_ENCODINGS[msg.encoding][1]


def image_to_labels(msg, max_pixels=None):
    """Decode a label (segmentation) image.

    Args:
        msg: sensor_msgs/Image, encoding mono8, 8UC1, mono16, 16UC1 or 32SC1.
        max_pixels: int, largest accepted width * height, or None for no limit.

    Returns:
        (H, W) int32 labels, 0 = background.

    Raises:
        MessageError: too large, unknown encoding, empty image, step too small or data
            truncated.

    """
    return _image_pixels(msg, LABEL_ENCODINGS, 'label', max_pixels).astype(np.int32)


def depth_to_image(depth, header, encoding='16UC1'):
    """Encode a depth image (REP 118).

    Args:
        depth: (H, W) float metres (0, NaN or negative = invalid), or uint16 millimetres
            (only with encoding '16UC1').
        header: std_msgs/Header to copy into the message.
        encoding: '16UC1' (millimetres; metres are rounded, depth beyond 65.535 m or invalid
            becomes 0) or '32FC1' (metres; invalid becomes 0).

    Returns:
        sensor_msgs/Image.

    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f'depth must have shape (H, W), got {depth.shape}')
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f'unsupported depth encoding {encoding!r}; expected one of '
                         f'{", ".join(DEPTH_ENCODINGS)}')
    if depth.dtype == np.uint16:
        if encoding != '16UC1':
            raise ValueError('uint16 depth (millimetres) can only be encoded as 16UC1')
        pixels = depth
    elif np.issubdtype(depth.dtype, np.floating):
        metres = depth.astype(np.float64)
        metres[~np.isfinite(metres) | (metres < 0)] = 0.0
        if encoding == '16UC1':
            mm = np.round(metres * 1000.0)
            mm[mm > np.iinfo(np.uint16).max] = 0
            pixels = mm.astype(np.uint16)
        else:
            pixels = metres.astype(np.float32)
    else:
        raise TypeError(f'depth must be float metres or uint16 millimetres, got {depth.dtype}')
    return _fill_image(Image(), pixels, encoding, header)


def labels_to_image(labels, header, encoding='16UC1'):
    """Encode a label image.

    Args:
        labels: (H, W) integer labels, 0 = background; each must fit the encoding.
        header: std_msgs/Header to copy into the message.
        encoding: mono8, 8UC1, mono16, 16UC1 or 32SC1.

    Returns:
        sensor_msgs/Image.

    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f'labels must have shape (H, W), got {labels.shape}')
    if not (np.issubdtype(labels.dtype, np.integer) or labels.dtype == np.bool_):
        raise TypeError(f'labels must be an integer array, got {labels.dtype}')
    if encoding not in LABEL_ENCODINGS:
        raise ValueError(f'unsupported label image encoding {encoding!r}; expected one of '
                         f'{", ".join(LABEL_ENCODINGS)}')
    dtype = LABEL_ENCODINGS[encoding]
    info = np.iinfo(dtype)
    if labels.size and (labels.min() < info.min or labels.max() > info.max):
        raise ValueError(f'labels span {labels.min()}..{labels.max()}, outside the '
                         f'{encoding} range {info.min}..{info.max}')
    return _fill_image(Image(), labels.astype(dtype), encoding, header)


def _colour_to_image(image, header, encoding):
    """Encode (H, W, 3) uint8 pixels (in ``encoding``'s channel order), tightly packed."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        order = encoding[:3].upper()
        raise ValueError(f'image must be (H, W, 3) uint8 {order}, got {image.shape} '
                         f'{image.dtype}')
    msg = Image()
    msg.header = header
    msg.height, msg.width = image.shape[:2]
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = 3 * image.shape[1]
    msg.data = np.ascontiguousarray(image).tobytes()
    return msg


def bgr_to_image(image, header):
    """Encode a colour image as ``bgr8``.

    Args:
        image: (H, W, 3) uint8, BGR (OpenCV order).
        header: std_msgs/Header to copy into the message.

    Returns:
        sensor_msgs/Image, tightly packed (step = 3 W).

    """
    return _colour_to_image(image, header, 'bgr8')


def rgb_to_image(image, header):
    """Encode a colour image as ``rgb8``.

    Args:
        image: (H, W, 3) uint8, RGB (e.g. ``BopFrame.color()``).
        header: std_msgs/Header to copy into the message.

    Returns:
        sensor_msgs/Image, tightly packed (step = 3 W).

    """
    return _colour_to_image(image, header, 'rgb8')


def image_to_rgb(msg, max_pixels=None):
    """Decode a colour image: ``rgb8``, ``bgr8``, ``rgba8`` or ``bgra8`` (alpha dropped).

    Args:
        msg: sensor_msgs/Image.
        max_pixels: int, largest accepted width * height, or None for no limit.

    Returns:
        (H, W, 3) uint8 RGB (a copy).

    Raises:
        MessageError: too large, another encoding (mono8, 16UC1, yuv422, ...), empty, step
            too small or truncated.

    """
    # the checks of a single-channel image whose 'pixel' is 3 or 4 bytes
    dtype = check_image(msg, COLOR_ENCODINGS, 'colour', max_pixels)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    channels = dtype.itemsize
    rows = np.frombuffer(msg.data, dtype=np.uint8)[:step * height].reshape(height, step)
    pixels = rows[:, :channels * width].reshape(height, width, channels)
    rgb = np.empty((height, width, 3), np.uint8)
    for channel, byte in enumerate(COLOR_ENCODINGS[msg.encoding][1]):
        rgb[:, :, channel] = pixels[:, :, byte]  # 1.2 ms at 640x480; a reversed view: 8
    return rgb


def image_to_bgr(msg, max_pixels=None):
    """Decode a colour image as :func:`image_to_rgb` does, in BGR (OpenCV) order.

    Returns:
        (H, W, 3) uint8 BGR (a copy).

    Raises:
        MessageError: as :func:`image_to_rgb`.

    """
    return np.ascontiguousarray(image_to_rgb(msg, max_pixels)[:, :, ::-1])


#: ``camera_matrix`` choices: the CameraInfo matrix whose intrinsics are used
CAMERA_MATRICES = ('P', 'K')


def _checked_matrix(values, size, name):
    """Return a CameraInfo matrix field as (3, 3) float64 pixels, or None when all zero.

    Args:
        values: the field (``msg.k`` or ``msg.p``).
        size: int, its expected number of entries (9 or 12).
        name: 'K' or 'P', for messages.

    Raises:
        MessageError: (problem 'intrinsics') wrong size, not finite or not a pinhole matrix.

    """
    M = np.asarray(values, dtype=np.float64).reshape(-1)
    if M.size != size:
        raise MessageError('intrinsics', f'camera_info {name} must have {size} entries, got '
                           f'{M.size}')
    if not np.all(np.isfinite(M)):
        raise MessageError('intrinsics', f'camera_info {name} has NaN or infinite entries')
    if not np.any(M):
        return None
    M = M.reshape(3, -1)[:, :3]  # K, or the left 3x3 of P = [K' | K' t]
    try:
        return check_intrinsics(M)
    except ValueError as exc:
        raise MessageError('intrinsics', f'camera_info {name} is not a pinhole matrix: {exc}') \
            from exc


def camera_info_to_intrinsics(msg, camera_matrix='P'):
    """Read the intrinsics of a camera info message and say which matrix gave them.

    REP 104: a rectified image (``image_rect``, distortion removed) is described by the
    projection matrix P, a raw one (``image_raw``) by K with the distortion D. With
    ``camera_matrix`` 'P', P[:3, :3] is used when P is set (not all zero), else K; with 'K',
    always K. P's last column (a stereo baseline, zero for a monocular or left camera) and
    the rectification rotation R are not applied: poses are in the rectified camera frame.
    K is checked whenever it is set, so a malformed K refuses the message even when P is
    used.

    Args:
        msg: sensor_msgs/CameraInfo.
        camera_matrix: 'P' or 'K' (see :data:`CAMERA_MATRICES`).

    Returns:
        (matrix, source): (3, 3) float64 intrinsics, pixels, and 'P' or 'K'.

    Raises:
        ValueError: ``camera_matrix`` is not 'P' or 'K'.
        MessageError: (problem 'intrinsics') the matrix used (or K) is malformed, or K and
            the matrix asked for are all zero (uncalibrated camera).

    """
    if camera_matrix not in CAMERA_MATRICES:
        raise ValueError(f'camera_matrix must be one of {", ".join(CAMERA_MATRICES)}, got '
                         f'{camera_matrix!r}')
    K = _checked_matrix(msg.k, 9, 'K')
    if camera_matrix == 'P':
        P = _checked_matrix(msg.p, 12, 'P')
        if P is not None:
            return P, 'P'
    if K is None:
        also = ' and so is P' if camera_matrix == 'P' else ''
        raise MessageError('intrinsics', f'camera_info K is all zeros{also} (uncalibrated '
                           'camera)')
    return K, 'K'


def camera_info_to_matrix(msg, camera_matrix='P'):
    """Read the intrinsics of a camera info message (see :func:`camera_info_to_intrinsics`).

    Args:
        msg: sensor_msgs/CameraInfo.
        camera_matrix: 'P' (P[:3, :3] when P is set, else K) or 'K'.

    Returns:
        (3, 3) float64 intrinsics, pixels.

    Raises:
        MessageError: (problem 'intrinsics') no usable matrix (see
            :func:`camera_info_to_intrinsics`).

    """
    return camera_info_to_intrinsics(msg, camera_matrix)[0]


def camera_info_is_distorted(msg):
    """Return True if the camera info has a non-zero distortion coefficient D."""
    return bool(np.any(np.asarray(msg.d, dtype=np.float64) != 0))  # NaN counts as set


def matrix_to_camera_info(K, width, height, header):
    """Build a camera info message for an undistorted pinhole camera.

    Args:
        K: (3, 3) float intrinsics, pixels.
        width: int, image width, pixels.
        height: int, image height, pixels.
        header: std_msgs/Header to copy into the message.

    Returns:
        sensor_msgs/CameraInfo with plumb_bob zero distortion, R = I and P = [K | 0].

    """
    K = check_intrinsics(K)
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f'camera size must be positive, got {width} x {height}')
    msg = CameraInfo()
    msg.header = header
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = 'plumb_bob'
    msg.d = [0.0] * 5
    msg.k = K.reshape(9).tolist()
    msg.r = np.eye(3).reshape(9).tolist()
    msg.p = np.hstack([K, np.zeros((3, 1))]).reshape(12).tolist()
    return msg


def frame_to_messages(frame, header, depth_encoding='16UC1', step=1):
    """Encode a BOP frame as the pose estimator's three input messages.

    Args:
        frame: cloudaae_ros.data.bop_dataset.BopFrame.
        header: std_msgs/Header shared by the three messages (stamp and frame_id).
        depth_encoding: '16UC1' (millimetres; the stored PNG values when the frame's
            depth_scale is 1 mm) or '32FC1' (metres).
        step: int >= 1, keep every ``step``-th pixel of each row and column (K scaled to
            match); 1 = full size.

    Returns:
        (depth, camera_info, mask): sensor_msgs/Image, sensor_msgs/CameraInfo and the
        '16UC1' label image (pixel = BOP obj_id of the first visible instance, 0 =
        background).

    Raises:
        ValueError: unknown encoding or ``step`` < 1.

    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ValueError(f'step must be an integer >= 1, got {step!r}')
    if depth_encoding not in DEPTH_ENCODINGS:
        raise ValueError(f'unsupported depth encoding {depth_encoding!r}; expected one of '
                         f'{", ".join(DEPTH_ENCODINGS)}')
    if depth_encoding == '16UC1' and np.isclose(frame.depth_scale, 0.001):
        depth = frame.depth_raw[::step, ::step]  # (h, w) uint16 millimetres
    else:
        depth = frame.depth[::step, ::step]  # (h, w) float32 metres
    labels = label_image(frame)[::step, ::step]  # (h, w) uint16
    K = frame.K * np.array([[1.0 / step], [1.0 / step], [1.0]])  # (3, 3) pixels
    height, width = depth.shape
    return (depth_to_image(depth, header, depth_encoding),
            matrix_to_camera_info(K, width, height, header),
            labels_to_image(labels, header, '16UC1'))
