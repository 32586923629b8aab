<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypelocation="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_sim</name>
  <version>0.1.0</version>
  <description>UAM traffic simulator core (flight life cycle, exact kinematics, demand, scenario schema, metrics, energy, MFD, in-process batch runner) and the ROS 2 simulator node.</description>
  <maintainer email="maintainers@uam-atm.dev">uam-atm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>uam_interfaces</exec_depend>
  <exec_depend>uam_common</exec_depend>
  <exec_depend>uam_guidance</exec_depend>
  <exec_depend>uam_avoidance</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
