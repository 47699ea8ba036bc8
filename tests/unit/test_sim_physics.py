"""The batched physics against hand-computed MPE steps."""

from __future__ import annotations

import math

import torch
from sim_scenes import food_scene, wolves_scene

from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.physics import physics_step
from spsp_sim.tasks import FoodCollection, WolvesPredation


def test_free_double_integrator_step() -> None:
    state = food_scene([(0.0, 0.0), (0.5, 0.5)], [(0.9, 0.9), (-0.9, -0.9)])
    state.vel[0, 0] = torch.tensor([0.4, -0.2])
    force = torch.zeros_like(state.pos)
    force[0, 0] = torch.tensor([5.0, 0.0])
    physics_step(state, force, obstacles_collide=False)
    # v = 0.75 v0 + F/m dt ; p = p0 + v dt
    vx, vy = 0.75 * 0.4 + 5.0 * 0.1, 0.75 * -0.2
    assert torch.allclose(state.vel[0, 0], torch.tensor([vx, vy]), atol=1e-6)
    assert torch.allclose(state.pos[0, 0], torch.tensor([vx * 0.1, vy * 0.1]), atol=1e-6)
    assert torch.allclose(state.pos[0, 1], torch.tensor([0.5, 0.5]))


def test_speed_is_clipped_to_the_role_limit() -> None:
    state = wolves_scene([(0.0, 0.0)], [(0.8, 0.8)], [])
    state.vel[0, 0] = torch.tensor([3.0, 4.0])
    physics_step(state, torch.zeros_like(state.pos), obstacles_collide=True)
    assert math.isclose(state.vel[0, 0].norm().item(), C.WOLF.max_speed, rel_tol=1e-6)
    assert torch.allclose(state.vel[0, 0] / C.WOLF.max_speed, torch.tensor([0.6, 0.8]))


def test_soft_contact_between_overlapping_discs() -> None:
    state = food_scene([(0.0, 0.0), (0.08, 0.0)], [(0.9, 0.9), (-0.9, -0.9)])
    physics_step(state, torch.zeros_like(state.pos), obstacles_collide=False)
    # penetration 0.1 - 0.08 = 0.02; F = 100 * 1e-3 * softplus(0.02 / 1e-3)
    f = 100 * 1e-3 * math.log1p(math.exp(20.0))
    assert torch.allclose(state.vel[0, 0], torch.tensor([-f * 0.1, 0.0]), atol=1e-5)
    assert torch.allclose(state.vel[0, 1], torch.tensor([f * 0.1, 0.0]), atol=1e-5)


def test_obstacle_pushes_a_wolf_out() -> None:
    state = wolves_scene([(0.25, 0.0)], [(-0.8, -0.8)], [(0.0, 0.0)])
    physics_step(state, torch.zeros_like(state.pos), obstacles_collide=True)
    f = 100 * 1e-3 * math.log1p(math.exp((0.275 - 0.25) / 1e-3))
    assert torch.allclose(state.vel[0, 0], torch.tensor([f * 0.1, 0.0]), atol=1e-4)


def test_walls_keep_every_agent_inside() -> None:
    env = BatchedSwarmEnv(FoodCollection(6), num_envs=16, seed=3)
    for step in range(60):
        actions = torch.full((16, 6), step % 4)  # drive everyone into each wall in turn
        env.step_physics(actions)
        limit = C.ARENA_HALF_SIDE - env.state.radius[..., None]
        assert (env.state.pos.abs() <= limit + 1e-6).all()


def test_same_seed_same_trajectory() -> None:
    def run(seed: int) -> torch.Tensor:
        env = BatchedSwarmEnv(WolvesPredation(3, 1, 2), num_envs=4, seed=seed)
        actions = torch.Generator().manual_seed(9)
        for _ in range(30):
            env.step(torch.randint(0, 4, (4, 3), generator=actions))
        return env.state.pos

    assert torch.equal(run(5), run(5))
    assert not torch.equal(run(5), run(6))
