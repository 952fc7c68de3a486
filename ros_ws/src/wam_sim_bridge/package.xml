<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wam_sim_bridge</name>
  <version>0.1.0</version>
  <description>PyBullet Barrett WAM standing in for the hardware driver, behind the topics and services a real driver provides.</description>
  <maintainer email="maintainers@tp-gmm-suite.invalid">TP-GMM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tp_gmm_core</exec_depend>
  <!-- tp_gmm_runtime: the suite's one parameter idiom, run_node, the message layouts; nothing
       of tp_gmm_nodes, so that the stand-in for a foreign driver pulls in no suite node -->
  <exec_depend>tp_gmm_runtime</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- launch/wam_sim.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <!-- pybullet: from PyPI, pinned in requirements.txt; docker/Dockerfile builds it against the
       system numpy. Its rosdep key (pip, unpinned, isolated build) would lose numpy support. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
