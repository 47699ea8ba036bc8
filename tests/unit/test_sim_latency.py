"""Latency in the batched simulator (spsp_sim.latency): command delay against hand-stepped
physics, dropped neighbour links, noisy poses, and that the defaults change nothing."""

from __future__ import annotations

import math

import pytest
import torch
from sim_scenes import C, food_scene, wolves_scene

from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.latency import LatencyConfig, drop_links
from spsp_sim.observations import build_observations
from spsp_sim.physics import physics_step
from spsp_sim.state import SwarmState
from spsp_sim.tasks import FoodCollection, Task, WolvesPredation

DIRECTIONS = torch.tensor(C.ACTION_DIRECTIONS)


def _actions(steps: int, envs: int, n: int, num_actions: int = 4, seed: int = 7) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.randint(0, num_actions, (steps, envs, n), generator=gen)


def _hand_forces(
    task: Task, state: SwarmState, actions: torch.Tensor, j: int, delays
) -> torch.Tensor:
    """The forces of step j by the rule: with d = m + f, a_{j-m} for the step's end and, when
    f > 0, a_{j-m-1} for its first f; before the first command, zero force."""
    n = state.num_learners
    forces = task.scripted_forces(state)
    for e, d in enumerate(delays):
        m = math.floor(d)
        f = d - m

        def command(i: int, e: int = e) -> torch.Tensor:
            if i < 0:
                return torch.zeros(n, 2)
            force = DIRECTIONS[actions[i, e]] * state.accel[e, :n, None]
            return torch.where(state.moving[e, :n, None], force, 0.0)

        own = command(j - m)
        if f > 0:
            own = f * command(j - m - 1) + (1 - f) * own
        forces[e, :n] = own
    return forces


def _play_by_hand(task: Task, start: SwarmState, actions: torch.Tensor, delays) -> SwarmState:
    state = start.clone()
    for j in range(actions.shape[0]):
        physics_step(state, _hand_forces(task, state, actions, j, delays), task.obstacles_collide)
    return state


def _play_env(
    task: Task, start: SwarmState, actions: torch.Tensor, config: LatencyConfig, seed: int = 0
) -> BatchedSwarmEnv:
    env = BatchedSwarmEnv(task, start.num_envs, seed=seed, latency=config)
    env.state = start.clone()
    for a in actions:
        result = env.step(a)
        assert not result.done.any()  # no reset in the way of the comparison
    return env


SCENE_SHEEP = [(0.0, 0.0), (0.09, 0.02), (-0.5, 0.4)]  # the first two touch: contact forces
SCENE_FOOD = [(0.8, 0.8), (-0.8, -0.8), (0.8, -0.8)]


@pytest.mark.parametrize("delay", [1.0, 2.0])
def test_integer_delay_is_the_hand_stepped_physics_bit_for_bit(delay: float) -> None:
    task = FoodCollection(3, max_steps=0)
    start = food_scene(SCENE_SHEEP, SCENE_FOOD)
    actions = _actions(10, 1, 3)
    env = _play_env(task, start, actions, LatencyConfig(delay_ticks=(delay, delay)))
    hand = _play_by_hand(task, start, actions, [delay])
    assert torch.equal(env.state.pos, hand.pos) and torch.equal(env.state.vel, hand.vel)
    undelayed = _play_by_hand(task, start, actions, [0.0])
    assert not torch.equal(env.state.pos, undelayed.pos)


@pytest.mark.parametrize("delay", [0.5, 0.25, 1.5])
def test_fractional_delay_splits_the_step_where_the_command_arrives(delay: float) -> None:
    task = FoodCollection(3, max_steps=0)
    start = food_scene(SCENE_SHEEP, SCENE_FOOD)
    actions = _actions(10, 1, 3)
    env = _play_env(task, start, actions, LatencyConfig(delay_ticks=(delay, delay)))
    hand = _play_by_hand(task, start, actions, [delay])
    torch.testing.assert_close(env.state.pos, hand.pos, rtol=0, atol=1e-6)
    torch.testing.assert_close(env.state.vel, hand.vel, rtol=0, atol=1e-6)
    for whole in (math.floor(delay), math.ceil(delay)):  # neither neighbouring whole delay
        other = _play_by_hand(task, start, actions, [float(whole)])
        assert (env.state.pos - other.pos).abs().max() > 1e-4


