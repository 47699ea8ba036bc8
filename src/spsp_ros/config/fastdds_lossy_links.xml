<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for swarms on lossy links (Wi-Fi, long range radios): every DDS writer
  announces what it sent (HEARTBEAT) every 100 ms instead of Fast DDS's default 3 s, so a lost
  sample of a reliable topic is repaired within about one tick, not seconds later with every
  later sample held behind it. Topics' QoS (history, depth, reliability, durability) still
  comes from spsp_ros.qos. Measured in docs/ros.md, "Lossy links". Use it on every host:

    export FASTRTPS_DEFAULT_PROFILES_FILE=$SPSP_ROOT/install/spsp_ros/share/spsp_ros/config/fastdds_lossy_links.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="spsp_lossy_links" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
