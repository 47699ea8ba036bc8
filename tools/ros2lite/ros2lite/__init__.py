"""ros2lite: the `ros2` commands a pip-only ROS 2 Jazzy install lacks, in pure Python.

ros2cli, `launch` and rosbag2 are on no package registry, so a venv of `ros-jazzy-*` wheels has
no `ros2` command. ros2lite covers the verbs this project's users need, with the output of the
real tools where it covers them: `run`, `topic list|echo|hz|pub|info`, `node list|info`,
`param list|get|set`, `interface show|list` and `bag record|info|play` (rosbag2 bags with MCAP
storage). tools/ros2lite/README.md lists every option and every difference from ros2cli.

Hand-over rule: a real ros2cli always wins. `$VENV/bin/ros2` (written by tools/bootstrap.sh)
runs `python -m ros2lite`, and the first thing ros2lite does (`handover.real_ros2`) is look for
the real command: if another `ros2` executable is on PATH (say /opt/ros/jazzy/bin/ros2; ros2lite
launchers are recognized by their marker line and skipped), or the `ros2cli` Python package is
importable, it execs that with the same arguments and does nothing itself. Set
ROS2LITE_NO_HANDOVER=1 to use ros2lite even then.
"""

__version__ = "0.2.0"
