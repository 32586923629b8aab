<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the processes of a `uam run` (not of a secure run, whose TLS
  profile replaces it): the builtin transports, shared memory and UDPv4, with a shared-memory
  segment large enough for the run's messages.

  Why: Fast DDS 2.14's default segment is 512 KiB per participant, and one /uam/traffic message
  of 10 000 aircraft is 560 KB (a paths snapshot of everyone about 7 MB). Buffers that do not fit
  are lost and repaired only at the writer's next heartbeat (every 3 s by default), so a host
  received a step's traffic seconds late: in real time at city scale, about ten deadline misses
  of a host's whole share in 300 steps, none with a 16 MiB segment.

  uam_tools.dds_profile fills segment_size (FILLED) for each run from its number of flights (at
  least the 16 MiB below) and points FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE
  at the copy in the run directory, unless the user set either. For `ros2 run` at city scale,
  export both variables with this file. Shared memory costs only the pages a run writes.
  Valid against Fast DDS 2.14's fastRTPS_profiles.xsd (share/fastRTPS_profiles.xsd).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>uam_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>                            <!-- FILLED -->
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>uam_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="uam_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>uam_shm</transport_id>
          <transport_id>uam_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
