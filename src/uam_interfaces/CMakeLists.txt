cmake_minimum_required(VERSION 3.8)
project(uam_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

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
