cmake_minimum_required(VERSION 3.21)
project(rbt_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SpeedSamples.msg"
  "msg/ForceSamples.msg"
  "msg/PresenceSwitch.msg"
  "msg/PlantTruth.msg"
  "msg/BrakeEstimate.msg"
  "msg/InertiaCalibration.msg"
  "msg/CellState.msg"
  "msg/MotorCommand.msg"
  "msg/MotorStatus.msg"
  "msg/TestResult.msg"
  "msg/SpeedSample.msg"
  "msg/ForceSample.msg"
  "msg/EstimateSample.msg"
  "msg/TestPoints.msg"
  "srv/Calibrate.srv"
  "srv/StartTest.srv"
  "srv/InjectFault.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
