"""The landmarks of an in-process world as a policy node gets them from /swarm/entities: for the
reference rollouts that the swarm tests compare real processes with."""

from __future__ import annotations

from spsp_ros.convert import Landmark
from spsp_sim.pymunk_world import PymunkSwarmWorld


def world_landmarks(world: PymunkSwarmWorld) -> list[Landmark]:
    """Every landmark of `world`'s (first) environment: kind, position, radius."""
    s = world.state
    return [
        Landmark(
            int(s.landmark_kind[0, k]),
            *s.landmark_pos[0, k].tolist(),
            float(s.landmark_radius[0, k]),
        )
        for k in range(s.landmark_pos.shape[1])
    ]
