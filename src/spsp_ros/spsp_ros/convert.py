"""Conversions between robot reports and spsp_msgs messages.

The one place the swarm's state messages are built and read: the sim node publishes its world
through it, the bridge its measured robots, and the policy nodes read both back into reports.
Robot ids are agent slots of the simulated world: learners first, then the scripted sheep.
`RobotReport` and `Landmark` are plain records; the learning core turns them into its
`SwarmState` (`spsp_sim.reports.assemble_state`). A simulated world's state is read here by its
tensor fields (`WorldState`), so this layer imports nothing of the learning core.

The policy nodes' per-tick traffic goes through the CDR codec (`spsp_ros.cdr`), bytes in and
out, never rclpy message objects: `read_states` and `read_vector` read what a `raw=True`
subscription hands over, `vector_bytes` and `command_bytes` what `Publisher.publish` sends as
it is. At 24 robots a process reads 23 vectors and one 24-robot states message per tick, which
rclpy turned into some 200 Python objects.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
from builtin_interfaces.msg import Time

from spsp_msgs.msg import (
    ForceCommand,
    RobotState,
    RobotStateArray,
    SemanticVector,
    StaticEntities,
    StaticEntity,
)
from spsp_ros.cdr import Codec
from spsp_ros.topics import ARENA_FRAME


class WorldState(Protocol):
    """The fields of `spsp_sim.state.SwarmState` read here ([B, ...] tensors; B = 1 used)."""

    pos: Any
    vel: Any
    radius: Any
    role: Any
    exists: Any
    alive: Any
    landmark_pos: Any
    landmark_radius: Any
    landmark_kind: Any
    landmark_exists: Any


@dataclass(frozen=True)
class RobotReport:
    """A robot's state as the swarm reports it (RobotState without the ROS types)."""

    robot_id: int
    role: int
    alive: bool
    x: float
    y: float
    vx: float
    vy: float
    radius: float

    @property
    def finite(self) -> bool:
        return all(map(math.isfinite, (self.x, self.y, self.vx, self.vy, self.radius)))


@dataclass(frozen=True)
class Landmark:
    """A food location or obstacle (arena units)."""

    kind: int
    x: float
    y: float
    radius: float


def robot_states_message(
    reports: Iterable[RobotReport],
    tick: int,
    stamp: Time,
    episode: int = 1,
    terminal: bool = False,
) -> RobotStateArray:
    """One states message: every reported robot, dead ones with alive = False."""
    msg = RobotStateArray()
    msg.header.stamp, msg.header.frame_id, msg.tick = stamp, ARENA_FRAME, tick
    msg.episode, msg.terminal = episode, terminal
    for r in reports:
        robot = RobotState(id=r.robot_id, role=r.role, alive=r.alive, tick=tick)
        robot.header = msg.header
        robot.position.x, robot.position.y = r.x, r.y
        robot.velocity.x, robot.velocity.y = r.vx, r.vy
        robot.radius = r.radius
        msg.states.append(robot)
    return msg


def reports_from_message(msg: RobotStateArray) -> list[RobotReport]:
    """The robots of a states message, as the ROS-free deployment code takes them."""
    return [
        RobotReport(r.id, r.role, r.alive, *_xy(r.position), *_xy(r.velocity), r.radius)
        for r in msg.states
    ]


@dataclass(frozen=True)
class States:
    """A states message as the policy nodes read it (`read_states`)."""

    tick: int
    episode: int
    terminal: bool
    reports: list[RobotReport]


class VectorIn(NamedTuple):
    """A neighbour's semantic vector as the policy nodes read it (`read_vector`; a tuple: 23
    a tick to make, where a frozen dataclass's constructor costs 5 us)."""

    sender_id: int
    tick: int
    round: int
    h_o: np.ndarray  # float32


_STATES = Codec(RobotStateArray)
_VECTOR = Codec(SemanticVector)
_COMMAND = Codec(ForceCommand)


