<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS settings of the tvc-hil processes in their default mode, loopback only (every tvc
  process sets FASTRTPS_DEFAULT_PROFILES_FILE to this file unless the user set one; SUBNET takes
  fastdds_subnet.xml instead: tvc_ros.runner.ros_environment). ROS 2 QoS (reliability, history,
  depth, durability) still comes from ROS.

  Loopback only. Every socket binds 127.0.0.1: UDPv4 whitelisted to the loopback address and
  none of Fast DDS's built-in transports; no shared memory either. Fast DDS offers its
  shared-memory transport to every participant on the host alike (it cannot be kept to the
  rig's own processes), and an outside reader on it (`ros2 topic echo` or a plotting script
  in ROS 2's defaults) reaches into the writers of the loop: one suspended (Ctrl-Z) or killed
  made the drive stall many times a run (docs/safety.md, "Outside readers"). Over UDP a reader
  that stops reading costs a writer nothing: its socket buffer fills and the kernel drops the
  rest. The sockets ask for 4 MiB buffers (the kernel caps them at net.core.rmem_max and
  wmem_max) instead of the kernel's default 208 KiB, with which a recorder on a loaded machine
  lost 14,000-40,000 messages of a 6 s run. Discovery is unicast to 127.0.0.1
  (the first 32 participants of the domain on this machine) and nothing is multicast. The
  processes run with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that rmw_fastrtps applies
  this profile as it is: its LOCALHOST mode (rmw_fastrtps 8.4, participant.cpp) adds a UDPv4
  transport of its own on every interface, which bound 0.0.0.0 and the external address and
  answered another host's discovery. Processes on this machine in LOCALHOST or SUBNET mode
  still discover the rig (they announce themselves to 127.0.0.1, or it to them).

  Three timings:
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
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>tvc_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tvc_default_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>tvc_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- a unicast metatraffic locator and no multicast one: no multicast listener -->
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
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
