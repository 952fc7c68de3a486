<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the wam_sim node (used when no other profile file is set).
     With Fast DDS's defaults (512 KiB shared-memory segment) best-effort 640x480 rgb8 images
     (900 KiB) arrived at ~5 of 15 Hz on our machine; with this 8 MiB segment they arrive at the
     full rate, also at subscribers using UDPv4 only. Only the publisher needs it. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>wam_sim_shm</transport_id>
        <type>SHM</type>
        <segment_size>8388608</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>wam_sim_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="wam_sim" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>wam_sim_shm</transport_id>
          <transport_id>wam_sim_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
