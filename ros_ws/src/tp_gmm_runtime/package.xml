<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tp_gmm_runtime</name>
  <version>0.1.0</version>
  <description>What every node of the suite shares, the nodes and the simulated driver alike: parameter declarations (one per parameter, with --help and docs from it), run_node, the QoS profiles, the Fast DDS profile for services, the message layouts of docs/interfaces.md.</description>
  <maintainer email="maintainers@tp-gmm-suite.invalid">TP-GMM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- tp_gmm_core.frames: quaternions for the message layouts -->
  <exec_depend>tp_gmm_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
