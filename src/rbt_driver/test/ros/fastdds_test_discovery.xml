<?xml version="1.0" encoding="UTF-8" ?>
<!-- Graph tests with 4+ participants on localhost: Fast DDS 2.14 (Jazzy) sometimes misses the initial
     announcements and discovers a new process only at the next lease announcement (default 3 s), longer
     than sim_plant's 1 s transient-local history. Announcing every 250 ms bounds discovery to ~0.5 s. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="rbt_test_fast_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
