<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypelocation="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_avoidance</name>
  <version>0.1.0</version>
  <description>ORCA collision avoidance in 2D and 3D (van den Berg et al. 2011) with neighbour search, and the per-aircraft avoidance agents with their host node.</description>
  <maintainer email="maintainers@uam-atm.dev">uam-atm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>uam_interfaces</exec_depend>
  <exec_depend>uam_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
