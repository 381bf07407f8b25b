<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS settings of the tvc-hil processes (every tvc process sets FASTRTPS_DEFAULT_PROFILES_FILE
  to this file unless the user set it). ROS 2 QoS (reliability, history, depth, durability) and
  the discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE) still come from ROS; this only changes
  three timings:
  * reliable writers send their heartbeat every 50 ms instead of every 3 s, so a sample a busy
    receiver missed is repaired at once, while it is still in the writer's history, instead of
    being lost;
  * a new participant announces itself 10 times, 100 ms apart, and then every second (instead
    of 5 times and every 3 s), so a process that missed the first announcements (busy starting
    up) still discovers the others within a second rather than three;
  * a reliable writer ignores NACKs for a sample during 50 ms after sending it (instead of 0):
    with 0, every sample sent to a reliable reader armed a timer that woke the event thread at
    once, several context switches per publish contending with the publishing thread for the
    writer's lock (docs/ros2.md, "Fast DDS"). A sample really lost is repaired at the next
    heartbeat, as before.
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
