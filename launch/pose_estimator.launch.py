# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
r"""Launch the pose estimator with its parameter file and its inputs remapped.

    ros2 launch cloudaae_ros pose_estimator.launch.py \\
        depth:=/camera/depth/image_rect_raw camera_info:=/camera/depth/camera_info \\
        mask:=/segmentation/labels color:=/camera/color/image_raw

Arguments (``ros2 launch cloudaae_ros pose_estimator.launch.py --show-args``): the
parameter file (default: the installed ``config/pose_estimator.yaml``), the namespace, the
node's name, the topics its inputs ``depth``, ``camera_info``, ``mask``,
``detections_2d`` (boxes) and ``color`` (the colour image registered to the depth image,
optional) read, ``use_sim_time`` (true when playing a recording with
``--clock``) and the log level.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'cloudaae_ros'
#: the node's input topics, each remapped to the launch argument of its name
INPUTS = ('depth', 'camera_info', 'mask', 'detections_2d', 'color')


def generate_launch_description():
    """Return the launch description: the arguments and the pose_estimator node."""
    config = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', 'pose_estimator.yaml'])
    arguments = [
        DeclareLaunchArgument('params_file', default_value=config,
                              description='parameter file of the node (YAML, /**: '
                              'ros__parameters:)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and its topics'),
        DeclareLaunchArgument('node_name', default_value='pose_estimator',
                              description='name of the node'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='use /clock (a recording played with --clock)'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description='debug, info, warn, error or fatal'),
    ] + [DeclareLaunchArgument(name, default_value=name,
                               description=f'topic the {name} input reads')
         for name in INPUTS]
    node = Node(
        package=PACKAGE,
        executable='pose_estimator',
        name=LaunchConfiguration('node_name'),
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file'),
                    {'use_sim_time': ParameterValue(LaunchConfiguration('use_sim_time'),
                                                    value_type=bool)}],
        remappings=[(name, LaunchConfiguration(name)) for name in INPUTS],
        arguments=['--ros-args', '--log-level', LaunchConfiguration('log_level')],
        output='screen',
        emulate_tty=True,
    )
    return LaunchDescription(arguments + [node])
