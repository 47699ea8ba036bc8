"""Conversions between the simulator's state and spsp_msgs messages (the ROS layer).

Robot ids are agent slots of the simulated world: learners first, then the scripted sheep.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time

from spsp_msgs.msg import RobotState, RobotStateArray, StaticEntities, StaticEntity
from spsp_sim.state import SwarmState
from spsp_sim.topics import ARENA_FRAME


def states_message(state: SwarmState, tick: int, stamp: Time, episode: int = 1) -> RobotStateArray:
    """Every slot of environment 0 that holds a robot (exists), dead ones with alive = False."""
    msg = RobotStateArray()
    msg.header.stamp, msg.header.frame_id, msg.tick = stamp, ARENA_FRAME, tick
    msg.episode = episode
    pos, vel = state.pos[0].tolist(), state.vel[0].tolist()
    radius, role = state.radius[0].tolist(), state.role[0].tolist()
    exists, alive = state.exists[0].tolist(), state.alive[0].tolist()
    for i in range(len(pos)):
        if not exists[i]:
            continue
        robot = RobotState()
        robot.header = msg.header
        robot.id, robot.role, robot.alive, robot.tick = i, role[i], alive[i], tick
        robot.position.x, robot.position.y = pos[i]
        robot.velocity.x, robot.velocity.y = vel[i]
        robot.radius = radius[i]
        msg.states.append(robot)
    return msg


def entities_message(state: SwarmState, episode: int, stamp: Time) -> StaticEntities:
    msg = StaticEntities()
    msg.header.stamp, msg.header.frame_id, msg.episode = stamp, ARENA_FRAME, episode
    kinds = state.landmark_kind[0].tolist()
    for k, (x, y) in enumerate(state.landmark_pos[0].tolist()):
        if not state.landmark_exists[0, k]:
            continue
        entity = StaticEntity(id=k, kind=kinds[k], radius=float(state.landmark_radius[0, k]))
        entity.position.x, entity.position.y = x, y
        msg.entities.append(entity)
    return msg
