"""QoS of every swarm topic (the ROS layer): one place, shared by all nodes and tools.

See the table in docs/ros.md ("Topic graph") for why each topic has the profile it has.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _reliable(depth: int, latched: bool) -> QoSProfile:
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


STATES = _reliable(1, latched=True)  # one snapshot per tick; a late node gets the current one
ENTITIES = _reliable(1, latched=True)  # changes once per episode
EPISODE = _reliable(60, latched=True)  # results must not be lost; late tools see recent steps
MARKERS = _reliable(10, latched=False)
CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # only the newest matters
SEMANTIC = _reliable(8, latched=True)  # every round's vector; a late-matched neighbour gets it
COMMAND = _reliable(4, latched=True)  # a command must arrive, or the sim times it out
ESTOP = _reliable(10, latched=False)  # volatile: `ros2 topic pub`'s default matches; the
# bridge itself latches the stop until a clear arrives
CMD_VEL = _reliable(1, latched=False)  # drivers subscribe with the default (reliable) profile
# poses: best effort matches both best-effort (sensor data) and reliable mocap publishers
POSE = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
