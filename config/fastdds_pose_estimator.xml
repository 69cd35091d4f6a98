<?xml version="1.0" encoding="UTF-8" ?>
<!-- Copyright 2026 cloudaae_ros contributors; Licensed under the Apache License, Version 2.0
     Fast DDS transport the pose_estimator node uses for itself when no profile is set
     (FASTRTPS_DEFAULT_PROFILES_FILE unset): nothing to export, nothing to install.
     A publisher on the same host writes to a shared-memory reader through its own segment,
     512 KB by default, smaller than one 640x480 depth image: fragments are lost, so a
     best-effort image is lost whole and a reliable one waits a heartbeat (about 3 s) for
     its repair. So the node receives on UDP only (its unicast locators are
     UDPv4, with 4 MB socket buffers; the kernel caps them at net.core.rmem_max), and sends
     through a 16 MB shared-memory segment to readers on this host (overlay, markers). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_large_buffers</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>4194304</receiveBufferSize>
      <sendBufferSize>4194304</sendBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cloudaae_pose_estimator" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp_large_buffers</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <defaultUnicastLocatorList>
        <locator><udpv4/></locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
</profiles>
