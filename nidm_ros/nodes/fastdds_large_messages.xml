<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile that nidm_ros's predictor and replay nodes load when the user has configured
  none (nidm_ros/nodes/transport.py). It adds one shared-memory transport with a 16 MiB segment to
  the participant. Fast DDS's default segment is 512 KiB: a PredictionArray above it (20 samples ×
  50 steps of more than about 16 vehicles) is cut into fragments and delivered about 10 ms later
  on localhost (docs/ros.md, "Large predictions over DDS"). The segment belongs to the writer, so
  subscribers need nothing. Nothing else changes: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
  rmw_fastrtps still sets the discovery peers and its own transports after this profile, and a
  shared-memory transport reaches no other machine.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>nidm_ros_large_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="nidm_ros_large_messages" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>nidm_ros_large_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>true</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
