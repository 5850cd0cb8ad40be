<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of hetuav: every DDS participant stays on this machine's loopback.

  Loaded through FASTDDS_DEFAULT_PROFILES_FILE (hetuav_ros/transport/dds_env.py sets it for
  every node, test and script; see docs/ROS.md). What it does:
  - UDPv4 only on the interface `lo` (allow-list), plus shared memory between processes;
    the built-in transports (which would bind every interface) are off.
  - Discovery by unicast to 127.0.0.1: no multicast locators at all. Each participant
    announces itself to the well-known ports of participant ids 0..maxInitialPeersRange-1
    on 127.0.0.1, so up to 120 participants on one host find each other (Fast DDS's
    default range, 4, and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST's 32 are too few for a
    50-UAV swarm; see shared/PLATFORM_NOTES.md).
  - UDP socket buffers of 4 MiB (this machine's net.core.rmem_max; the kernel caps a larger
    request): with the default 208 KiB, one 50-UAV mission overflowed receive buffers
    356 547 times (/proc/net/snmp RcvbufErrors, out of 1.7 M datagrams), and every lost
    discovery or data packet waits for a heartbeat to be repaired; with 4 MiB, 9 817 times.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hetuav_udp_lo</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>120</maxInitialPeersRange>
        <interfaces>
          <allowlist>
            <interface name="lo"/>
          </allowlist>
        </interfaces>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hetuav_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="hetuav_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>hetuav_shm</transport_id>
          <transport_id>hetuav_udp_lo</transport_id>
        </userTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
