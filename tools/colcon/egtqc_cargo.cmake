# egtqc_cargo.cmake: how the ament_cmake packages of this repository (egtqc_node/,
# sim_bridge/, cli/ = package `egtqc`) build their binaries with cargo and install them where
# `ros2 run` and `ros2 launch` look: <prefix>/lib/<package>/<executable>.
#
# Why ament_cmake packages that drive cargo, and not colcon-ros-cargo + cargo-ament-build
# (read and tried: colcon-ros-cargo 0.2.0, colcon-cargo 0.2.0, cargo-ament-build 0.1.11):
#  - colcon-ros-cargo runs `cargo ament-build --install-base ... -- --manifest-path
#    <pkg>/Cargo.toml --target-dir <build-base>/<pkg>`: a target dir per package, so
#    egtqc_node, sim_bridge and the CLI would each compile the whole shared graph (egtqc_core,
#    rustdds, ros2-client, ...) again, and none of them would reuse the workspace's target/
#    after a `cargo build --release` (cargo refuses a second --target-dir in --cargo-args). It
#    also builds in the dev profile unless told otherwise.
#  - before each build it rewrites `.cargo/config.toml` in the folder colcon runs in (a
#    [patch.crates-io] table): run from the repository root that replaces the workspace's own
#    config (the xtask alias, target-cpu, MUJOCO_DYNAMIC_LINK_DIR).
#  - the ROS package must be named like the crate (egtqc_cli), extra files (launch files) come
#    from [package.metadata.ros] in Cargo.toml, and it needs cargo-ament-build on PATH.
#  - colcon-cargo (which it pulls in) identifies every Cargo.toml as a package: the workspace
#    root and all 15 crates, not only the three ROS packages.
# Here instead: ONE ordinary `cargo build` in the workspace root (so the workspace's
# .cargo/config.toml, Cargo.lock and target dir apply), shared by the three packages, and
# ordinary ament_cmake install rules; it works the same with a ROS 2 install from apt
# (`source /opt/ros/<distro>/setup.bash`) as with the pip wheels of tools/colcon/env.bash.
#
# The cargo command every package runs is the same, and builds the three ROS binaries together
# (`cargo build --release --locked -p egtqc_node -p sim_bridge -p egtqc_cli --bins`), so the
# features of shared dependencies are unified the same way for all three and match that
# command typed by hand: after it (or after `cargo xtask test`'s build) colcon's cargo steps
# compile nothing. The first package to run it builds all three binaries; the other two find
# them fresh (cargo's lock on the target dir serialises parallel colcon jobs).
#
# Cache variables (`colcon build --cmake-args -DNAME=VALUE`):
#   EGTQC_CARGO_PROFILE     cargo profile (default release; dev builds into target/debug)
#   EGTQC_CARGO_TARGET_DIR  cargo target dir; empty (default): whatever cargo uses for the
#                           workspace (CARGO_TARGET_DIR, build.target-dir, else <root>/target),
#                           asked from `cargo metadata` at build time
#   EGTQC_CARGO             the cargo executable (default: found on PATH or in ~/.cargo/bin)

include_guard(GLOBAL)

if(CMAKE_VERSION VERSION_LESS 3.19)
  message(FATAL_ERROR "egtqc: CMake 3.19 or newer is needed (string(JSON) in egtqc_cargo_build.cmake)")
endif()

get_filename_component(EGTQC_WORKSPACE_ROOT "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)
set(EGTQC_CARGO_BUILD_SCRIPT "${CMAKE_CURRENT_LIST_DIR}/egtqc_cargo_build.cmake")

set(EGTQC_CARGO_PROFILE "release" CACHE STRING
  "cargo profile of the ROS 2 binaries (release: what `cargo build --release` builds)")
set(EGTQC_CARGO_TARGET_DIR "" CACHE PATH
  "cargo target dir; empty: the workspace's own, from `cargo metadata` at build time")
find_program(EGTQC_CARGO cargo HINTS "$ENV{CARGO_HOME}/bin" "$ENV{HOME}/.cargo/bin")
if(NOT EGTQC_CARGO)
  message(FATAL_ERROR
    "egtqc: cargo not found on PATH nor in ~/.cargo/bin; install Rust (https://rustup.rs) "
    "or pass --cmake-args -DEGTQC_CARGO=/path/to/cargo")
endif()

# The workspace packages whose binaries the ROS packages install; built by one command.
set(EGTQC_CARGO_PACKAGES egtqc_node sim_bridge egtqc_cli)

# egtqc_cargo_install(BINS <bin>... [BIN_LINKS <bin>...])
#
# Builds the workspace's ROS binaries (see above) when the package is built, and installs each
# of BINS to lib/${PROJECT_NAME}/; each of BIN_LINKS also gets a symlink bin/<bin> ->
# ../lib/${PROJECT_NAME}/<bin>, which ament's PATH hook puts on PATH when the install is sourced.
function(egtqc_cargo_install)
  cmake_parse_arguments(ARG "" "" "BINS;BIN_LINKS" ${ARGN})
  if(NOT ARG_BINS)
    message(FATAL_ERROR "egtqc_cargo_install: no BINS given")
  endif()
  set(out_dir "${CMAKE_CURRENT_BINARY_DIR}/cargo")
  set(outputs "")
  foreach(bin IN LISTS ARG_BINS)
    list(APPEND outputs "${out_dir}/${bin}")
  endforeach()
  # Lists travel to the script with `,` between items (a `;` would split the command line).
  string(REPLACE ";" "," packages "${EGTQC_CARGO_PACKAGES}")
  string(REPLACE ";" "," bins "${ARG_BINS}")
  # Never created, so the command runs on every build and cargo decides what is stale.
  set(always "${out_dir}/.cargo-build-always-runs")
  set_property(SOURCE "${always}" PROPERTY SYMBOLIC TRUE)
  add_custom_command(
    OUTPUT ${outputs} "${always}"
    COMMAND "${CMAKE_COMMAND}"
      "-DCARGO=${EGTQC_CARGO}"
      "-DROOT=${EGTQC_WORKSPACE_ROOT}"
      "-DPROFILE=${EGTQC_CARGO_PROFILE}"
      "-DTARGET_DIR=${EGTQC_CARGO_TARGET_DIR}"
      "-DPACKAGES=${packages}"
      "-DBINS=${bins}"
      "-DOUT_DIR=${out_dir}"
      -P "${EGTQC_CARGO_BUILD_SCRIPT}"
    WORKING_DIRECTORY "${EGTQC_WORKSPACE_ROOT}"
    USES_TERMINAL
    VERBATIM
    COMMENT "cargo build --profile ${EGTQC_CARGO_PROFILE} (${EGTQC_CARGO_PACKAGES}) for ${PROJECT_NAME}")
  add_custom_target(${PROJECT_NAME}_cargo_build ALL DEPENDS ${outputs} "${always}")
  install(PROGRAMS ${outputs} DESTINATION "lib/${PROJECT_NAME}")
  foreach(bin IN LISTS ARG_BIN_LINKS)
    install(CODE "
      set(_dir \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/bin\")
      file(MAKE_DIRECTORY \"\${_dir}\")
      file(REMOVE \"\${_dir}/${bin}\")
      file(CREATE_LINK \"../lib/${PROJECT_NAME}/${bin}\" \"\${_dir}/${bin}\" SYMBOLIC)
      message(STATUS \"Installing: \${_dir}/${bin} -> ../lib/${PROJECT_NAME}/${bin}\")
    ")
  endforeach()
endfunction()
