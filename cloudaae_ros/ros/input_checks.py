# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The pose estimator's input checks: one message, a matched triple, a decoded frame.

Each check reports a problem through ``bad(kind, text)`` (the node counts it as
``bad_<kind>`` in /diagnostics and logs it, throttled per kind) and returns a falsy value;
nothing here raises for bad input. ``kind`` is one of :data:`BAD_KINDS`.
"""

from cloudaae_ros.ros import conversions as conv

#: ``bad_<kind>`` counters of /diagnostics: '<topic>_<problem>' for a message that cannot be
#: decoded (topic depth, mask, color or camera_info; problem one of conversions.PROBLEMS;
#: ``color_size_mismatch`` / ``color_frame_id_mismatch``: a colour image of another size or
#: frame than its depth image, not registered to it), then
#: frame-level problems and internal failures (a frame or callback that raised).
BAD_KINDS = tuple(f'{topic}_{problem}' for topic in ('depth', 'mask', 'color')
                  for problem in conv.PROBLEMS if problem != 'intrinsics') + (
    'color_size_mismatch', 'color_frame_id_mismatch',
    'camera_info_intrinsics', 'frame_id_mismatch', 'size_mismatch', 'depth_no_valid',
    'detections_2d_malformed', 'estimator_error', 'callback_error')


def check_message(key, msg, params, bad):
    """Check one message on its own, without decoding its pixels.

    Args:
        key: 'depth', 'camera_info', 'mask' or 'color'.
        msg: the message.
        params: PoseEstimatorParams (camera_matrix, max_pixels).
        bad: callable (kind, text) -> None.

    Returns:
        True if it may be kept; False after reporting the problem.

    """
    try:
        if key == 'camera_info':
            conv.camera_info_to_matrix(msg, params.camera_matrix)
        elif key == 'color':
            conv.check_image(msg, conv.COLOR_ENCODINGS, 'colour', params.max_pixels)
        else:
            conv.check_image(msg, conv.DEPTH_ENCODINGS if key == 'depth'
                             else conv.LABEL_ENCODINGS, 'depth' if key == 'depth'
                             else 'label', params.max_pixels)
    except conv.MessageError as exc:
        bad(f'{key}_{exc.problem}', str(exc) + (COLOR_IGNORED if key == 'color' else ''))
        return False
    return True


#: what a refused colour image's warning adds: the frame goes on without it
COLOR_IGNORED = '; colour image ignored, posing on depth alone'


def parse_color(color_msg, depth_msg, depth_shape, params, bad):
    """Decode a frame's colour image and check it against its depth image.

    Registered to the depth image means one frame_id (a depth image aligned to the colour
    camera takes the colour camera's frame) and one size.

    Args:
        color_msg: sensor_msgs/Image (rgb8, bgr8, rgba8 or bgra8) matched to the frame.
        depth_msg: sensor_msgs/Image, the frame's depth image (its ``header.frame_id``).
        depth_shape: (H, W) of the frame's depth image, pixels.
        params: PoseEstimatorParams (max_pixels).
        bad: callable (kind, text) -> None.

    Returns:
        (H, W, 3) uint8 RGB image registered to the depth image, or None after reporting
        (kinds 'color_<problem>', 'color_frame_id_mismatch', 'color_size_mismatch'): the
        frame is posed on depth alone.

    """
    if color_msg.header.frame_id != depth_msg.header.frame_id:
        bad('color_frame_id_mismatch', f'colour image frame_id '
            f'{color_msg.header.frame_id!r} and depth image frame_id '
            f'{depth_msg.header.frame_id!r} must be one: the colour image must be registered '
            'to the depth image (e.g. a depth image aligned to the colour camera)'
            + COLOR_IGNORED)
        return None
    height, width = (int(v) for v in depth_shape)
    if (int(color_msg.height), int(color_msg.width)) != (height, width):
        bad('color_size_mismatch', f'colour image {color_msg.width}x{color_msg.height} and '
            f'depth image {width}x{height} (width x height) must agree: the colour image '
            'must be registered to the depth image' + COLOR_IGNORED)
        return None
    try:
        return conv.image_to_rgb(color_msg, params.max_pixels)
    except conv.MessageError as exc:
        bad(f'color_{exc.problem}', str(exc) + COLOR_IGNORED)
        return None


def check_frame(depth_msg, info_msg, mask_msg, bad):
    """Cross-check a matched triple by its fields (one frame_id, one image size).

    ``mask_msg`` None checks the depth image and camera_info alone (a depth-only frame).

    Returns:
        True if it agrees; False after reporting the problem (kinds 'frame_id_mismatch',
        'size_mismatch').

    """
    if mask_msg is None:
        mask_msg = depth_msg
    frames = {depth_msg.header.frame_id, info_msg.header.frame_id,
              mask_msg.header.frame_id}
    if len(frames) != 1:
        bad('frame_id_mismatch', f'depth {depth_msg.header.frame_id!r}, camera_info '
            f'{info_msg.header.frame_id!r} and mask {mask_msg.header.frame_id!r} '
            'must share one frame_id')
        return False
    sizes = [(int(m.width), int(m.height)) for m in (depth_msg, mask_msg, info_msg)]
    if len(set(sizes)) != 1:
        (dw, dh), (mw, mh), (iw, ih) = sizes
        bad('size_mismatch', f'depth {dw}x{dh}, mask {mw}x{mh} and camera_info '
            f'{iw}x{ih} (width x height) must agree')
        return False
    return True


def distortion_warning(info_msg, camera_matrix):
    """Return the warning for a K used with non-zero distortion (the node does not undistort)."""
    return (f'camera_info has distortion D = {list(info_msg.d)} and its K is used (P is '
            f'{"all zero" if camera_matrix == "P" else "not asked for"}): the node does not '
            'undistort, so poses are biased towards the image border; feed a rectified depth '
            'image (camera_matrix P) or one without distortion')


def parse_frame(depth_msg, info_msg, mask_msg, params, bad, warn):
    """Decode and cross-check one matched triple.

    Args:
        depth_msg: sensor_msgs/Image, depth.
        info_msg: sensor_msgs/CameraInfo.
        mask_msg: sensor_msgs/Image, labels, or None (a depth-only frame).
        params: PoseEstimatorParams (max_pixels, camera_matrix).
        bad: callable (kind, text) -> None.
        warn: callable text -> None for the distortion warning (throttled by the caller).

    Returns:
        (depth, depth_scale, K, labels): (H, W) uint16 or float32 metres depth, metres per
        unit (or None), (3, 3) K pixels, (H, W) int32 labels (None without a mask); or None
        after reporting.

    """
    if not check_frame(depth_msg, info_msg, mask_msg, bad):
        return None
    max_pixels = params.max_pixels
    try:
        depth, scale = conv.image_to_depth(depth_msg, max_pixels)
    except conv.MessageError as exc:
        bad(f'depth_{exc.problem}', str(exc))
        return None
    try:
        K, source = conv.camera_info_to_intrinsics(info_msg, params.camera_matrix)
    except conv.MessageError as exc:
        bad(f'camera_info_{exc.problem}', str(exc))
        return None
    if source == 'K' and conv.camera_info_is_distorted(info_msg):
        warn(distortion_warning(info_msg, params.camera_matrix))
    if mask_msg is None:
        return depth, scale, K, None
    try:
        labels = conv.image_to_labels(mask_msg, max_pixels)
    except conv.MessageError as exc:
        bad(f'mask_{exc.problem}', str(exc))
        return None
    return depth, scale, K, labels