def read_states(data: bytes) -> States:
    """A serialized states message (`raw=True`); `cdr.CdrError` if it is not one."""
    msg = _STATES.decode(data)
    reports = [
        RobotReport(
            r["id"],
            r["role"],
            r["alive"],
            r["position"]["x"],
            r["position"]["y"],
            r["velocity"]["x"],
            r["velocity"]["y"],
            r["radius"],
        )
        for r in msg["states"]
    ]
    return States(msg["tick"], msg["episode"], msg["terminal"], reports)


def read_vector(data: bytes) -> VectorIn:
    """A serialized SemanticVector (`raw=True`); `cdr.CdrError` if it is not one."""
    msg = _VECTOR.decode(data)
    return VectorIn(msg["sender_id"], msg["tick"], msg["round"], msg["h_o"])


def _header(stamp: tuple[int, int]) -> dict:
    return {"stamp": {"sec": stamp[0], "nanosec": stamp[1]}, "frame_id": ARENA_FRAME}


def vector_bytes(
    stamp: tuple[int, int],
    sender_id: int,
    role: int,
    tick: int,
    round_: int,
    position: tuple[float, float],
    h_o: np.ndarray,
    factors: dict[str, np.ndarray],
) -> bytes:
    """A SemanticVector, serialized; `stamp` (sec, nanosec), `factors` by field name."""
    return _VECTOR.encode(
        {
            "header": _header(stamp),
            "sender_id": sender_id,
            "role": role,
            "tick": tick,
            "round": round_,
            "sender_position": {"x": position[0], "y": position[1]},
            "h_o": h_o,
            **factors,
        }
    )


def command_bytes(
    stamp: tuple[int, int], robot_id: int, tick: int, action: int, force: tuple[float, float]
) -> bytes:
    """A ForceCommand, serialized (`action` ForceCommand.ACTION_NONE: a ready report)."""
    return _COMMAND.encode(
        {
            "header": _header(stamp),
            "id": robot_id,
            "tick": tick,
            "action": action,
            "force": {"x": force[0], "y": force[1]},
        }
    )


def landmarks_from_message(msg: StaticEntities) -> list[Landmark]:
    """The entities of an entities message, as the ROS-free deployment code takes them."""
    return [Landmark(e.kind, e.position.x, e.position.y, e.radius) for e in msg.entities]


def _xy(vector) -> tuple[float, float]:
    return vector.x, vector.y


def state_reports(state: WorldState) -> list[RobotReport]:
    """Every slot of environment 0 that holds a robot (exists), as reports."""
    pos, vel = state.pos[0].tolist(), state.vel[0].tolist()
    radius, role = state.radius[0].tolist(), state.role[0].tolist()
    exists, alive = state.exists[0].tolist(), state.alive[0].tolist()
    return [
        RobotReport(i, role[i], alive[i], *pos[i], *vel[i], radius[i])
        for i in range(len(pos))
        if exists[i]
    ]


def states_message(
    state: WorldState, tick: int, stamp: Time, episode: int = 1, terminal: bool = False
) -> RobotStateArray:
    """The simulated world's robots (environment 0) as one states message."""
    return robot_states_message(state_reports(state), tick, stamp, episode, terminal)


def landmarks_message(
    landmarks: Iterable[tuple[int, Landmark]], episode: int, stamp: Time
) -> StaticEntities:
    """The static entities message of (id, landmark) pairs, in arena units."""
    msg = StaticEntities()
    msg.header.stamp, msg.header.frame_id, msg.episode = stamp, ARENA_FRAME, episode
    for ident, landmark in landmarks:
        entity = StaticEntity(id=ident, kind=landmark.kind, radius=landmark.radius)
        entity.position.x, entity.position.y = landmark.x, landmark.y
        msg.entities.append(entity)
    return msg


def entities_message(state: WorldState, episode: int, stamp: Time) -> StaticEntities:
    """The simulated world's food or obstacles (environment 0)."""
    kinds, radii = state.landmark_kind[0].tolist(), state.landmark_radius[0].tolist()
    exists = state.landmark_exists[0].tolist()
    landmarks = [
        (k, Landmark(kinds[k], x, y, radii[k]))
        for k, (x, y) in enumerate(state.landmark_pos[0].tolist())
        if exists[k]
    ]
    return landmarks_message(landmarks, episode, stamp)
