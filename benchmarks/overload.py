# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: the pose_estimator node fed at twice the rate it can process, for minutes.

Starts the node as a separate process on a private ROS domain (bundled Fast DDS large-image
profile), measures its processing rate by sending the bundled demo frames one at a time,
then publishes full-size demo frames (640x480, 16UC1) at ``--factor`` (default 2) times that
rate for ``--seconds`` (default 180). Latency is the PoseArray's arrival time minus the depth
stamp (same host clock). Reported per ``--window`` seconds of sending: frames sent and
answered, latency p50/p95; overall: frames dropped by the node's single-slot mailbox (from
/diagnostics), frames never answered, and the node's resident memory at the start and end
of the overload. With a single-slot mailbox the latency stays near one to two processing
times however long the overload lasts: no queue grows. Last line:
``p95_ms_first=... p95_ms_last=... dropped=... rss_growth_pct=...``.
"""

import os
import random
import sys

import psutil

from benchmarks.common import machine, parser, result_line
from cloudaae_ros.resources import use_large_image_transport
from node_driver import demo_frames, Driver, measure_processing, overload, spawn_estimator


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--seconds', type=float, default=180.0, help='overload duration, s')
    p.add_argument('--window', type=float, default=30.0, help='report window, s')
    p.add_argument('--factor', type=float, default=2.0,
                   help='send rate / measured processing rate')
    p.add_argument('--checkpoint', default="''")
    args = p.parse_args(argv)
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(120, 200))
    use_large_image_transport(os.environ)
    env = dict(os.environ)
    frames = demo_frames()
    est = spawn_estimator(env, {'checkpoint': args.checkpoint, 'device': args.device,
                                'publish_markers': 'false', 'diagnostics_period': 1.0})
    driver = Driver()
    try:
        if not driver.wait_for_estimator():
            raise RuntimeError('pose_estimator did not come up')
        seconds_per_frame = measure_processing(driver, frames)
        rate = args.factor / seconds_per_frame
        proc = psutil.Process(est.pid)
        rss0 = proc.memory_info().rss
        result = overload(driver, frames, rate, args.seconds, args.window)
        rss1 = proc.memory_info().rss
        alive = est.poll() is None
    finally:
        driver.close()
        est.terminate()
        est.wait(10)
    print(f'machine: {machine(args.device)}')
    print(f'one frame at a time: {1000 * seconds_per_frame:.0f} ms per frame; sending '
          f'{rate:.2f} Hz ({args.factor:g}x) for {args.seconds:.0f} s')
    print(f'{"window s":>9} {"sent":>6} {"answered":>9} {"p50 ms":>8} {"p95 ms":>8}')
    for w in result['windows']:
        print(f'{w["start_s"]:>9.0f} {w["sent"]:>6} {w["answered"]:>9} {w["p50_ms"]:>8.0f} '
              f'{w["p95_ms"]:>8.0f}')
    print(f'sent {result["sent"]}, answered {result["answered"]} (wrong '
          f'{result["wrong_answers"]}), dropped by the mailbox {result["dropped"]}, by the '
          f'synchroniser {result["sync_dropped"]} (messages), never in the mailbox '
          f'{result["sent"] - result["received"]}; '
          f'estimator alive: {alive}; RSS '
          f'{rss0 / 2**20:.0f} -> {rss1 / 2**20:.0f} MiB')
    print(result_line(p95_ms_first=result['windows'][0]['p95_ms'],
                      p95_ms_last=result['windows'][-1]['p95_ms'], dropped=result['dropped'],
                      unanswered=result['sent'] - result['answered'],
                      rss_growth_pct=100.0 * (rss1 - rss0) / rss0))
    return 0


if __name__ == '__main__':
    sys.exit(main())
