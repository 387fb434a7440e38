<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings of dynamics_node (rmw_fastrtps_cpp), used unless the environment already
  configures Fast DDS (FASTRTPS_DEFAULT_PROFILES_FILE, FASTDDS_DEFAULT_PROFILES_FILE or
  RMW_FASTRTPS_USE_QOS_FROM_XML set): see pt1300_dynamics.node.use_fastdds_profile and
  docs/NODE.md. ROS QoS set in code (reliability, history, depth) still apply.

  historyMemoryPolicy DYNAMIC: a sample's buffer is freed when the sample leaves the history.
  rmw_fastrtps' default (PREALLOCATED_WITH_REALLOC) grows each history slot to the largest
  sample it has held and keeps it: after a few max_points trajectories (3.6 MB in, 8.4 MB out)
  the node kept ~25 MB more (docs/RELIABILITY.md). For the small streaming samples the cost is
  one malloc/free each.
  publishMode SYNCHRONOUS: rmw_fastrtps' default, stated because RMW_FASTRTPS_USE_QOS_FROM_XML
  makes the XML decide it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="pt1300_dynamics_writer" is_default_profile="true">
    <qos>
      <publishMode>
        <kind>SYNCHRONOUS</kind>
      </publishMode>
    </qos>
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_writer>
  <data_reader profile_name="pt1300_dynamics_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
</profiles>