def test_a_split_step_with_an_unchanged_command_is_an_ordinary_step() -> None:
    task = FoodCollection(3, max_steps=0)
    start = food_scene(SCENE_SHEEP, SCENE_FOOD)
    actions = _actions(1, 1, 3).expand(6, 1, 3)  # one command held
    env = _play_env(task, start, actions, LatencyConfig(delay_ticks=(0.5, 0.5)))
    hand = start.clone()
    physics_step(hand, _hand_forces(task, hand, actions, 0, [0.5]), False)  # half a command
    for j in range(1, 6):  # then whole steps of it, as without delay
        physics_step(hand, _hand_forces(task, hand, actions, j, [0.0]), False)
    torch.testing.assert_close(env.state.pos, hand.pos, rtol=0, atol=1e-6)


def test_per_episode_delays_from_a_range_each_env_its_own() -> None:
    task = FoodCollection(3, max_steps=0)
    config = LatencyConfig(delay_ticks=(0.0, 2.0))
    env = BatchedSwarmEnv(task, 6, seed=4, latency=config)
    delays = env.latency.delay.tolist()
    assert all(0.0 <= d <= 2.0 for d in delays) and len(set(delays)) == 6
    start = env.state.clone()
    actions = _actions(8, 6, 3)
    env = _play_env(task, start, actions, config, seed=4)  # seed 4's delays again
    assert env.latency.delay.tolist() == delays
    hand = _play_by_hand(task, start, actions, delays)
    torch.testing.assert_close(env.state.pos, hand.pos, rtol=0, atol=1e-6)


def test_delays_are_drawn_again_and_queues_emptied_at_reset() -> None:
    config = LatencyConfig(delay_ticks=(0.0, 2.0))
    env = BatchedSwarmEnv(FoodCollection(3, max_steps=3), 16, seed=1, latency=config)
    first = env.latency.delay.clone()
    for a in _actions(3, 16, 3):
        result = env.step(a)
    assert result.done.all()
    assert not torch.equal(env.latency.delay, first)
    assert (env.latency.queue == -1).all()


def test_the_prey_is_not_delayed() -> None:
    task = WolvesPredation(2, 1, 1, max_steps=0)
    start = wolves_scene([(-0.6, -0.6), (-0.5, -0.7)], [(0.3, 0.3)], [(0.0, -0.5)])
    actions = _actions(8, 1, 2)
    env = _play_env(task, start, actions, LatencyConfig(delay_ticks=(1.0, 1.0)))
    hand = _play_by_hand(task, start, actions, [1.0])
    assert torch.equal(env.state.pos, hand.pos)
    assert (env.state.pos[0, 2] - start.pos[0, 2]).abs().sum() > 0  # the sheep fled at once


@pytest.mark.parametrize("task", [FoodCollection((2, 4)), WolvesPredation(3, 2, 2)])
def test_no_latency_is_todays_env_bit_for_bit(task: Task) -> None:
    today = BatchedSwarmEnv(task, 8, seed=3)
    configured = BatchedSwarmEnv(task, 8, seed=3, latency=LatencyConfig())
    assert configured.latency is None
    n = today.state.num_learners
    for a in _actions(60, 8, n):  # through resets
        want, got = today.step(a), configured.step(a)
        assert torch.equal(want.reward, got.reward) and torch.equal(want.done, got.done)
        for name in ("self_state", "homogeneous", "adjacency", "non_agent"):
            assert torch.equal(getattr(want.observation, name), getattr(got.observation, name))
    assert torch.equal(today.state.pos, configured.state.pos)


def test_delay_zero_through_the_queue_is_todays_physics() -> None:
    """An active latency (dropped links) with no delay steps whole undelayed steps."""
    task = WolvesPredation(3, 1, 2)
    today = BatchedSwarmEnv(task, 8, seed=5)
    queued = BatchedSwarmEnv(task, 8, seed=5, latency=LatencyConfig(drop_vectors=0.5))
    assert queued.latency is not None
    for a in _actions(60, 8, 3):
        want, got = today.step(a), queued.step(a)
        assert torch.equal(want.reward, got.reward)
        assert torch.equal(want.observation.self_state, got.observation.self_state)
    assert torch.equal(today.state.pos, queued.state.pos)
    assert torch.equal(today.state.vel, queued.state.vel)


# --- dropped neighbour vectors -------------------------------------------------------------
def _full_adjacency(envs: int, n: int) -> torch.Tensor:
    return torch.ones(envs, n, n, dtype=torch.bool)


def test_dropped_links_keep_self_and_drop_at_rate_p() -> None:
    p, n = 0.3, 8
    own = torch.eye(n, dtype=torch.bool)
    mask = drop_links(_full_adjacency(4000, n), p, torch.Generator().manual_seed(0), own)
    assert mask[:, own].all()
    kept = mask[:, ~own].float().mean().item()
    assert kept == pytest.approx(1 - p, abs=0.005)  # 224000 links: std 0.001


