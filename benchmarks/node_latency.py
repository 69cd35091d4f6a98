# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: scene_player at 10 Hz with 5 objects -> pose_estimator over DDS.

Renders a 5-object YCB-V scene set, starts both nodes as separate processes on a private
ROS domain, and measures for ``--seconds`` (default 30): latency from the depth image's
stamp to the PoseArray's arrival (same host clock), the fraction of published frames
answered, and the estimator's resident memory growth after a warm-up. Last line:
``p50_ms=... p95_ms=... answered_fraction=... rss_growth_pct=...``.
"""

import os
import random
import subprocess
import sys
import tempfile
import time

import numpy as np
import psutil
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.node import Node

from benchmarks.common import machine, parser, result_line
from cloudaae_ros.resources import use_large_image_transport
from cloudaae_ros.data.bop_rendering import render_bop_dataset
from cloudaae_ros.data.scene_rendering import RenderConfig


class Probe(Node):
    """Record the latency of every PoseArray and count ground-truth frames."""

    def __init__(self):
        """Subscribe to poses and the player's ground truth."""
        super().__init__('latency_probe')
        self.latency, self.sent = [], 0
        self.create_subscription(PoseArray, 'poses', self._on_poses, 100)
        self.create_subscription(PoseArray, 'ground_truth/poses', self._on_gt, 100)

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _on_poses(self, msg):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.latency.append((self._now_ns() - stamp) / 1e6)

    def _on_gt(self, _msg):
        self.sent += 1


def spawn(module, params, env):
    """Start a node module with ``-p`` parameters."""
    cmd = [sys.executable, '-m', module, '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)


def spin_for(node, seconds):
    """Spin ``node`` for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--seconds', type=float, default=30.0)
    p.add_argument('--rate', type=float, default=10.0)
    p.add_argument('--checkpoint', default="''")
    args = p.parse_args(argv)
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(120, 200)))
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    use_large_image_transport(env)
    use_large_image_transport(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        render_bop_dataset(tmp, 1, 10, RenderConfig(objects_per_scene=(5, 5), seed=5))
        rclpy.init()
        probe = Probe()
        est = spawn('cloudaae_ros.ros.pose_estimator_node', {
            'checkpoint': args.checkpoint, 'device': args.device, 'publish_markers': 'false'},
            env)
        spin_for(probe, 1.0)
        while probe.count_subscribers('depth') == 0 and est.poll() is None:
            spin_for(probe, 0.2)
        player = spawn('cloudaae_ros.ros.scene_player_node', {
            'dataset': tmp, 'rate_hz': args.rate, 'loop': 'true'}, env)
        try:
            spin_for(probe, 5.0)  # warm-up
            rss0 = psutil.Process(est.pid).memory_info().rss
            probe.latency.clear()
            sent0 = probe.sent
            spin_for(probe, args.seconds)
            rss1 = psutil.Process(est.pid).memory_info().rss
            sent = probe.sent - sent0
        finally:
            for proc in (player, est):
                proc.terminate()
                proc.wait(10)
            probe.destroy_node()
            rclpy.try_shutdown()
    lat = np.array(probe.latency) if probe.latency else np.array([np.inf])
    print(f'machine: {machine(args.device)}')
    print(f'{sent} frames sent at {args.rate} Hz over {args.seconds:.0f} s, '
          f'{len(probe.latency)} answered; estimator RSS {rss0 / 2**20:.0f} -> '
          f'{rss1 / 2**20:.0f} MiB')
    print(result_line(p50_ms=float(np.percentile(lat, 50)), p95_ms=float(np.percentile(lat, 95)),
                      answered_fraction=len(probe.latency) / max(sent, 1),
                      rss_growth_pct=100.0 * (rss1 - rss0) / rss0))
    return 0


if __name__ == '__main__':
    sys.exit(main())
