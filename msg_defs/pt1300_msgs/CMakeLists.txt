cmake_minimum_required(VERSION 3.16)
project(pt1300_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/EffortComponents.msg"
  "srv/ComputeFK.srv"
  "srv/ComputeIK.srv"
  "srv/InverseDynamics.srv"
  "srv/PlanMove.srv"
  "srv/MaxPayload.srv"
  "srv/FastestMove.srv"
  DEPENDENCIES std_msgs geometry_msgs sensor_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
