<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS settings of the tvc-hil processes when the rig is opened to other hosts on purpose
  (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET or SYSTEM_DEFAULT; tvc_ros.runner.ros_environment picks
  the profile by mode). Fast DDS's own transports: UDP on every interface, multicast discovery,
  shared memory on this machine. The timings are those of fastdds.xml, the default loopback
  profile, which says why (tests/test_dds_boundary.py holds the two files to the same timings).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="tvc_default_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration>
              <sec>20</sec>
              <nanosec>0</nanosec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
              <nanosec>0</nanosec>
            </leaseAnnouncement>
            <initialAnnouncements>
              <count>10</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="tvc_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
        <nackSupressionDuration>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </nackSupressionDuration>
      </times>
    </data_writer>
  </profiles>
</dds>
