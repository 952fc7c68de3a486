<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tp_gmm_core</name>
  <version>0.1.0</version>
  <description>Task-parameterized Gaussian mixture models (Calinon et al., IROS 2013): EM, Eq. 5 products, GMR, baselines, metrics and benchmarks. Pure numpy, no ROS import.</description>
  <maintainer email="maintainers@tp-gmm-suite.invalid">TP-GMM suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-joblib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
