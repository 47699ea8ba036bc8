"""The PPO loop, in the manner of CleanRL's ppo.py: each update collects a rollout of plain
tensors, computes GAE, and optimizes eq. (5) over minibatches for a few epochs. The arithmetic
is in algorithm.py, checkpoints in checkpoint.py, the arguments in args.py.

Every agent shares one network; each agent's reward, value and advantage are its own.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from spsp_policy.networks import NetworkConfig, SwarmPolicy, build_network
from spsp_policy.policy_io import load_policy
from spsp_policy.ppo.algorithm import (
    RunningMeanStd,
    gae,
    log_prob_entropy,
    ppo_loss,
    sample_actions,
)
from spsp_policy.ppo.args import CHECKPOINT, Args, make_task, parse_args
from spsp_policy.ppo.checkpoint import StopRequest, load_checkpoint, save_checkpoint
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import Observation
from spsp_sim.runtime import configure_simulation_process


@dataclass
class Rollout:
    """num_steps x num_envs steps of experience, as [T, B, ...] tensors."""

    obs: Observation
    actions: Tensor
    logprobs: Tensor
    values: Tensor
    rewards: Tensor  # scaled when norm_reward
    dones: Tensor  # [T, B]: step t's observation begins an episode (see algorithm.gae)
    next_value: Tensor  # value of the observation after the last step, to bootstrap GAE
    finished: dict[str, Tensor]  # reward, length and success of the episodes that ended


def stack_observations(observations: list[Observation]) -> Observation:
    """[T] observations of [B, ...] into one of [T, B, ...]."""
    return Observation(
        **{
            f.name: torch.stack([getattr(o, f.name) for o in observations])
            for f in dataclasses.fields(Observation)
        }
    )


@dataclass
class Trainer:
    """A PPO run: the network, the optimizer, the simulator and the counters."""

    args: Args
    net: SwarmPolicy = field(init=False)
    optimizer: torch.optim.Optimizer = field(init=False)
    env: BatchedSwarmEnv = field(init=False)

    def __post_init__(self) -> None:
        args = self.args
        configure_simulation_process(args.threads)
        self.device = torch.device(args.device)
        torch.manual_seed(args.seed)
        self.task = make_task(args)
        self.curriculum = args.curriculum()
        self.stage = self.curriculum.stage(0)
        config = NetworkConfig(
            method=args.method, hidden=args.hidden, num_actions=self.task.num_actions
        )
        self.net = build_network(config).to(self.device)
        self.init_record: dict[str, Any] | None = None
        if args.init_from:
            loaded, record = load_policy(args.init_from, expect_method=args.method)
            if loaded.config != config:
                raise ValueError(
                    f"--init-from {args.init_from}: its network {loaded.config} differs from "
                    f"this run's {config}"
                )
            self.net.load_state_dict(loaded.state_dict())
            self.init_record = record
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=args.learning_rate, eps=1e-5)
        self.env = BatchedSwarmEnv(self.task, args.num_envs, self.device, seed=args.seed)
        self.next_obs = self.env.reset()
        n = self.env.state.num_learners
        self.next_done = torch.zeros(args.num_envs, dtype=torch.bool, device=self.device)
        self.return_rms = RunningMeanStd(self.device)
        self.discounted = torch.zeros(args.num_envs, n, dtype=torch.float64, device=self.device)
        self.update = 0
        self.env_steps = 0
        self.wall_seconds = 0.0
        self.history: list[dict[str, float]] = []
        self.saved_update = 0  # the update of the last checkpoint written or read

    @property
    def run_dir(self) -> Path:
        return Path(self.args.run_dir)

    def autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.args.bf16)

    def collect(self) -> Rollout:
        """One rollout of num_steps x num_envs with the current network."""
        args = self.args
        # the curriculum's stage is a function of env steps: a resumed run sees the same task
        self.stage = self.curriculum.stage(self.env_steps)
        observations, actions, logprobs, values, rewards, dones = [], [], [], [], [], []
        finished: dict[str, list[Tensor]] = {"reward": [], "length": [], "success": []}
        for _ in range(args.num_steps):
            obs = self.next_obs
            with torch.no_grad(), self.autocast():
                out = self.net(obs)
            action = sample_actions(out.logits.float())
            logp, _ = log_prob_entropy(out.logits.float(), action)
            result = self.env.step(action, self.stage)
            reward = result.reward.double()
            if args.norm_reward:
                self.discounted = self.discounted * args.gamma * (~result.done[:, None]) + reward
                self.return_rms.update(self.discounted[obs.agent_mask])
                reward = reward / torch.sqrt(self.return_rms.var + 1e-8)
            observations.append(obs)
            dones.append(self.next_done)
            actions.append(action)
            logprobs.append(logp)
            values.append(out.value.float())
            rewards.append(reward.float())
            self.next_obs, self.next_done = result.observation, result.done
            finished["reward"].append(result.episode_reward[result.done])
            finished["length"].append(result.episode_length[result.done])
            finished["success"].append(result.success[result.done])
        with torch.no_grad(), self.autocast():
            next_value = self.net(self.next_obs).value.float()
        return Rollout(
            obs=stack_observations(observations),
            actions=torch.stack(actions),
            logprobs=torch.stack(logprobs),
            values=torch.stack(values),
            rewards=torch.stack(rewards),
            dones=torch.stack(dones),
            next_value=next_value,
            finished={k: torch.cat(v).float() for k, v in finished.items()},
        )

    def optimize(self, rollout: Rollout, advantages: Tensor, returns: Tensor) -> dict[str, float]:
        """update_epochs epochs of minibatch steps on eq. (5); the mean of each loss term."""
        args = self.args
        flat = args.batch_env_steps

        def merge(x: Tensor) -> Tensor:  # [T, B, ...] -> [T * B, ...]: minibatches of steps
            return x.reshape(flat, *x.shape[2:])

        obs: Observation = rollout.obs.map(merge)
        actions, old_logp = merge(rollout.actions), merge(rollout.logprobs)
        advantages, returns = merge(advantages), merge(returns)
        old_values = merge(rollout.values)
        agents = obs.agent_mask.float()
        size = flat // args.num_minibatches
        stats: dict[str, list[float]] = {
            k: [] for k in ("loss_pi", "loss_v", "entropy", "loss_ds", "approx_kl", "clipfrac")
        }
        for _ in range(args.update_epochs):
            order = torch.randperm(flat, device=self.device)
            for start in range(0, flat, size):
                idx = order[start : start + size]
                mb_obs = obs.map(lambda x, idx=idx: x[idx])
                with self.autocast():
                    out = self.net(mb_obs, with_semantic_loss=args.ds_coef > 0)
                semantic_loss = out.semantic_loss.float()
                logp, entropy = log_prob_entropy(out.logits.float(), actions[idx])
                loss = ppo_loss(
                    logp, entropy, old_logp[idx], advantages[idx], out.value.float(),
                    old_values[idx], returns[idx], agents[idx], semantic_loss,
                    clip_coef=args.clip_coef, clip_value=args.clip_value, vf_coef=args.vf_coef,
                    pi_coef=args.pi_coef, ent_coef=args.ent_coef, ds_coef=args.ds_coef,
                )  # fmt: skip
                self.optimizer.zero_grad()
                loss.total.backward()
                nn.utils.clip_grad_norm_(self.net.parameters(), args.max_grad_norm)
                self.optimizer.step()
                stats["loss_pi"].append(loss.policy.item())
                stats["loss_v"].append(loss.value.item())
                stats["entropy"].append(loss.entropy.item())
                stats["loss_ds"].append(semantic_loss.item())
                stats["approx_kl"].append(loss.approx_kl.item())
                stats["clipfrac"].append(loss.clipfrac.item())
        return {k: sum(v) / len(v) for k, v in stats.items()}

    def train_one_update(self) -> dict[str, float]:
        """Collect, GAE, optimize: one PPO update, and its row of the history."""
        args = self.args
        if args.anneal_lr:
            frac = 1.0 - self.update / args.num_updates
            self.optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        start = time.perf_counter()
        rollout = self.collect()
        advantages, returns = gae(
            rollout.rewards, rollout.values, rollout.dones, rollout.next_value, self.next_done,
            gamma=args.gamma, lam=args.gae_lambda,
        )  # fmt: skip
        stats = self.optimize(rollout, advantages, returns)
        elapsed = time.perf_counter() - start
        self.update += 1
        self.env_steps += args.batch_env_steps
        self.wall_seconds += elapsed
        fin = rollout.finished
        stats.update(
            episodes=float(fin["reward"].numel()),
            episode_reward=float(fin["reward"].mean()) if fin["reward"].numel() else math.nan,
            episode_length=float(fin["length"].mean()) if fin["length"].numel() else math.nan,
            success_rate=float(fin["success"].mean()) if fin["success"].numel() else math.nan,
            env_steps_per_s=args.batch_env_steps / elapsed,
            env_steps=float(self.env_steps),
            wall_seconds=self.wall_seconds,
            learning_rate=self.optimizer.param_groups[0]["lr"],
            collision_penalty=self.task.collision_penalty * self.stage.collision_penalty_scale,
            prey_accel_scale=self.stage.prey_accel_scale,
        )
        self.history.append(
            {k: round(v, 6) if math.isfinite(v) else None for k, v in stats.items()}
        )
        return stats


def train(args: Args) -> Trainer:
    """Train, resuming from run_dir's checkpoint when there is one."""
    trainer = Trainer(args)
    checkpoint = trainer.run_dir / CHECKPOINT
    if checkpoint.exists():
        load_checkpoint(trainer, checkpoint)
    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(trainer.run_dir / "tb"))
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=args.num_updates, initial=trainer.update, unit="update")
    first = trainer.update
    with StopRequest() as stop:
        try:
            while trainer.update < args.num_updates and not stop.requested:
                if args.stop_after_updates and trainer.update - first >= args.stop_after_updates:
                    break
                stats = trainer.train_one_update()
                if writer is not None:
                    for key, value in stats.items():
                        if math.isfinite(value):
                            writer.add_scalar(f"train/{key}", value, trainer.env_steps)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        success=f"{stats['success_rate']:.2f}",
                        reward=f"{stats['episode_reward']:.2f}",
                        sps=f"{stats['env_steps_per_s']:.0f}",
                    )
                if trainer.update % args.checkpoint_every == 0:
                    save_checkpoint(trainer)
            if trainer.update != trainer.saved_update:
                save_checkpoint(trainer)
        finally:
            if writer is not None:
                writer.close()
            if bar is not None:
                bar.close()
    return trainer


def main(argv: list[str] | None = None) -> None:
    """`python -m spsp_policy.ppo [flags | --resume RUN_DIR]`."""
    train(parse_args(argv))
