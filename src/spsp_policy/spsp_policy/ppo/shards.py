"""Shards: the num_envs environments of a run as S slices, so that its results depend on S but
not on how many ranks share the work (any number that divides S, 1 included).

Each shard is a BatchedSwarmEnv of num_envs / S environments with its own generator (layouts
and auto-resets) and its own action-sampling generator, both seeded from (seed, shard) alone.
Whatever mixes environments is global: the minibatch permutation (torch's global RNG, the same
on every rank, over the flat index t * num_envs + env of all shards), reward scaling (the
running moments of every shard's discounted returns, summed over the ranks each step), the
advantage normalization and the masked means of eq. (5) (sums over every shard's part of a
minibatch, divided by its global counts) and the beta-VAE loss of SPSP (its noise drawn for the
whole minibatch, its L1 and KL divided by global counts). A rank computes each of its shards on
its own, as another rank would, then the ranks sum.

A single process defaults to one shard: the same path with S = 1. Runs from before shards
(policy.json without training.args.shards) seeded their environment with `seed` and sampled
actions from torch's global RNG; they resume on this path, but not bit for bit.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from spsp_policy import fused
from spsp_policy.networks import PolicyOutput, SwarmPolicy, entity_sequence
from spsp_policy.ppo.distributed import Dist
from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.latency import LatencyConfig
from spsp_sim.observations import Observation
from spsp_sim.tasks import Task


def stream_seed(seed: int, shard: int, stream: str) -> int:
    """The seed of one random stream of one shard: a function of the run's seed and the shard,
    never of the rank."""
    digest = hashlib.blake2b(f"{seed}/{shard}/{stream}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1  # manual_seed takes < 2**63


def local_shards(num_shards: int, dist: Dist) -> range:
    """The shards this rank steps: a contiguous block of num_shards / world."""
    per_rank = num_shards // dist.world
    return range(dist.rank * per_rank, (dist.rank + 1) * per_rank)


@dataclass
class Shard:
    """One slice of the environments, its random streams and its per-environment PPO state."""

    index: int
    env: BatchedSwarmEnv
    sampler: torch.Generator  # action sampling
    next_obs: Observation
    next_done: Tensor  # [E] bool
    discounted: Tensor  # [E, n] float64: the discounted return, for reward scaling

    @classmethod
    def make(
        cls,
        task: Task,
        num_envs: int,
        index: int,
        count: int,
        seed: int,
        device,
        latency: LatencyConfig | None = None,
        neighbours_k: int = C.NEIGHBOURS_ALL,
        command_memory: int = 0,
    ) -> Shard:
        sampler = torch.Generator(device=device)
        sampler.manual_seed(stream_seed(seed, index, "actions"))
        env = BatchedSwarmEnv(
            task,
            num_envs // count,
            device,
            seed=stream_seed(seed, index, "env"),
            latency=latency,
            neighbours_k=neighbours_k,
            command_memory=command_memory,
        )
        next_obs = env.reset()
        size, n = env.num_envs, env.state.num_learners
        done = torch.zeros(size, dtype=torch.bool, device=device)
        discounted = torch.zeros(size, n, dtype=torch.float64, device=device)
        return cls(index, env, sampler, next_obs, done, discounted)

    def state(self) -> dict[str, Any]:
        """The checkpoint's record of this shard, on the CPU (rank 0 writes every shard)."""
        latency = {} if self.env.latency is None else {"latency": self.env.latency.state_dict()}
        if self.env.latency is None and self.env.commands is not None:  # else in the latency's
            latency["commands"] = self.env.commands.queue.cpu()
        return {
            **latency,
            "env_state": {k: v.cpu() for k, v in self.env.state.tensors().items()},
            "env_totals": {
                "reward": self.env.episode_reward.cpu(),
                "captures": self.env.episode_captures.cpu(),
            },
            "env_generator": self.env.generator.get_state(),
            "sampler": self.sampler.get_state(),
            "next_done": self.next_done.cpu(),
            "discounted": self.discounted.cpu(),
        }

    def load(self, state: dict[str, Any]) -> None:
        device = self.env.device
        for name, value in state["env_state"].items():
            setattr(self.env.state, name, value.to(device))
        self.env.episode_reward = state["env_totals"]["reward"].to(device)
        self.env.episode_captures = state["env_totals"]["captures"].to(device)
        self.env.generator.set_state(state["env_generator"].cpu())
        if state.get("sampler") is not None:  # none from one-shard runs of before (global RNG)
            self.sampler.set_state(state["sampler"].cpu())
        self.next_done = state["next_done"].to(device)
        self.discounted = state["discounted"].to(device)
        if self.env.latency is not None:  # before observe: it draws the same noise again
            self.env.latency.load_state_dict(state["latency"])
        elif self.env.commands is not None:  # the command memory's last commands
            self.env.commands.queue = state["commands"].to(device)
        self.next_obs = self.env.observe()


