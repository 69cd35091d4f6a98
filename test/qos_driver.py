# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Test helper, run as its own process: a camera-like publisher of a chosen reliability.

``python test/qos_driver.py --reliability reliable --malformed 200 --frames 4`` waits for
the pose_estimator, publishes ``--malformed`` sets of malformed messages (bad encoding,
truncated data, zero K and P, mismatched sizes), then ``--frames`` full-size (640x480) demo
frames at ``--rate`` Hz alternating 16UC1 and 32FC1 depth, each sent once, and prints one
JSON line: frames sent and answered, the stamps never answered, latencies and the
estimator's last diagnostics. ``--resend`` sends a frame up to 3 times, each after the
previous one went unanswered for 5 s, and reports the sends needed; ``--overlay`` also
subscribes to the overlay topic and reports the overlays received. A process of its own,
so that Fast DDS reads this process's environment (with or without
``FASTRTPS_DEFAULT_PROFILES_FILE``) at its first participant.
"""

import argparse
import copy
import json
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

import node_driver  # noqa: E402
from cloudaae_ros.ros import conversions as conv  # noqa: E402


def malformed_sets(count, frames):
    """Return ``count`` malformed (depth, camera_info, mask) sets built from ``frames``."""
    out = []
    for i in range(count):
        depth, info, mask = (copy.deepcopy(m) for m in frames[i % len(frames)][:3])
        kind = i % 4
        if kind == 0:
            depth.encoding = 'rgb8'
        elif kind == 1:
            depth.data = bytes(depth.data)[:1000]
        elif kind == 2:  # uncalibrated: K and P all zero (P alone would still be used)
            info.k, info.p = [0.0] * 9, [0.0] * 12
        else:
            mask = conv.labels_to_image(conv.image_to_labels(mask)[::2], mask.header)
        out.append((depth, info, mask))
    return out


def main(argv=None):
    """Run the publisher and print the JSON line; return 0."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument('--reliability', choices=('reliable', 'best_effort'), required=True)
    p.add_argument('--malformed', type=int, default=200)
    p.add_argument('--frames', type=int, default=4)
    p.add_argument('--rate', type=float, default=1.0)
    p.add_argument('--timeout', type=float, default=15.0, help='s to wait for the last answer')
    p.add_argument('--resend', action='store_true', help='resend unanswered frames')
    p.add_argument('--overlay', action='store_true', help='subscribe to overlay')
    p.add_argument('--wait-qos', default='', help='wait until the estimator diagnostics '
                   'report this input QoS for every topic')
    args = p.parse_args(argv)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE
                     if args.reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT)
    driver = node_driver.Driver(f'qos_driver_{args.reliability}', qos=qos)
    overlays = {}  # stamp ns -> (encoding, width, height, frame_id)
    if args.overlay:
        def on_overlay(msg):
            with driver.lock:
                overlays[node_driver.stamp_ns(msg.header)] = (
                    msg.encoding, msg.width, msg.height, msg.header.frame_id)
        driver.node.create_subscription(Image, 'overlay', on_overlay, qos_profile_sensor_data)
    try:
        if not driver.wait_for_estimator(60):
            raise RuntimeError('pose_estimator did not come up')
        if args.wait_qos:
            driver.wait(lambda: driver.diagnostics and all(
                driver.diagnostics[-1][1].get(f'input_qos_{k}') == args.wait_qos
                for k in ('depth', 'camera_info', 'mask')), 20)
        frames = {enc: node_driver.demo_frames(f'qos_{enc}', depth_encoding=enc)
                  for enc in ('16UC1', '32FC1')}
        t0 = time.monotonic()
        for bad in malformed_sets(args.malformed, frames['16UC1']):
            driver.send(bad, driver.now_ns() - 3600 * 10**9)  # stamps far from the frames'
            time.sleep(0.01)
        malformed_s = time.monotonic() - t0
        sent, sends = [], []
        for i in range(args.frames):
            enc = ('16UC1', '32FC1')[i % 2]
            frame = frames[enc][i // 2 % len(frames[enc])]
            for tries in range(1, 4 if args.resend else 2):
                stamp = driver.send(frame)
                if not args.resend or driver.wait(lambda: stamp in driver.answers, 5.0):
                    break
            sent.append(stamp)
            sends.append(tries)
            time.sleep(1.0 / args.rate)
        driver.wait(lambda: all(s in driver.answers for s in sent), args.timeout)
        with driver.lock:
            missing = [s for s in sent if s not in driver.answers]
            latency_ms = [round((driver.answers[s][0] - s) / 1e6) if s in driver.answers
                          else None for s in sent]
        diag = driver.last_diagnostics()
        if args.overlay:
            driver.wait(lambda: sent[-1] in overlays, 5.0)
        with driver.lock:
            overlay_report = {str(s): list(overlays[s]) for s in sent if s in overlays}
    finally:
        driver.close()
    print(json.dumps({'reliability': args.reliability, 'malformed': args.malformed,
                      'malformed_s': round(malformed_s, 2), 'sent': len(sent),
                      'answered': len(sent) - len(missing), 'missing': missing,
                      'latency_ms': latency_ms, 'sends': sends, 'overlays': overlay_report,
                      'diagnostics': diag}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
