"""The world state both backends share: batched torch tensors over B environments x N agents.

Agents are stored in slots. The first `num_learners` slots hold the learning agents (sheep in food
collection, wolves in predation); the rest hold the scripted agents (the prey sheep). Counts vary
through masks, never through shapes: `exists` marks occupied slots (padding or a robot that
dropped out is False), `alive` is the life state (a caught sheep stays observable with alive
False, but leaves the physics).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor


@dataclass
class SwarmState:
    """One batch of worlds. Shapes: B envs, N agent slots, L landmark slots."""

    pos: Tensor  # [B, N, 2] m
    vel: Tensor  # [B, N, 2] m/s
    role: Tensor  # [B, N] long, constants.ROLE_*
    radius: Tensor  # [B, N] m
    accel: Tensor  # [B, N] m/s^2 per unit action
    max_speed: Tensor  # [B, N] m/s, inf where uncapped
    exists: Tensor  # [B, N] bool
    alive: Tensor  # [B, N] bool
    landmark_pos: Tensor  # [B, L, 2] m
    landmark_radius: Tensor  # [B, L] m
    landmark_kind: Tensor  # [B, L] long, constants.KIND_*
    landmark_exists: Tensor  # [B, L] bool
    step: Tensor  # [B] long, steps taken in the current episode
    num_learners: int  # learner slots come first

    @property
    def num_envs(self) -> int:
        return self.pos.shape[0]

    @property
    def moving(self) -> Tensor:
        """Agents that take part in the physics: present and alive."""
        return self.exists & self.alive

    def tensors(self) -> dict[str, Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "num_learners"}

    def clone(self) -> SwarmState:
        return replace(self, **{k: v.clone() for k, v in self.tensors().items()})

    def index(self, envs: Tensor | slice) -> SwarmState:
        """The sub-batch of the given environments."""
        return replace(self, **{k: v[envs] for k, v in self.tensors().items()})

    def assign(self, envs: Tensor, other: SwarmState) -> None:
        """Overwrite the given environments, in place, with `other` (same slot counts)."""
        for name, value in self.tensors().items():
            value[envs] = getattr(other, name).to(value.device)

    def to(self, device: torch.device | str) -> SwarmState:
        return replace(self, **{k: v.to(device) for k, v in self.tensors().items()})
