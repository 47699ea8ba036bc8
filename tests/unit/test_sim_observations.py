"""Observation masking at D_O and D_I, padding, and agent counts that change."""

from __future__ import annotations

import torch
from sim_scenes import food_scene, wolves_scene

from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import build_observations
from spsp_sim.tasks import FoodCollection, WolvesPredation


def test_observation_radius_and_interaction_radius() -> None:
    # sheep 1 at 1.49 (seen), sheep 2 at 1.51 (not seen, but within D_I), sheep 3 at 2.01 (neither)
    sheep = [(-0.9, 0.0), (0.59, 0.0), (0.61, 0.0), (-0.9, 0.0)]
    state = food_scene(sheep, [(0.0, 0.9), (0.0, -0.9), (0.7, 0.7), (-0.65, 0.0)])
    state.pos[0, 3] = torch.tensor([-0.9, 0.0]) + torch.tensor([1.2, 1.6]) * 2.01 / 2.0
    obs = build_observations(state)
    assert obs.homogeneous_mask[0, 0].tolist() == [True, True, False, False]
    assert obs.adjacency[0, 0].tolist() == [True, True, True, False]
    # food at distance 0.9*sqrt(1+1)... : (0,0.9) is 1.27 away, (0.7,0.7) is 1.74, (-0.65,0) 0.25
    assert obs.non_agent_mask[0, 0].tolist() == [True, True, False, True]
    assert obs.heterogeneous.shape[2] == 0  # food collection has no other agents


def test_features_are_relative_and_padding_is_zero() -> None:
    state = wolves_scene([(0.0, 0.0), (0.5, 0.0), (-0.9, -0.9)], [(0.2, 0.3)], [(0.6, 0.6)])
    state.vel[0, 3] = torch.tensor([0.1, -0.2])
    state.pos[0, 2] = torch.tensor([0.9, 0.9])  # 1.27 from wolf 0: seen
    obs = build_observations(state)
    assert torch.allclose(obs.self_state[0, 0], torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0]))
    assert torch.allclose(obs.heterogeneous[0, 0, 0], torch.tensor([0.2, 0.3, 0.1, -0.2, 1.0]))
    assert torch.allclose(obs.non_agent[0, 0, 0], torch.tensor([0.6, 0.6, 0.0, 0.0, 1.0]))
    assert torch.allclose(obs.homogeneous[0, 0, 0], torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0]))
    far = wolves_scene([(-0.9, -0.9), (0.9, 0.9)], [(0.9, -0.9)], [])
    obs = build_observations(far)
    assert not obs.homogeneous_mask[0, 0, 1]
    assert torch.equal(obs.homogeneous[0, 0, 1], torch.zeros(C.ENTITY_FEATURES))


def test_caught_sheep_stay_visible_with_life_state_zero() -> None:
    state = wolves_scene([(0.0, 0.0), (0.5, 0.5), (-0.5, 0.5)], [(0.1, 0.0)], [])
    task = WolvesPredation(3, 1, 0)
    task.apply_outcome(state, task.outcome(state))
    obs = build_observations(state)
    assert obs.heterogeneous_mask[0, 0, 0]
    assert obs.heterogeneous[0, 0, 0, 4] == 0.0


def test_counts_differ_within_one_batch() -> None:
    env = BatchedSwarmEnv(FoodCollection((2, 6)), num_envs=64, seed=0)
    obs = env.observe()
    counts = obs.agent_mask.sum(-1)
    assert counts.min() == 2 and counts.max() == 6
    assert torch.equal(env.state.landmark_exists.sum(-1), counts)
    pad = ~obs.agent_mask
    assert not obs.homogeneous_mask[pad].any() and not obs.adjacency[pad].any()
    assert not obs.homogeneous_mask.transpose(1, 2)[pad].any()
    for _ in range(60):  # episodes reset with new counts; nothing assumes a fixed n
        result = env.step(torch.randint(0, 4, (64, 6)))
    assert (result.reward[~result.observation.agent_mask] == 0).all()


def test_an_agent_dropping_out_mid_episode_disappears_from_observations() -> None:
    env = BatchedSwarmEnv(WolvesPredation(4, 2, 2), num_envs=2, seed=1)
    env.step(torch.zeros(2, 4, dtype=torch.long))
    env.state.exists[0, 1] = False
    result = env.step(torch.zeros(2, 4, dtype=torch.long))
    obs = result.observation
    assert not obs.agent_mask[0, 1] and not obs.homogeneous_mask[0, :, 1].any()
    assert not obs.adjacency[0, :, 1].any() and result.reward[0, 1] == 0
    assert obs.agent_mask[1].all()
