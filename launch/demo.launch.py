# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Launch the demo: the scene player feeding the pose estimator (``make demo`` as launch).

    ros2 launch cloudaae_ros demo.launch.py                  # the bundled demo scenes
    ros2 launch cloudaae_ros demo.launch.py dataset:=/data/ycbv_real_video rate_hz:=5.0
    ros2 launch cloudaae_ros demo.launch.py bag:=/tmp/ycbv_real.mcap   # a recording

The scene player plays a BOP dataset (``dataset``, default the bundled demo scenes) or a
recording (``bag``, e.g. written by ``python -m cloudaae_ros bag --from-bop``) on
``depth``, ``camera_info``, ``mask`` and, where the scenes have ``rgb/`` images (or the
recording ``/color``), ``color``, which the pose estimator reads with its default names;
its outputs (``poses``, ``detections``, ``pose/<class>``, ``markers``, ``overlay``, ``/tf``)
are there for RViz or ``python -m cloudaae_ros record``. Both processes get the
bundled large-image Fast DDS profile unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is set.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'cloudaae_ros'


def generate_launch_description():
    """Return the launch description: the arguments, the scene player and the estimator."""
    share = FindPackageShare(PACKAGE)
    profile = EnvironmentVariable('FASTRTPS_DEFAULT_PROFILES_FILE', default_value=(
        PathJoinSubstitution([share, 'config', 'fastdds_large_images.xml'])))
    arguments = [
        DeclareLaunchArgument('dataset', default_value='', description='BOP dataset root '
                              "for the scene player ('' = the bundled demo scenes)"),
        DeclareLaunchArgument('bag', default_value='', description='a rosbag2 recording '
                              'to play instead of the dataset'),
        DeclareLaunchArgument('rate_hz', default_value='2.0', description='frames per '
                              'second of the dataset'),
        DeclareLaunchArgument('loop', default_value='false', description='play again after '
                              'the last frame'),
        DeclareLaunchArgument('estimator_params', default_value=PathJoinSubstitution(
            [share, 'config', 'pose_estimator.yaml']), description="the estimator's "
            'parameter file'),
        DeclareLaunchArgument('player_params', default_value=PathJoinSubstitution(
            [share, 'config', 'scene_player.yaml']), description="the scene player's "
            'parameter file'),
        DeclareLaunchArgument('fastdds_profile', default_value=profile,
                              description='Fast DDS profile of both processes'),
    ]
    env = {'FASTRTPS_DEFAULT_PROFILES_FILE': LaunchConfiguration('fastdds_profile')}
    estimator = Node(package=PACKAGE, executable='pose_estimator', name='pose_estimator',
                     parameters=[LaunchConfiguration('estimator_params')],
                     additional_env=env, output='screen', emulate_tty=True)
    player = Node(
        package=PACKAGE, executable='scene_player', name='scene_player',
        parameters=[LaunchConfiguration('player_params'), {
            'dataset': ParameterValue(LaunchConfiguration('dataset'), value_type=str),
            'bag': ParameterValue(LaunchConfiguration('bag'), value_type=str),
            'rate_hz': ParameterValue(LaunchConfiguration('rate_hz'), value_type=float),
            'loop': ParameterValue(LaunchConfiguration('loop'), value_type=bool)}],
        additional_env=env, output='screen', emulate_tty=True)
    return LaunchDescription(arguments + [estimator, player])
