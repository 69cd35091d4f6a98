# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Geometry stage: rotations and rotation sets, back-projection, hidden point removal, ICP.

Pure numpy/torch/scipy building blocks used by every later stage; no learning, no I/O.
"""

from cloudaae_ros.geometry.rotations import (  # noqa: F401
    axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quaternion, quaternion_to_matrix,
    quaternion_to_axis_angle, axis_angle_to_quaternion, random_rotations, geodesic_angle)

from cloudaae_ros.geometry.backprojection import (  # noqa: F401
    SegmentRejected, SegmentConfig, PreparedSegment, depth_to_metres, check_intrinsics,
    backproject, project, statistical_outlier_mask, clean_segment, resample, prepare_segment,
    REASONS, DEPTH_RANGE)

from cloudaae_ros.geometry.point_components import (  # noqa: F401
    component_labels, large_components_mask)

from cloudaae_ros.geometry.hpr import (  # noqa: F401
    flip_radius, spherical_flip, hpr_open3d, hpr_with_occluders, REFERENCE_GAMMA)

from cloudaae_ros.geometry.icp import (  # noqa: F401
    IcpConfig, IcpResult, refine_pose_open3d, kabsch, refine_pose, RANK_TOLERANCE)

from cloudaae_ros.geometry.rotation_sets import (  # noqa: F401
    super_fibonacci_rotations, covering_radius, principal_axes, half_turns,
    align_principal_axes)

from cloudaae_ros.geometry.batched_icp import (  # noqa: F401
    NearestPointGrid, GridStack, kabsch_batched, nearest_model_points, coarse_icp,
    grid_voxel, MAX_GRID_CELLS)
