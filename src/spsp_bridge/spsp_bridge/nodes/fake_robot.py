"""A fake holonomic robot driver, for tests and dry runs of the bridge without hardware.

    ros2 run spsp_bridge fake_robot --ros-args -p robot_id:=0 -p x_m:=0.3 -p y_m:=-0.2 \\
        -p latency_s:=0.05 -p position_noise_m:=0.005

It subscribes to geometry_msgs/Twist on its cmd_vel (body frame by default, as a RoboMaster's
driver takes it), moves a `HolonomicBody` under acceleration and speed limits, and publishes
geometry_msgs/PoseStamped as a motion-capture system would: at `rate_hz`, `latency_s` late,
with Gaussian position and yaw noise, and losing each message with `drop_probability`. Stamps
are the time of the measurement, not of the delivery, as mocap drivers stamp them.
"""

from __future__ import annotations

import math
import random
import time
from collections import deque

from geometry_msgs.msg import PoseStamped, Twist
from rclpy.node import Node

from spsp_bridge.holonomic import HolonomicBody
from spsp_ros import qos, topics
from spsp_ros.lifecycle import ros_node, spin_until


class FakeRobot(Node):
    def __init__(self) -> None:
        super().__init__("fake_robot")
        declare = self.declare_parameter
        declare("robot_id", 0)
        declare("name", "")
        declare("pose_pattern", topics.POSE_PATTERN)
        declare("cmd_vel_pattern", topics.CMD_VEL_PATTERN)
        declare("twist_frame", "body")
        declare("frame_id", "world")
        declare("x_m", 0.0)
        declare("y_m", 0.0)
        declare("yaw_rad", 0.0)
        declare("rate_hz", 50.0)
        declare("latency_s", 0.0)
        declare("position_noise_m", 0.0)
        declare("yaw_noise_rad", 0.0)
        declare("drop_probability", 0.0)
        declare("max_accel_mps2", 20.0)
        declare("max_speed_mps", 3.0)
        declare("command_timeout_s", 0.5)
        declare("seed", 0)
        p = lambda name: self.get_parameter(name).value  # noqa: E731
        robot_id, name = int(p("robot_id")), str(p("name")) or None
        if p("twist_frame") not in ("body", "world"):
            raise ValueError(f"twist_frame must be body or world, not {p('twist_frame')!r}")
        self.body_frame = p("twist_frame") == "body"
        self.frame_id = str(p("frame_id"))
        self.body = HolonomicBody(
            float(p("x_m")),
            float(p("y_m")),
            float(p("yaw_rad")),
            float(p("max_accel_mps2")),
            float(p("max_speed_mps")),
            float(p("command_timeout_s")),
        )
        self.latency = float(p("latency_s"))
        self.noise, self.yaw_noise = float(p("position_noise_m")), float(p("yaw_noise_rad"))
        self.drop = float(p("drop_probability"))
        self.random = random.Random(int(p("seed")) * 1000 + robot_id)
        self.outbox: deque[tuple[float, PoseStamped]] = deque()
        self.pose_pub = self.create_publisher(
            PoseStamped, topics.robot_pattern(str(p("pose_pattern")), robot_id, name), qos.POSE
        )
        self.create_subscription(
            Twist,
            topics.robot_pattern(str(p("cmd_vel_pattern")), robot_id, name),
            self.on_cmd_vel,
            qos.CMD_VEL,
        )
        self.dt = 1.0 / float(p("rate_hz"))
        self.last = time.monotonic()
        self.create_timer(self.dt, self.on_timer)
        self.create_timer(0.002, self.flush)  # deliveries at their due time, not the step's

    def on_cmd_vel(self, msg: Twist) -> None:
        self.body.command(
            time.monotonic(), msg.linear.x, msg.linear.y, msg.angular.z, self.body_frame
        )

    def on_timer(self) -> None:
        now = time.monotonic()
        self.body.step(now, now - self.last)
        self.last = now
        if self.random.random() < self.drop:
            return
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), self.frame_id
        msg.pose.position.x = self.body.x + self.random.gauss(0.0, self.noise)
        msg.pose.position.y = self.body.y + self.random.gauss(0.0, self.noise)
        yaw = self.body.yaw + self.random.gauss(0.0, self.yaw_noise)
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.outbox.append((now + self.latency, msg))
        self.flush()

    def flush(self) -> None:
        now = time.monotonic()
        while self.outbox and self.outbox[0][0] <= now:
            self.pose_pub.publish(self.outbox.popleft()[1])


def main(args: list[str] | None = None) -> None:
    with ros_node("fake_robot", FakeRobot, (ValueError,), args) as (_, executor):
        spin_until(executor)


if __name__ == "__main__":
    main()
