<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS settings of the tvc-hil processes (tvc hil sets FASTRTPS_DEFAULT_PROFILES_FILE to
  this file). ROS 2 QoS (reliability, history, depth, durability) still come from the code;
  this only makes reliable writers send their heartbeat every 50 ms instead of every 3 s, so a
  sample a busy receiver missed is repaired at once, while it is still in the writer's
  history (a 1 kHz topic keeps 1 s of it), rather than lost.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="tvc_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
