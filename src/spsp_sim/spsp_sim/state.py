"""The world state both backends share: batched torch tensors over B environments x N agents.

Agents are stored in slots. The first `num_learners` slots hold the learning agents (sheep in food
collection, wolves in predation); the rest hold the scripted agents (the prey sheep). Counts vary
through masks, never through shapes: `exists` marks occupied slots (padding or a robot that
dropped out is False), `alive` is the life state (a caught sheep stays observable with alive
False, but leaves the physics).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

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
    # [B, n] float64 duals of the last food matching: a warm start that changes speed, not results
    assignment_duals: Tensor
    num_learners: int  # learner slots come first
    _distances: Distances | None = field(default=None, repr=False, compare=False)

    @property
    def num_envs(self) -> int:
        return self.pos.shape[0]

    @property
    def moving(self) -> Tensor:
        """Agents that take part in the physics: present and alive."""
        return self.exists & self.alive

    def distances(self) -> Distances:
        """Centre distances agent-agent and agent-landmark, computed once per configuration.

        Physics, rewards, the escape strategy and the observations all need them for the same
        positions; the cache is keyed on the position tensors' identity and version, so any
        write to them (in place or by assignment) invalidates it.
        """
        key = (id(self.pos), self.pos._version, id(self.landmark_pos), self.landmark_pos._version)
        if self._distances is None or self._distances.key != key:
            mode = "donot_use_mm_for_euclid_dist"  # exact near zero, unlike the matmul form
            self._distances = Distances(
                key,
                torch.cdist(self.pos, self.pos, compute_mode=mode),
                torch.cdist(self.pos, self.landmark_pos, compute_mode=mode)
                if self.landmark_pos.shape[1]
                else self.pos.new_zeros(*self.pos.shape[:2], 0),
            )
        return self._distances

    def tensors(self) -> dict[str, Tensor]:
        skip = ("num_learners", "_distances")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}

    def clone(self) -> SwarmState:
        return replace(self, _distances=None, **{k: v.clone() for k, v in self.tensors().items()})

    def index(self, envs: Tensor | slice) -> SwarmState:
        """The sub-batch of the given environments."""
        return replace(self, _distances=None, **{k: v[envs] for k, v in self.tensors().items()})

    def assign(self, envs: Tensor, other: SwarmState) -> None:
        """Overwrite the given environments, in place, with `other` (same slot counts)."""
        for name, value in self.tensors().items():
            value[envs] = getattr(other, name).to(value.device)

    def to(self, device: torch.device | str) -> SwarmState:
        return replace(
            self, _distances=None, **{k: v.to(device) for k, v in self.tensors().items()}
        )


@dataclass
class Distances:
    """Pairwise centre distances of one configuration (see SwarmState.distances)."""

    key: tuple[int, int, int, int]
    agent_agent: Tensor  # [B, N, N] m
    agent_landmark: Tensor  # [B, N, L] m
