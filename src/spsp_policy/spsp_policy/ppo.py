"""PPO for swarm policies (SPSP or TRANSFER) on the batched simulator, in one readable file.

In the manner of CleanRL's ppo.py: a dataclass of arguments, a rollout buffer of plain tensors,
GAE, clipped surrogate, one loop. Every agent shares one network; each agent's reward, value and
advantage are its own. The total loss is eq. (5) of the paper:

    L = 0.5 L_V + 1 L_pi - 0.01 H + 0.01 L_ds

Runs checkpoint at update boundaries and resume exactly (same parameters, optimizer, RNG and
simulator state), so one run may span several sessions. `--init-from` starts from earlier
weights: the curriculum by model reload (food n = 3 -> 6 -> 12 ..., wolves (3, 1) -> (6, 2) ...).

    python -m spsp_policy.ppo --method spsp --task food --n-agents 3 --run-dir runs/spsp-food-3
    python -m spsp_policy.ppo --resume runs/spsp-food-3     # continue it, in a later session
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from spsp_policy.networks import NetworkConfig, SwarmPolicy, build_network
from spsp_policy.policy_io import load_policy, save_policy
from spsp_sim import constants as C
from spsp_sim import tasks
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import Observation
from spsp_sim.runtime import configure_simulation_process
from spsp_sim.tasks import Task

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.safetensors"


@dataclass
class Args:
    """Training arguments. Every field is a command-line flag (--num-envs, --init-from, ...)."""

    method: str = "spsp"
    """network: spsp or transfer"""
    task: str = "food"
    """food (sheep food collection) or wolves (wolves predation)"""
    n_agents: int = 3
    """learners: sheep in food collection, wolves in predation"""
    n_sheep: int = 1
    """wolves task: prey sheep (m)"""
    n_obstacles: int = 2
    """wolves task: obstacles (l)"""
    seed: int = 1
    """seeds the simulator, the network initialization and the sampling"""
    total_env_steps: int = 2_000_000
    """environment steps to train for (one step of one environment, all its agents)"""
    num_envs: int = 32
    """parallel environments per rollout"""
    num_steps: int = 128
    """steps per environment per rollout (32 x 128 = 4096 per update, as in the paper)"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    anneal_lr: bool = True
    """decay the learning rate linearly to 0 over total_env_steps"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    num_minibatches: int = 4
    """minibatches per epoch (split over environment steps, each with all its agents)"""
    update_epochs: int = 4
    """optimization epochs per rollout"""
    clip_coef: float = 0.2
    """PPO ratio clipping"""
    clip_value: bool = True
    """clip the value update as CleanRL does"""
    vf_coef: float = 0.5
    """beta_1 of eq. (5): value loss weight"""
    pi_coef: float = 1.0
    """beta_2 of eq. (5): policy loss weight"""
    ent_coef: float = 0.01
    """beta_3 of eq. (5): entropy bonus weight"""
    ds_coef: float = 0.01
    """beta_4 of eq. (5): disentangled semantic (beta-VAE) loss weight; SPSP only"""
    max_grad_norm: float = 0.5
    """gradient norm limit"""
    norm_reward: bool = True
    """scale rewards by the running std of the discounted return"""
    collision_penalty_start: float = 1.0
    """curriculum: the training collision penalty starts at this fraction of the task's
    (constants.COLLISION_PENALTY) and ramps linearly to all of it over curriculum_env_steps;
    1.0 is no curriculum. Evaluation always uses the full penalty"""
    prey_accel_start: float = 1.0
    """curriculum, wolves task: the prey's escape starts with this fraction of its acceleration
    (so of its speed) and ramps linearly to all of it over curriculum_env_steps"""
    curriculum_env_steps: int = 0
    """env steps, counted from this run's start, over which the curricula ramp to the real task"""
    hidden: int = 128
    """hidden size of the network"""
    init_from: str | None = None
    """policy file to start from (curriculum by model reload)"""
    run_dir: str = "runs/default"
    """where checkpoints, TensorBoard logs and the policy go"""
    checkpoint_every: int = 5
    """updates between checkpoints (one is also written at the end, and on SIGINT/SIGTERM)"""
    stop_after_updates: int = 0
    """updates to run in this invocation, then checkpoint and exit (0: until total_env_steps)"""
    threads: int = 1
    """torch intra-op threads (1: other processes on a 2-core machine cannot stall it)"""
    device: str = "cpu"
    """torch device"""
    bf16: bool = True
    """bfloat16 matmuls through torch.autocast in rollouts and updates (about 2x faster on CPUs
    with AMX, such as these); losses, softmaxes and the optimizer stay float32"""
    progress: bool = True
    """show a progress bar"""
    tensorboard: bool = True
    """write TensorBoard scalars to run_dir/tb"""

    def __post_init__(self) -> None:
        for name in ("collision_penalty_start", "prey_accel_start"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.curriculum_env_steps < 0:
            raise ValueError(f"curriculum_env_steps must be >= 0, got {self.curriculum_env_steps}")
        if self.task != "wolves" and self.prey_accel_start != 1.0:
            raise ValueError("prey_accel_start applies to the wolves task only")

    @property
    def batch_env_steps(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        return max(1, self.total_env_steps // self.batch_env_steps)


def make_task(args: Args) -> Task:
    return tasks.make_task(args.task, args.n_agents, args.n_sheep, args.n_obstacles)


def task_record(args: Args) -> dict[str, Any]:
    record: dict[str, Any] = {"name": args.task, "n_agents": args.n_agents}
    if args.task == "wolves":
        record.update(n_sheep=args.n_sheep, n_obstacles=args.n_obstacles)
    return record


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
        mean, var, n = x.mean(), x.var(unbiased=False), x.numel()
        delta, total = mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def state(self) -> dict[str, Tensor]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load(self, state: dict[str, Tensor]) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]


def sample_actions(logits: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Categorical sample [B, n] from logits [B, n, A]."""
    probs = torch.softmax(logits, dim=-1)
    flat = torch.multinomial(probs.reshape(-1, probs.shape[-1]), 1, generator=generator)
    return flat.reshape(probs.shape[:-1])


def log_prob_entropy(logits: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
    logp = torch.log_softmax(logits, dim=-1)
    chosen = logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(logp.exp() * logp).sum(-1)
    return chosen, entropy


def stack_observations(observations: list[Observation]) -> Observation:
    """[T] observations of [B, ...] into one of [T, B, ...]."""
    return Observation(
        **{
            f.name: torch.stack([getattr(o, f.name) for o in observations])
            for f in dataclasses.fields(Observation)
        }
    )


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    return (x * mask).sum() / mask.sum().clamp_min(1)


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
        self._saved_update = 0

    def autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.args.bf16)

    # --- checkpoints ---------------------------------------------------------------------
    @property
    def run_dir(self) -> Path:
        return Path(self.args.run_dir)

    def checkpoint_state(self) -> dict[str, Any]:
        return {
            "args": dataclasses.asdict(self.args),
            "net": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "env_state": self.env.state.tensors(),
            "env_totals": {
                "reward": self.env.episode_reward,
                "captures": self.env.episode_captures,
            },
            "env_generator": self.env.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "next_done": self.next_done,
            "return_rms": self.return_rms.state(),
            "discounted": self.discounted,
            "update": self.update,
            "env_steps": self.env_steps,
            "wall_seconds": self.wall_seconds,
            "history": json.dumps(self.history),
        }

    def save_checkpoint(self) -> None:
        """Atomic: a crash or a full disk mid-write leaves the previous checkpoint intact."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.run_dir / (CHECKPOINT + ".tmp")
        try:
            torch.save(self.checkpoint_state(), tmp)
            tmp.replace(self.run_dir / CHECKPOINT)
            self.save_policy()
        except OSError as err:
            tmp.unlink(missing_ok=True)
            raise OSError(
                f"could not write a checkpoint to {self.run_dir} ({err}); the previous "
                f"checkpoint, at update {self._saved_update}, is intact"
            ) from err
        self._saved_update = self.update

    def load_checkpoint(self, path: Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=True)
        # fields added since the checkpoint was written read as their defaults
        defaults = dataclasses.asdict(Args())
        saved = {**defaults, **state["args"]}
        saved_args = {k: v for k, v in saved.items() if k not in _RESUMABLE}
        current = {k: v for k, v in dataclasses.asdict(self.args).items() if k not in _RESUMABLE}
        if saved_args != current:
            changed = {k for k in current if saved_args.get(k) != current[k]}
            raise ValueError(f"{path}: was written with other arguments ({sorted(changed)})")
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        for name, value in state["env_state"].items():
            setattr(self.env.state, name, value)
        self.env.episode_reward = state["env_totals"]["reward"]
        self.env.episode_captures = state["env_totals"]["captures"]
        self.env.generator.set_state(state["env_generator"])
        torch.set_rng_state(state["torch_rng"])
        self.next_done = state["next_done"]
        self.return_rms.load(state["return_rms"])
        self.discounted = state["discounted"]
        self.update, self.env_steps = state["update"], state["env_steps"]
        self.wall_seconds = state["wall_seconds"]
        self.history = json.loads(state["history"])
        self.next_obs = self.env.observe()
        self._saved_update = self.update

    def save_policy(self) -> Path:
        meta = {
            "task": task_record(self.args),
            "training": {
                "args": dataclasses.asdict(self.args),
                "env_steps": self.env_steps,
                "updates": self.update,
                "wall_seconds": round(self.wall_seconds, 1),
                "init_from": self.args.init_from,
            },
        }
        return save_policy(self.run_dir / POLICY, self.net, meta)

    # --- one update ----------------------------------------------------------------------
    def curriculum(self, start: float) -> float:
        """A curriculum value ramping from `start` to 1: a function of env_steps, so a resumed
        run sees the same task as an uninterrupted one."""
        if self.args.curriculum_env_steps <= 0:
            return 1.0
        done = min(1.0, self.env_steps / self.args.curriculum_env_steps)
        return start + (1.0 - start) * done

    def set_curriculum(self) -> None:
        args = self.args
        self.task.collision_penalty = C.COLLISION_PENALTY * self.curriculum(
            args.collision_penalty_start
        )
        if isinstance(self.task, tasks.WolvesPredation):
            self.task.prey_accel_scale = self.curriculum(args.prey_accel_start)

    def collect(self) -> dict[str, Tensor]:
        """One rollout of num_steps x num_envs, as plain [T, B, ...] tensors."""
        args, T = self.args, self.args.num_steps
        self.set_curriculum()
        observations, actions, logprobs, values, rewards, dones = [], [], [], [], [], []
        finished: dict[str, list[Tensor]] = {"reward": [], "length": [], "success": []}
        for _ in range(T):
            obs = self.next_obs
            with torch.no_grad(), self.autocast():
                out = self.net(obs)
            action = sample_actions(out.logits.float())
            logp, _ = log_prob_entropy(out.logits.float(), action)
            result = self.env.step(action)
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
        buffer = {
            "obs": stack_observations(observations),
            "actions": torch.stack(actions),
            "logprobs": torch.stack(logprobs),
            "values": torch.stack(values),
            "rewards": torch.stack(rewards),
            "dones": torch.stack(dones),
        }
        buffer["advantages"], buffer["returns"] = self.gae(buffer, next_value)
        buffer["finished"] = {k: torch.cat(v).float() for k, v in finished.items()}
        return buffer

    def gae(self, buffer: dict[str, Any], next_value: Tensor) -> tuple[Tensor, Tensor]:
        args = self.args
        rewards, values, dones = buffer["rewards"], buffer["values"], buffer["dones"]
        advantages = torch.zeros_like(rewards)
        last = torch.zeros_like(next_value)
        for t in reversed(range(args.num_steps)):
            if t == args.num_steps - 1:
                nonterminal, next_values = (~self.next_done).float()[:, None], next_value
            else:
                nonterminal, next_values = (~dones[t + 1]).float()[:, None], values[t + 1]
            delta = rewards[t] + args.gamma * next_values * nonterminal - values[t]
            last = delta + args.gamma * args.gae_lambda * nonterminal * last
            advantages[t] = last
        return advantages, advantages + values

    def optimize(self, buffer: dict[str, Any]) -> dict[str, float]:
        args = self.args
        flat = args.batch_env_steps

        def merge(x: Tensor) -> Tensor:
            return x.reshape(flat, *x.shape[2:])

        obs: Observation = buffer["obs"].map(merge)
        actions, old_logp = merge(buffer["actions"]), merge(buffer["logprobs"])
        advantages, returns = merge(buffer["advantages"]), merge(buffer["returns"])
        old_values = merge(buffer["values"])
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
                mask = agents[idx]
                with self.autocast():
                    out = self.net(mb_obs, with_semantic_loss=args.ds_coef > 0)
                out.logits, out.value = out.logits.float(), out.value.float()
                out.semantic_loss = out.semantic_loss.float()
                logp, entropy = log_prob_entropy(out.logits, actions[idx])
                log_ratio = logp - old_logp[idx]
                ratio = log_ratio.exp()
                adv = advantages[idx]
                valid = mask.bool()
                adv = (adv - adv[valid].mean()) / (adv[valid].std() + 1e-8)
                loss_pi = masked_mean(
                    torch.max(
                        -adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
                    ),
                    mask,
                )
                if args.clip_value:
                    v_clipped = old_values[idx] + (out.value - old_values[idx]).clamp(
                        -args.clip_coef, args.clip_coef
                    )
                    loss_v = 0.5 * masked_mean(
                        torch.max(
                            (out.value - returns[idx]) ** 2, (v_clipped - returns[idx]) ** 2
                        ),
                        mask,
                    )
                else:
                    loss_v = 0.5 * masked_mean((out.value - returns[idx]) ** 2, mask)
                ent = masked_mean(entropy, mask)
                loss = (
                    args.vf_coef * loss_v
                    + args.pi_coef * loss_pi
                    - args.ent_coef * ent
                    + args.ds_coef * out.semantic_loss
                )
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.net.parameters(), args.max_grad_norm)
                self.optimizer.step()
                with torch.no_grad():
                    stats["approx_kl"].append(masked_mean((ratio - 1) - log_ratio, mask).item())
                    clipped = ((ratio - 1).abs() > args.clip_coef).float()
                    stats["clipfrac"].append(masked_mean(clipped, mask).item())
                stats["loss_pi"].append(loss_pi.item())
                stats["loss_v"].append(loss_v.item())
                stats["entropy"].append(ent.item())
                stats["loss_ds"].append(float(out.semantic_loss.detach()))
        return {k: sum(v) / len(v) for k, v in stats.items()}

    def train_one_update(self) -> dict[str, float]:
        args = self.args
        if args.anneal_lr:
            frac = 1.0 - self.update / args.num_updates
            self.optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        start = time.perf_counter()
        buffer = self.collect()
        stats = self.optimize(buffer)
        elapsed = time.perf_counter() - start
        self.update += 1
        self.env_steps += args.batch_env_steps
        self.wall_seconds += elapsed
        fin = buffer["finished"]
        stats.update(
            episodes=float(fin["reward"].numel()),
            episode_reward=float(fin["reward"].mean()) if fin["reward"].numel() else math.nan,
            episode_length=float(fin["length"].mean()) if fin["length"].numel() else math.nan,
            success_rate=float(fin["success"].mean()) if fin["success"].numel() else math.nan,
            env_steps_per_s=args.batch_env_steps / elapsed,
            env_steps=float(self.env_steps),
            wall_seconds=self.wall_seconds,
            learning_rate=self.optimizer.param_groups[0]["lr"],
            collision_penalty=self.task.collision_penalty,
            prey_accel_scale=getattr(self.task, "prey_accel_scale", 1.0),
        )
        self.history.append(
            {k: round(v, 6) if math.isfinite(v) else None for k, v in stats.items()}
        )
        return stats


# Arguments that may change between the invocations of one run (run_dir: a run may be moved).
# total_env_steps is not among them: it sets the learning-rate schedule.
_RESUMABLE = {
    "progress", "tensorboard", "checkpoint_every", "threads", "stop_after_updates", "run_dir",
}  # fmt: skip


class _StopRequest:
    """SIGINT/SIGTERM ask the loop to stop after the current update; a second SIGINT aborts.

    Checkpoints are only written between updates, where the state is consistent, so a stop
    never costs more than the update in flight, and a resumed run continues exactly.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous = {}

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this update (Ctrl-C again to abort)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def train(args: Args) -> Trainer:
    """Train, resuming from run_dir's checkpoint when there is one."""
    trainer = Trainer(args)
    checkpoint = trainer.run_dir / CHECKPOINT
    if checkpoint.exists():
        trainer.load_checkpoint(checkpoint)
    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(trainer.run_dir / "tb"))
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=args.num_updates, initial=trainer.update, unit="update")
    first = trainer.update
    with _StopRequest() as stop:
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
                    trainer.save_checkpoint()
            if trainer.update != trainer._saved_update:
                trainer.save_checkpoint()
        finally:
            if writer is not None:
                writer.close()
            if bar is not None:
                bar.close()
    return trainer


