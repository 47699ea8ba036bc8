"""QoS of every swarm topic (the ROS layer): one place, shared by all nodes and tools.

See the table in docs/ros.md ("Topic graph") for why each topic has the profile it has.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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


def on_time(profile: QoSProfile) -> QoSProfile:
    """The best-effort twin of a per-tick topic's reliable `profile`, for a second reader in
    real time. Fast DDS hands a reliable reader's samples over in order, so one lost sample
    holds back every later one until the writer resends it (at its next heartbeat: 3 s by
    default), while the sim steps on and drops the silent robot; the twin hands over whatever
    arrives, at once. It cannot replace the reliable reader: a best-effort reader gets no
    latched history (tick 0's states, a ready report sent before it matched), nothing it
    loses is resent, and the writers stay reliable for recorders and `ros2 topic echo`."""
    return QoSProfile(
        depth=profile.depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def subscribe(
    node: Any,
    msg_type: Any,
    topic: str,
    callback: Callable[[Any], None],
    profile: QoSProfile,
    *,
    twin: bool,
    raw: bool = False,
) -> Any:
    """`node`'s reliable subscription to `topic`, and with `twin` its best-effort twin
    (`on_time`) calling the same `callback`, which then sees most samples twice and a held-back
    one after its successors: it keeps only what is newer than what it has. Returns the
    reliable subscription (the one whose matches the ready checks count)."""
    sub = node.create_subscription(msg_type, topic, callback, profile, raw=raw)
    if twin:
        node.create_subscription(msg_type, topic, callback, on_time(profile), raw=raw)
    return sub


class Newest:
    """What a callback fed by twin readers keeps: a sample whose key (a tick; the states'
    (tick, terminal)) is newer than every key taken so far; duplicates and held-back samples
    are dropped, quietly (they are expected)."""

    def __init__(self) -> None:
        self.last: Any = None

    def take(self, key: Any) -> bool:
        if self.last is not None and key <= self.last:
            return False
        self.last = key
        return True
