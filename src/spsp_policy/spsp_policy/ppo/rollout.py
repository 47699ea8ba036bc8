"""A rollout of plain tensors: the steps of one shard's environments, stacked as [T, E, ...],
flattened for the minibatches, and the statistics of the episodes that ended in it."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from spsp_policy.ppo.distributed import Dist
from spsp_sim.batched_env import StepResult
from spsp_sim.observations import Observation


@dataclass
class Rollout:
    """num_steps x E steps of experience (E: one shard's environments), as [T, E, ...]."""

    obs: Observation
    actions: Tensor
    logprobs: Tensor
    values: Tensor
    rewards: Tensor  # scaled when norm_reward
    dones: Tensor  # [T, E]: step t's observation begins an episode (see algorithm.gae)
    next_value: Tensor  # value of the observation after the last step, to bootstrap GAE
    finished: dict[str, Tensor]  # reward, length and success of the episodes that ended


@dataclass
class Step:
    """One step of one shard, before its reward is scaled."""

    obs: Observation
    done: Tensor  # whether obs begins an episode
    action: Tensor
    logprob: Tensor
    value: Tensor
    result: StepResult


@dataclass
class Batch:
    """A shard's rollout flattened to T * E samples, with its GAE, for the minibatches."""

    obs: Observation
    actions: Tensor
    old_logp: Tensor
    old_values: Tensor
    advantages: Tensor
    returns: Tensor
    agents: Tensor  # [T * E, n] float: 1 for a real agent

    @classmethod
    def of(cls, rollout: Rollout, advantages: Tensor, returns: Tensor) -> Batch:
        def merge(x: Tensor) -> Tensor:  # [T, E, ...] -> [T * E, ...]: minibatches of steps
            return x.reshape(x.shape[0] * x.shape[1], *x.shape[2:])

        obs = rollout.obs.map(merge)
        return cls(
            obs,
            merge(rollout.actions),
            merge(rollout.logprobs),
            merge(rollout.values),
            merge(advantages),
            merge(returns),
            obs.agent_mask.float(),
        )


def stack_steps(steps: list[Step], rewards: list[Tensor], next_value: Tensor) -> Rollout:
    """[T] steps of [E, ...] into one rollout of [T, E, ...]."""
    obs = Observation(
        **{
            f.name: torch.stack([getattr(s.obs, f.name) for s in steps])
            for f in dataclasses.fields(Observation)
        }
    )
    finished = {
        "reward": torch.cat([s.result.episode_reward[s.result.done] for s in steps]).float(),
        "length": torch.cat([s.result.episode_length[s.result.done] for s in steps]).float(),
        "success": torch.cat([s.result.success[s.result.done] for s in steps]).float(),
    }
    return Rollout(
        obs=obs,
        actions=torch.stack([s.action for s in steps]),
        logprobs=torch.stack([s.logprob for s in steps]),
        values=torch.stack([s.value for s in steps]),
        rewards=torch.stack(rewards),
        dones=torch.stack([s.done for s in steps]),
        next_value=next_value,
        finished=finished,
    )


def episode_stats(
    rollouts: list[Rollout],
    dist: Dist,
    device: torch.device,
    sizes: list[int] | None = None,
    mixed: tuple[int, ...] = (),
) -> dict[str, float]:
    """Count and means of the episodes that ended, over every shard of every rank (in float32,
    as single-process runs have always logged them); in a run that mixes sizes (`mixed`, with
    `sizes` each rollout's learner count) also each size's success rate, success_rate_n<N>,
    for a mixed run's overall rate says little about its largest size."""
    groups = sorted(set(mixed))
    sums = torch.zeros(1 + len(groups), 4, device=device)
    for i, r in enumerate(rollouts):
        reward, length, success = (r.finished[k] for k in ("reward", "length", "success"))
        count = reward.new_tensor(reward.numel())
        part = torch.stack([count, reward.sum(), length.sum(), success.sum()])
        sums[0] += part
        if groups:
            sums[1 + groups.index(sizes[i])] += part
    dist.all_reduce(sums)
    per_size = {
        f"success_rate_n{n}": (g[3] / g[0]).item() if g[0].item() else math.nan
        for n, g in zip(groups, sums[1:], strict=True)
    }
    if not sums[0, 0].item():
        return dict(
            episodes=0.0,
            episode_reward=math.nan,
            episode_length=math.nan,
            success_rate=math.nan,
            **per_size,
        )
    reward, length, success = (sums[0, 1:] / sums[0, 0]).tolist()
    return dict(
        episodes=sums[0, 0].item(),
        episode_reward=reward,
        episode_length=length,
        success_rate=success,
        **per_size,
    )
