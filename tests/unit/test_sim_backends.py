"""The pymunk world and the batched simulator share their task logic and observations."""

from __future__ import annotations

import pytest
import torch

from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.tasks import FoodCollection, Task, WolvesPredation

TASKS = [FoodCollection(4), WolvesPredation(3, 2, 2)]


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_same_state_gives_same_observations_and_rewards(task: Task) -> None:
    env = BatchedSwarmEnv(task, num_envs=1, seed=4)
    world = PymunkSwarmWorld(task, seed=0)
    for _ in range(10):  # drive the pymunk world somewhere, then hand its state over
        world.step(torch.randint(0, 4, (world.state.num_learners,)))
    env.state = world.state.clone()
    a, b = world.observe(), env.observe()
    for name in a.__dataclass_fields__:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    ra, rb = task.outcome(world.state.clone()), task.outcome(env.state.clone())
    assert torch.equal(ra.reward, rb.reward) and torch.equal(ra.success, rb.success)


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_contact_free_steps_agree_between_backends(task: Task) -> None:
    env = BatchedSwarmEnv(task, num_envs=1, seed=2)
    n = env.state.num_learners
    env.state.pos[0, :] = torch.tensor(
        [[-0.6 + 0.3 * i, -0.3 * (i % 2)] for i in range(env.state.pos.shape[1])]
    )
    env.state.landmark_pos[0, :] = torch.tensor(
        [[0.6, 0.6], [-0.6, 0.6], [0.0, -0.8], [0.8, -0.5]]
    )[: env.state.landmark_pos.shape[1]]
    world = PymunkSwarmWorld(task)
    world.reset(env.state)
    actions = torch.tensor([1, 3, 2, 0][:n])  # everyone moves apart
    for _ in range(3):
        rb = env.step_physics(actions[None])
        ra = world.step(actions)
        assert torch.allclose(world.state.pos, env.state.pos, atol=1e-5)
        assert torch.allclose(world.state.vel, env.state.vel, atol=1e-5)
        assert torch.allclose(ra.reward, rb.reward, atol=1e-5)


def test_pymunk_walls_keep_agents_inside() -> None:
    world = PymunkSwarmWorld(WolvesPredation(3, 1, 2), seed=1)
    for step in range(80):
        world.step(torch.full((3,), (step // 20) % 4))
        # a rigid solver corrects penetration over a few sub-steps: allow 1 cm of it
        limit = C.ARENA_HALF_SIDE - world.state.radius[..., None] + 0.01
        assert (world.state.pos.abs() <= limit).all()


def test_pymunk_catches_remove_the_sheep() -> None:
    world = PymunkSwarmWorld(WolvesPredation(3, 1, 0), seed=0)
    state = world.state.clone()
    state.pos[0] = torch.tensor([[0.0, 0.0], [-0.6, 0.6], [0.6, -0.6], [0.11, 0.0]])
    state.vel.zero_()
    world.reset(state)
    world.step(torch.tensor([0, 0, 0]))
    assert world.success and world.done and world.episode_captures == 1
    assert world.bodies[3] is None
