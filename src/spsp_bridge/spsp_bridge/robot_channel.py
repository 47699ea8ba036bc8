"""One robot as the bridge sees it: poses in, force commands in, a safe velocity out. No ROS.

Each control tick (`control`) the latest force command is integrated by the double integrator
the policy was trained on (`spsp_sim.physics.next_velocity`: mass, damping, speed cap) into a
velocity in arena units, scaled to m/s, and passed through the safety rules: speed limit,
acceleration limit, geofence. The integrator starts from the velocity last sent, so that a
clipped command does not wind it up. A stale command or pose (the watchdog), the emergency stop
or a finished run gives zero velocity and resets the integrator.
"""

from __future__ import annotations

import math

import torch

from spsp_bridge.frames import ArenaFrame, world_to_body
from spsp_bridge.safety import (
    SafetyLimits,
    command_problem,
    fence_velocity,
    limit_accel,
    limit_speed,
)
from spsp_bridge.velocity_estimate import VelocityEstimator
from spsp_sim.physics import next_velocity

OK = "ok"
NO_POSE = "no pose"
NO_COMMAND = "no command"
ESTOP = "emergency stop"
NOT_STARTED = "waiting to start"
FINISHED = "run finished"
CAUGHT = "caught"


class RobotChannel:
    def __init__(
        self,
        robot_id: int,
        frame: ArenaFrame,
        limits: SafetyLimits,
        dt: float,
        max_speed_arena: float = math.inf,
        estimator: VelocityEstimator | None = None,
    ) -> None:
        self.robot_id, self.frame, self.limits, self.dt = robot_id, frame, limits, dt
        self.max_speed_arena = max_speed_arena
        self.fence = frame.fence(limits.geofence_inset_m)
        self.estimator = estimator or VelocityEstimator()
        self.pose: tuple[float, float, float] | None = None  # x_m, y_m, yaw
        self.pose_received = -math.inf
        self.force: tuple[float, float] = (0.0, 0.0)
        self.command_tick = -1
        self.command_received = -math.inf
        self.sent = (0.0, 0.0)  # world frame, m/s
        self.status = NO_POSE

    # --- inputs --------------------------------------------------------------------------
    def on_pose(self, now: float, stamp: float, x_m: float, y_m: float, yaw: float) -> str | None:
        """A measured pose (stamp: when it was measured); returns why it was refused."""
        if not all(map(math.isfinite, (x_m, y_m, yaw))):
            return f"non-finite pose ({x_m}, {y_m}, yaw {yaw})"
        problem = self.estimator.update(stamp, x_m, y_m)
        if problem is not None:
            return problem
        self.pose, self.pose_received = (x_m, y_m, yaw), now
        return None

    def on_command(self, now: float, tick: int, fx: float, fy: float) -> str | None:
        """A force command (arena frame, N); returns why it was refused, or None."""
        problem = command_problem(fx, fy, self.limits.max_force)
        if problem is not None:
            return problem
        if tick < self.command_tick:
            return f"tick {tick} older than tick {self.command_tick} already obeyed"
        self.force, self.command_tick, self.command_received = (fx, fy), tick, now
        return None

    def pose_fresh(self, now: float) -> bool:
        return self.pose is not None and now - self.pose_received <= self.limits.pose_timeout_s

    def arena_state(self, now: float) -> tuple[float, float, float, float] | None:
        """x, y, vx, vy in arena units, or None without a fresh pose."""
        if not self.pose_fresh(now):
            return None
        x, y = self.frame.to_arena(self.pose[0], self.pose[1])
        s = self.frame.scale
        return x, y, self.estimator.vx / s, self.estimator.vy / s

    # --- the control tick ----------------------------------------------------------------
    def control(
        self, now: float, hold: str | None = None, integrate: bool = True
    ) -> tuple[float, float]:
        """World-frame velocity (m/s) to send now; sets `status` to why it is zero, if it is.

        `hold` is a reason to send zero whatever the commands say (ESTOP, the run not started
        or finished). `integrate` False keeps the velocity last sent (the command it answers
        was integrated when it arrived, within this tick), through the watchdog and the
        geofence again."""
        if hold is not None:
            self.status = hold
        elif not self.pose_fresh(now):
            self.status = NO_POSE
        elif now - self.command_received > self.limits.command_timeout_s:
            self.status = NO_COMMAND
        else:
            self.status = OK
        if self.status != OK:
            self.sent = (0.0, 0.0)
            return self.sent
        if not integrate:
            self.sent = fence_velocity(self.pose[0], self.pose[1], *self.sent, self.fence, self.dt)
            return self.sent
        s = self.frame.scale
        vel = torch.tensor([self.sent[0] / s, self.sent[1] / s], dtype=torch.float64)
        force = torch.tensor(self.force, dtype=torch.float64)
        cap = torch.tensor(self.max_speed_arena, dtype=torch.float64)
        vx, vy = (next_velocity(vel, force, cap) * s).tolist()
        vx, vy = limit_speed(vx, vy, self.limits.max_speed_mps)
        vx, vy = limit_accel(vx, vy, *self.sent, self.limits.max_accel_mps2, self.dt)
        vx, vy = fence_velocity(self.pose[0], self.pose[1], vx, vy, self.fence, self.dt)
        self.sent = (vx, vy)
        return self.sent

    def twist(self, vx: float, vy: float, body_frame: bool) -> tuple[float, float]:
        """The linear velocity to put in cmd_vel: rotated into the body frame by the measured
        yaw (what holonomic drivers such as the RoboMaster's expect), or left in world frame."""
        if not body_frame or self.pose is None:
            return vx, vy
        return world_to_body(vx, vy, self.pose[2])
