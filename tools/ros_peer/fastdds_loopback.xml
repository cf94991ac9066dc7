<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the test peer, loaded through FASTDDS_DEFAULT_PROFILES_FILE together
  with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (both set by egtqc_tests::PeerEnv), so
  that every Fast DDS locator, advertised or used, is 127.0.0.1:

  - one UDPv4 transport allowed on the loopback interface only, no built-in transports
    (no shared memory: rclpy-to-rclpy traffic also goes over UDP on lo);
  - discovery by unicast to the initial peer 127.0.0.1 (participant ids 0..31), no multicast
    (setting a unicast metatraffic locator stops Fast DDS from adding its multicast one);
  - reliable writers heartbeat every 100 ms (see the data_writer profile below).

  Why not ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone: rmw_fastrtps then installs its own
  SHM + UDPv4 transports (no interface filter, replacing any from XML), and although discovery
  stays on 127.0.0.1, the participant advertises the host's other addresses (e.g. eth0) as
  its unicast locators; RustDDS then sends user data and ACKNACKs to that eth0 address.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>egtqc_loopback_udpv4</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="egtqc_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>egtqc_loopback_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
    <!--
      Heartbeats every 100 ms instead of Fast DDS's 3 s: RustDDS drops DATA from a writer it
      has not matched yet, and Fast DDS often matches first (its SEDP arrives later than
      RustDDS's), so the first request or message after discovery is only repaired at the
      next heartbeat. With the default that made the first service call take 3 s.
    -->
    <data_writer profile_name="egtqc_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
