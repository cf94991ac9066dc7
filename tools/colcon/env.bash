# Source this (bash or zsh) before `colcon build` in this repository when no ROS 2 install is
# sourced: it is the underlay that `source /opt/ros/<distro>/setup.bash` would be, made of the
# pip wheels `cargo xtask provision` installed:
#   .cache/venvs/ros     ament_cmake, the rosidl generators, cmake, ninja, rclpy (Kilted)
#   .cache/venvs/colcon  colcon (tools/colcon/requirements.txt)
# It puts both venvs' bin/ on PATH (the ROS one first, so cmake's FindPython3 and `python3`
# are the interpreter that has ament_package, the generators and rclpy) and the ROS venv on
# AMENT_PREFIX_PATH (colcon-ros adds it to CMAKE_PREFIX_PATH for ament_cmake packages).
# Sourcing it twice adds nothing twice. See tools/colcon/README.md for the commands.

if [ -n "${BASH_VERSION:-}" ]; then
  _egtqc_colcon_here="${BASH_SOURCE[0]}"
elif [ -n "${ZSH_VERSION:-}" ]; then
  _egtqc_colcon_here="${(%):-%x}"
else
  _egtqc_colcon_here="$0"
fi
EGTQC_ROOT="$(cd "$(dirname "$_egtqc_colcon_here")/../.." && pwd)"
unset _egtqc_colcon_here

_egtqc_ros_venv="$EGTQC_ROOT/.cache/venvs/ros"
_egtqc_colcon_venv="$EGTQC_ROOT/.cache/venvs/colcon"

if [ ! -x "$_egtqc_ros_venv/bin/python" ] || [ ! -x "$_egtqc_colcon_venv/bin/colcon" ]; then
  echo "tools/colcon/env.bash: $_egtqc_ros_venv or $_egtqc_colcon_venv is missing;" \
    "run \`cargo xtask provision\` in $EGTQC_ROOT first" >&2
  unset _egtqc_ros_venv _egtqc_colcon_venv
  return 1 2>/dev/null || exit 1
fi

# _egtqc_prepend NAME DIR: DIR in front of the `:`-list in $NAME, unless it is in it already.
_egtqc_prepend() {
  eval "_egtqc_value=\"\${$1:-}\""
  case ":$_egtqc_value:" in
    *":$2:"*) ;;
    *) eval "export $1=\"$2${_egtqc_value:+:$_egtqc_value}\"" ;;
  esac
  unset _egtqc_value
}

_egtqc_prepend PATH "$_egtqc_colcon_venv/bin"
_egtqc_prepend PATH "$_egtqc_ros_venv/bin"
_egtqc_prepend AMENT_PREFIX_PATH "$_egtqc_ros_venv"
export EGTQC_ROOT

unset -f _egtqc_prepend
unset _egtqc_ros_venv _egtqc_colcon_venv
