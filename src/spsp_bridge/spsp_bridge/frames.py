"""Arena units <-> metres, and world <-> body frame: the bridge's geometry, without ROS.

Policies act in the training arena, the square [-ARENA_HALF_SIDE, ARENA_HALF_SIDE]^2 (REP 103:
x east, y north). A real arena is any square of `side_m` metres centred on `origin` in the pose
source's frame (a motion-capture or odometry frame, axes aligned with the arena's). Scaling is
uniform, so forces, velocities and positions all scale by the same metres per arena unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from spsp_sim import constants as C


@dataclass(frozen=True)
class ArenaFrame:
    side_m: float = 2 * C.ARENA_HALF_SIDE  # the real arena's side, metres
    origin_x_m: float = 0.0  # the real arena's centre, in the pose frame
    origin_y_m: float = 0.0

    def __post_init__(self) -> None:
        values = (self.side_m, self.origin_x_m, self.origin_y_m)
        if not all(map(math.isfinite, values)) or self.side_m <= 0:
            raise ValueError(f"arena side must be a positive length, origin finite: {values}")

    @property
    def scale(self) -> float:
        """Metres per arena unit."""
        return self.side_m / (2 * C.ARENA_HALF_SIDE)

    def to_arena(self, x_m: float, y_m: float) -> tuple[float, float]:
        return (x_m - self.origin_x_m) / self.scale, (y_m - self.origin_y_m) / self.scale

    def to_metres(self, x: float, y: float) -> tuple[float, float]:
        return x * self.scale + self.origin_x_m, y * self.scale + self.origin_y_m

    def fence(self, inset_m: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x_min, x_max), (y_min, y_max) in metres: the arena shrunk by `inset_m`."""
        half = self.side_m / 2 - inset_m
        if half <= 0:
            raise ValueError(
                f"geofence inset {inset_m} m leaves no room in a {self.side_m} m arena"
            )
        ox, oy = self.origin_x_m, self.origin_y_m
        return (ox - half, ox + half), (oy - half, oy + half)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Rotation about z (rad) of a unit quaternion; REP 103, counter-clockwise positive."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def world_to_body(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """A world-frame vector in the frame of a robot heading `yaw` (x forward, y left)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy


def body_to_world(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx - s * vy, s * vx + c * vy
