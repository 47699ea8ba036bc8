"""Robots that answer each tick's states after a fixed time of their own, as a slow link or a
slow computer would: `late_robots.py MS0 MS1 ...` (robot i waits MSi ms). Each answers tick 0
at once (the ready report), then every non-terminal tick with action 0. With `--resend` each
command k is followed by command k - 1 again, as a reliable reader hands over a sample held
back behind a lost one after its twin best-effort reader had its successor. With
`--best-effort` the commands go out best effort, which only a twin reader matches (a reliable
reader does not); the ready report is then repeated until tick 1 comes. Runs until SIGINT."""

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
    flags = {"--resend", "--best-effort"}
    resend, best_effort = "--resend" in sys.argv, "--best-effort" in sys.argv
    waits = [float(ms) / 1000.0 for ms in sys.argv[1:] if ms not in flags]
    rclpy.init()
    node = rclpy.create_node("late_robots")
    profile = qos.on_time(qos.COMMAND) if best_effort else qos.COMMAND
    pubs = [
        node.create_publisher(ForceCommand, topics.robot_topic(i, topics.COMMAND), profile)
        for i in range(len(waits))
    ]
    due: list[tuple[float, int, int]] = []  # (when, robot, tick)
    started = [False]  # tick 1 seen
    next_ready = [0.0]

    def send(robot: int, tick: int) -> None:
        msg = ForceCommand()
        msg.id, msg.tick, msg.action = robot, tick, 0
        msg.header.frame_id = topics.ARENA_FRAME
        pubs[robot].publish(msg)

    def on_states(msg: RobotStateArray) -> None:
        if msg.terminal:
            return
        started[0] = started[0] or msg.tick > 0
        now = time.monotonic()
        for robot, wait in enumerate(waits):
            if msg.tick == 0:
                send(robot, 0)
            else:
                due.append((now + wait, robot, msg.tick))

    def on_timer() -> None:
        now = time.monotonic()
        if best_effort and not started[0] and now >= next_ready[0]:
            next_ready[0] = now + 0.1  # a best-effort ready report may be lost: say it again
            for robot in range(len(waits)):
                send(robot, 0)
        for item in [d for d in due if d[0] <= now]:
            due.remove(item)
            send(item[1], item[2])
            if resend and item[2] > 1:
                send(item[1], item[2] - 1)

    node.create_subscription(RobotStateArray, topics.STATES, on_states, qos.STATES)
    node.create_timer(0.002, on_timer)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        spin(node)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
