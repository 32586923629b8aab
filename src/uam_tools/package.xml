<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypelocation="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_tools</name>
  <version>0.1.0</version>
  <description>The uam command line and what runs around the nodes: the launcher and process supervision, the rosbag2/MCAP recorder, replay, the Foxglove live view, run reports and the DDS smoke test.</description>
  <maintainer email="maintainers@uam-atm.dev">uam-atm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>uam_interfaces</exec_depend>
  <exec_depend>uam_common</exec_depend>
  <exec_depend>uam_sim</exec_depend>
  <exec_depend>uam_experiments</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-cryptography</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-foxglove-sdk</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags</test_depend>
  <test_depend>python3-websockets</test_depend>
  <exec_depend>python3-protobuf</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
