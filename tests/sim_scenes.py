"""Hand-built world states for the simulator tests."""

from __future__ import annotations

import torch

from spsp_sim import constants as C
from spsp_sim.state import SwarmState
from spsp_sim.tasks import FoodCollection, WolvesPredation


def food_scene(sheep: list[tuple[float, float]], food: list[tuple[float, float]]) -> SwarmState:
    """One food-collection environment with the given positions, at rest."""
    n = len(sheep)
    state = FoodCollection(n).sample(1, torch.Generator().manual_seed(0))
    state.pos[0] = torch.tensor(sheep)
    state.landmark_pos[0] = torch.tensor(food)
    state.vel.zero_()
    return state


def wolves_scene(
    wolves: list[tuple[float, float]],
    sheep: list[tuple[float, float]],
    obstacles: list[tuple[float, float]],
) -> SwarmState:
    """One predation environment with the given positions, at rest."""
    task = WolvesPredation(len(wolves), len(sheep), len(obstacles))
    state = task.sample(1, torch.Generator().manual_seed(0))
    state.pos[0] = torch.tensor(wolves + sheep)
    if obstacles:
        state.landmark_pos[0] = torch.tensor(obstacles)
    state.vel.zero_()
    return state


__all__ = ["C", "food_scene", "wolves_scene"]
