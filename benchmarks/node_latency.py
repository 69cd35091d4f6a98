# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: scene_player at 10 Hz with 5 objects -> pose_estimator over DDS.

Renders a 5-object YCB-V scene set, starts both nodes as separate processes on a private
ROS domain, and measures for ``--seconds`` (default 30): latency from the depth image's
stamp to the PoseArray's arrival (same host clock), the fraction of published frames
answered, and the estimator's resident memory growth after a warm-up. Last line:
``p50_ms=... p95_ms=... answered_fraction=... rss_growth_pct=...``.

``--sequence``: plays the rendered sequence ``data/demo_sequence`` (30 consecutive 320x240
frames, 5 objects) at ``--rate`` (10 Hz) from this process, forward then backward
(ping-pong, so the camera motion stays smooth however long it runs) with stamps always
increasing by one period, through two node runs on the same frames: ``tracking:=true``,
then ``tracking:=false``. Per-object costs come from the node's /diagnostics over the
measured window: ``tracked_object_ms`` is the cheap path per segment that took it (tracking
run), ``search_object_ms`` the full estimation per estimated segment of the frame-by-frame
run (what every object costs without tracking). Last line: ``answered_fraction= p50_ms=
p95_ms= tracked_object_ms= search_object_ms= tracked_vs_search=`` of the tracking run, the
frame-by-frame run's ``off_answered_fraction= off_p50_ms=``, ``tracks_max=`` and
``rss_growth_pct=`` (tracking run, from the end of the first minute of measurement when
``--seconds`` > 60, the soak; else from the end of the warm-up).

