<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (2.x, ROS 2 Jazzy) default profiles of the processes `quad run` and `quad serve`
  start (FASTRTPS_DEFAULT_PROFILES_FILE, unless the caller set one). rmw_fastrtps applies
  ROS_AUTOMATIC_DISCOVERY_RANGE and the ROS QoS on top of them. Both settings are for a new
  process such as a user's `ros2 topic pub - -once` (tests/bringup/mission_delivery.py):

  * participant announcements every 0.25 s instead of 3 s: the new participant learns of a
    graph participant that missed its initial announcements at that participant's next
    periodic one; with 3 s the planner matched up to 2.7 s late (90th percentile 2.7 s over
    15 new processes; 0.25 s: 0.41 s, max 0.75 s), for about 0.02 CPU-s/s more in the idle
    serve graph;
  * readers send their first ACKNACK 1 ms after matching a writer instead of 70 ms: when the
    user's process already knows the planner's subscription it publishes at once, before the
    planner has matched its writer, so the planner drops the sample and gets it again only by
    asking; with 70 ms it often asked after the writer's 0.1 s keep-alive had ended (5 senders
    at a time: 35 of 40 answered; with 1 ms: 40 of 40, and 50 of 50);
  * writers send a heartbeat every 50 ms instead of every 3 s while samples are unacknowledged:
    readers acknowledge only in answer to one, and a stopping node waits (at most 1 s) until
    its publications are acknowledged, so every node of `quad run` waited the full second
    (measured: LQR, planner, sim 1.01-1.04 s each; with 50 ms: 0.01-0.10 s).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="quad_graph" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_reader profile_name="quad_reader" is_default_profile="true">
      <times>
        <initialAcknackDelay>
          <sec>0</sec>
          <nanosec>1000000</nanosec>
        </initialAcknackDelay>
      </times>
    </data_reader>
    <data_writer profile_name="quad_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
