"""The PPO loop, in the manner of CleanRL's ppo.py: `Trainer.train_one_update` reads one update
top to bottom (the rollout, GAE, epochs of minibatches, the loss of eq. (5), the optimizer step);
`train` runs updates and checkpoints. The arithmetic is in algorithm.py, checkpoints in
checkpoint.py, the arguments in args.py; the shards of the environments and their global
normalizers in shards.py, the ranks in distributed.py.

Every agent shares one network; each agent's reward, value and advantage are its own. The
num_envs environments are S shards (one by default in a single process), each stepped by one
rank; every minibatch is one of the global batch, its normalizers summed over every shard.

Over 400 lines because the update is kept in one function, as CleanRL's loop is.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from spsp_policy.actions import log_prob_entropy, sample_actions
from spsp_policy.networks import NetworkConfig, SPSPNetwork, SwarmPolicy, build_network
from spsp_policy.policy_io import finite_or_none, load_policy
from spsp_policy.ppo.algorithm import PPOLoss, RunningMeanStd, gae, ppo_loss
from spsp_policy.ppo.args import CHECKPOINT, Args, make_task, parse_args
from spsp_policy.ppo.checkpoint import (
    CheckpointWriteError,
    StopRequest,
    load_checkpoint,
    save_checkpoint,
    saved_shards,
)
from spsp_policy.ppo.distributed import (
    Dist,
    auto_ranks,
    end_rank,
    launch,
    under_torchrun,
    with_shards,
)
from spsp_policy.ppo.rollout import Batch, Rollout, Step, episode_stats, stack_steps
from spsp_policy.ppo.shards import (
    MinibatchNorms,
    Shard,
    epoch_norms,
    forward_encoded,
    local_shards,
    moment_sums,
    normalizer_terms,
    semantic_part,
    split_minibatch,
)
from spsp_sim import constants as C
from spsp_sim.runtime import configure_simulation_process, native_bf16

LOSS_TERMS = ("loss_pi", "loss_v", "entropy", "loss_ds", "approx_kl", "clipfrac")
LOSS_COEFS = ("clip_coef", "clip_value", "vf_coef", "pi_coef", "ent_coef", "ds_coef")  # Args'


@dataclass
class Trainer:
    """A PPO run, or one rank's share of it: the network, the optimizer, the shards of the
    simulator this rank steps, and the counters."""

    args: Args
    dist: Dist = field(default_factory=Dist)
    net: SwarmPolicy = field(init=False)
    optimizer: torch.optim.Optimizer = field(init=False)

    def __post_init__(self) -> None:
        self.args = args = with_shards(self.args, self.dist.world, None)
        configure_simulation_process(args.threads)
        self.device = self.dist.device(args.device)
        # bf16 where the hardware has it: a run may resume on another machine
        self.bf16 = args.bf16 and native_bf16(self.device)
        torch.manual_seed(args.seed)
        self.task = make_task(args)
        self.curriculum = args.curriculum()
        self.stage = self.curriculum.stage(0)
        config = NetworkConfig.for_method(
            args.method,
            hidden=args.hidden,
            num_actions=self.task.num_actions,
            neighbours_k=args.neighbours_k or None,  # 0: the method's (spsp-rt: 8), else all
            command_memory=args.command_memory,
        )
        self.net = build_network(config).to(self.device)
        self.init_record: dict[str, Any] | None = None
        if args.init_from:
            loaded, record = load_policy(args.init_from)  # a fitting network: load_weights_into
            load_weights_into(self.net, loaded, args.init_from)
            self.init_record = record
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=args.learning_rate, eps=1e-5)
        # what a critic warm-up leaves still: all but the critic's head (the trunk is shared)
        head = {id(p) for p in self.net.critic.parameters()}
        self.trunk = [p for p in self.net.parameters() if id(p) not in head]
        k = self.net.config.neighbours_k  # --neighbours-k, or the method's (spsp-rt: 8)
        memory = self.net.config.command_memory  # the method's (spsp-rt) or --command-memory
        self.sizes = args.shard_sizes()  # each shard's learner count (every shard of every rank)
        tasks = {n: make_task(args, n) for n in set(self.sizes)}
        self.shards = [
            Shard.make(
                tasks[self.sizes[s]],
                args.num_envs,
                s,
                args.shards,
                args.seed,
                self.device,
                args.latency(),
                k,
                memory,
            )
            for s in local_shards(args.shards, self.dist)
        ]
        self.return_rms = RunningMeanStd(self.device)
        self.update = 0
        self.env_steps = 0
        self.wall_seconds = 0.0
        self.history: list[dict[str, float | None]] = []
        self.saved_update = 0  # the update of the last checkpoint written or read

    @property
    def run_dir(self) -> Path:
        return Path(self.args.run_dir)

    def autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    def train_one_update(self) -> dict[str, float]:
        """One PPO update, and its row of the history: a rollout of every local shard, GAE,
        update_epochs epochs of minibatches of the global batch (every shard of every rank),
        each one optimizer step on eq. (5)."""
        args = self.args
        if args.anneal_lr:
            frac = 1.0 - self.update / args.num_updates
            self.optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        start = time.perf_counter()

        # the rollout: num_steps steps of each local shard's environments, rewards scaled
        rollouts = self.collect()

        # advantages and returns (GAE), per shard, flattened to one sample per env step
        batches = []
        for shard, r in zip(self.shards, rollouts, strict=True):
            advantages, returns = gae(
                r.rewards,
                r.values,
                r.dones,
                r.next_value,
                shard.next_done,
                gamma=args.gamma,
                lam=args.gae_lambda,
            )
            batches.append(Batch.of(r, advantages, returns))

        # epochs of minibatches: a permutation of the global batch (the same on every rank),
        # each minibatch split into its local shards' parts, its normalizers global
        flat = args.batch_env_steps
        size = flat // args.num_minibatches
        terms = [normalizer_terms(b.agents, b.advantages, b.obs) for b in batches]
        # L_ds for every SPSP network (spsp and its variants: spsp-skip, spsp-rt, ...)
        with_vae = isinstance(self.net, SPSPNetwork) and args.ds_coef > 0
        # the noise covers the largest shard's learners, alike on every rank whatever it steps
        slots, factors = max(self.sizes), self.net.config.factors
        stats: dict[str, list[float]] = {k: [] for k in LOSS_TERMS}
        for _ in range(args.update_epochs):
            order = torch.randperm(flat, device=self.device)
            minibatches = [order[i : i + size] for i in range(0, flat, size)]
            parts = [split_minibatch(idx, self.shards, args.num_envs) for idx in minibatches]
            norms = epoch_norms(terms, parts, self.dist)  # the epoch's in one all_reduce
            for idx, mb_parts, mb_norms in zip(minibatches, parts, norms, strict=True):
                noise = None  # the beta-VAE's, for the whole minibatch, alike on every rank
                if with_vae:
                    noise = torch.randn(len(idx), slots, factors, device=self.device)

                # the loss of each local part, its gradients summed over the parts
                self.optimizer.zero_grad()
                total = torch.zeros(len(LOSS_TERMS), device=self.device)
                for batch, (rows, positions) in zip(batches, mb_parts, strict=True):
                    if rows.numel() == 0:
                        continue
                    n = batch.agents.shape[-1]
                    part_noise = None if noise is None else noise[positions, :n]
                    loss, semantic_loss = self.part_loss(batch, rows, part_noise, mb_norms)
                    loss.total.backward()
                    values = (loss.policy, loss.value, loss.entropy, semantic_loss)
                    total += torch.stack([*values, loss.approx_kl, loss.clipfrac]).detach()

                if self.update < args.critic_warmup_updates:  # the critic's head alone
                    for param in self.trunk:
                        param.grad = None
                # the step: gradients summed over the ranks, clipped as one global gradient
                self.dist.all_reduce_grads(self.net.parameters(), total)
                nn.utils.clip_grad_norm_(self.net.parameters(), args.max_grad_norm)
                self.optimizer.step()
                for key, value in zip(LOSS_TERMS, total.tolist(), strict=True):
                    stats[key].append(value)

        elapsed = time.perf_counter() - start
        self.update += 1
        self.env_steps += args.batch_env_steps
        self.wall_seconds += elapsed
        row = {k: sum(v) / len(v) for k, v in stats.items()}  # each loss term's mean
        sizes = [self.sizes[shard.index] for shard in self.shards]
        row.update(episode_stats(rollouts, self.dist, self.device, sizes, self.args.mix_sizes))
        row.update(
            env_steps_per_s=args.batch_env_steps / elapsed,
            bf16=float(self.bf16),  # which precision each part of a run trained in
            env_steps=float(self.env_steps),
            wall_seconds=self.wall_seconds,
            learning_rate=self.optimizer.param_groups[0]["lr"],
            collision_penalty=self.task.collision_penalty * self.stage.collision_penalty_scale,
            prey_accel_scale=self.stage.prey_accel_scale,
        )
        self.history.append({k: finite_or_none(round(v, 6)) for k, v in row.items()})
        return row

    def collect(self) -> list[Rollout]:
        """One rollout of num_steps x E per local shard with the current network. Rewards are
        scaled by the running std of the discounted return of every environment, merged in at
        the end from every step's moments summed over the ranks in one all_reduce (the ranks
        need not step in lockstep)."""
        args = self.args
        # the curriculum's stage is a function of env steps: a resumed run sees the same task
        self.stage = self.curriculum.stage(self.env_steps)
        steps: list[list[Step]] = [[] for _ in self.shards]
        rewards: list[list[Tensor]] = [[] for _ in self.shards]
        moments = []  # per step: [count, sum, sum of squares] of this rank's discounted returns
        for _ in range(args.num_steps):
            returns = []
            for shard, s, r in zip(self.shards, steps, rewards, strict=True):
                step = self.act(shard)
                reward = step.result.reward.double()
                if args.norm_reward:
                    returns.append(self.discount(shard, step, reward))
                s.append(step)
                r.append(reward)
                shard.next_obs, shard.next_done = step.result.observation, step.result.done
            if args.norm_reward:
                moments.append(moment_sums(returns))
        if moments:
            scales = self.return_rms.scales(self.dist.all_reduce(torch.stack(moments)))
            rewards = [[x / scale for x, scale in zip(r, scales, strict=True)] for r in rewards]
        rewards = [[x.float() for x in r] for r in rewards]
        rollouts = []
        for shard, s, r in zip(self.shards, steps, rewards, strict=True):
            with torch.no_grad(), self.autocast():
                next_value = self.net(shard.next_obs).value.float()
            rollouts.append(stack_steps(s, r, next_value))
        return rollouts

    def act(self, shard: Shard) -> Step:
        """One step of a shard's environments with actions sampled from the current network."""
        obs = shard.next_obs
        with torch.no_grad(), self.autocast():
            out = self.net(obs)
        action = sample_actions(out.logits.float(), shard.sampler)
        logp, _ = log_prob_entropy(out.logits.float(), action)
        result = shard.env.step(action, self.stage)
        return Step(obs, shard.next_done, action, logp, out.value.float(), result)

    def discount(self, shard: Shard, step: Step, reward: Tensor) -> Tensor:
        """The real agents' discounted returns after this step, for reward scaling."""
        running = ~step.result.done[:, None]
        shard.discounted = shard.discounted * self.args.gamma * running + reward
        return shard.discounted[step.obs.agent_mask]

    def part_loss(
        self, batch: Batch, rows: Tensor, noise: Tensor | None, norms: MinibatchNorms
    ) -> tuple[PPOLoss, Tensor]:
        """Eq. (5) on one shard's part of a minibatch (its `rows`), with the minibatch's global
        normalizers: this part's share of the whole minibatch's loss; and its L_ds."""
        mb_obs = batch.obs.map(lambda x: x[rows])
        with self.autocast():
            out, encoded = forward_encoded(self.net, mb_obs)
            semantic_loss = out.semantic_loss
            if noise is not None:
                semantic_loss = semantic_part(self.net, mb_obs, encoded, noise, norms)
        semantic_loss = semantic_loss.float()
        logp, entropy = log_prob_entropy(out.logits.float(), batch.actions[rows])
        loss = ppo_loss(
            logp,
            entropy,
            batch.old_logp[rows],
            batch.advantages[rows],
            out.value.float(),
            batch.old_values[rows],
            batch.returns[rows],
            batch.agents[rows],
            semantic_loss,
            **{name: getattr(self.args, name) for name in LOSS_COEFS},
            adv_moments=(norms.adv_mean, norms.adv_std),
            count=norms.agents,
        )
        return loss, semantic_loss