``--sequence --mask-every N``: the mask is sent only with every N-th depth frame (the
first of the run included; the others are depth + camera_info only), so the tracking run
answers the frames between masks from its tracks (depth-only updates); the frame-by-frame
run is left out for N > 1 (it can answer only the masked frames). ``answered_fraction`` is
then the depth frames answered over the depth frames sent in the measured window (all of
them after the first mask), and the line adds ``depth_only_object_ms=`` (a depth-only
frame's update per tracked object), ``late_masks=`` (masks used after their depth frame
was answered without them) and ``deferred_searches=`` (scheduled searches run beside the
frames).
"""

import itertools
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
from node_driver import Driver, sequence_frames, spawn_estimator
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


def ping_pong(n):
    """Yield frame positions 0, 1, .., n - 1, n - 2, .., 1, 0, 1, .. forever."""
    order = list(range(n)) + list(range(n - 2, 0, -1))
    while True:
        yield from order


def play(driver, frames, rate_hz, seconds, order, on_tick=None, masks=None):
    """Send frames from ``order`` at ``rate_hz`` for ``seconds``, stamps one period apart.

    Args:
        driver: node_driver.Driver.
        frames: list from node_driver.sequence_frames.
        rate_hz: float, frames per second.
        seconds: float, how long to send.
        order: iterator of frame positions (e.g. :func:`ping_pong`).
        on_tick: callable(elapsed seconds) called after each send, or None.
        masks: iterator of bool, whether each frame is sent with its mask (None: all).

    Returns:
        list of int stamps (ns) sent.

    """
    period_ns = int(round(1e9 / rate_hz))
    start_ns, start = driver.now_ns(), time.monotonic()
    sent = []
    while time.monotonic() - start < seconds:
        stamp = start_ns + len(sent) * period_ns  # always increasing by one period
        sent.append(driver.send(frames[next(order)], stamp,
                                True if masks is None else next(masks)))
        if on_tick is not None:
            on_tick(time.monotonic() - start)
        time.sleep(max(0.0, start + len(sent) / rate_hz - time.monotonic()))
    return sent


def _number(values, key):
    return float(values.get(key, 'nan'))


def mask_schedule(every):
    """Yield True for every ``every``-th frame, the first included, else False, forever."""
    for i in itertools.count():
        yield i % every == 0


def run_sequence_mode(args, frames, tracking):
    """One node run on the sequence; return a dict of its measures."""
    env = dict(os.environ)
    est = spawn_estimator(env, {'checkpoint': args.checkpoint, 'device': args.device,
                                'publish_markers': 'false', 'diagnostics_period': 1.0,
                                'tracking': 'true' if tracking else 'false',
                                **dict(p.split(':=', 1) for p in args.param)})
    driver = Driver('sequence_driver')
    order, masks = ping_pong(len(frames)), mask_schedule(args.mask_every)
    try:
        if not driver.wait_for_estimator():
            raise RuntimeError('pose_estimator did not come up')
        proc = psutil.Process(est.pid)
        play(driver, frames, args.rate, 5.0, order, masks=masks)  # warm-up
        driver.wait(lambda: len(driver.diagnostics) >= 2, 5.0)
        mark = driver.now_ns()
        driver.wait(lambda: driver.diagnostics[-1][0] > mark, 5.0)
        before = driver.last_diagnostics()
        rss = {'start': proc.memory_info().rss}

        def tick(elapsed):
            if elapsed >= 60.0 and 'minute' not in rss:
                rss['minute'] = proc.memory_info().rss
        sent = play(driver, frames, args.rate, args.seconds, order, tick, masks)
        rss['end'] = proc.memory_info().rss
        driver.wait(lambda: sent[-1] in driver.answers, 5.0)
        mark = driver.now_ns()
        driver.wait(lambda: driver.diagnostics[-1][0] > mark + 1.1e9, 5.0)
        after = driver.last_diagnostics()
        with driver.lock:
            answers = {s: driver.answers[s][0] for s in sent if s in driver.answers}
    finally:
        driver.close()
        est.terminate()
        est.wait(10)

    def delta(key):
        return _number(after, key) - _number(before, key)
    lat = np.array([(answers[s] - s) / 1e6 for s in sent if s in answers]) if answers \
        else np.array([np.inf])
    ref = rss.get('minute', rss['start']) if args.seconds > 60 else rss['start']
    return {'sent': len(sent), 'answered': len(answers),
            'p50_ms': float(np.percentile(lat, 50)), 'p95_ms': float(np.percentile(lat, 95)),
            'tracked_object_ms': delta('tracked_total_ms') / max(delta('cheap_segments'), 1),
            'search_object_ms': delta('search_total_ms') / max(delta('searched_segments'), 1),
            'tracked_segments': delta('tracked_segments'),
            'searched_segments': delta('searched_segments'),
            'tracks_max': int(_number(after, 'tracks_max')),
            'depth_only_object_ms': delta('depth_only_total_ms') / max(
                delta('depth_only_frame_updates'), 1),
            'depth_only_frames': delta('depth_only_frames'),
            'depth_only_verified': delta('depth_only_verified'),
            'depth_only_updates': delta('depth_only_updates'),
            'late_masks': delta('late_masks_used'), 'mask_waits': delta('mask_waits'),
            'mask_wait_hits': delta('mask_wait_hits'),
            'deferred_searches': delta('deferred_searches'),
            'deferred_object_ms': delta('deferred_total_ms') / max(
                delta('deferred_segments'), 1),
            'dropped': delta('frames_dropped'),
            'resets': int(delta('tracker_resets')), 'mode': after.get('tracking', '?'),
            'rss_mib': (rss['start'] / 2**20, ref / 2**20, rss['end'] / 2**20),
            'rss_growth_pct': 100.0 * (rss['end'] - ref) / ref}


def main_sequence(args):
    """Run the sequence benchmark (tracking on, then off) and print the result line."""
    frames = sequence_frames()
    runs = {on: run_sequence_mode(args, frames, on)
            for on in ((True, False) if args.mask_every == 1 else (True,))}
    print(f'machine: {machine(args.device)}')
    for on, r in runs.items():
        print(f'tracking {r["mode"]}: {r["sent"]} frames sent at {args.rate:g} Hz over '
              f'{args.seconds:.0f} s, {r["answered"]} answered, p50 {r["p50_ms"]:.0f} ms, p95 '
              f'{r["p95_ms"]:.0f} ms; segments {r["tracked_segments"]:.0f} tracked (cheap '
              f'path only), {r["searched_segments"]:.0f} searched; per object: cheap path '
              f'{r["tracked_object_ms"]:.1f} ms, search {r["search_object_ms"]:.1f} ms; '
              f'tracks max {r["tracks_max"]}, resets {r["resets"]}; RSS '
              '{:.0f} -> {:.0f} -> {:.0f} MiB'.format(*r['rss_mib']))
    on = runs[True]
    print(f'mask every {args.mask_every} frame(s): {on["depth_only_frames"]:.0f} depth-only '
          f'frames, {on["depth_only_verified"]:.0f} of {on["depth_only_updates"]:.0f} '
          f'depth-only track updates verified ({on["depth_only_object_ms"]:.1f} ms per '
          f'object); late masks used {on["late_masks"]:.0f}; frames held for their mask '
          f'{on["mask_waits"]:.0f} ({on["mask_wait_hits"]:.0f} got it); deferred searches '
          f'{on["deferred_searches"]:.0f} ({on["deferred_object_ms"]:.1f} ms per object); '
          f'mailbox drops {on["dropped"]:.0f}')
    if args.mask_every > 1:
        print(result_line(answered_fraction=on['answered'] / max(on['sent'], 1),
                          p50_ms=on['p50_ms'], p95_ms=on['p95_ms'],
                          depth_only_object_ms=on['depth_only_object_ms'],
                          p95_vs_p50=on['p95_ms'] / on['p50_ms'],
                          tracked_object_ms=on['tracked_object_ms'],
                          late_masks=on['late_masks'],
                          deferred_searches=on['deferred_searches'],
                          tracks_max=on['tracks_max'], rss_growth_pct=on['rss_growth_pct']))
        return 0
    off = runs[False]
    print(result_line(answered_fraction=on['answered'] / max(on['sent'], 1),
                      p50_ms=on['p50_ms'], p95_ms=on['p95_ms'],
                      tracked_object_ms=on['tracked_object_ms'],
                      search_object_ms=off['search_object_ms'],
                      tracked_vs_search=on['tracked_object_ms'] / off['search_object_ms'],
                      p95_vs_p50=on['p95_ms'] / on['p50_ms'],
                      depth_only_object_ms=on['depth_only_object_ms'],
                      off_answered_fraction=off['answered'] / max(off['sent'], 1),
                      off_p50_ms=off['p50_ms'], tracks_max=on['tracks_max'],
                      rss_growth_pct=on['rss_growth_pct']))
    return 0


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--seconds', type=float, default=30.0)
    p.add_argument('--rate', type=float, default=10.0)
    p.add_argument('--checkpoint', default="''")
    p.add_argument('--sequence', action='store_true',
                   help='play data/demo_sequence ping-pong, with tracking and without')
    p.add_argument('--mask-every', type=int, default=1, metavar='N',
                   help='--sequence: send the mask only with every N-th depth frame')
    p.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                   help='--sequence: an extra node parameter (repeatable)')
    args = p.parse_args(argv)
    if args.mask_every < 1:
        p.error(f'--mask-every must be >= 1, got {args.mask_every}')
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(120, 200)))
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    use_large_image_transport(env)
    use_large_image_transport(os.environ)
    if args.sequence:
        return main_sequence(args)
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
