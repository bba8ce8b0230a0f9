cmake_minimum_required(VERSION 3.8)
project(pam_pogo_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

# Listed, not globbed: a new interface changes this file, so CMake reconfigures (a glob is
# evaluated once, at the first configure, and a cached build would miss the new file).
set(_msgs
  msg/ControllerStatus.msg
  msg/AssistState.msg
  msg/CylinderStates.msg
  msg/EmgBlock.msg
  msg/Footswitches.msg
  msg/GaitPhase.msg
  msg/GroundTruth.msg
  msg/Heartbeat.msg
  msg/KinematicState.msg
  msg/MeanTrajectory.msg
  msg/ModeState.msg
  msg/ReferenceState.msg
  msg/SafetyStatus.msg
  msg/SessionEvent.msg
  msg/ValveCommands.msg
  msg/VentCommand.msg
)
set(_srvs
  srv/FilePath.srv
  srv/SetMode.srv
  srv/StartSession.srv
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msgs}
  ${_srvs}
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
