# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""vision_msgs/Detection2DArray (a box detector's output) -> the boxes of the box segmenter.

Each Detection2D gives one box: ``bbox.center.position`` and ``bbox.size_x`` /
``size_y`` (pixels, the image's x right and y down) become ``(x0, y0, x1, y1)``
(:func:`cloudaae_ros.inference.box_segments.centre_size_to_box`), and its class is the
``hypothesis.class_id`` of its best-scoring result (a class name, or an integer label
resolved as a label image's, :func:`cloudaae_ros.inference.box_segments.box_class`); a
detection without results has class ''. The rotation ``bbox.center.theta`` must be 0 (an
axis-aligned box). :func:`cloudaae_ros.inference.box_segments.boxes_to_segments` then
cuts the segments.
"""

from cloudaae_ros.inference.box_segments import centre_size_to_box


def detection_to_box(detection):
    """Return (class key, (4,) float64 box) of one vision_msgs/Detection2D.

    Raises:
        ValueError: a rotated box, or a box centre or size that is not finite / negative.

    """
    bbox = detection.bbox
    if bbox.center.theta != 0.0:  # NaN too
        raise ValueError(f'rotated 2D boxes are not supported (theta = {bbox.center.theta})')
    best = max(detection.results, key=lambda r: r.hypothesis.score, default=None)
    key = best.hypothesis.class_id if best is not None else ''
    return key, centre_size_to_box(bbox.center.position.x, bbox.center.position.y,
                                   bbox.size_x, bbox.size_y)


def detections_to_boxes(msg):
    """Return [(class key, box)] of a vision_msgs/Detection2DArray, in message order.

    Raises:
        ValueError: a detection :func:`detection_to_box` refuses (naming its index).

    """
    out = []
    for i, detection in enumerate(msg.detections):
        try:
            out.append(detection_to_box(detection))
        except ValueError as exc:
            raise ValueError(f'detection {i}: {exc}') from exc
    return out
