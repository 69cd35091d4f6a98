<?xml version="1.0" encoding="UTF-8" ?>
<!-- Copyright 2026 cloudaae_ros contributors; Licensed under the Apache License, Version 2.0
     Fast DDS profile for full-size depth images between processes on one host.
     The default shared-memory segment (512 KB) is smaller than a 640x480 depth image
     (614 KB at 16UC1, 1.2 MB at 32FC1), so best-effort images fall back to UDP and are
     lost in bursts. A 16 MB segment carries them. Use:
       export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix cloudaae_ros)/share/cloudaae_ros/config/fastdds_large_images.xml
     in the camera process and the node (make demo and the benchmarks set it when it is not
     set already). Not required: without any profile the pose_estimator receives on UDP
     (config/fastdds_pose_estimator.xml) and logs a hint naming this file. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cloudaae_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
