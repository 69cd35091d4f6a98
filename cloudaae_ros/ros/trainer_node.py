# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ROS 2 trainer node: runs the library trainer and reports progress on /diagnostics.

``ros2 run cloudaae_ros trainer --ros-args -p output:=/tmp/run [-p config:=...]``.
Training runs on a worker thread; Ctrl-C (or shutdown) asks it to stop after the current
step, which writes a final checkpoint before the node exits.
"""

from dataclasses import dataclass
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.node import Node

from cloudaae_ros.resources import config_path
from cloudaae_ros.ros.diagnostics import diagnostic_array, diagnostic_status
from cloudaae_ros.ros.node_help import usage
from cloudaae_ros.ros.parameters import check_fields, declare, param, ParameterError
from cloudaae_ros.ros.runtime import run_node


@dataclass(frozen=True)
class TrainerParams:
    """Parameters of the trainer node."""

    config: str = param(str(config_path('train_ycbv.yaml')), 'Training YAML (class table, '
                        'pose source, training, synthesis, network, loss).', read_only=True)
    output: str = param('', 'Run directory for checkpoints and TensorBoard logs (required).',
                        read_only=True)
    resume: bool = param(False, 'Continue from the latest checkpoint in output.',
                         read_only=True)
    max_steps: int = param(0, 'Override training.max_steps (0 = keep the YAML value).',
                           range=(0, 100000000), read_only=True)
    device: str = param('', 'Override training.device (auto, cpu, cuda, cuda:N; empty = '
                        'keep).', read_only=True)
    diagnostics_period: float = param(2.0, 'Seconds between /diagnostics messages.',
                                      range=(0.1, 3600.0), read_only=True)

    def __post_init__(self):
        """Check ranges and the required output."""
        check_fields(self)
        if not self.output:
            raise ParameterError("parameter 'output' is required (a run directory)")


class TrainerNode(Node):
    """Run a Trainer on a thread; publish its progress as diagnostics."""

    def __init__(self):
        """Declare parameters, build the trainer, start the training thread."""
        super().__init__('trainer')
        from cloudaae_ros.training.trainer import Trainer
        from cloudaae_ros.training.config import load_train_spec
        self.params = declare(self, TrainerParams)
        p = self.params
        overrides = {'max_steps': p.max_steps or None, 'device': p.device or None}
        spec = load_train_spec(p.config, overrides)
        self.trainer = Trainer(spec, p.output, resume=p.resume,
                               log=lambda msg: self.get_logger().info(msg))
        self.state = {'step': self.trainer.step, 'samples_per_s': 0.0, 'terms': {}}
        self.summary = None
        self.error = None
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.timer = self.create_timer(p.diagnostics_period, self.publish_diagnostics)
        self.thread = threading.Thread(target=self._train, name='trainer', daemon=True)
        self.thread.start()

    def _on_step(self, trainer, terms, rate):
        self.state = {'step': trainer.step, 'samples_per_s': rate, 'terms': dict(terms)}

    def _train(self):
        try:
            self.summary = self.trainer.run(progress=False, on_step=self._on_step)
            self.get_logger().info(f"training finished ({self.summary['reason']}) at step "
                                   f"{self.summary['steps']}; checkpoint "
                                   f"{self.summary['checkpoint']}")
        except Exception as exc:  # noqa: BLE001 - reported, and the node stays up
            self.error = str(exc)
            self.get_logger().error(f'training failed: {exc}')

    def publish_diagnostics(self):
        """Publish step, loss terms, samples/s and the last checkpoint."""
        s = self.state
        values = {'step': s['step'], 'samples_per_s': s['samples_per_s'],
                  'last_checkpoint': str(self.trainer.last_checkpoint or ''),
                  **{f'loss_{k}': v for k, v in s['terms'].items()}}
        level, message = DiagnosticStatus.OK, 'training'
        if self.error:
            level, message = DiagnosticStatus.ERROR, self.error
        elif not self.thread.is_alive():
            message = 'finished'
        status = diagnostic_status('trainer: progress', values, level, message)
        self.diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))

    def stop(self, timeout=600.0):
        """Ask the trainer to stop, wait for its final checkpoint."""
        self.trainer.request_stop()
        self.thread.join(timeout)


def _finish(node):
    """Stop training (final checkpoint), report once more; exit status 1 if it failed."""
    node.stop()
    if node.context.ok():
        node.publish_diagnostics()
    return 1 if node.error else 0


def _spin(node):
    while rclpy.ok() and node.thread.is_alive():
        rclpy.spin_once(node, timeout_sec=0.5)


def main(args=None):
    """Run the node (Jazzy form); Ctrl-C writes a final checkpoint."""
    return run_node('trainer', TrainerNode, spin=_spin,
                    startup_errors=(ValueError, FileNotFoundError), args=args,
                    finish=_finish,
                    usage=usage('trainer', __doc__, TrainerParams,
                                module='cloudaae_ros.ros.trainer_node'))


if __name__ == '__main__':
    sys.exit(main())
