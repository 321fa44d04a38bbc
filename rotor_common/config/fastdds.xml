<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS tuning that rubmon executables load when FASTDDS_DEFAULT_PROFILES_FILE is unset
  (set RUBMON_DDS_PROFILE=0 to opt out).  Only repair timing changes: the default 3 s
  heartbeat period means a sample lost on the transport waits up to 3 s for retransmission,
  which stalls a lossless (KEEP_ALL) replay or recording; 50 ms repairs it promptly.
  ROS QoS (reliability, durability, history, depth) still comes from the code.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="default publisher" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="default subscriber" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
