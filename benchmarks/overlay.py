# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: what the ``overlay`` topic costs the pose estimator per frame.

Estimates every bundled demo frame (640x480, 3 to 7 objects) with the bundled model, then
times, per frame: the estimate (the baseline, in the same process), drawing the overlay
(depth colour map, posed model points, labels) and encoding it as a ``bgr8`` message. The
node draws only while the topic has a subscriber. Last line: ``estimate_ms=...
overlay_ms=... overlay_fraction=...`` (medians over the frames).
"""

import statistics
import sys

from benchmarks.common import machine, parser, result_line, timed
from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.evaluation.overlay import draw_overlay, OverlayPose
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.resources import data_path


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    args = p.parse_args(argv)
    from std_msgs.msg import Header
    from cloudaae_ros.ros.conversions import bgr_to_image
    estimator = Estimator(EstimatorConfig(device=args.device))
    rows = []
    for frame in BopDataset(data_path('demo_scenes')).frames():
        segments = frame_segments(frame)

        def estimate():
            return estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                            depth_scale=frame.depth_scale)
        estimate_s = timed(estimate, args.repeats)
        poses = [OverlayPose(e.class_id, estimator.model_points(e.class_id), e.R, e.t,
                             f'{e.name} {e.score:.2f}') for e in estimate().estimates]

        def overlay():
            image = draw_overlay(frame.depth_raw, frame.K, poses, frame.depth_scale)
            return bgr_to_image(image, Header())
        rows.append((len(poses), estimate_s, timed(overlay, args.repeats)))
    print(f'machine: {machine(args.device)}')
    print(f'{"objects":>8} {"estimate ms":>12} {"overlay ms":>11} {"ratio":>7}')
    for n, est, ov in rows:
        print(f'{n:>8} {1000 * est:>12.1f} {1000 * ov:>11.2f} {ov / est:>7.3f}')
    est_ms = 1000 * statistics.median(r[1] for r in rows)
    ov_ms = 1000 * statistics.median(r[2] for r in rows)
    print(result_line(estimate_ms=est_ms, overlay_ms=ov_ms,
                      overlay_fraction=statistics.median(r[2] / r[1] for r in rows)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
