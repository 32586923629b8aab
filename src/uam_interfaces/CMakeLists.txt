cmake_minimum_required(VERSION 3.8)
project(uam_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

# Python nodes (rclpy over rmw_fastrtps_cpp) need only the C, type-description, C type support
# and Python code. The C++ code (about 45 % of the build's CPU time) is for C++ users (rclcpp,
# ros2 bag, C++ bridges): generated when rclcpp is installed (a full ROS 2) or with
# -DUAM_INTERFACES_CPP=ON.
ament_index_has_resource(_uam_rclcpp_prefix packages rclcpp)
if(_uam_rclcpp_prefix)
  set(_uam_cpp_default ON)
else()
  set(_uam_cpp_default OFF)
endif()
option(UAM_INTERFACES_CPP "Also generate the C++ headers and type supports" ${_uam_cpp_default})
if(NOT UAM_INTERFACES_CPP)
  # The message dependencies' exported packages register the C++ generators too: drop them.
  list(FILTER AMENT_EXTENSIONS_rosidl_generate_idl_interfaces EXCLUDE REGEX "^rosidl_[a-z_]*_cpp:")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Airspace.msg"
  "msg/FlightPath.msg"
  "msg/FlightPaths.msg"
  "msg/FlightPlan.msg"
  "msg/FlightPlans.msg"
  "msg/GuidanceStatus.msg"
  "msg/Handover.msg"
  "msg/Layer.msg"
  "msg/Metrics.msg"
  "msg/Participant.msg"
  "msg/Region.msg"
  "msg/Traffic.msg"
  "msg/Tube.msg"
  "msg/VelocityCommands.msg"
  "srv/Replan.srv"
  "srv/SetRegionCapacity.srv"
  "srv/SetRegionClosed.srv"
  "srv/SubmitFlight.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
