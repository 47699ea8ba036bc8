"""The training simulator: B environments of one task, stepped together as torch tensors.

Device-agnostic, seeded and deterministic: the same seed and actions give the same episodes.
Finished environments reset themselves; `step` reports the finished episodes' totals.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.observations import Observation, build_observations
from spsp_sim.physics import physics_step
from spsp_sim.state import SwarmState
from spsp_sim.tasks import StepOutcome, Task


@dataclass
class StepResult:
    """One step of every environment. Episode totals are valid where `done` is True."""

    observation: Observation  # after auto-reset of the finished environments
    reward: Tensor  # [B, n] per learner
    done: Tensor  # [B] bool, episode ended (success or time limit)
    success: Tensor  # [B] bool
    episode_reward: Tensor  # [B] sum over the episode of the mean learner reward
    episode_length: Tensor  # [B] steps
    episode_captures: Tensor  # [B] sheep caught during the episode


def mean_learner_reward(state: SwarmState, reward: Tensor) -> Tensor:
    """[B] the mean reward over the learners present (the paper's per-step reward)."""
    present = state.exists[:, : state.num_learners]
    return (reward * present).sum(-1) / present.sum(-1).clamp_min(1)


class BatchedSwarmEnv:
    """B environments of `task` on `device`, seeded with `seed`."""

    def __init__(
        self,
        task: Task,
        num_envs: int,
        device: torch.device | str = "cpu",
        seed: int = 0,
        max_steps: int = C.MAX_EPISODE_STEPS,
    ) -> None:
        self.task, self.num_envs, self.max_steps = task, num_envs, max_steps
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.state = task.sample(num_envs, self.generator)
        self._zero_totals()

    def _zero_totals(self) -> None:
        self.episode_reward = torch.zeros(self.num_envs, device=self.device)
        self.episode_captures = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def reset(self) -> Observation:
        self.state = self.task.sample(self.num_envs, self.generator)
        self._zero_totals()
        return self.observe()

    def observe(self) -> Observation:
        return build_observations(self.state)

    def step_physics(self, actions: Tensor) -> StepOutcome:
        """Advance every environment one step, without resetting finished ones."""
        forces = self.task.action_forces(self.state, actions.to(self.device))
        physics_step(self.state, forces, self.task.obstacles_collide)
        self.state.step += 1
        return self.task.outcome(self.state)

    def step(self, actions: Tensor) -> StepResult:
        """actions: [B, n] discrete action indices of the learner slots."""
        outcome = self.step_physics(actions)
        self.episode_reward += mean_learner_reward(self.state, outcome.reward)
        self.episode_captures += outcome.captures
        done = outcome.success | (self.state.step >= self.max_steps)
        result = StepResult(
            observation=None,  # type: ignore[arg-type] - set below, after the resets
            reward=outcome.reward,
            done=done,
            success=outcome.success,
            episode_reward=self.episode_reward.clone(),
            episode_length=self.state.step.clone(),
            episode_captures=self.episode_captures.clone(),
        )
        if done.any():
            envs = done.nonzero().squeeze(-1)
            self.state.assign(envs, self.task.sample(len(envs), self.generator))
            self.episode_reward[envs] = 0.0
            self.episode_captures[envs] = 0
        result.observation = self.observe()
        return result