def parse_args(argv: list[str] | None = None) -> Args:
    """Command-line flags from the Args fields, with their docstrings as help."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    docs = _field_docs()
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool):
            parser.add_argument(flag, type=_parse_bool, default=default, help=docs.get(f.name))
        else:
            kind = type(default) if default is not None else str
            parser.add_argument(flag, type=kind, default=default, help=docs.get(f.name))
    try:
        return Args(**vars(parser.parse_args(argv)))
    except ValueError as err:
        parser.error(str(err))


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _field_docs() -> dict[str, str]:
    """The docstring under each Args field (CleanRL's style), read from this file's source."""
    import ast
    import inspect
    import itertools

    tree = ast.parse(inspect.getsource(Args))
    docs, body = {}, tree.body[0].body
    for node, nxt in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = nxt.value.value
    return docs


def resume_args(run_dir: Path | str, **overrides: Any) -> Args:
    """The arguments a run was started with, read from its checkpoint, for `--resume`."""
    path = Path(run_dir) / CHECKPOINT
    if not path.is_file():
        raise SystemExit(f"error: {path}: no checkpoint to resume")
    saved = torch.load(path, map_location="cpu", weights_only=True)["args"]
    unknown = set(saved) - {f.name for f in dataclasses.fields(Args)}
    if unknown:
        raise SystemExit(f"error: {path}: written by another version (fields {sorted(unknown)})")
    return Args(**{**saved, "run_dir": str(run_dir), **overrides})


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--resume", metavar="RUN_DIR")
    parser.add_argument("--stop-after-updates", type=int, default=0)
    known, rest = parser.parse_known_args(argv)
    if known.resume:
        if rest:
            raise SystemExit(f"error: --resume takes the run's own arguments; drop {rest}")
        args = resume_args(known.resume, stop_after_updates=known.stop_after_updates)
    else:
        args = parse_args(argv)
    train(args)


if __name__ == "__main__":
    main()
