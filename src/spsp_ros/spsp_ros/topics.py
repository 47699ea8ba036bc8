"""Topic names of the swarm stack: the one place they are defined.

Swarm-wide topics are absolute. Per-robot topics are relative names, resolved in each robot's
namespace (`/robot_<id>`, see `robot_namespace`), so that `-r __ns:=/robot_3` is all a policy
node needs to find its own topics.

| topic                   | type                            | from -> to                     |
|-------------------------|---------------------------------|--------------------------------|
| /swarm/states           | spsp_msgs/RobotStateArray       | sim or bridge -> policy nodes  |
| /swarm/entities         | spsp_msgs/StaticEntities        | sim or bridge -> policy nodes  |
| /swarm/episode          | spsp_msgs/EpisodeStatus         | sim -> launcher, tools         |
| /swarm/markers          | visualization_msgs/MarkerArray  | sim -> RViz, Foxglove          |
| /clock                  | rosgraph_msgs/Clock             | sim -> everyone (use_sim_time) |
| /robot_<id>/semantic    | spsp_msgs/SemanticVector        | policy node -> its neighbours  |
| /robot_<id>/cmd_force   | spsp_msgs/ForceCommand          | policy node -> sim or bridge   |
| /swarm/estop            | std_msgs/Bool                   | operator -> bridge (latched)   |
| /robot_<id>/cmd_vel     | geometry_msgs/Twist             | bridge -> robot driver         |
| /robot_<id>/pose        | geometry_msgs/PoseStamped       | mocap or driver -> bridge      |

The last two are the bridge's defaults; `cmd_vel_pattern` and `pose_pattern` rename them to
match a fleet's drivers and motion capture.
"""

from __future__ import annotations

STATES = "/swarm/states"
ENTITIES = "/swarm/entities"
EPISODE = "/swarm/episode"
MARKERS = "/swarm/markers"
CLOCK = "/clock"
SEMANTIC = "semantic"  # relative, in the robot's namespace
COMMAND = "cmd_force"  # relative, in the robot's namespace
ARENA_FRAME = "arena"
ESTOP = "/swarm/estop"
CMD_VEL_PATTERN = "/robot_{id}/cmd_vel"  # {id}: robot index; {name}: its configured name
POSE_PATTERN = "/robot_{id}/pose"


def robot_namespace(robot_id: int) -> str:
    return f"/robot_{robot_id}"


def robot_topic(robot_id: int, name: str) -> str:
    """The absolute name of a per-robot topic, as another node subscribes to it."""
    return f"{robot_namespace(robot_id)}/{name}"


def robot_pattern(pattern: str, robot_id: int, name: str | None = None) -> str:
    """Fill a per-robot topic pattern such as "/vrpn_mocap/{name}/pose"."""
    try:
        return pattern.format(id=robot_id, name=name if name is not None else f"robot_{robot_id}")
    except (KeyError, IndexError, ValueError) as err:
        raise ValueError(f"bad topic pattern {pattern!r}: use {{id}} and {{name}} only") from err
