<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tp_gmm_examples</name>
  <version>0.1.0</version>
  <description>The applications of the TP-GMM suite, above the libraries they show: the dough demo (demo_pipeline), the worked example of a new task on the simulated WAM (example_place), the operator they share, the core library example.</description>
  <maintainer email="maintainers@tp-gmm-suite.invalid">TP-GMM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>tp_gmm_core</exec_depend>
  <exec_depend>tp_gmm_runtime</exec_depend>
  <exec_depend>tp_gmm_nodes</exec_depend>
  <!-- the demo and the worked example start the simulated WAM as a process -->
  <exec_depend>wam_sim_bridge</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
