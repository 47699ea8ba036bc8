"""Records every robot's force commands (tick, id, action) as JSON lines until SIGINT."""

from __future__ import annotations

import contextlib
import json
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from spin import spin

from spsp_msgs.msg import ForceCommand, RobotStateArray
from spsp_ros import topics


def main() -> None:
    robots = int(sys.argv[1])
    late = {int(a) for a in sys.argv[2:]}  # robots started later: "connected" waits not for them
    rclpy.init()
    node = rclpy.create_node("command_recorder")
    qos = QoSProfile(
        depth=50,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )

    def on_command(msg: ForceCommand) -> None:
        if msg.tick > 0:
            print(json.dumps({"tick": msg.tick, "id": msg.id, "action": msg.action}), flush=True)

    def on_states(msg: RobotStateArray) -> None:
        ids = [r.id for r in msg.states if r.role == 0]
        record = {"states": msg.tick, "ids": ids, "episode": msg.episode}
        if msg.terminal:
            record["terminal"] = True
        print(json.dumps(record), flush=True)

    subs = [
        node.create_subscription(
            ForceCommand, topics.robot_topic(i, topics.COMMAND), on_command, qos
        )
        for i in range(robots)
    ]
    node.create_subscription(RobotStateArray, topics.STATES, on_states, qos)
    print(json.dumps({"ready": True}), flush=True)
    connected = False

    def check_connected() -> None:  # every robot's command publisher matched: nothing is missed
        nonlocal connected
        expected = [sub for i, sub in enumerate(subs) if i not in late]
        if not connected and all(sub.get_publisher_count() > 0 for sub in expected):
            connected = True
            print(json.dumps({"connected": True}), flush=True)

    node.create_timer(0.05, check_connected)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        spin(node)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
