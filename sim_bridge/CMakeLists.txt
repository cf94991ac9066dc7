# The ROS 2 package sim_bridge: installs the cargo-built `sim_bridge` to
# lib/sim_bridge/sim_bridge, where `ros2 run sim_bridge sim_bridge` and the launch files'
# `pkg: sim_bridge, exec: sim_bridge` find it. An ament_cmake package that drives cargo rather
# than a colcon-ros-cargo one, so it reuses the workspace's target dir; the reasons and the
# options are in tools/colcon/egtqc_cargo.cmake. The binary finds libmujoco through the rpath
# tasks/build.rs gives it (the provisioned .cache/mujoco of this checkout).
cmake_minimum_required(VERSION 3.19)
project(sim_bridge NONE)

find_package(ament_cmake REQUIRED)
include("${CMAKE_CURRENT_SOURCE_DIR}/../tools/colcon/egtqc_cargo.cmake")

egtqc_cargo_install(BINS sim_bridge)

ament_package()
