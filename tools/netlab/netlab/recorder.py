"""The base station's recorder: a JSON line per /swarm/states message and per command, with its
arrival time, until SIGINT. `netlab.runs.progress` reads it back.

    python tools/netlab/netlab/recorder.py PATH ROBOTS

Each topic has twin readers (`spsp_ros.qos.subscribe`), so an arrival is a sample's first copy.
It prints {"ready": true} once subscribed, and records {"matched": ...} once it has discovered
every robot's command publisher: over lossy links its discovery can lag seconds behind the
sim's (a lost discovery sample waits for the built-in writers' slower repair), and commands it
had not matched yet would read as a robot's silence (`netlab.runs.progress` counts from then).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path


def record(path: Path, robots: int) -> None:
    """Write a JSON line per /swarm/states message and per command, with its arrival time
    (CLOCK_MONOTONIC, and the wall clock of the nodes' log lines), until SIGINT: the swarm's
    progress as the base station saw it."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from spsp_msgs.msg import ForceCommand, RobotStateArray
    from spsp_ros import qos, topics

    rclpy.init()
    node = rclpy.create_node("link_recorder")
    with open(path, "w", buffering=1) as f:

        def write(record: dict) -> None:
            f.write(json.dumps({"t": time.monotonic(), "wall": time.time(), **record}) + "\n")

        def on_states(msg: RobotStateArray) -> None:
            write({"states": msg.tick, "episode": msg.episode})

        def on_command(msg: ForceCommand) -> None:
            write({"robot": msg.id, "tick": msg.tick})

        # twin readers, as the real-time nodes have: a sample's first copy to arrive counts,
        # not the reliable reader's, which a lost sample holds back until it is resent
        qos.subscribe(node, RobotStateArray, topics.STATES, on_states, qos.STATES, twin=True)
        commands = [topics.robot_topic(i, topics.COMMAND) for i in range(robots)]
        for topic in commands:
            qos.subscribe(node, ForceCommand, topic, on_command, qos.COMMAND, twin=True)
        print(json.dumps({"ready": True}), flush=True)
        matched = False
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            # rclpy.spin waits without a timeout and can lose a SIGINT that comes as its wait
            # begins (tests/ros/spin.py): short waits let the KeyboardInterrupt out
            while rclpy.ok(context=node.context):
                rclpy.spin_once(node, timeout_sec=0.1)
                if not matched and all(node.count_publishers(t) for t in commands):
                    matched = True
                    write({"matched": True})
    rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path)
    parser.add_argument("robots", type=int)
    args = parser.parse_args(argv)
    record(args.path, args.robots)


if __name__ == "__main__":
    main()
