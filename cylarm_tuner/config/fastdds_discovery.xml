<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the closed loop's processes (ros_processes.private_domain
  points Fast DDS's profile-file variables at this file unless the user set one).

  A participant announces itself 5 times 100 ms apart when it is created, then every 3 s (Fast DDS
  defaults). A node whose participant comes up after those first 0.5 s, as the simulator and the
  controller do after the recorder's (a Python process takes about that long to import rclpy),
  missed them and learned of the recorder only at its next announcement: the episode waited
  about 3 s before its first state in about half the episodes (docs/design.md, "Discovery").
  Announcing 30 times 100 ms apart covers any node that starts within 3 s.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="cylarm_closed_loop" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
