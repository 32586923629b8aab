<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypelocation="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_experiments</name>
  <version>0.1.0</version>
  <description>The paper's experiments, figures and reproduction report (no ROS: runs the in-process simulator).</description>
  <maintainer email="maintainers@uam-atm.dev">uam-atm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>uam_common</exec_depend>
  <exec_depend>uam_guidance</exec_depend>
  <exec_depend>uam_avoidance</exec_depend>
  <exec_depend>uam_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-markdown</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
