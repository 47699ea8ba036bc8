"""Engage or clear the bridge's emergency stop from a shell, with no ros2cli needed.

    ros2 run spsp_bridge estop engage     # every robot to zero velocity, latched
    ros2 run spsp_bridge estop clear

It publishes std_msgs/Bool on /swarm/estop and waits until every bridge listening has
acknowledged it; it exits 1 when no bridge is listening within --wait seconds. With a full ROS 2
install, `ros2 topic pub --once /swarm/estop std_msgs/msg/Bool "{data: true}"` does the same.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.duration import Duration
from std_msgs.msg import Bool

from spsp_ros import qos, topics


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["engage", "clear"])
    parser.add_argument("--wait", type=float, default=10.0, help="seconds to find a bridge")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv or sys.argv)[1:])
    rclpy.init()
    node = rclpy.create_node("estop")
    try:
        pub = node.create_publisher(Bool, topics.ESTOP, qos.ESTOP)
        deadline = time.monotonic() + args.wait
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if pub.get_subscription_count() == 0:
            print(f"estop: no bridge is listening on {topics.ESTOP}", file=sys.stderr)
            sys.exit(1)
        pub.publish(Bool(data=args.action == "engage"))
        if not pub.wait_for_all_acked(Duration(seconds=args.wait)):
            print("estop: not every bridge acknowledged the message", file=sys.stderr)
            sys.exit(1)
        print(f"estop: {args.action}d ({pub.get_subscription_count()} listening)")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