def split_minibatch(
    idx: Tensor, shards: list[Shard], num_envs: int
) -> list[tuple[Tensor, Tensor]]:
    """Each local shard's part of a global minibatch: its rows (flat indices into the shard's
    own rollout) and their positions in the minibatch, in the minibatch's order."""
    size = shards[0].env.num_envs
    env = idx % num_envs
    owner = env // size
    parts = []
    for shard in shards:
        mine = owner == shard.index
        rows = (idx[mine] // num_envs) * size + env[mine] % size
        parts.append((rows, mine.nonzero().squeeze(-1)))
    return parts


def moment_sums(samples: list[Tensor]) -> Tensor:
    """[count, sum, sum of squares] of all the values in `samples`, in float64: sums over
    shards and ranks add up to the whole's (RunningMeanStd.update_sums)."""
    sums = torch.zeros(3, dtype=torch.float64, device=samples[0].device)
    for x in samples:
        x = x.double().flatten()
        sums += torch.stack([x.new_tensor(x.numel()), x.sum(), (x * x).sum()])
    return sums


def normalizer_terms(agents: Tensor, advantages: Tensor, obs: Observation) -> Tensor:
    """Per sample [N, 4]: its agents, the sum and the sum of squares of their advantages, and
    the entity slots they observe (the beta-VAE's L1 count), for `minibatch_norms`."""
    present = agents.double()
    adv = advantages.double() * present
    entity_mask = torch.cat([mask for _, mask in obs.groups()], dim=-1)  # as entity_sequence's
    entities = (entity_mask & obs.agent_mask[..., None]).sum((-1, -2)).double()
    return torch.stack([present.sum(-1), adv.sum(-1), (adv * adv).sum(-1), entities], dim=-1)


@dataclass
class MinibatchNorms:
    """A global minibatch's counts and advantage moments, the same on every rank."""

    agents: Tensor  # real agents in the minibatch (the masked means' denominator)
    adv_mean: Tensor
    adv_std: Tensor  # unbiased, as torch.std
    entities: Tensor  # entity slots observed by those agents (the L1 denominator)


def epoch_norms(
    terms: list[Tensor], parts: list[list[tuple[Tensor, Tensor]]], dist: Dist
) -> list[MinibatchNorms]:
    """Each minibatch's normalizers (parts: per minibatch, its part of each local shard): the
    `normalizer_terms` of its rows summed over every shard of every rank, in one all_reduce
    for the epoch."""
    zero = torch.zeros(4, dtype=torch.float64, device=terms[0].device)
    sums = torch.stack(
        [sum((t[rows].sum(0) for t, (rows, _) in zip(terms, p, strict=True)), zero) for p in parts]
    )
    norms = []
    for count, total, square, entities in dist.all_reduce(sums):
        mean = total / count.clamp_min(1)
        var = (square - count * mean * mean) / (count - 1).clamp_min(1)
        std = var.clamp_min(0).sqrt()
        norms.append(
            MinibatchNorms(count.clamp_min(1).float(), mean.float(), std.float(), entities.float())
        )
    return norms


def forward_encoded(net: SwarmPolicy, obs: Observation) -> tuple[PolicyOutput, dict]:
    """net(obs) without the semantic loss, and the encoding that `semantic_part` needs."""
    encoded = net.encode(obs)
    h = net.interact_batched(encoded["message"], obs.adjacency, obs.neighbours)
    logits, value = net.heads(h)
    return PolicyOutput(logits, value, logits.new_zeros(()), encoded["message"]), encoded


def semantic_part(
    net: SwarmPolicy, obs: Observation, encoded: dict, noise: Tensor, norms: MinibatchNorms
) -> Tensor:
    """This part's share of the minibatch's beta-VAE loss L_ds (networks.vae_loss, with the
    same decoder sum, fused.decoder_l1): L1 and KL summed here and divided by the global
    counts, so that the parts add up to the whole.

    `noise` [m, n, K] is this part's rows of the reparameterization noise drawn for the whole
    minibatch; networks.SPSPNetwork.semantic_loss draws its own per call instead.
    """
    mu, logvar = encoded["z_disentangled"], encoded["z_logvar"]
    agents = obs.agent_mask
    z = mu + noise * torch.exp(0.5 * logvar)
    target, mask = entity_sequence(obs)
    z, mu, logvar = z[agents], mu[agents], logvar[agents]
    target, mask = target[agents], mask[agents]
    if z.shape[0] == 0 or target.shape[1] == 0:
        return z.new_zeros(())
    l1_sum = fused.decoder_l1(z, target, mask, net.decoder, net.reconstruct)
    l1 = l1_sum / (norms.entities * target.shape[-1]).clamp_min(1)
    kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).sum() / norms.agents
    return l1 + net.config.beta * kl
