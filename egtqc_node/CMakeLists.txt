# The ROS 2 package egtqc_node: installs the cargo-built `egtqc_node` (and the fleet learner
# `egtqc_learner`) to lib/egtqc_node/, where `ros2 run egtqc_node egtqc_node` and the launch
# files' `pkg: egtqc_node, exec: egtqc_node` find them. An ament_cmake package that drives cargo rather
# than a colcon-ros-cargo one, so it reuses the workspace's target dir; the reasons and the
# options are in tools/colcon/egtqc_cargo.cmake.
cmake_minimum_required(VERSION 3.19)
project(egtqc_node NONE)

find_package(ament_cmake REQUIRED)
include("${CMAKE_CURRENT_SOURCE_DIR}/../tools/colcon/egtqc_cargo.cmake")

egtqc_cargo_install(BINS egtqc_node egtqc_learner)

ament_package()
