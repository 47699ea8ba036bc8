"""Batched MPE physics: double integrator with soft contacts and arena walls.

Per step: contact forces from colliding discs, obstacles and walls are added to the action
force; then v <- (1 - damping) v + (F / m) dt, |v| is clipped to the role's max speed, and
p <- p + v dt. MPE's soft contacts can let a fast disc overshoot a wall for a step, so positions
are finally projected into the arena and the outward velocity removed: walls keep every agent
inside.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.state import SwarmState


def soft_contact_magnitude(gap: Tensor) -> Tensor:
    """MPE's contact force for a signed gap d - r_a - r_b (negative when overlapping)."""
    return C.CONTACT_FORCE * C.CONTACT_MARGIN * F.softplus(-gap / C.CONTACT_MARGIN)


def _pairwise_contact(
    pos_a: Tensor, pos_b: Tensor, dist: Tensor, reach: Tensor, pair: Tensor
) -> Tensor:
    """[B, Na, 2] sum over b of the soft contact force b exerts on a.

    sum_b w_ab (p_a - p_b) with w_ab = magnitude / distance is computed as p_a sum_b w_ab - W p_b,
    a batched matmul, so no [B, Na, Nb, 2] tensor is ever built.
    """
    weight = soft_contact_magnitude(dist - reach) / dist.clamp_min(1e-9)
    weight = torch.where(pair, weight, 0.0)
    return pos_a * weight.sum(-1, keepdim=True) - weight @ pos_b


def contact_forces(state: SwarmState, obstacles_collide: bool) -> Tensor:
    """[B, N, 2] total contact force on each agent from other agents, obstacles and walls."""
    moving = state.moving
    dist = state.distances()
    pair = moving[:, :, None] & moving[:, None, :]
    pair &= ~torch.eye(pair.shape[-1], dtype=torch.bool, device=pair.device)
    reach = state.radius[:, :, None] + state.radius[:, None, :]
    force = _pairwise_contact(state.pos, state.pos, dist.agent_agent, reach, pair)

    if obstacles_collide and state.landmark_pos.shape[1]:
        obstacle = state.landmark_exists & (state.landmark_kind == C.KIND_OBSTACLE)
        reach = state.radius[:, :, None] + state.landmark_radius[:, None, :]
        hit = moving[:, :, None] & obstacle[:, None, :]
        force = force + _pairwise_contact(
            state.pos, state.landmark_pos, dist.agent_landmark, reach, hit
        )

    # walls: a disc at x touches the +x wall when ARENA_HALF_SIDE - x < r
    r = state.radius[..., None]
    push_in = soft_contact_magnitude(C.ARENA_HALF_SIDE + state.pos - r)  # from the -x/-y walls
    push_out = soft_contact_magnitude(C.ARENA_HALF_SIDE - state.pos - r)  # from the +x/+y walls
    return force + torch.where(moving[..., None], push_in - push_out, 0.0)


def next_velocity(vel: Tensor, force: Tensor, max_speed: Tensor) -> Tensor:
    """The double integrator of one step: damped velocity plus F/m dt, capped at max_speed.

    vel, force [..., 2]; max_speed [...] (inf where uncapped). The hardware bridge turns force
    commands into velocities with this same function.
    """
    vel = vel * (1.0 - C.DAMPING) + force / C.MASS * C.DT
    speed = vel.norm(dim=-1, keepdim=True)
    cap = max_speed[..., None]
    return torch.where(speed > cap, vel / speed.clamp_min(1e-12) * cap, vel)


def integrate(state: SwarmState, force: Tensor) -> None:
    """Advance `state` by one step under the total force [B, N, 2], in place."""
    moving = state.moving[..., None]
    vel = torch.where(moving, next_velocity(state.vel, force, state.max_speed), 0.0)
    pos = state.pos + vel * C.DT

    limit = C.ARENA_HALF_SIDE - state.radius[..., None]
    clamped = pos.clamp(-limit, limit)
    outside = clamped != pos
    state.vel = torch.where(outside, 0.0, vel)
    state.pos = torch.where(moving, clamped, state.pos)


def physics_step(state: SwarmState, action_force: Tensor, obstacles_collide: bool) -> None:
    """One MPE step of every environment, in place."""
    integrate(state, action_force + contact_forces(state, obstacles_collide))
