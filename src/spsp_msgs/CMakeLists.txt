cmake_minimum_required(VERSION 3.20)
project(spsp_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RobotState.msg"
  "msg/RobotStateArray.msg"
  "msg/SemanticVector.msg"
  "msg/ForceCommand.msg"
  "msg/StaticEntity.msg"
  "msg/StaticEntities.msg"
  "msg/EpisodeStatus.msg"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
