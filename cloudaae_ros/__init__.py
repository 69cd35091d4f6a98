# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""CloudAAE 6D object pose estimation: ROS-free library plus thin ROS 2 nodes."""

__version__ = '0.1.0'
