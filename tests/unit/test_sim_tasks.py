"""Rewards, success and catches on constructed scenes; the Hungarian matching against scipy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment
from sim_scenes import food_scene, wolves_scene

from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.curriculum import Curriculum
from spsp_sim.tasks import (
    REAL_TASK,
    FoodCollection,
    TaskStage,
    WolvesPredation,
    matched_food_distances,
)


@pytest.mark.parametrize("n", [2, 3, 5, 7])
def test_matching_equals_scipy(n: int) -> None:
    state = FoodCollection(n).sample(64, torch.Generator().manual_seed(n))
    mean, worst = matched_food_distances(state)
    cost = torch.cdist(state.pos, state.landmark_pos).double().numpy()
    for b in range(64):
        rows, cols = linear_sum_assignment(cost[b])
        assert mean[b].item() == pytest.approx(cost[b][rows, cols].mean(), abs=1e-5)
        assert worst[b].item() == pytest.approx(cost[b][rows, cols].max(), abs=1e-5)


def test_food_reward_is_minus_mean_matched_distance() -> None:
    # matched optimally: sheep 0 -> food 1 (0.3), sheep 1 -> food 0 (0.5)
    state = food_scene([(0.0, 0.0), (1.0 - 0.05, 0.0)], [(0.45, 0.0), (0.0, 0.3)])
    outcome = FoodCollection(2).outcome(state)
    assert torch.allclose(outcome.reward, torch.tensor([[-0.4, -0.4]]), atol=1e-6)
    assert not outcome.success


def test_food_collision_costs_each_sheep_one() -> None:
    state = food_scene(
        [(0.0, 0.0), (0.09, 0.0), (0.5, 0.5)], [(0.0, 0.0), (0.09, 0.0), (0.5, 0.5)]
    )
    outcome = FoodCollection(3).outcome(state)
    assert torch.allclose(outcome.reward, torch.tensor([[-1.0, -1.0, 0.0]]), atol=1e-6)
    assert outcome.success  # every matched distance is 0


def test_food_success_needs_every_match_below_threshold() -> None:
    sheep = [(0.0, 0.0), (0.5, 0.5)]
    assert FoodCollection(2).outcome(food_scene(sheep, [(0.0, 0.099), (0.5, 0.5)])).success
    assert not FoodCollection(2).outcome(food_scene(sheep, [(0.0, 0.101), (0.5, 0.5)])).success


def test_wolf_catch_rewards_every_wolf_and_removes_the_sheep() -> None:
    state = wolves_scene([(0.0, 0.0), (-0.6, 0.6), (0.6, -0.6)], [(0.12, 0.0)], [])
    task = WolvesPredation(3, 1, 0)
    outcome = task.outcome(state)
    assert state.alive[0, 3], "outcome() must not change the state"
    task.apply_outcome(state, outcome)
    assert torch.equal(outcome.captures, torch.tensor([1]))
    assert torch.allclose(outcome.reward, torch.full((1, 3), C.CATCH_REWARD))
    assert not state.alive[0, 3] and state.exists[0, 3]
    assert outcome.success
    again = WolvesPredation(3, 1, 0).outcome(state)  # a dead sheep is not caught twice
    assert torch.equal(again.captures, torch.tensor([0]))


def test_wolf_collisions_with_wolves_and_obstacles_cost_one_each() -> None:
    state = wolves_scene(
        [(0.0, 0.0), (0.1, 0.0), (0.5, 0.26)], [(-0.9, -0.9)], [(0.5, 0.5), (-0.5, 0.5)]
    )
    outcome = WolvesPredation(3, 1, 2).outcome(state)
    assert torch.allclose(outcome.reward, torch.tensor([[-1.0, -1.0, -1.0]]))
    assert not outcome.success


def test_training_curriculum_scales_collision_penalty_and_prey_escape() -> None:
    state = wolves_scene(
        [(0.0, 0.0), (0.1, 0.0), (0.5, 0.26)], [(-0.5, -0.5)], [(0.5, 0.5), (-0.5, 0.5)]
    )
    task = WolvesPredation(3, 1, 2)
    full_escape = task.scripted_forces(state)
    stage = Curriculum(0.0, 0.0, env_steps=1000).stage(250)  # a quarter of the way
    assert stage == TaskStage(collision_penalty_scale=0.25, prey_accel_scale=0.25)
    stage = TaskStage(collision_penalty_scale=0.25, prey_accel_scale=0.5)
    assert torch.allclose(task.outcome(state, stage).reward, torch.tensor([[-0.25] * 3]))
    assert full_escape[0, 3].norm() > 0
    assert torch.allclose(task.scripted_forces(state, stage), 0.5 * full_escape)
    assert torch.equal(task.scripted_forces(state), full_escape), "the task is not changed"
    food = FoodCollection(3)
    scene = food_scene(
        [(0.0, 0.0), (0.09, 0.0), (0.5, 0.5)], [(0.0, 0.0), (0.09, 0.0), (0.5, 0.5)]
    )
    no_penalty = TaskStage(collision_penalty_scale=0.0)
    assert torch.allclose(food.outcome(scene, no_penalty).reward, torch.zeros(1, 3), atol=1e-6)
    assert Curriculum().stage(0) == REAL_TASK == Curriculum(0.5, 0.5, 100).stage(100)


def test_rewards_and_time_limit_are_constructor_arguments() -> None:
    state = wolves_scene(
        [(0.0, 0.0), (0.3, 0.0), (0.5, 0.26)], [(0.62, 0.26)], [(0.5, 0.5), (-0.5, 0.5)]
    )  # wolf 2 touches the sheep and an obstacle
    task = WolvesPredation(3, 1, 2, collision_penalty=0.5, catch_reward=4.0, max_steps=7)
    assert torch.allclose(task.outcome(state).reward, torch.tensor([[4.0, 4.0, 3.5]]))
    assert task.time_up(torch.tensor([6, 7, 8])).tolist() == [False, True, True]
    assert not WolvesPredation(max_steps=0).time_up(torch.tensor([10**6])).any()
    food = FoodCollection(2, success_distance=0.2)
    assert food.outcome(food_scene([(0.0, 0.0), (0.5, 0.5)], [(0.0, 0.15), (0.5, 0.5)])).success
    env = BatchedSwarmEnv(FoodCollection(3, max_steps=4), num_envs=2, seed=0)
    dones = [bool(env.step(torch.zeros(2, 3, dtype=torch.long)).done.all()) for _ in range(4)]
    assert dones == [False, False, False, True]
    with pytest.raises(ValueError, match="collision_penalty"):
        FoodCollection(3, collision_penalty=-1.0)
    with pytest.raises(ValueError, match="prey_accel_start"):
        Curriculum(prey_accel_start=1.5)


def test_caught_sheep_leave_the_physics() -> None:
    env = BatchedSwarmEnv(WolvesPredation(3, 1, 0), num_envs=1, seed=0)
    env.state.pos[0] = torch.tensor([[0.0, 0.0], [-0.6, 0.6], [0.6, -0.6], [0.1, 0.0]])
    env.state.vel.zero_()
    env.task.apply_outcome(env.state, env.task.outcome(env.state))  # the first wolf touches it
    assert not env.state.alive[0, 3]
    frozen = env.state.pos[0, 3].clone()
    for _ in range(5):
        env.step_physics(torch.zeros(1, 3, dtype=torch.long))
    assert torch.equal(env.state.pos[0, 3], frozen)
    assert torch.equal(env.state.vel[0, 3], torch.zeros(2))


def test_obstacles_are_placed_without_overlap() -> None:
    state = WolvesPredation(3, 1, 4).sample(256, torch.Generator().manual_seed(1))
    gap = torch.cdist(state.landmark_pos, state.landmark_pos) + torch.eye(4) * 10
    assert (gap >= 2 * C.OBSTACLE_RADIUS - 1e-6).all()
    limit = C.OBSTACLE_PLACEMENT_HALF_SIDE - C.OBSTACLE_RADIUS
    assert (state.landmark_pos.abs() <= limit + 1e-6).all()


def test_impossible_obstacle_count_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="without overlap"):
        WolvesPredation(3, 1, 40).sample(4, torch.Generator().manual_seed(0))


def test_bad_actions_are_refused() -> None:
    env = BatchedSwarmEnv(FoodCollection(3), num_envs=2)
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(2, 4, dtype=torch.long))
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        env.step(torch.full((2, 3), 4))
    noop = BatchedSwarmEnv(FoodCollection(3, noop_action=True), num_envs=2)
    noop.step(torch.full((2, 3), 4))  # the optional fifth action is a no-op


def test_episodes_end_on_success_or_time_limit_and_reset() -> None:
    env = BatchedSwarmEnv(FoodCollection(3), num_envs=8, seed=0)
    lengths = []
    for _ in range(C.MAX_EPISODE_STEPS):
        result = env.step(torch.zeros(8, 3, dtype=torch.long))
        lengths += result.episode_length[result.done].tolist()
    assert C.MAX_EPISODE_STEPS in lengths
    assert (env.state.step < C.MAX_EPISODE_STEPS).all()
    assert np.isfinite(env.episode_reward.numpy()).all()
