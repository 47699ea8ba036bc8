"""The training arguments and the command line: one parser, one flag per Args field, plus
`--resume RUN_DIR`, which reads a run's arguments back from its checkpoint."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import torch

from spsp_sim import constants as C
from spsp_sim import tasks
from spsp_sim.curriculum import Curriculum
from spsp_sim.latency import HELP as LATENCY_HELP
from spsp_sim.latency import LatencyConfig
from spsp_sim.tasks import Task

# The files of a run directory: the checkpoint (every argument and all the state a resume
# needs) and the latest policy (with its .json record), for evaluation and deployment.
CHECKPOINT = "checkpoint.pt"
POLICY = "policy.safetensors"
SNAPSHOTS = "snapshots"  # run_dir/snapshots/policy-u<update>.safetensors, never overwritten


def snapshot_name(update: int) -> str:
    """The file name of the policy snapshot of `update` in SNAPSHOTS."""
    return f"policy-u{update:05d}.safetensors"


# Arguments that may change between the invocations of one run (run_dir: a run may be moved).
# total_env_steps is not among them: it sets the learning-rate schedule.
RESUMABLE = {
    "progress",
    "tensorboard",
    "checkpoint_every",
    "threads",
    "stop_after_updates",
    "run_dir",
    "ranks",
    "snapshot_every",
}

T = TypeVar("T")


def arg(default: T, help: str) -> T:
    """An Args field with its --help text, kept in the field's metadata so that the parser reads
    it at run time (attribute docstrings would need the source file)."""
    return field(default=default, metadata={"help": help})


@dataclass
class Args:
    """Training arguments. Every field is a command-line flag (--num-envs, --init-from, ...)."""

    method: str = arg(
        "spsp", "network: spsp, transfer, or an SPSP variant of spsp_policy.networks.METHODS"
    )
    task: str = arg("food", "food (sheep food collection) or wolves (wolves predation)")
    n_agents: int = arg(3, "learners: sheep in food collection, wolves in predation")
    n_sheep: int = arg(1, "wolves task: prey sheep (m)")
    n_obstacles: int = arg(2, "wolves task: obstacles (l)")
    food_reward: str = arg(
        "team",
        "food task: team (the paper's: minus the mean matched sheep-food distance, alike for "
        "every sheep) or own (each sheep's own matched distance); evaluation's MER is the "
        "team's either way",
    )
    success_bonus: float = arg(
        0.0,
        "food task: added to every sheep's reward at the step its episode succeeds (0: the "
        "paper's reward); evaluation's MER leaves it out",
    )
    mix_sizes: tuple[int, ...] = arg(
        (),
        "learner counts mixed in one rollout, one per shard in turn (shard s runs the size at "
        "s mod their count), so the shards must be a multiple of their count; n_agents is "
        "still the size the policy file records (empty: every shard runs n_agents)",
    )
    seed: int = arg(1, "seeds the simulator, the network initialization and the sampling")
    total_env_steps: int = arg(
        2_000_000, "environment steps to train for (one step of one environment, all its agents)"
    )
    num_envs: int = arg(32, "parallel environments per rollout, all ranks together")
    num_steps: int = arg(
        128, "steps per environment per rollout (32 x 128 = 4096 per update, as in the paper)"
    )
    learning_rate: float = arg(3e-4, "Adam learning rate")
    anneal_lr: bool = arg(True, "decay the learning rate linearly to 0 over total_env_steps")
    gamma: float = arg(0.99, "discount")
    gae_lambda: float = arg(0.95, "GAE lambda")
    num_minibatches: int = arg(
        4, "minibatches per epoch (split over environment steps, each with all its agents)"
    )
    update_epochs: int = arg(4, "optimization epochs per rollout")
    clip_coef: float = arg(0.2, "PPO ratio clipping")
    clip_value: bool = arg(True, "clip the value update as CleanRL does")
    vf_coef: float = arg(0.5, "beta_1 of eq. (5): value loss weight")
    pi_coef: float = arg(1.0, "beta_2 of eq. (5): policy loss weight")
    ent_coef: float = arg(0.01, "beta_3 of eq. (5): entropy bonus weight")
    ds_coef: float = arg(
        0.01, "beta_4 of eq. (5): disentangled semantic (beta-VAE) loss weight; SPSP only"
    )
    max_grad_norm: float = arg(0.5, "gradient norm limit")
    critic_warmup_updates: int = arg(
        0,
        "the first updates of this run (counted from its start, as the curricula are) step "
        "the critic's head alone: a stage that starts from another size's policy, or under "
        "another reward, fits its values before they steer the policy (0: none)",
    )
    norm_reward: bool = arg(True, "scale rewards by the running std of the discounted return")
    collision_penalty_start: float = arg(
        1.0,
        "curriculum: the training collision penalty starts at this fraction of the task's "
        "(constants.COLLISION_PENALTY) and ramps linearly to all of it over "
        "curriculum_env_steps; 1.0 is no curriculum. Evaluation always uses the full penalty",
    )
    prey_accel_start: float = arg(
        1.0,
        "curriculum, wolves task: the prey's escape starts with this fraction of its "
        "acceleration (so of its speed) and ramps linearly to all of it over "
        "curriculum_env_steps",
    )
    curriculum_env_steps: int = arg(
        0,
        "env steps, counted from this run's start, over which the curricula ramp to the real task",
    )
    delay_ticks: tuple[float, float] = arg((0.0, 0.0), LATENCY_HELP["delay_ticks"])
    drop_vectors: float = arg(0.0, LATENCY_HELP["drop_vectors"])
    pose_noise: float = arg(0.0, LATENCY_HELP["pose_noise"])
    velocity_noise: float = arg(0.0, LATENCY_HELP["velocity_noise"])
    noop_action: bool = arg(
        False, "a fifth, zero-force action beside the paper's four (a robot can hold still)"
    )
    hidden: int = arg(128, "hidden size of the network")
    neighbours_k: int = arg(
        C.NEIGHBOURS_ALL,
        "topological neighbourhoods: each agent perceives the K nearest entities of each group "
        "and interacts with its K nearest agents, itself included (0: the method's, which is "
        "all in range, the paper's, for every method but spsp-rt's 8); saved in the policy "
        "file, which evaluation and deployment read it from",
    )
    command_memory: int = arg(
        0,
        "command memory: each agent also observes its own last C commands (the force "
        "direction of each, newest first; none before its first), which a command delay "
        "leaves in flight (0: none, the paper's; spsp-rt: 2, fixed by the method); saved in "
        "the policy file, which evaluation and deployment read it from",
    )
    init_from: str | None = arg(None, "policy file to start from (curriculum by model reload)")
    run_dir: str = arg("runs/default", "where checkpoints, TensorBoard logs and the policy go")
    checkpoint_every: int = arg(
        5, "updates between checkpoints (one is also written at the end, and on SIGINT/SIGTERM)"
    )
    snapshot_every: int = arg(
        0,
        "updates between policy snapshots kept in run_dir/snapshots (policy-u<update>), which "
        "later checkpoints never overwrite; a multiple of checkpoint_every (0: none)",
    )
    stop_after_updates: int = arg(
        0, "updates to run in this invocation, then checkpoint and exit (0: until total_env_steps)"
    )
    threads: int = arg(
        1, "torch intra-op threads (1: other processes on a 2-core machine cannot stall it)"
    )
    device: str = arg(
        "cpu", "torch device: cpu or cuda (under torchrun each rank takes cuda:LOCAL_RANK)"
    )
    shards: int = arg(
        0,
        "slices of the num_envs environments, each with its own random streams: a run gives the "
        "same results on any number of ranks that divides it. 0: the checkpoint's when "
        "resuming, else one per rank (1 in a single process)",
    )
    ranks: int = arg(
        0,
        "processes to train on when not started by torchrun, one shard or more each; 0: "
        "min(2, cores // threads) on cpu (fewer where they would not divide shards), 1 on cuda",
    )
    bf16: bool = arg(
        True,
        "bfloat16 matmuls through torch.autocast in rollouts and updates, where the hardware "
        "has them (CPUs with AMX or AVX512-BF16, CUDA devices with bf16: about 2x faster); "
        "elsewhere the run computes in float32, as emulated bf16 is several times slower. "
        "Losses, softmaxes and the optimizer stay float32",
    )
    progress: bool = arg(True, "show a progress bar")
    tensorboard: bool = arg(True, "write TensorBoard scalars to run_dir/tb")

    def __post_init__(self) -> None:
        self.curriculum()  # refuses out-of-range values
        self.delay_ticks = self.latency().delay_ticks  # a tuple of floats, from any sequence
        if self.food_reward not in tasks.FOOD_REWARDS:
            raise ValueError(f"food_reward must be one of {tasks.FOOD_REWARDS}")
        if self.task != "food" and self.success_bonus:
            raise ValueError("success_bonus applies to the food task only")
        make_task(self)  # refuses a reward it cannot give (a negative success_bonus)
        if self.task != "wolves" and self.prey_accel_start != 1.0:
            raise ValueError("prey_accel_start applies to the wolves task only")
        if self.critic_warmup_updates < 0:
            raise ValueError(
                f"critic_warmup_updates must be >= 0, got {self.critic_warmup_updates}"
            )
        if self.shards < 0 or self.ranks < 0:
            raise ValueError("shards and ranks must be >= 0 (0: chosen for you)")
        if self.snapshot_every < 0 or self.snapshot_every % self.checkpoint_every:
            raise ValueError(
                f"snapshot_every {self.snapshot_every} is not a multiple of checkpoint_every "
                f"{self.checkpoint_every} (snapshots are taken with checkpoints)"
            )
        if self.shards and self.num_envs % self.shards:
            raise ValueError(f"num_envs {self.num_envs} is not divisible by shards {self.shards}")
        self.mix_sizes = tuple(int(n) for n in self.mix_sizes)
        if any(n < 1 for n in self.mix_sizes):
            raise ValueError(f"mix_sizes {list(self.mix_sizes)}: every size must be >= 1")
        if self.shards:
            self.shard_sizes()  # refuses a shard count that does not divide among the sizes

    def shard_sizes(self) -> list[int]:
        """Each shard's learner count: mix_sizes in turn, or n_agents for every shard."""
        if not self.mix_sizes:
            return [self.n_agents] * self.shards
        if self.shards % len(self.mix_sizes):
            raise ValueError(
                f"{self.shards} shards cannot mix {len(self.mix_sizes)} sizes "
                f"{list(self.mix_sizes)} equally: give --shards a multiple of "
                f"{len(self.mix_sizes)}"
            )
        return [self.mix_sizes[s % len(self.mix_sizes)] for s in range(self.shards)]

    def curriculum(self) -> Curriculum:
        """The training curriculum these arguments describe (no curriculum by default)."""
        return Curriculum(
            self.collision_penalty_start, self.prey_accel_start, self.curriculum_env_steps
        )

    def latency(self) -> LatencyConfig:
        """The latency the training environments run with (none by default)."""
        return LatencyConfig(
            tuple(self.delay_ticks), self.drop_vectors, self.pose_noise, self.velocity_noise
        )

    @property
    def batch_env_steps(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        return max(1, self.total_env_steps // self.batch_env_steps)


def make_task(args: Args, n_agents: int | None = None) -> Task:
    """The task of the arguments, with `n_agents` learners if given (a shard of a mixed run)."""
    n = args.n_agents if n_agents is None else n_agents
    return tasks.make_task(
        args.task,
        n,
        args.n_sheep,
        args.n_obstacles,
        noop_action=args.noop_action,
        food_reward=args.food_reward,
        success_bonus=args.success_bonus,
    )


def task_record(args: Args) -> dict[str, Any]:
    """The task as a policy file records it."""
    record: dict[str, Any] = {"name": args.task, "n_agents": args.n_agents}
    if args.task == "wolves":
        record.update(n_sheep=args.n_sheep, n_obstacles=args.n_obstacles)
    return record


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


# --- the command line --------------------------------------------------------------------------
USAGE = """examples:
  python -m spsp_policy.ppo --method spsp --task food --n-agents 3 --run-dir runs/spsp-food-3
  python -m spsp_policy.ppo --resume runs/spsp-food-3     # continue it, in a later session
  python -m spsp_policy.ppo --ranks 1 ...                  # one process (default: 2 on 2 cores)
  torchrun --nproc-per-node 4 -m spsp_policy.ppo ...       # 4 ranks, on this or several machines
  python -m spsp_policy.ppo --method spsp --task food --n-agents 6 --run-dir runs/spsp-food-6 \\
      --init-from runs/spsp-food-3/policy.safetensors    # curriculum by model reload"""

# Flags --resume accepts beside it: the rest come from the run's checkpoint.
_WITH_RESUME = {"stop_after_updates", "ranks", "snapshot_every"}


def flag(name: str) -> str:
    """The command-line flag of an Args field: n_agents -> --n-agents."""
    return "--" + name.replace("_", "-")


def build_parser() -> argparse.ArgumentParser:
    """The one parser: --resume and a flag per Args field, each with its help and default.

    Nothing has a parser default (SUPPRESS), so the parsed namespace holds only the flags given:
    Args supplies the defaults, and --resume can refuse any flag given beside it.
    """
    parser = argparse.ArgumentParser(
        prog="python -m spsp_policy.ppo",
        description="PPO for swarm policies (SPSP or TRANSFER) on the batched simulator.",
        epilog=USAGE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        argument_default=argparse.SUPPRESS,
    )
    parser.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR with the arguments it was started with, read from its "
        f"checkpoint; only {', '.join(flag(n) for n in sorted(_WITH_RESUME))} may be given "
        "beside it",
    )
    for f in dataclasses.fields(Args):
        default = f.default
        help_text = f"{f.metadata['help']} (default: {default})"
        if isinstance(default, bool):
            parser.add_argument(flag(f.name), type=_parse_bool, metavar="BOOL", help=help_text)
        elif isinstance(default, tuple) and not default:  # mix_sizes: N [N ...]
            parser.add_argument(flag(f.name), type=int, nargs="+", metavar="N", help=help_text)
        elif isinstance(default, tuple):  # delay_ticks: MIN MAX
            parser.add_argument(
                flag(f.name),
                type=type(default[0]),
                nargs=len(default),
                metavar=("MIN", "MAX"),
                help=help_text,
            )
        else:
            kind = type(default) if default is not None else str
            parser.add_argument(flag(f.name), type=kind, help=help_text)
    return parser


def parse_args(argv: list[str] | None = None) -> Args:
    """The run's arguments: from the flags, or with --resume from the run's checkpoint."""
    parser = build_parser()
    given = vars(parser.parse_args(argv))
    run_dir = given.pop("resume", None)
    try:
        if run_dir is None:
            return Args(**given)
        extra = sorted(set(given) - _WITH_RESUME)
        if extra:
            parser.error(
                "--resume takes the run's own arguments; drop "
                + ", ".join(flag(name) for name in extra)
            )
        # an invocation's stop_after_updates and ranks are its own: they do not carry over;
        # snapshot_every does, unless given
        return resume_args(
            run_dir,
            stop_after_updates=given.get("stop_after_updates", 0),
            ranks=given.get("ranks", 0),
            **({"snapshot_every": given["snapshot_every"]} if "snapshot_every" in given else {}),
        )
    except ValueError as err:
        parser.error(str(err))


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")
