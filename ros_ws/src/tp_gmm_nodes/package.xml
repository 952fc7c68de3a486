<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tp_gmm_nodes</name>
  <version>0.1.0</version>
  <description>ROS 2 nodes for TP-GMM skills: dough detection, demonstration recording, training service, real-time reproduction.</description>
  <maintainer email="maintainers@tp-gmm-suite.invalid">TP-GMM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>tp_gmm_core</exec_depend>
  <exec_depend>tp_gmm_runtime</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- launch/*.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <!-- rosbags (bag reading and writing, with its lz4 and zstd modules): from PyPI, pinned in
       requirements.txt and docker/Dockerfile; its rosdep key would install it unpinned.
       foxglove-sdk (the live view's WebSocket server and mcap writer): from PyPI the same way;
       websockets, protobuf and mcap only for its client, the tests and the scene picture. -->
  <!-- wam_sim_bridge is no dependency: pipeline.launch.py includes it only with use_sim:=true
       (and demo_pipeline starts it only without attach), so a robot PC builds
       packages-up-to tp_gmm_nodes without the simulator. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
