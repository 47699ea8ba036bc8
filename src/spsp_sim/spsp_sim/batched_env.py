"""The training simulator: B environments of one task, stepped together as torch tensors.

Device-agnostic, seeded and deterministic: the same seed and actions give the same episodes.
Finished environments reset themselves; `step` reports the finished episodes' totals.
With a `LatencyConfig` (spsp_sim.latency) the commands act late and the observations come from
noisy poses with dropped neighbour links; without one (or an inactive one) nothing changes.
With `command_memory` c > 0 each learner's observation holds its own last c commands
(`spsp_sim.observations`), from the latency's command queue or, without latency, from the env's
own (`CommandQueue` both); c = 0 keeps none.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.latency import CommandQueue, Latency, LatencyConfig
from spsp_sim.observations import Observation, build_observations
from spsp_sim.physics import physics_step
from spsp_sim.tasks import REAL_TASK, StepOutcome, Task, TaskStage, mean_learner_reward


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


class BatchedSwarmEnv:
    """B environments of `task` on `device`, seeded with `seed`; episodes end when the task
    says so (`Task.episode_done`: success or its time limit). `latency`: command delay, dropped
    links and pose noise (None or inactive: none, today's env exactly). `neighbours_k`: the K of
    the observations (the policy's `NetworkConfig.neighbours_k`; 0: every entity in range).
    `command_memory`: how many of its own last commands each learner observes (the policy's
    `NetworkConfig.command_memory`; 0: none)."""

    def __init__(
        self,
        task: Task,
        num_envs: int,
        device: torch.device | str = "cpu",
        seed: int = 0,
        latency: LatencyConfig | None = None,
        neighbours_k: int = C.NEIGHBOURS_ALL,
        command_memory: int = 0,
    ) -> None:
        if command_memory < 0:
            raise ValueError(f"command_memory must be >= 0, got {command_memory}")
        self.task, self.num_envs = task, num_envs
        self.neighbours_k, self.command_memory = neighbours_k, command_memory
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.state = task.sample(num_envs, self.generator)
        self.latency: Latency | None = None
        n = self.state.num_learners
        # the learners' last commands, newest first: the latency's queue where there is one
        self.commands: CommandQueue | None = None
        if latency is not None and latency.active:
            self.latency = Latency(latency, num_envs, n, seed, self.device, command_memory)
            self.commands = self.latency.commands
        elif command_memory > 0:
            self.commands = CommandQueue(num_envs, command_memory, n, self.device)
        self._zero_totals()

    def _zero_totals(self) -> None:
        self.episode_reward = torch.zeros(self.num_envs, device=self.device)
        self.episode_captures = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def reset(self) -> Observation:
        self.state = self.task.sample(self.num_envs, self.generator)
        self._zero_totals()
        self._reset_commands(torch.arange(self.num_envs, device=self.device))
        return self.observe()

    def _reset_commands(self, envs: Tensor) -> None:
        """New episodes in `envs`: no command sent (and, with latency, fresh delays)."""
        if self.latency is not None:
            self.latency.reset(envs)
        elif self.commands is not None:
            self.commands.reset(envs)

    def recent_commands(self) -> Tensor | None:
        """[B, n, c] each learner's last c commands, newest first; None without memory."""
        if self.command_memory == 0 or self.commands is None:
            return None
        return self.commands.recent(self.command_memory)

    def observe(self) -> Observation:
        commands = self.recent_commands()
        if self.latency is not None:
            return self.latency.observe(self.state, self.neighbours_k, commands)
        return build_observations(self.state, neighbours_k=self.neighbours_k, commands=commands)

    def step_physics(self, actions: Tensor, stage: TaskStage = REAL_TASK) -> StepOutcome:
        """Advance every environment one step, without resetting finished ones."""
        actions = actions.to(self.device)
        if self.latency is not None:
            forces = self.latency.forces(self.task, self.state, actions, stage)
        else:
            forces = self.task.action_forces(self.state, actions, stage)
            if self.commands is not None:
                self.commands.push(actions)
        physics_step(self.state, forces, self.task.obstacles_collide)
        self.state.step += 1
        outcome = self.task.outcome(self.state, stage)
        self.task.apply_outcome(self.state, outcome)
        return outcome

    def step(self, actions: Tensor, stage: TaskStage = REAL_TASK) -> StepResult:
        """actions: [B, n] discrete action indices of the learner slots; `stage`: where a
        training curriculum has brought the task (evaluation uses the real task)."""
        outcome = self.step_physics(actions, stage)
        self.episode_reward += mean_learner_reward(self.state, outcome.reward)
        self.episode_captures += outcome.captures
        done = self.task.episode_done(self.state, outcome)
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
            self._reset_commands(envs)
        result.observation = self.observe()
        return result
