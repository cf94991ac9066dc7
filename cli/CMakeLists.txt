# The ROS 2 package `egtqc` (this folder's crate is egtqc_cli): installs the cargo-built
# `egtqc` to lib/egtqc/egtqc (`ros2 run egtqc egtqc`) with a bin/egtqc symlink (on PATH once
# the install is sourced), and the launch files of launch_configs/ to share/egtqc/launch/
# (`ros2 launch egtqc system.launch.yaml`, or `egtqc launch` on the installed file: both find
# the nodes at <prefix>/lib/<pkg>/<exec>). An ament_cmake package that drives cargo rather
# than a colcon-ros-cargo one, so it reuses the workspace's target dir; the reasons and the
# options are in tools/colcon/egtqc_cargo.cmake.
cmake_minimum_required(VERSION 3.19)
project(egtqc NONE)

find_package(ament_cmake REQUIRED)
include("${CMAKE_CURRENT_SOURCE_DIR}/../tools/colcon/egtqc_cargo.cmake")

egtqc_cargo_install(BINS egtqc BIN_LINKS egtqc)

file(GLOB EGTQC_LAUNCH_FILES CONFIGURE_DEPENDS
  "${EGTQC_WORKSPACE_ROOT}/launch_configs/*.launch.yaml")
install(FILES ${EGTQC_LAUNCH_FILES} DESTINATION "share/${PROJECT_NAME}/launch")

ament_package()
