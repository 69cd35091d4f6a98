# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Command-line entry: ``python -m cloudaae_ros <command> ...``.

Commands: synthesize, train, evaluate, export, visualize, bag, record, demo, pose_estimator,
scene_player, trainer (the last three are the ROS 2 nodes). Expected errors (bad files, bad config)
print one ``error:`` line and exit with status 2; no traceback.
"""

import argparse
import importlib
import sys

COMMANDS = {
    'synthesize': ('cloudaae_ros.commands.synthesize', 'synthesise segments for a look'),
    'train': ('cloudaae_ros.commands.train', 'train with on-line synthesis'),
    'evaluate': ('cloudaae_ros.commands.evaluate', 'evaluate on a BOP dataset'),
    'export': ('cloudaae_ros.commands.export', 'export a weights-only checkpoint'),
    'visualize': ('cloudaae_ros.commands.visualize', 'draw a results CSV, one PNG per frame'),
    'bag': ('cloudaae_ros.commands.bag', 'write a BOP set as a ROS 2 recording (rosbag2)'),
    'record': ('cloudaae_ros.ros.recorder', "record the estimator's outputs to a rosbag2"),
    'demo': ('cloudaae_ros.ros.demo', 'run the live demo over ROS 2'),
    'pose_estimator': ('cloudaae_ros.ros.pose_estimator_node', 'ROS 2 pose estimator node'),
    'scene_player': ('cloudaae_ros.ros.scene_player_node', 'ROS 2 scene player node'),
    'trainer': ('cloudaae_ros.ros.trainer_node', 'ROS 2 trainer node'),
}
ROS_COMMANDS = ('pose_estimator', 'scene_player', 'trainer')
EXPECTED_ERRORS = (FileNotFoundError, ValueError, KeyError)  # KeyError: unknown class name


def main(argv=None):
    """Dispatch to the chosen command's main function; return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help') or argv[0] not in COMMANDS:
        parser = argparse.ArgumentParser(prog='python -m cloudaae_ros')
        parser.add_argument('command', choices=sorted(COMMANDS))
        lines = '\n'.join(f'  {k:15s} {v[1]}' for k, v in COMMANDS.items())
        parser.epilog = 'commands (each answers --help):\n' + lines
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
        if not argv or argv[0] in ('-h', '--help'):
            parser.print_help()
            return 0
        parser.parse_args(argv[:1])
    module = importlib.import_module(COMMANDS[argv[0]][0])
    if argv[0] in ROS_COMMANDS:
        return module.main([sys.argv[0]] + argv[1:]) or 0
    try:
        return module.main(argv[1:]) or 0
    except EXPECTED_ERRORS as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f'error: {msg}', file=sys.stderr)
        return 2
