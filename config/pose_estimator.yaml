# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
# Parameters of the pose_estimator node (cloudaae_ros.ros.pose_estimator_node).
# ros2 run cloudaae_ros pose_estimator --ros-args --params-file config/pose_estimator.yaml
# `ros2 param describe /pose_estimator <name>` shows each description and range.
# Inputs (remap them to your camera): depth, camera_info, mask (or detections_2d), color.
/**:
  ros__parameters:
    checkpoint: ''            # '' = bundled model (models/ycbv_default); read-only
    device: auto              # auto | cpu | cuda | cuda:N; read-only
    refinement: hypotheses    # none | icp | hypotheses (coarse search + verification + ICP)
    icp_iterations: 10        # 1 .. 100
    icp_max_distance: 0.01    # metres, times 0.9 per iteration; 0.0001 .. 0.5
    num_hypotheses: 64        # fixed near-uniform rotations per segment; 0 .. 1024
    inlier_distance: 0.005    # metres, verification: segment point explained; 0.0005 .. 0.1
    depth_tolerance: 0.01     # metres, verification: visible model point agrees; 0.001 .. 0.2
    min_segment_points: 50    # 10 .. 1000000 (fewer give no usable principal axes or fit)
    segment_erode_px: -1      # mask border left out of each segment, px; -1 .. 20 (0 = none,
                              # -1 = by refinement: 1 with none / icp, 0 with hypotheses / boxes)
    segment_min_component: -1.0  # drop a segment's components below this share of its largest;
                              # -1 .. 1 (0 = none, -1 = by refinement: 0.1 none / icp, 0 hypotheses)
    depth_min: 0.1            # metres
    depth_max: 5.0            # metres, > depth_min
    sync_slop: 0.01           # seconds, 0 .. 1
    sync_max_latency: 1.0     # seconds a message waits for its partners (late masks); 0.01 .. 2
    camera_matrix: P          # P (rectified depth, REP 104; K when P is zero) | K (raw depth)
    # label_map: ['1:master_chef_can', '5:mustard_bottle']   # default: label L = class L - 1
    # mesh-only objects, posed from their meshes without training (changeable at run time):
    objects_dir: ''           # BOP models folder (obj_XXXXXX.ply in mm, models_info.json);
                              # object obj_XXXXXX answers to label obj_id above the network's
    # objects: ['bracket:/data/bracket.stl:mm']         # name:path:unit (m | cm | mm)
    # object_symmetries: ['bracket:half_turn_z']      # name:continuous_x|y|z,half_turn_x|y|z
    # network_off: ['power_drill']                      # network classes posed from meshes
    split_instances: false
    max_segments: 32          # segments estimated per frame; the rest: too_many_segments
    max_pixels: 8388608       # width * height; larger images are refused before decoding
    publish_markers: true
    publish_overlay: true     # overlay image, drawn only while someone subscribes
    segmentation_input: mask  # mask (label image) | boxes (Detection2DArray on detections_2d)
    use_color: true           # subscribe to color (rgb8|bgr8|rgba8|bgra8, registered to depth);
                              # used when there for the frame's stamp
    color_wait: 0.1           # seconds a frame waits at most for its colour image on its way
                              # (only while the colour stream is live); 0 = never wait
    publish_tf: true          # object frames on /tf: <tf_prefix><class>_<id> in the depth frame
    tf_prefix: ''             # before every child frame id, e.g. 'cloudaae/'
    input_qos: auto           # auto (follow the publishers) | sensor_data | reliable
    # tracking (refinement hypotheses only; otherwise frame by frame, logged once)
    tracking: true
    tracking_gate_distance: 0.1       # metres, segment centroid to predicted track centroid
    tracking_confirm_hits: 2          # hits before a track is confirmed
    tracking_max_misses: 5            # missed frames before a confirmed track is dropped
    tracking_max_age: 1.0             # seconds unseen before a track is dropped
    tracking_reset_gap: 2.0           # seconds; a longer gap or a stamp going back resets
    tracking_min_score: 0.3           # cheap path accepted from this verification score
    tracking_score_drop: 0.15         # ... and at most this below the track's median score
    tracking_research_period: 20      # frames between full searches of a track (0 = on failure)
    tracking_twin_margin: 0.05        # scores this close are twins: keep the track's rotation
    tracking_switch_votes: 2          # searches a different pose must win in a row
    tracking_switch_margin: 0.15      # ... or once by more than this
    tracking_history: 8               # scores kept per track
    tracking_max_tracks: 64           # tracks kept at once
    tracking_velocity: true           # constant-velocity prediction
    tracking_max_angular_speed: 3.0   # rad/s; faster apparent turns give no velocity
    tracking_max_speed: 2.0           # m/s; likewise
    tracking_birth_hypotheses: 256    # rotations of a new track's search (0 = num_hypotheses)
    tracking_birth_survivors: 64      # survivors of that search (0 = all)
    tracking_track_icp_iterations: 3  # paper's ICP iterations on the cheap path, 0 .. 100
    tracking_depth_only: true         # tracks update from the depth image when no mask came
    tracking_max_unmasked: 0.5        # seconds a track coasts unpublished, then is dropped
    tracking_max_mask_delay: 1.0      # seconds; older late masks are ignored
    tracking_mask_wait: 0.5           # seconds a depth frame waits for a mask that usually comes
    tracking_segment_dilation_px: 4   # pixels the predicted silhouette is grown by
    tracking_segment_depth_band: 0.02     # metres around the predicted surface
    tracking_segment_min_pixels: 50       # fewer: no depth-only segment
    tracking_segment_verify_dilation_px: 1  # the tight second cut, pixels
    tracking_segment_verify_band: 0.01    # metres, its depth band
    tracking_segment_support_distance: 0.005  # metres; the table plane is cut off (0 = keep)
    tracking_defer_research: true     # scheduled full searches on their own thread
    min_score: 0.0            # estimates scoring below are dropped from every output; 0 .. 1
    autostart: true           # configure + activate at start-up; false: wait unconfigured
                              # for a lifecycle manager (read-only)
    diagnostics_period: 1.0   # seconds; read-only
