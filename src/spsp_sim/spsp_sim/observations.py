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
    observer: Tensor, entities: Tensor, dist: Tensor, visible_radius: float, mask: Tensor
) -> tuple[Tensor, Tensor]:
    """Features [B, n, M, 5] of M entities relative to n observers, zero where not visible.

    observer [B, n, 5] and entities [B, M, 5] are [x, y, vx, vy, flag] rows (the observer's flag
    0), so one broadcast subtraction gives relative position, relative velocity and the flag.
    `mask` [B, n, M] (both present) is narrowed to centre distances within `visible_radius`.
    """
    if entities.shape[1] == 0:  # e.g. phi2 in food collection: skip the arithmetic
        return entities.new_zeros(*observer.shape[:2], 0, C.ENTITY_FEATURES), mask
    mask = mask & (dist <= visible_radius)
    features = (entities[:, None, :, :] - observer[:, :, None, :]).mul_(mask[..., None])
    return features, mask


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

    alive = state.alive.to(dtype)
    self_state = torch.cat([pos, vel, alive[:, :n, None]], dim=-1) * exists[..., None]
    observer = torch.cat([pos, vel, torch.zeros_like(pos[..., :1])], dim=-1)
    agents = torch.cat([state.pos, state.vel, alive[..., None]], dim=-1)
    landmarks = torch.cat(
        [state.landmark_pos, torch.zeros_like(state.landmark_pos),
         state.landmark_exists.to(dtype)[..., None]], dim=-1,
    )  # fmt: skip
    dist = state.distances()
    present = exists[:, :, None] & state.exists[:, None, :]

    # i sees itself at distance 0, so phi1 and the adjacency include it
    homogeneous, homogeneous_mask = _entity_features(
        observer, agents[:, :n], dist.agent_agent[:, :n, :n], observation_radius, present[..., :n]
    )
    adjacency = present[..., :n] & (dist.agent_agent[:, :n, :n] <= interaction_radius)
    heterogeneous, heterogeneous_mask = _entity_features(
        observer, agents[:, n:], dist.agent_agent[:, :n, n:], observation_radius, present[..., n:]
    )
    non_agent, non_agent_mask = _entity_features(
        observer, landmarks, dist.agent_landmark[:, :n], observation_radius,
        exists[:, :, None] & state.landmark_exists[:, None, :],
    )  # fmt: skip

    return Observation(
        self_state=self_state,
        homogeneous=homogeneous,
        homogeneous_mask=homogeneous_mask,
        heterogeneous=heterogeneous,
        heterogeneous_mask=heterogeneous_mask,
        non_agent=non_agent,
        non_agent_mask=non_agent_mask,
        adjacency=adjacency,
        agent_mask=exists.clone(),  # not a view: resets write state.exists in place
    )
