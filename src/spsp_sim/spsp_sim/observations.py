"""Observations of the learning agents: one function, used by training and by the ROS nodes.

For learner i: its own state, and three groups of entities within D_O = 1.5 with features
relative to i: phi1 the homogeneous agents (i itself included), phi2 the other agents (the sheep,
for a wolf), phi3 the non-agents (food or obstacles). Groups are padded to their slot counts with
masks. The interaction adjacency links learners within D_I = 2.0 (same role by construction:
every learner has the learners' role).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.state import SwarmState


@dataclass
class Observation:
    """Batched observations of the learners. n learner slots; M_g entity slots per group."""

    self_state: Tensor  # [B, n, SELF_FEATURES]: x, y, vx, vy, alive
    homogeneous: Tensor  # [B, n, n, ENTITY_FEATURES] phi1
    homogeneous_mask: Tensor  # [B, n, n] bool
    heterogeneous: Tensor  # [B, n, M2, ENTITY_FEATURES] phi2
    heterogeneous_mask: Tensor  # [B, n, M2] bool
    non_agent: Tensor  # [B, n, L, ENTITY_FEATURES] phi3
    non_agent_mask: Tensor  # [B, n, L] bool
    adjacency: Tensor  # [B, n, n] bool, learners within D_I (self included)
    agent_mask: Tensor  # [B, n] bool, learner slots that hold an agent

    def groups(self) -> tuple[tuple[Tensor, Tensor], ...]:
        """(entities, mask) of phi1, phi2, phi3, in the order of constants.GROUPS."""
        return (
            (self.homogeneous, self.homogeneous_mask),
            (self.heterogeneous, self.heterogeneous_mask),
            (self.non_agent, self.non_agent_mask),
        )

    def map(self, fn) -> Observation:
        """Apply `fn` to every tensor (indexing, device moves, flattening)."""
        return replace(self, **{f.name: fn(getattr(self, f.name)) for f in fields(self)})


def _entity_features(
    observer_pos: Tensor,
    observer_vel: Tensor,
    pos: Tensor,
    vel: Tensor,
    flag: Tensor,
    visible_radius: float,
    observer_exists: Tensor,
    entity_exists: Tensor,
) -> tuple[Tensor, Tensor, Tensor]:
    """Features [B, n, M, 5] of M entities relative to n observers, zero where not visible.

    Returns the features, the visibility mask [B, n, M] (both exist, centre distance within
    `visible_radius`) and the distances [B, n, M].
    """
    batch, n, m = observer_pos.shape[0], observer_pos.shape[1], pos.shape[1]
    features = torch.empty(batch, n, m, C.ENTITY_FEATURES, dtype=pos.dtype, device=pos.device)
    torch.sub(pos[:, None, :, :], observer_pos[:, :, None, :], out=features[..., 0:2])
    torch.sub(vel[:, None, :, :], observer_vel[:, :, None, :], out=features[..., 2:4])
    features[..., 4] = flag[:, None, :]
    dist = torch.cdist(observer_pos, pos) if m else features.new_zeros(batch, n, 0)
    mask = (dist <= visible_radius) & observer_exists[:, :, None] & entity_exists[:, None, :]
    features.mul_(mask[..., None])
    return features, mask, dist


def build_observations(
    state: SwarmState,
    observation_radius: float = C.OBSERVATION_RADIUS,
    interaction_radius: float = C.INTERACTION_RADIUS,
) -> Observation:
    """Observations of every learner slot of every environment."""
    n = state.num_learners
    pos, vel = state.pos[:, :n], state.vel[:, :n]
    exists = state.exists[:, :n]
    dtype = pos.dtype

    self_state = torch.cat([pos, vel, state.alive[:, :n, None].to(dtype)], dim=-1)
    alive = state.alive.to(dtype)

    homogeneous, homogeneous_mask, dist = _entity_features(
        pos, vel, pos, vel, alive[:, :n], observation_radius, exists, exists
    )
    # i sees itself at distance 0, so phi1 and the adjacency include it
    adjacency = (dist <= interaction_radius) & exists[:, :, None] & exists[:, None, :]

    others = slice(n, None)
    heterogeneous, heterogeneous_mask, _ = _entity_features(
        pos, vel, state.pos[:, others], state.vel[:, others], alive[:, others],
        observation_radius, exists, state.exists[:, others],
    )  # fmt: skip

    non_agent, non_agent_mask, _ = _entity_features(
        pos, vel, state.landmark_pos, torch.zeros_like(state.landmark_pos),
        state.landmark_exists.to(dtype), observation_radius, exists, state.landmark_exists,
    )  # fmt: skip

    return Observation(
        self_state=self_state * exists[..., None],
        homogeneous=homogeneous,
        homogeneous_mask=homogeneous_mask,
        heterogeneous=heterogeneous,
        heterogeneous_mask=heterogeneous_mask,
        non_agent=non_agent,
        non_agent_mask=non_agent_mask,
        adjacency=adjacency,
        agent_mask=exists,
    )
