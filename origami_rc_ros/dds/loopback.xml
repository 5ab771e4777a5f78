<?xml version="1.0" encoding="UTF-8" ?>
<!--
  origami_rc_ros: every participant talks over the loopback interface only (docs/NODES.md,
  "Isolation").  Discovery and data go to 127.0.0.1 (UDP, unicast: no multicast) and, between
  processes of this host, shared memory; no socket is bound to another interface, so another
  host or network namespace can neither discover nor command a node.  Applied by every node
  (nodes/common.run_node), bringup and the launch files unless ORIGAMI_RC_DDS=network or a
  Fast DDS profiles file of your own is set.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>origami_rc_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>origami_rc_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <!-- participants discovered on this host: roughly one per ROS 2 process -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="origami_rc_loopback" is_default_profile="true">
    <rtps>
      <builtin>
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
      </builtin>
      <userTransports>
        <transport_id>origami_rc_shm</transport_id>
        <transport_id>origami_rc_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
