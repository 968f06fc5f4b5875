<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS settings for the graph's processes (the launcher sets
     FASTRTPS_DEFAULT_PROFILES_FILE to this file). A participant that stops
     announcing itself for leaseDuration is dropped from the ROS graph: with the
     default 20 s a killed validator would hold its batch that long. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="aa_participant" is_default_profile="true">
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
