# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ROS 2 nodes and message helpers of cloudaae_ros.

The library modules (``cloudaae_ros/*.py``) never import rclpy; everything that touches ROS
messages lives here: :mod:`~cloudaae_ros.ros.conversions` (the one message <-> array
module), :mod:`~cloudaae_ros.ros.sync` (approximate-time synchronisation),
:mod:`~cloudaae_ros.ros.depth_frames` (depth frames with their mask, without it, or late),
:mod:`~cloudaae_ros.ros.parameters` (ROS parameters from frozen dataclasses) and the nodes
:mod:`~cloudaae_ros.ros.pose_estimator_node` and :mod:`~cloudaae_ros.ros.scene_player_node`.
"""
