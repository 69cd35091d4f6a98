# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
# Parameters of the scene_player node (cloudaae_ros.ros.scene_player_node).
# ros2 run cloudaae_ros scene_player --ros-args --params-file config/scene_player.yaml
/**:
  ros__parameters:
    dataset: ''               # BOP root; '' = bundled demo set (data/demo_scenes); read-only
    bag: ''                   # rosbag2 recording to play instead of the dataset; read-only
    split: test               # read-only
    rate_hz: 2.0              # frames per second; read-only
    loop: true
    depth_encoding: '16UC1'   # '16UC1' (millimetres) or '32FC1' (metres)
    frame_id: camera_color_optical_frame
    max_frames: 0             # 0 = all; read-only
    start_delay: 0.0          # seconds before the first frame; read-only
    exit_when_done: false     # with loop false: exit after the last frame; read-only
    wait_for_inputs: true     # first frame waits for depth/camera_info/mask subscribers; read-only
    wait_for_subscribers: false  # also wait for ground_truth/* subscribers; read-only
    wait_timeout: 30.0        # seconds the first frame waits at most (0 = no limit); read-only
    cache_frames: 32          # frames kept in memory after their first read (0 = none); read-only
    pace_answers: false       # hold each next frame for the answer (poses) to the last, stamped
                              # when it was due (1 / rate_hz apart); read-only
    pace_timeout: 30.0        # seconds a frame waits for that answer at most; read-only
