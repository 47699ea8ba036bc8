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


def robot_namespace(robot_id: int) -> str:
    return f"/robot_{robot_id}"


def robot_topic(robot_id: int, name: str) -> str:
    """The absolute name of a per-robot topic, as another node subscribes to it."""
    return f"{robot_namespace(robot_id)}/{name}"
