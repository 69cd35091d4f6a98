# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The live demo: scene_player and pose_estimator in two processes, scored over DDS.

``python -m cloudaae_ros demo`` (``make demo``) starts the pose estimator with the bundled
model, waits until it subscribes, starts the scene player on the bundled demo scenes,
listens to ``pose/<class_name>``, ``ground_truth/*`` and ``overlay``, prints every object's
estimated pose with its ADD(-S) error, writes each frame's overlay (the node's ``overlay``
topic) as a PNG and names their folder, and ends with the summary line. The estimates are
deterministic: the same summary every run as long as every frame reaches the estimator
(the player waits for its subscribers, then plays in lock step: each frame waits for the
estimator's answer to the last, up to 30 s, so a busy machine does not make the node drop
frames as stale; a frame lost on the way is named in the summary's "objects answered").
Colour passes through: where the scenes have ``rgb/`` images (the bundled demo scenes do,
and ``--dataset data/ycbv_real_video``) the player publishes ``color``, the estimator
(``use_color`` default true; ``--no-color`` turns it off) takes it and draws the overlays
on it.
"""

import argparse
from collections import defaultdict
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import cv2

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import String

from cloudaae_ros.evaluation.metrics import add, adds
from cloudaae_ros.inference.estimator import EstimatorConfig, REFINEMENTS
from cloudaae_ros.data.object_models import default_class_table, load_object_models
from cloudaae_ros.resources import use_large_image_transport
from cloudaae_ros.ros.conversions import image_to_bgr, MessageError, msg_to_pose
from cloudaae_ros.ros.sync import stamp_to_ns


class DemoListener(Node):
    """Collect estimates and ground truth by stamp."""

    def __init__(self, class_names, overlay_dir=None):
        """Subscribe to every class's pose topic, the ground truth and the overlay.

        Args:
            class_names: the class table's names.
            overlay_dir: folder for the overlay PNGs (``<stamp ns>.png``), or None: no
                overlay subscription (the node then draws none).

        """
        super().__init__('cloudaae_demo')
        self.overlay_dir = overlay_dir
        self.overlays = {}  # stamp ns -> PNG path
        self.estimates = defaultdict(list)  # stamp ns -> [(class name, R, t)]
        self.truth = {}  # stamp ns -> (labels dict, [(R, t)])
        self._gt_poses = {}
        self._labels = {}
        for name in class_names:
            self.create_subscription(PoseStamped, f'pose/{name}',
                                     lambda m, n=name: self._on_pose(n, m), 50)
        self.create_subscription(PoseArray, 'ground_truth/poses', self._on_gt, 50)
        self.create_subscription(String, 'ground_truth/labels', self._on_labels, 50)
        if overlay_dir is not None:
            self.create_subscription(Image, 'overlay', self._on_overlay,
                                     qos_profile_sensor_data)

    def _on_overlay(self, msg):
        try:
            image = image_to_bgr(msg)
        except MessageError as exc:
            self.get_logger().warning(f'overlay not saved: {exc}')
            return
        stamp = stamp_to_ns(msg.header.stamp)
        path = Path(self.overlay_dir) / f'{stamp}.png'
        if cv2.imwrite(str(path), image):
            self.overlays[stamp] = path

    def name_overlays(self):
        """Rename each overlay PNG to ``<scene_id>_<im_id>.png``; return how many exist."""
        for stamp, path in sorted(self.overlays.items()):
            if stamp in self.truth:
                labels = self.truth[stamp][0]
                named = path.with_name(f"{int(labels['scene_id']):06d}_"
                                       f"{int(labels['im_id']):06d}.png")
                path.replace(named)
                self.overlays[stamp] = named
        return len(self.overlays)

    def _on_pose(self, name, msg):
        R, t = msg_to_pose(msg.pose)
        self.estimates[stamp_to_ns(msg.header.stamp)].append((name, R, t, msg.header.frame_id))

    def _on_gt(self, msg):
        self._gt_poses[stamp_to_ns(msg.header.stamp)] = [msg_to_pose(p) for p in msg.poses]
        self._join()

    def _on_labels(self, msg):
        data = json.loads(msg.data)
        self._labels[int(data['stamp'][0]) * 10**9 + int(data['stamp'][1])] = data
        self._join()

    def _join(self):
        for stamp in set(self._gt_poses) & set(self._labels):
            self.truth[stamp] = (self._labels.pop(stamp), self._gt_poses.pop(stamp))


def _spawn(module, params):
    cmd = [sys.executable, '-m', module, '--ros-args']
    for key, value in params.items():
        cmd += ['-p', f'{key}:={value}']
    return subprocess.Popen(cmd)


def _wait(node, predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        rclpy.spin_once(node, timeout_sec=0.1)
    return predicate()


def score(listener, models, table):
    """Print one line per ground-truth object and return (answered, total, errors).

    Args:
        listener: DemoListener after the run.
        models: list of ObjectModel by class id.
        table: ClassTable.

    Returns:
        answered (int), total (int), errors: list of (ADD(-S) metres, ADD-S metres,
        diameter metres), one per answered object.

    """
    answered, total, errors, diameters = 0, 0, [], {}
    for stamp in sorted(listener.truth):
        labels, poses = listener.truth[stamp]
        found = {name: (R, t) for name, R, t, _f in listener.estimates.get(stamp, [])}
        print(f"frame scene {labels['scene_id']} image {labels['im_id']}:")
        for name, (R_gt, t_gt) in zip(labels['classes'], poses):
            if name not in table.names:  # an object the model does not know
                continue
            total += 1
            if name not in found:
                print(f'  {name:20s} no estimate')
                continue
            cid = table.id_of(name)
            R, t = found[name]
            symmetric = table.classes[cid].symmetric
            e_adds = adds(R, t, R_gt, t_gt, models[cid].points)
            err = e_adds if symmetric else add(R, t, R_gt, t_gt, models[cid].points)
            diam = diameters.setdefault(cid, models[cid].diameter)
            errors.append((err, e_adds, diam))
            answered += 1
            also = '' if symmetric else f'  (ADD-S {e_adds / diam * 100:5.1f}%)'
            print(f"  {name:20s} t=[{t[0]:+.3f} {t[1]:+.3f} {t[2]:+.3f}] m  "
                  f"{'ADD-S' if symmetric else 'ADD'} {err * 1000:6.1f} mm "
                  f'({err / diam * 100:5.1f}% of diameter){also}')
    return answered, total, errors


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros demo', description=__doc__)
    p.add_argument('--checkpoint', default='', help='default: the bundled model')
    p.add_argument('--dataset', default='', help='BOP root; default: bundled demo scenes')
    p.add_argument('--rate', type=float, default=1.0, help='frames per second')
    p.add_argument('--depth-encoding', default='16UC1', choices=['16UC1', '32FC1'])
    p.add_argument('--timeout', type=float, default=300.0, help='seconds in all')
    p.add_argument('--overlays', default='', help='folder for the overlay PNGs (default: a '
                   'new folder under the temporary directory; named at the end)')
    p.add_argument('--no-color', action='store_true', help="the estimator ignores the scenes' "
                   'colour images (use_color false): depth alone')
    p.add_argument('--refine', default=EstimatorConfig.refinement, choices=REFINEMENTS,
                   help="the estimator's refinement (default: the node's default)")
    return p


def main(argv=None):
    """Run the demo; return 0 when every frame was answered."""
    args = build_parser().parse_args(argv)
    table = default_class_table()
    models = load_object_models(table)
    use_large_image_transport(os.environ)
    overlay_dir = Path(args.overlays) if args.overlays else Path(tempfile.mkdtemp(
        prefix='cloudaae_demo_overlays_'))
    overlay_dir.mkdir(parents=True, exist_ok=True)
    rclpy.init()
    listener = DemoListener(table.names, overlay_dir)
    procs = []
    try:
        procs.append(_spawn('cloudaae_ros.ros.pose_estimator_node', {
            'checkpoint': args.checkpoint or "''", 'device': 'auto',
            'refinement': args.refine, 'use_color': 'false' if args.no_color else 'true',
            # every demo frame has its mask: wait for it (a busy machine delivers it late)
            'tracking_mask_wait': 1.0}))
        if not _wait(listener, lambda: listener.count_subscribers('depth') > 0
                     or procs[0].poll() is not None, 60.0) or procs[0].poll() is not None:
            print('error: pose_estimator did not start', file=sys.stderr)
            return 1
        player = _spawn('cloudaae_ros.ros.scene_player_node', {
            'dataset': args.dataset or "''", 'rate_hz': args.rate, 'loop': 'false',
            'exit_when_done': 'true', 'depth_encoding': args.depth_encoding,
            'wait_for_subscribers': 'true', 'start_delay': 1.0,
            # lock step: a frame the busy estimator has not answered yet holds the next one
            'pace_answers': 'true'})
        procs.append(player)
        _wait(listener, lambda: player.poll() is not None, args.timeout)
        _wait(listener, lambda: all(s in listener.estimates and s in listener.overlays
                                    for s in listener.truth), 10.0)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    answered, total, errors = score(listener, models, table)
    listener.destroy_node()
    rclpy.try_shutdown()
    print(f'overlays: {listener.name_overlays()} PNGs in {overlay_dir}')
    return _summary(answered, total, errors, len(listener.truth), args.refine)  # the last line


def _summary(answered, total, errors, frames, refinement=EstimatorConfig.refinement):
    correct = sum(e < 0.1 * d for e, _, d in errors)
    surface = sum(s < 0.1 * d for _, s, d in errors)
    mean_mm = np.mean([e for e, _, _ in errors]) * 1000 if errors else float('nan')
    if surface > correct:
        print('(ADD-S counts a pose right when the surface is in place; ADD also needs the '
              "turn about a can's axis or a box's half-turn flip, which depth alone cannot "
              'see: README, model card)')
    print(f'summary: {frames} frames, {answered}/{total} objects answered, '
          f'ADD-S < 10% diameter: {surface}/{total}, '
          f'ADD(-S) < 10% diameter: {correct}/{total} '
          f'({100.0 * correct / max(total, 1):.1f}%), mean ADD(-S) {mean_mm:.1f} mm, '
          f'refinement {refinement}')
    return 0 if frames > 0 and answered == total else 1


if __name__ == '__main__':
    sys.exit(main())
