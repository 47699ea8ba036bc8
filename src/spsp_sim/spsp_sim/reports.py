"""Robot states as a swarm reports them, assembled into the simulator's `SwarmState`.

Policy nodes build their observations from it, and the hardware bridge scores the task on it:
both turn reported states into the same batch-of-one state the simulators and training use.
The reports themselves are the ROS layer's records (`spsp_ros.convert.RobotReport`,
`Landmark`); this module names only the fields it reads (`ReportLike`, `LandmarkLike`), so the
learning core needs nothing of ROS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import torch
from torch import Tensor

from spsp_sim.state import SwarmState


def finite(value: float) -> bool:
    return math.isfinite(value)


class ReportLike(Protocol):
    """What a robot report holds: its id, role and life, position and velocity (m, m/s)."""

    robot_id: int
    role: int
    alive: bool
    x: float
    y: float
    vx: float
    vy: float
    radius: float

    @property
    def finite(self) -> bool: ...


class LandmarkLike(Protocol):
    """A food location or obstacle: its kind, centre and radius (arena units)."""

    kind: int
    x: float
    y: float
    radius: float


def assemble_state(
    robots: Sequence[ReportLike], landmarks: Sequence[LandmarkLike], learner_role: int
) -> tuple[SwarmState, list[int]]:
    """A SwarmState (batch of one) with the learner-role robots first, sorted by id.

    Returns it and the robot id of each agent slot. Robots whose reported state is not finite
    are left out (they cannot be placed); the caller decides how loudly to say so.
    """
    usable = [r for r in robots if r.finite]
    learners = sorted((r for r in usable if r.role == learner_role), key=lambda r: r.robot_id)
    others = sorted((r for r in usable if r.role != learner_role), key=lambda r: r.robot_id)
    ordered = learners + others
    n, slots = len(learners), len(ordered)
    marks = [m for m in landmarks if all(map(finite, (m.x, m.y, m.radius)))]

    def column(values: list[float]) -> Tensor:
        return torch.tensor(values, dtype=torch.float32).reshape(1, len(values))

    state = SwarmState(
        pos=torch.tensor([[[r.x, r.y] for r in ordered]], dtype=torch.float32).reshape(
            1, slots, 2
        ),
        vel=torch.tensor([[[r.vx, r.vy] for r in ordered]], dtype=torch.float32).reshape(
            1, slots, 2
        ),
        role=torch.tensor([[r.role for r in ordered]], dtype=torch.long).reshape(1, slots),
        radius=column([r.radius for r in ordered]),
        accel=torch.zeros(1, slots),  # unused by observations
        max_speed=torch.full((1, slots), torch.inf),
        exists=torch.ones(1, slots, dtype=torch.bool),
        alive=torch.tensor([[r.alive for r in ordered]], dtype=torch.bool).reshape(1, slots),
        landmark_pos=torch.tensor([[[m.x, m.y] for m in marks]], dtype=torch.float32).reshape(
            1, len(marks), 2
        ),
        landmark_radius=column([m.radius for m in marks]),
        landmark_kind=torch.tensor([[m.kind for m in marks]], dtype=torch.long).reshape(
            1, len(marks)
        ),
        landmark_exists=torch.ones(1, len(marks), dtype=torch.bool),
        step=torch.zeros(1, dtype=torch.long),
        assignment_duals=torch.zeros(1, n, dtype=torch.float64),
        num_learners=n,
    )
    return state, [r.robot_id for r in ordered]
