"""The bridge's safety rules, without ROS: command checks, speed and acceleration limits, the
geofence. Each rule is a small function so that it can be tested on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SafetyLimits:
    max_speed_mps: float = 2.0  # the fastest the policies move in a 2 m arena (5 N, damping)
    max_accel_mps2: float = 10.0  # per-tick velocity change a 5 N command can cause, 2 m arena
    max_force: float = 10.0  # N in arena units: twice the largest action; above is a bug
    command_timeout_s: float = 0.5  # watchdog on the policy's commands
    pose_timeout_s: float = 0.5  # watchdog on the pose source
    geofence_inset_m: float = 0.05  # the fence is the arena shrunk by this

    def __post_init__(self) -> None:
        for name in (
            "max_speed_mps",
            "max_accel_mps2",
            "max_force",
            "command_timeout_s",
            "pose_timeout_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, not {value}")


def command_problem(fx: float, fy: float, max_force: float) -> str | None:
    """Why a force command must not be obeyed (NaN, infinite, out of range), or None."""
    if not (math.isfinite(fx) and math.isfinite(fy)):
        return f"non-finite force ({fx}, {fy})"
    if math.hypot(fx, fy) > max_force:
        return f"force ({fx:.3g}, {fy:.3g}) beyond the {max_force:g} N limit"
    return None


def limit_speed(vx: float, vy: float, max_speed: float) -> tuple[float, float]:
    speed = math.hypot(vx, vy)
    if speed <= max_speed:
        return vx, vy
    return vx / speed * max_speed, vy / speed * max_speed


def limit_accel(
    vx: float, vy: float, last_vx: float, last_vy: float, max_accel: float, dt: float
) -> tuple[float, float]:
    """The velocity closest to (vx, vy) reachable from the last one within max_accel * dt."""
    dx, dy = limit_speed(vx - last_vx, vy - last_vy, max_accel * dt)
    return last_vx + dx, last_vy + dy


def fence_velocity(
    x: float, y: float, vx: float, vy: float, fence: tuple[tuple[float, float], ...], dt: float
) -> tuple[float, float]:
    """Cut each velocity component that would carry the robot past the fence within dt.

    Inside, a robot may move up to the fence; on or beyond it, only back inwards or along it.
    """
    out = []
    for p, v, (low, high) in zip((x, y), (vx, vy), fence, strict=True):
        out.append(
            min(v, max(0.0, (high - p) / dt)) if v > 0 else max(v, min(0.0, (low - p) / dt))
        )
    return out[0], out[1]
