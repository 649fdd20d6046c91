<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile: DDS traffic (discovery and data) only through the interfaces listed.
     Use: export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/fastdds_one_interface.xml
     Replace 127.0.0.1 by the address of the plant-network interface the DCS bridge is on. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_one_interface</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="boiler_ctrl_one_interface" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_one_interface</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
