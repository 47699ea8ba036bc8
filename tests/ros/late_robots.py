"""Robots that answer each tick's states after a fixed time of their own, as a slow link or a
slow computer would: `late_robots.py MS0 MS1 ...` (robot i waits MSi ms). Each answers tick 0
at once (the ready report), then every non-terminal tick with action 0. Runs until SIGINT."""

from __future__ import annotations

import contextlib
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from spin import spin

from spsp_msgs.msg import ForceCommand, RobotStateArray
from spsp_ros import qos, topics


def main() -> None:
    waits = [float(ms) / 1000.0 for ms in sys.argv[1:]]
    rclpy.init()
    node = rclpy.create_node("late_robots")
    pubs = [
        node.create_publisher(ForceCommand, topics.robot_topic(i, topics.COMMAND), qos.COMMAND)
        for i in range(len(waits))
    ]
    due: list[tuple[float, int, int]] = []  # (when, robot, tick)

    def send(robot: int, tick: int) -> None:
        msg = ForceCommand()
        msg.id, msg.tick, msg.action = robot, tick, 0
        msg.header.frame_id = topics.ARENA_FRAME
        pubs[robot].publish(msg)

    def on_states(msg: RobotStateArray) -> None:
        if msg.terminal:
            return
        now = time.monotonic()
        for robot, wait in enumerate(waits):
            if msg.tick == 0:
                send(robot, 0)
            else:
                due.append((now + wait, robot, msg.tick))

    def on_timer() -> None:
        now = time.monotonic()
        for item in [d for d in due if d[0] <= now]:
            due.remove(item)
            send(item[1], item[2])

    node.create_subscription(RobotStateArray, topics.STATES, on_states, qos.STATES)
    node.create_timer(0.002, on_timer)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        spin(node)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
