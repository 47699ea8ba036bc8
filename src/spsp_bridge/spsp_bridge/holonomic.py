"""A holonomic robot's motion, without ROS: what the fake robot driver simulates.

It tracks the commanded velocity (body or world frame) under an acceleration limit and a speed
limit, as a real omnidirectional base does, and stops on its own when commands stop coming (a
driver-side watchdog, as most drivers have).
"""

from __future__ import annotations

import math

from spsp_bridge.frames import body_to_world
from spsp_bridge.safety import limit_accel, limit_speed


class HolonomicBody:
    def __init__(
        self,
        x: float,
        y: float,
        yaw: float,
        max_accel: float = 20.0,
        max_speed: float = 3.0,
        command_timeout_s: float = 0.5,
    ) -> None:
        self.x, self.y, self.yaw = x, y, yaw
        self.vx = self.vy = self.wz = 0.0  # world frame
        self.max_accel, self.max_speed = max_accel, max_speed
        self.command_timeout_s = command_timeout_s
        self.target = (0.0, 0.0)  # world frame, m/s
        self.target_wz = 0.0
        self.command_at = -math.inf

    def command(self, now: float, vx: float, vy: float, wz: float, body_frame: bool) -> None:
        if not all(map(math.isfinite, (vx, vy, wz))):
            return  # a driver ignores garbage
        self.target = body_to_world(vx, vy, self.yaw) if body_frame else (vx, vy)
        self.target_wz, self.command_at = wz, now

    def step(self, now: float, dt: float) -> None:
        target, wz = self.target, self.target_wz
        if now - self.command_at > self.command_timeout_s:
            target, wz = (0.0, 0.0), 0.0
        target = limit_speed(*target, self.max_speed)
        self.vx, self.vy = limit_accel(*target, self.vx, self.vy, self.max_accel, dt)
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.yaw = math.remainder(self.yaw + wz * dt, math.tau)
