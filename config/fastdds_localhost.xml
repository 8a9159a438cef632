<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile used by the workspace's scripts and tests (scripts/_env.sh, conftest.py set
     FASTRTPS_DEFAULT_PROFILES_FILE to this file unless you set it yourself).
     Why: with 4+ participants on localhost, Fast DDS 2.14 (Jazzy) was seen to miss a new process's
     initial announcements and discover it only at the next lease announcement (default 3 s) -
     longer than sim_plant's 1 s transient-local history, so late subscribers lost the start of a
     run. Announcing every 250 ms bounds discovery to about 0.5 s; the extra traffic is a few small
     packets a second per participant on the loopback interface.
     The lease duration (how long a silent participant is kept) is 5 s instead of 20 s: a killed
     node's publishers leave the graph within 5 s (the driver alarms on more than one publisher of a
     watched topic, docs/driver.md, so a restarted node is not blocked for 20 s); 5 s is still 20
     announcements, far above the longest scheduling stall seen (0.7 s). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="rbt_localhost_fast_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
