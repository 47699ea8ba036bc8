"""PPO's arithmetic as pure functions of plain tensors: GAE, the loss of eq. (5) and reward
scaling (sampling and log-probabilities are in spsp_policy.actions, beside the networks).
Nothing here knows about networks, simulators or arguments, so each piece can be checked
against numbers worked out by hand (tests/unit/test_ppo_math.py).

Shapes: T rollout steps, B environments, n agents per environment (padded; `mask` marks the
real ones), A actions.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


def gae(
    rewards: Tensor,
    values: Tensor,
    dones: Tensor,
    next_value: Tensor,
    next_done: Tensor,
    *,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalized advantage estimates and the returns they imply (advantages + values).

    rewards, values: [T, B, n]. dones: [T, B] bool, True where step t's observation begins a new
    episode (the step before it ended one), as in CleanRL. next_value [B, n] and next_done [B]
    are the value and done of the observation after the last step: they bootstrap the tail.
    """
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(rewards.shape[0])):
        if t == rewards.shape[0] - 1:
            nonterminal, next_values = (~next_done).float()[:, None], next_value
        else:
            nonterminal, next_values = (~dones[t + 1]).float()[:, None], values[t + 1]
        delta = rewards[t] + gamma * next_values * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        advantages[t] = last
    return advantages, advantages + values


class PPOLoss(NamedTuple):
    """The total loss of eq. (5) and its terms; approx_kl and clipfrac are diagnostics only."""

    total: Tensor
    policy: Tensor
    value: Tensor
    entropy: Tensor
    approx_kl: Tensor
    clipfrac: Tensor


def ppo_loss(
    logp: Tensor,
    entropy: Tensor,
    old_logp: Tensor,
    advantages: Tensor,
    values: Tensor,
    old_values: Tensor,
    returns: Tensor,
    mask: Tensor,
    semantic_loss: Tensor,
    *,
    clip_coef: float,
    clip_value: bool,
    vf_coef: float,
    pi_coef: float,
    ent_coef: float,
    ds_coef: float,
    adv_moments: tuple[Tensor, Tensor] | None = None,
    count: Tensor | None = None,
) -> PPOLoss:
    """Eq. (5): L = vf_coef L_V + pi_coef L_pi - ent_coef H + ds_coef L_ds, over a minibatch.

    Every tensor but semantic_loss (the scalar beta-VAE loss L_ds, 0 for TRANSFER) is one value
    per agent, [M, n]; `mask` (1 for a real agent, 0 for padding) restricts every mean to the
    real agents. The advantages are normalized over the minibatch's real agents here, so callers
    pass them raw. With clip_value, the value loss is clipped around old_values as in CleanRL.

    For one part of a minibatch split over shards, `adv_moments` (mean, std) and `count` (real
    agents) are the whole minibatch's: each term is then this part's share of the whole's, and
    the parts' losses sum to the loss of the whole minibatch.
    """
    log_ratio = logp - old_logp
    ratio = log_ratio.exp()
    if adv_moments is None:
        valid = mask.bool()
        adv_moments = advantages[valid].mean(), advantages[valid].std()
    adv = (advantages - adv_moments[0]) / (adv_moments[1] + 1e-8)
    loss_pi = masked_mean(
        torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip_coef, 1 + clip_coef)), mask, count
    )
    if clip_value:
        v_clipped = old_values + (values - old_values).clamp(-clip_coef, clip_coef)
        loss_v = 0.5 * masked_mean(
            torch.max((values - returns) ** 2, (v_clipped - returns) ** 2), mask, count
        )
    else:
        loss_v = 0.5 * masked_mean((values - returns) ** 2, mask, count)
    ent = masked_mean(entropy, mask, count)
    total = vf_coef * loss_v + pi_coef * loss_pi - ent_coef * ent + ds_coef * semantic_loss
    with torch.no_grad():
        approx_kl = masked_mean((ratio - 1) - log_ratio, mask, count)
        clipfrac = masked_mean(((ratio - 1).abs() > clip_coef).float(), mask, count)
    return PPOLoss(total, loss_pi, loss_v, ent, approx_kl, clipfrac)


def masked_mean(x: Tensor, mask: Tensor, count: Tensor | None = None) -> Tensor:
    """Mean of x over mask's 1s (padded agents count for nothing); 0 when the mask is empty.
    With `count` (the 1s of a larger mask, >= 1), the sum over this mask divided by it."""
    return (x * mask).sum() / (mask.sum().clamp_min(1) if count is None else count)


class RunningMeanStd:
    """Running variance of a stream (Welford, batched), for reward scaling."""

    def __init__(self, device: torch.device) -> None:
        self.mean = torch.zeros((), dtype=torch.float64, device=device)
        self.var = torch.ones((), dtype=torch.float64, device=device)
        self.count = torch.tensor(1e-4, dtype=torch.float64, device=device)

    def update(self, x: Tensor) -> None:
        x = x.double().flatten()
        if x.numel() == 0:
            return
        self.update_moments(x.mean(), x.var(unbiased=False), x.numel())

    def update_sums(self, count: Tensor, total: Tensor, square: Tensor) -> None:
        """Merge in a batch given by its count, sum and sum of squares (which add over ranks)."""
        mean = total / count
        self.update_moments(mean, (square / count - mean * mean).clamp_min(0.0), count)

    def scales(self, sums: Tensor) -> list[Tensor]:
        """Merge in T batches, sums [T, 3] as for update_sums, in order; for each, the reward
        scale sqrt(var + 1e-8) just after it (the same as T steps of update)."""
        out = []
        for row, count in zip(sums, sums[:, 0].tolist(), strict=True):
            if count:
                self.update_sums(*row)
            out.append(torch.sqrt(self.var + 1e-8))
        return out

    def update_moments(self, mean: Tensor, var: Tensor, n: Tensor | int) -> None:
        """Merge in a batch of n values with this mean and (biased) variance."""
        delta, total = mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def state(self) -> dict[str, Tensor]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load(self, state: dict[str, Tensor]) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]