def test_dropped_links_p_zero_is_identity_and_draws_are_seeded() -> None:
    adjacency = torch.rand(5, 6, 6, generator=torch.Generator().manual_seed(1)) > 0.3
    own = torch.eye(6, dtype=torch.bool)
    assert drop_links(adjacency, 0.0, torch.Generator(), own) is adjacency
    first = drop_links(adjacency, 0.5, torch.Generator().manual_seed(9), own)
    again = drop_links(adjacency, 0.5, torch.Generator().manual_seed(9), own)
    other = drop_links(adjacency, 0.5, torch.Generator().manual_seed(10), own)
    assert torch.equal(first, again) and not torch.equal(first, other)
    assert not (first & ~adjacency).any()  # only drops, never adds


def test_env_drops_only_interaction_links() -> None:
    env = BatchedSwarmEnv(FoodCollection(6), 32, seed=2, latency=LatencyConfig(drop_vectors=0.4))
    obs, exact = env.observe(), build_observations(env.state)
    assert torch.equal(obs.homogeneous, exact.homogeneous)  # perception is not messaging
    assert torch.equal(obs.self_state, exact.self_state)
    assert not (obs.adjacency & ~exact.adjacency).any()
    own = torch.eye(6, dtype=torch.bool).expand_as(exact.adjacency) & exact.adjacency
    assert obs.adjacency[own].all()
    assert 0.5 < obs.adjacency[~own & exact.adjacency].float().mean() < 0.7


def test_dropped_links_keep_self_among_k_nearest_slots() -> None:
    """With K nearest neighbours (issue 33, lever 1) a robot's own link is wherever its own
    index sits among its K slots: never dropped; the others drop at about p."""
    latency = LatencyConfig(drop_vectors=0.4)
    env = BatchedSwarmEnv(FoodCollection(8), 64, seed=2, latency=latency, neighbours_k=3)
    obs = env.observe()
    exact = build_observations(env.state, neighbours_k=3)
    assert obs.adjacency.shape == exact.adjacency.shape == (64, 8, 3)
    assert torch.equal(obs.neighbours, exact.neighbours)
    own = (exact.neighbours == torch.arange(8)[None, :, None]) & exact.adjacency
    assert own.sum(-1).eq(1).all()  # every robot holds itself in one slot
    assert obs.adjacency[own].all()
    assert not (obs.adjacency & ~exact.adjacency).any()
    assert 0.5 < obs.adjacency[~own & exact.adjacency].float().mean() < 0.7


# --- noisy poses ---------------------------------------------------------------------------
def test_pose_noise_changes_observations_not_the_true_state() -> None:
    task = FoodCollection(4)
    exact = BatchedSwarmEnv(task, 64, seed=6)
    noisy = BatchedSwarmEnv(task, 64, seed=6, latency=LatencyConfig(pose_noise=0.01))
    for a in _actions(20, 64, 4):
        want, got = exact.step(a), noisy.step(a)
        assert torch.equal(want.reward, got.reward)  # the physics and task see the true state
    assert torch.equal(exact.state.pos, noisy.state.pos)
    assert torch.equal(exact.state.vel, noisy.state.vel)
    error = got.observation.self_state[..., :2] - noisy.state.pos
    assert error.std().item() == pytest.approx(0.01, rel=0.1)
    torch.testing.assert_close(
        got.observation.self_state[..., 2:], want.observation.self_state[..., 2:]
    )


def test_velocity_noise_is_optional_and_separate() -> None:
    env = BatchedSwarmEnv(
        FoodCollection(4), 64, seed=6, latency=LatencyConfig(velocity_noise=0.05)
    )
    obs = env.step(_actions(1, 64, 4)[0]).observation
    assert torch.equal(obs.self_state[..., :2], env.state.pos)
    assert (obs.self_state[..., 2:4] - env.state.vel).std().item() == pytest.approx(0.05, rel=0.1)


def test_latency_options_are_checked() -> None:
    with pytest.raises(ValueError, match="delay_ticks"):
        LatencyConfig(delay_ticks=(2.0, 1.0))
    with pytest.raises(ValueError, match="drop_vectors"):
        LatencyConfig(drop_vectors=1.0)
    with pytest.raises(ValueError, match="noise"):
        LatencyConfig(pose_noise=-0.1)
    assert not LatencyConfig().active
    assert LatencyConfig.from_record(None) == LatencyConfig()
    config = LatencyConfig((0.0, 2.0), 0.1, 0.005, 0.0)
    assert LatencyConfig.from_record(config.record()) == config