def train(args: Args) -> Trainer:
    """Train, resuming from run_dir's checkpoint when there is one. Under torchrun (or the
    launcher) this is one rank's part: every rank calls it with the same arguments."""
    dist = Dist.from_environment(args.device)
    checkpoint = Path(args.run_dir) / CHECKPOINT
    trainer = Trainer(with_shards(args, dist.world, saved_shards(checkpoint)), dist)
    if checkpoint.exists():
        load_checkpoint(trainer, checkpoint)
    if args.bf16 and not trainer.bf16 and dist.main:  # said before the progress bar draws
        print(
            f"{trainer.device.type} without native bfloat16 matmuls: training in float32",
            flush=True,
        )
    if dist.main:  # a folder that cannot be made is said now, not after the first updates
        try:
            trainer.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            message = f"cannot make the run folder {trainer.run_dir} ({err})"
            raise CheckpointWriteError(message) from err
    writer = None
    if args.tensorboard and dist.main:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(trainer.run_dir / "tb"))
    bar = None
    if args.progress and dist.main:
        from tqdm import tqdm

        bar = tqdm(total=args.num_updates, initial=trainer.update, unit="update")
    first = trainer.update
    with StopRequest() as stop:
        try:
            # every rank stops after the same update: a signal may reach only some of them
            while trainer.update < args.num_updates and not dist.any(
                stop.requested, trainer.device
            ):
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


