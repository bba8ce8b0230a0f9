<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS settings of every participant of the workcell (the launcher and setup.bash point
     FASTRTPS_DEFAULT_PROFILES_FILE here; on a full ROS 2 install export it before `ros2 run`).

     leaseDuration: how long the other participants keep one they no longer hear from. The DDS
     default of 20 s kept a killed node's endpoints in everyone's graph for 20 s: a restarted
     controller counted as a second writer of /pam/valve_commands (arming refused), a client
     sent its service requests to the dead server. 3 s, announced every 1 s, bounds that on
     this host; a loaded machine that stalls a process for more than 2 s is not a workcell. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="pam_pogo_participant" is_default_profile="true">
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
  </profiles>
</dds>
