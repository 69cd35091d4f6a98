# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Data stage: object models, poses, synthesis, batches, BOP datasets.

Object models and their class table, pose sources, on-line synthesis of training segments,
the worker batch stream that feeds training, BOP dataset reading, and rendered BOP test
sets (ray-cast scenes written in the BOP layout); mesh-only objects and which of them are
a network's classes (matched by their surface, not their obj_id).
"""

from cloudaae_ros.data.object_models import (ClassInfo, ClassTable, load_class_table,  # noqa: F401
                                             default_class_table, ObjectModel, model_diameter,
                                             sample_mesh_surface, load_model_points,
                                             load_object_models, subsample_evenly,
                                             stack_model_points, MODEL_SUFFIXES)

from cloudaae_ros.data.pose_sources import (Frustum, FilePoseSource, KdePoseSource)  # noqa: F401

from cloudaae_ros.data.synthesis import (SynthesisConfig, SyntheticBatch,  # noqa: F401
                                         draw_occluders, sample_indices, Synthesizer,
                                         encode_segments, LINEMOD_SYNTHESIS, YCBV_SYNTHESIS)

from cloudaae_ros.data.batch_stream import (batch_rng, make_batch, BatchStream)  # noqa: F401

from cloudaae_ros.data.bop_dataset import (obj_id_to_class_id, class_id_to_obj_id,  # noqa: F401
                                           frame_segments, BopGt, BopFrame, label_image, read_json,
                                           read_png, read_ply_vertices, BopDataset)

from cloudaae_ros.data.scene_rendering import (RenderConfig, load_meshes,  # noqa: F401
                                               camera_rays, add_depth_noise, jitter_mask,
                                               render_frame, sample_table_layout, sample_camera,
                                               YCBV_K)

from cloudaae_ros.data.camera_trajectories import (TrajectoryConfig,  # noqa: F401
                                                   sample_trajectory)

from cloudaae_ros.data.bop_rendering import (write_models, render_bop_dataset)  # noqa: F401

from cloudaae_ros.data.mesh_objects import (MeshObject, load_mesh_object,  # noqa: F401
                                            bop_mesh_objects, axis_symmetries, AXIS_SYMMETRIES)

from cloudaae_ros.data.class_matching import (ClassMatch, match_network_classes,  # noqa: F401
                                              nearest_distances, surface_gap, symmetries_agree,
                                              describe_symmetries, symmetry_warning,
                                              MATCH_TOLERANCE, DIAMETER_TOLERANCE)

from cloudaae_ros.data.model_colours import (bake_object_colours, load_mesh_colours,  # noqa: F401
                                             load_object_colours, sample_coloured_mesh)