def _train_or_exit(args: Args) -> None:
    """train(), with a checkpoint that could not be written said in one line, not a trace."""
    try:
        train(args)
    except CheckpointWriteError as err:
        raise SystemExit(f"error: {err}") from err


def main(argv: list[str] | None = None) -> None:
    """`python -m spsp_policy.ppo [flags | --resume RUN_DIR]`: under torchrun, this rank's
    part; otherwise --ranks processes (default: one per core, at most 2) or this one alone."""
    args = parse_args(argv)
    if under_torchrun():
        if args.ranks and args.ranks != Dist.from_environment(args.device).world:
            raise SystemExit(f"error: --ranks {args.ranks}, but torchrun started other ranks")
        _train_or_exit(args)
        end_rank()
    saved = saved_shards(Path(args.run_dir) / CHECKPOINT)
    ranks = auto_ranks(args, saved)
    try:
        with_shards(args, ranks, saved)  # refuse a bad split here, not in every rank
    except ValueError as err:
        raise SystemExit(f"error: {err}") from err
    if ranks == 1:
        _train_or_exit(args)
    else:
        launch(args, ranks, train)


def load_weights_into(net: SwarmPolicy, loaded: SwarmPolicy, source: str) -> None:
    """`loaded`'s weights into `net` (--init-from): the same network, but for K (which sets no
    parameter: a policy trained with all neighbours may start a K run, spsp-skip's may start
    spsp-rt's), for the zero-force action (`--noop-action`) that `net` may add after the four
    moves, and for a longer command memory (`--command-memory`, spsp-rt's 2 from spsp-skip's
    none). The new action's actor row keeps its initial, near-zero weights, so the policy starts
    as `loaded`'s with a fifth choice it has yet to learn to use; the weights of the commands
    `loaded` did not remember start at zero, so the policy starts as `loaded`'s exactly (the
    same logits, whatever the commands), and learns to read them."""
    memory = net.config.command_memory
    config = replace(loaded.config, neighbours_k=net.config.neighbours_k)
    if type(loaded) is type(net):  # a variant of the same network: its settings decide below
        config = replace(config, method=net.config.method)
    grows = config.num_actions == C.NUM_ACTIONS and net.config.num_actions > C.NUM_ACTIONS
    remembers = config.command_memory <= memory
    if (
        replace(config, num_actions=net.config.num_actions, command_memory=memory) != net.config
        or (config.num_actions != net.config.num_actions and not grows)
        or not remembers
    ):
        raise ValueError(
            f"--init-from {source}: its network {loaded.config} differs from this run's "
            f"{net.config}"
        )
    state = loaded.state_dict()
    mine = net.state_dict()
    if grows:
        for name in ("actor.weight", "actor.bias"):
            grown = mine[name].clone()
            grown[: C.NUM_ACTIONS] = state[name]
            state[name] = grown
    for name in net.command_weights():  # the older commands' columns, newest first: zero
        grown = torch.zeros_like(mine[name])
        if name in state:
            grown[:, : state[name].shape[1]] = state[name]
        state[name] = grown
    net.load_state_dict(state)
