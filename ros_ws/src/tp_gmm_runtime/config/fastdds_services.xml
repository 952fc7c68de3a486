<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile every node of the suite loads for its own process (tp_gmm_runtime.dds_profile).
     A service sends its response only once its response writer has matched the caller's
     response reader, and waits for that at most the writer's max_blocking_time (100 ms by
     default): on a starved host discovery can be later than that, and the answer was dropped
     ("failed to send response (timeout): client will not receive response"). rmw_fastrtps reads
     this limit from the publisher profile named "service" (ros2/rmw_fastrtps#704). A response
     whose caller never matches holds that executor thread up to this long. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>5</sec>
            <nanosec>0</nanosec>
          </max_blocking_time>
        </reliability>
      </qos>
    </publisher>
  </profiles>
</dds>
