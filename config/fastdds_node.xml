<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings of dynamics_node (rmw_fastrtps_cpp), used unless the environment already
  configures Fast DDS (FASTRTPS_DEFAULT_PROFILES_FILE, FASTDDS_DEFAULT_PROFILES_FILE or
  RMW_FASTRTPS_USE_QOS_FROM_XML set): see pt1300_dynamics.node.use_fastdds_profile and
  docs/NODE.md. ROS QoS set in code (reliability, history, depth) still apply.

  historyMemoryPolicy DYNAMIC: a sample's buffer is freed when the sample leaves the history.
  rmw_fastrtps' default (PREALLOCATED_WITH_REALLOC) grows each history slot to the largest
  sample it has held and keeps it: after a few max_points trajectories (3.6 MB in, 8.4 MB out)
  the node kept ~15 MB more (docs/WORKAROUNDS.md). For the small streaming samples the cost is
  one malloc/free each.
  publishMode SYNCHRONOUS: rmw_fastrtps' default, stated because RMW_FASTRTPS_USE_QOS_FROM_XML
  makes the XML decide it.

  leaseDuration 3 s, announced every 1 s (Fast DDS: 20 s, every 3 s): how long the others keep
  a participant of this profile matched after its process died without saying goodbye
  (SIGKILL, a crash, the OOM killer). For that time Fast DDS 2.14 reopens the dead process's
  shared-memory port on every sample sent to it, which makes each publish to a dead reader
  8-10x dearer (make bench-dead-reader): a 1 kHz node whose killed subscriber used the default
  lease fell 200 ms behind for 20 s (docs/NODE.md). The lease is the dead participant's own,
  so start the cell's readers of the node with this profile too (the launch file's
  fastdds_profile:=true gives it to the node and RViz); controllers then also learn of a
  killed node in 3 s.
  rmw_fastrtps keeps these settings with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (it replaces
  only the transports and locators).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="pt1300_dynamics_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration>
            <sec>3</sec>
          </leaseDuration>
          <leaseAnnouncement>
            <sec>1</sec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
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
