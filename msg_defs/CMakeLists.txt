cmake_minimum_required(VERSION 3.8)
project(boiler_ctrl_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PlantFrame.msg"
  "msg/Prediction.msg"
  "msg/Solution.msg"
  "msg/SetpointCommand.msg"
  "msg/RunInfo.msg"
  "msg/ModeState.msg"
  "msg/RecorderState.msg"
  "msg/CommandPath.msg"
  "srv/SetMode.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
