# Source this file to use the workspace: `source env.sh` (bash or zsh).
#
# Pip-only setup: activates the project venv (the ros-jazzy-* wheels), points AMENT_PREFIX_PATH at
# it and sources the colcon install. DDS discovery stays on this machine and logs stay in the
# workspace unless you already set ROS_AUTOMATIC_DISCOVERY_RANGE / ROS_LOG_DIR (for example
# SUBNET for a real multi-machine fleet).
if [ -n "${BASH_SOURCE[0]:-}" ]; then
  SPSP_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
else
  SPSP_ROOT="$(cd "$(dirname "${(%):-%N}")" && pwd)"
fi
export SPSP_ROOT
export VIRTUAL_ENV="${SPSP_VENV:-$SPSP_ROOT/.venv}"
case ":$PATH:" in
  *":$VIRTUAL_ENV/bin:"*) ;;
  *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;;
esac
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
if [ -f "$SPSP_ROOT/install/setup.sh" ]; then
  # colcon's setup script reads unset variables; tolerate `set -u` in the caller.
  case $- in *u*) set +u; . "$SPSP_ROOT/install/setup.sh"; set -u ;;
             *) . "$SPSP_ROOT/install/setup.sh" ;; esac
fi
# tools/netlab (the network namespaces and link switch of the swarm tests and benchmarks), for
# bench/ and for the programs the tests start inside the namespaces
case ":${PYTHONPATH:-}:" in
  *":$SPSP_ROOT/tools/netlab:"*) ;;
  *) export PYTHONPATH="$SPSP_ROOT/tools/netlab${PYTHONPATH:+:$PYTHONPATH}" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$SPSP_ROOT/log/ros}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# what sourcing /opt/ros/jazzy/setup.bash sets: tools read it (rosbag2 writes it into bags)
export ROS_DISTRO="${ROS_DISTRO:-jazzy}"
