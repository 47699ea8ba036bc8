"""Observations of the learning agents: one function, used by training and by the ROS nodes.

For learner i: its own state, and three groups of entities within D_O = 1.5 with features
relative to i: phi1 the homogeneous agents (i itself included), phi2 the other agents (the sheep,
for a wolf), phi3 the non-agents (food or obstacles). Groups are padded to their slot counts with
masks. The interaction adjacency links learners within D_I = 2.0 (same role by construction:
every learner has the learners' role).

Topological neighbourhoods (`neighbours_k` = K > 0): each group keeps K slots, the K nearest
visible entities (ties to the lower index; the observer itself always among its phi1 and its
interaction slots), in slot order; the interaction keeps the K nearest learners within D_I as
indices `neighbours` [B, n, K] into the learner slots. A group with at most K slots is passed as
it is, so K >= n gives exactly the observations of K = 0 (all): the per-sample cost stops
growing with n once n > K.

Command memory (`commands`, c > 0): a robot's own last c commands, newest first, as the unit
direction of each one's force (`spsp_sim.tasks.command_directions`; zero for the no-op and
where no command was sent yet this episode). With a command delay the commands still in flight
decide the next motion, so positions and velocities alone are not Markov; a robot knows what
it published, so it can be given them. The training env keeps them in its command queue
(`spsp_sim.latency.CommandQueue`), a policy node remembers its own (`spsp_policy.deployment`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.state import SwarmState
from spsp_sim.tasks import command_directions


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
    adjacency: Tensor  # [B, n, S] bool, interaction slot s holds a learner within D_I
    neighbours: Tensor  # [B, n, S] long, the learner slot of interaction slot s
    agent_mask: Tensor  # [B, n] bool, learner slots that hold an agent
    # [B, n, 2c] the direction of each learner's last c commands, newest first (x, y each);
    # [B, n, 0] without command memory (None: filled so)
    commands: Tensor = None  # type: ignore[assignment]

    # S = n (every learner; K = 0 or K >= n): slot s is learner s, `adjacency` is the [B, n, n]
    # matrix of learners within D_I (self included) and `neighbours` the identity; S = K < n:
    # the K nearest learners within D_I, self included, in slot order.

    def __post_init__(self) -> None:
        if self.commands is None:
            self.commands = self.self_state.new_zeros(*self.self_state.shape[:-1], 0)

    @property
    def dense(self) -> bool:
        """Whether the interaction slots are every learner in slot order (S = n)."""
        return self.adjacency.shape[-1] == self.adjacency.shape[-2]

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


def slot_limit(neighbours_k: int | None) -> int | None:
    """K as a slot count: None for all (K = 0 or None); refuses a negative K."""
    if neighbours_k is not None and neighbours_k < 0:
        raise ValueError(f"neighbours_k must be >= 0 (0: all), got {neighbours_k}")
    return neighbours_k or None


def nearest_slots(dist: Tensor, mask: Tensor, k: int, own: bool = False) -> Tensor:
    """Indices [B, n, k] of the k nearest candidates of mask [B, n, M] (then unmasked ones, to
    fill k), ordered by slot. A stable sort breaks ties by index, so the choice is deterministic
    on every backend; `own` (M spans the observers, observer i is candidate i) puts the observer
    first even when another one shares its position."""
    key = dist.masked_fill(~mask, torch.inf)
    if own:
        key = key.clone()
        key.diagonal(dim1=-2, dim2=-1).fill_(-1.0)
    return key.sort(dim=-1, stable=True).indices[..., :k].sort(dim=-1).values


def _entity_features(
    observer: Tensor,
    entities: Tensor,
    dist: Tensor,
    visible_radius: float,
    mask: Tensor,
    k: int | None = None,
    own: bool = False,
) -> tuple[Tensor, Tensor]:
    """Features [B, n, M, 5] of M entities relative to n observers, zero where not visible.

    observer [B, n, 5] and entities [B, M, 5] are [x, y, vx, vy, flag] rows (the observer's flag
    0), so one broadcast subtraction gives relative position, relative velocity and the flag.
    `mask` [B, n, M] (both present) is narrowed to centre distances within `visible_radius`.
    With k < M, only the k nearest visible entities of each observer fill its k slots
    (`nearest_slots`, `own` as there): the features are computed for those alone.
    """
    if entities.shape[1] == 0:  # e.g. phi2 in food collection: skip the arithmetic
        return entities.new_zeros(*observer.shape[:2], 0, C.ENTITY_FEATURES), mask
    mask = mask & (dist <= visible_radius)
    if k is not None and entities.shape[1] > k:
        index = nearest_slots(dist, mask, k, own)  # [B, n, k]
        mask = mask.gather(-1, index)
        rows = index.flatten(1)[..., None].expand(-1, -1, entities.shape[-1])  # [B, n k, 5]
        picked = entities.gather(1, rows).view(*index.shape, entities.shape[-1])
        return (picked - observer[:, :, None, :]).mul_(mask[..., None]), mask
    features = (entities[:, None, :, :] - observer[:, :, None, :]).mul_(mask[..., None])
    return features, mask


def build_observations(
    state: SwarmState,
    observation_radius: float = C.OBSERVATION_RADIUS,
    interaction_radius: float = C.INTERACTION_RADIUS,
    neighbours_k: int | None = C.NEIGHBOURS_ALL,
    commands: Tensor | None = None,
) -> Observation:
    """Observations of every learner slot of every environment; `neighbours_k`: K of the
    topological neighbourhoods (0: every entity in range, see the module docstring);
    `commands` [B, n, c]: each learner's last c actions, newest first (NO_COMMAND: none sent),
    for the command memory (None: none, c = 0)."""
    k = slot_limit(neighbours_k)
    n = state.num_learners
    pos, vel = state.pos[:, :n], state.vel[:, :n]
    exists = state.exists[:, :n]
    dtype = pos.dtype

    alive = state.alive.to(dtype)
    self_state = torch.cat([pos, vel, alive[:, :n, None]], dim=-1) * exists[..., None]
    observer = torch.cat([pos, vel, torch.zeros_like(pos[..., :1])], dim=-1)
    agents = torch.cat([state.pos, state.vel, alive[..., None]], dim=-1)
    landmarks = torch.cat(
        [
            state.landmark_pos,
            torch.zeros_like(state.landmark_pos),
            state.landmark_exists.to(dtype)[..., None],
        ],
        dim=-1,
    )
    dist = state.distances()
    present = exists[:, :, None] & state.exists[:, None, :]

    # i sees itself at distance 0, so phi1 and the adjacency include it
    learners = dist.agent_agent[:, :n, :n]
    homogeneous, homogeneous_mask = _entity_features(
        observer, agents[:, :n], learners, observation_radius, present[..., :n], k, own=True
    )
    adjacency = present[..., :n] & (learners <= interaction_radius)
    if k is not None and n > k:
        neighbours = nearest_slots(learners, adjacency, k, own=True)
        adjacency = adjacency.gather(-1, neighbours)
    else:
        neighbours = torch.arange(n, device=pos.device).expand(pos.shape[0], n, n)
    others = dist.agent_agent[:, :n, n:]
    heterogeneous, heterogeneous_mask = _entity_features(
        observer, agents[:, n:], others, observation_radius, present[..., n:], k
    )
    non_agent, non_agent_mask = _entity_features(
        observer,
        landmarks,
        dist.agent_landmark[:, :n],
        observation_radius,
        exists[:, :, None] & state.landmark_exists[:, None, :],
        k,
    )

    return Observation(
        commands=command_features(commands, exists, dtype),
        self_state=self_state,
        homogeneous=homogeneous,
        homogeneous_mask=homogeneous_mask,
        heterogeneous=heterogeneous,
        heterogeneous_mask=heterogeneous_mask,
        non_agent=non_agent,
        non_agent_mask=non_agent_mask,
        adjacency=adjacency,
        neighbours=neighbours,
        agent_mask=exists.clone(),  # not a view: resets write state.exists in place
    )


def command_features(commands: Tensor | None, exists: Tensor, dtype: torch.dtype) -> Tensor:
    """[B, n, 2c] the command memory's features of `commands` [B, n, c] (newest first): each
    command's force direction, zero in slots that hold no agent, as the own state is."""
    if commands is None:
        return exists.new_zeros(*exists.shape, 0, dtype=dtype)
    if commands.shape[:2] != exists.shape:
        raise ValueError(
            f"commands of shape {tuple(commands.shape)} for {tuple(exists.shape)} learner slots"
        )
    directions = command_directions(commands, dtype) * exists[..., None, None]
    return directions.flatten(-2)
