<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of one process of a `uam run secure` run: every participant joins
  only through TLS over TCP, with mutual certificate verification, and nothing else.

  This file is the template uam_tools.security fills per process (the values below are
  examples; the code sets each element marked FILLED and repeats the initial-peer locator once
  per other process of the run). It is a complete profile as it stands, valid against Fast DDS
  2.14's fastRTPS_profiles.xsd (share/fastRTPS_profiles.xsd of the installation).

  - One TCPv4 transport, TLS on (a <tls> element sets apply_security), bound to loopback.
  - verify_mode VERIFY_PEER + VERIFY_FAIL_IF_NO_PEER_CERT: both ends of every connection must
    present a certificate signed by the run's CA (verify_file), or the handshake fails.
  - useBuiltinTransports false: no UDPv4, no shared memory; nothing of the run is reachable
    but through this transport.
  - is_default_profile: rmw_fastrtps takes the participant QoS from the default profile of
    FASTDDS_DEFAULT_PROFILES_FILE; entity QoS stays the project's own (RMW_FASTRTPS_USE_QOS_FROM_XML
    is not needed).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>uam_tls</transport_id>
        <type>TCPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>                                   <!-- FILLED -->
        </interfaceWhiteList>
        <listening_ports>
          <port>40001</port>                                             <!-- FILLED -->
        </listening_ports>
        <!-- Without it Nagle's algorithm meets delayed ACKs: ~40 ms per lock-step exchange. -->
        <enable_tcp_nodelay>true</enable_tcp_nodelay>
        <tls>
          <cert_chain_file>cert.pem</cert_chain_file>                    <!-- FILLED -->
          <private_key_file>key.pem</private_key_file>                   <!-- FILLED -->
          <verify_file>identity_ca.cert.pem</verify_file>                <!-- FILLED -->
          <verify_mode>
            <verify>VERIFY_PEER</verify>
            <verify>VERIFY_FAIL_IF_NO_PEER_CERT</verify>
          </verify_mode>
          <options>
            <option>DEFAULT_WORKAROUNDS</option>
            <option>NO_COMPRESSION</option>
            <option>NO_SSLV2</option>
            <option>NO_SSLV3</option>
            <option>NO_TLSV1</option>
            <option>NO_TLSV1_1</option>
          </options>
        </tls>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="uam_tls_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <initialPeersList>
            <locator>                                                    <!-- FILLED, repeated -->
              <tcpv4>
                <address>127.0.0.1</address>
                <physical_port>40002</physical_port>
              </tcpv4>
            </locator>
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>uam_tls</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
