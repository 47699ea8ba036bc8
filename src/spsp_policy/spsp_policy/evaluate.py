"""Evaluate a policy file on a task: S%, MER, MEL (food) or Score (wolves), with 95% intervals.

Two backends play the episodes:

- `mpe` (the default): the batched MPE-style simulator the policies train in, seeded from
  `--seed`; environment e of the batch plays `episodes / num_envs` episodes, so results do not
  depend on which episodes happen to finish first.
- `pymunk`: the rigid-contact world of the ROS sim node (`PymunkSwarmWorld`), to measure the
  sim-to-sim gap. It replays the very initial states of the `mpe` evaluation with the same seed
  (a cheap MPE pass records them), so episode i starts alike in both backends and a difference
  is the physics, not the layouts. `num_envs` worlds step together and share one forward pass;
  `--workers` splits the episodes over processes. Each episode samples its actions from its own
  seeded stream, so the result depends on neither the batching nor the workers.

`--delay D [D_MAX]` (ticks), `--drop-vectors P`, `--pose-noise STD` play the mpe episodes with
a command delay, dropped neighbour links and noisy poses (spsp_sim.latency); the episodes start
alike with and without them (their draws have a stream of their own).

    python -m spsp_policy.evaluate --policy weights/spsp-food-3.safetensors --task food --n 3 \\
        --episodes 500 --json results/spsp-food-3.json
    python -m spsp_policy.evaluate --policy weights/spsp-food-3.safetensors --task food --n 3 \\
        --episodes 500 --backend pymunk --workers 2
    python -m spsp_policy.evaluate --policy weights/spsp-food-6.safetensors --task food --n 6 \\
        --episodes 200 --delay 1

One file (over 400 lines) so that the evaluation protocol of Table 1 and Fig. 3 (the spec,
both backends' episode loops, the metrics and the command line) reads in one place.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import math
import multiprocessing
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from spsp_policy.actions import sample_actions
from spsp_policy.networks import SwarmPolicy
from spsp_policy.policy_io import PolicyFileError, load_policy, trained_latency
from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.latency import HELP as LATENCY_HELP
from spsp_sim.latency import LatencyConfig
from spsp_sim.metrics import EpisodeRecord, summarize
from spsp_sim.observations import Observation, slot_limit
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.runtime import configure_simulation_process
from spsp_sim.state import SwarmState
from spsp_sim.tasks import Task, make_task

BACKENDS = ("mpe", "pymunk")
"""mpe: the batched training simulator (soft contacts); pymunk: the ROS sim node's world"""


@dataclass(frozen=True)
class EvalSpec:
    """What to evaluate: the task's counts and the episodes."""

    task: str
    n_agents: int
    n_sheep: int = 1
    n_obstacles: int = 2
    episodes: int = 500
    seed: int = 12345
    num_envs: int = 50
    greedy: bool = False  # argmax actions instead of sampling from the policy
    backend: str = "mpe"  # one of BACKENDS
    # latency (spsp_sim.latency), mpe only; the defaults are none, and a spec's record omits them
    delay_ticks: tuple[float, float] = (0.0, 0.0)
    drop_vectors: float = 0.0
    pose_noise: float = 0.0
    velocity_noise: float = 0.0
    # the step limit of an episode; the paper's (50) unless asked: how many episodes a slow
    # policy would finish given longer
    max_steps: int = C.MAX_EPISODE_STEPS
    # the K of the observations (NetworkConfig.neighbours_k); None: the policy file's. K sets
    # no parameter, so a policy runs on any K: does it do better with more neighbours than it
    # was trained with?
    neighbours_k: int | None = None

    def __post_init__(self) -> None:
        slot_limit(self.neighbours_k)  # refuses a negative K, as a network's config does
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.backend not in BACKENDS:
            raise ValueError(
                f"unknown backend {self.backend!r}; choose one of {', '.join(BACKENDS)}"
            )
        object.__setattr__(self, "delay_ticks", self.latency().delay_ticks)  # hashable
        if self.latency().active and self.backend != "mpe":
            raise ValueError("delay, dropped vectors and pose noise: the mpe backend only")

    def latency(self) -> LatencyConfig:
        return LatencyConfig(
            tuple(self.delay_ticks), self.drop_vectors, self.pose_noise, self.velocity_noise
        )

    def record(self) -> dict[str, Any]:
        """The spec as results record it; latency options only where given, so that the
        records (and paper_tables' reuse keys) of evaluations without latency stay as they
        were."""
        record = asdict(self)
        default = LatencyConfig()
        for name, value in self.latency().record().items():
            if getattr(self.latency(), name) == getattr(default, name):
                del record[name]
            else:
                record[name] = value
        if self.max_steps == C.MAX_EPISODE_STEPS:
            del record["max_steps"]
        if self.neighbours_k is None:
            del record["neighbours_k"]
        return record

    def make_task(self, num_actions: int) -> Task:
        noop = num_actions == 5
        return make_task(
            self.task, self.n_agents, self.n_sheep, self.n_obstacles, noop, self.max_steps
        )


def run_episodes(net: SwarmPolicy, spec: EvalSpec, workers: int = 1) -> list[EpisodeRecord]:
    """Play spec.episodes episodes in spec.backend; `workers` processes (pymunk only)."""
    if spec.backend == "pymunk":
        return run_pymunk_episodes(net, spec, mpe_episode_starts(net, spec), workers)
    return _run_mpe(net, spec, keep_starts=False)[0]


def mpe_episode_starts(net: SwarmPolicy, spec: EvalSpec) -> list[SwarmState]:
    """The initial state (a batch of one) of each episode of the mpe evaluation of `spec`, in
    the order of its records: where the pymunk backend starts its episodes."""
    return _run_mpe(net, spec, keep_starts=True)[1]


def mpe_episodes_and_starts(
    net: SwarmPolicy, spec: EvalSpec
) -> tuple[list[EpisodeRecord], list[SwarmState]]:
    """The mpe evaluation's records and their starts from one play (keeping the starts does
    not change the records): for comparing the backends on the same episodes."""
    return _run_mpe(net, spec, keep_starts=True)


def _run_mpe(
    net: SwarmPolicy, spec: EvalSpec, keep_starts: bool
) -> tuple[list[EpisodeRecord], list[SwarmState]]:
    """Each environment of the batch contributes an equal quota of episodes. Which layout an
    auto-reset draws depends on which environments finish together, so the starts can only be
    recorded on the way, not drawn up front."""
    num_envs = min(spec.num_envs, spec.episodes)
    if spec.episodes % num_envs:
        raise ValueError(f"episodes ({spec.episodes}) must be a multiple of num_envs ({num_envs})")
    quota = spec.episodes // num_envs
    task, k = spec.make_task(net.config.num_actions), net.config.neighbours_k
    env = BatchedSwarmEnv(
        task,
        num_envs,
        seed=spec.seed,
        latency=spec.latency(),
        neighbours_k=k,
        command_memory=net.config.command_memory,
    )
    sampler = torch.Generator().manual_seed(spec.seed)
    obs = env.reset()
    done_count = torch.zeros(num_envs, dtype=torch.long)
    records: list[list[EpisodeRecord]] = [[] for _ in range(num_envs)]
    starts: list[list[SwarmState]] = [[] for _ in range(num_envs)]
    if keep_starts:
        for e in range(num_envs):
            starts[e].append(env.state.index(slice(e, e + 1)).clone())
    with torch.no_grad():
        while (done_count < quota).any():
            logits = net(obs).logits
            actions = logits.argmax(-1) if spec.greedy else sample_actions(logits, sampler)
            result = env.step(actions)
            obs = result.observation
            for e in result.done.nonzero().flatten().tolist():
                if done_count[e] < quota:
                    records[e].append(
                        EpisodeRecord(
                            reward=float(result.episode_reward[e]),
                            length=int(result.episode_length[e]),
                            success=bool(result.success[e]),
                            captures=int(result.episode_captures[e]),
                        )
                    )
                    done_count[e] += 1
                    if keep_starts and done_count[e] < quota:  # env.state is after the reset
                        starts[e].append(env.state.index(slice(e, e + 1)).clone())
    flat = [r for env_records in records for r in env_records]
    return flat, [s for env_starts in starts for s in env_starts]


def run_pymunk_episodes(
    net: SwarmPolicy, spec: EvalSpec, starts: list[SwarmState], workers: int = 1
) -> list[EpisodeRecord]:
    """Play one episode from each of `starts` in PymunkSwarmWorld; records in their order.

    Worker k plays a contiguous share of the episodes; every episode has its own action stream
    (from spec.seed and its index), so the records do not depend on `workers`.
    """
    global _FORKED
    indexed = list(enumerate(starts))
    workers = max(1, min(workers, len(indexed)))
    if workers == 1:
        played = _play_pymunk(net, spec, indexed)
    else:
        share = -(-len(indexed) // workers)
        # fork: the children inherit the network and the starts (pickled, 500 starts cost a
        # quarter of playing them); only the shares' bounds and the records cross the pipes
        _FORKED = (net, spec, indexed)
        try:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                bounds = [(k, k + share) for k in range(0, len(indexed), share)]
                parts = pool.map(_play_share, bounds)
        finally:
            _FORKED = None
        played = [item for part in parts for item in part]
    return [record for _, record in sorted(played, key=lambda item: item[0])]


_FORKED: tuple[SwarmPolicy, EvalSpec, list[tuple[int, SwarmState]]] | None = None


def _play_share(bounds: tuple[int, int]) -> list[tuple[int, EpisodeRecord]]:
    """A worker's share of the episodes, [first, last), of the evaluation it was forked for."""
    assert _FORKED is not None, "a pymunk worker runs only in a process forked for it"
    net, spec, indexed = _FORKED
    return _play_pymunk(net, spec, indexed[bounds[0] : bounds[1]])


def _episode_sampler(seed: int, index: int) -> torch.Generator:
    """An independent action stream for episode `index` of an evaluation seeded with `seed`."""
    state = np.random.SeedSequence([seed, index]).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state))


def _stack(observations: list[Observation]) -> Observation:
    """Observations of single worlds (batches of one) as one batch, for one forward pass."""
    first = observations[0]
    return type(first)(
        **{f.name: torch.cat([getattr(o, f.name) for o in observations]) for f in fields(first)}
    )


def _play_pymunk(
    net: SwarmPolicy, spec: EvalSpec, starts: list[tuple[int, SwarmState]]
) -> list[tuple[int, EpisodeRecord]]:
    """spec.num_envs worlds in flight: each plays an episode, then takes the next start."""
    torch.set_num_threads(1)  # a worker process: one thread, as every simulation process
    task = spec.make_task(net.config.num_actions)
    pending = iter(starts)
    # the policy's K and command memory: observations as it was trained with
    k, memory = net.config.neighbours_k, net.config.command_memory
    count = min(spec.num_envs, len(starts))
    worlds = [PymunkSwarmWorld(task, neighbours_k=k, command_memory=memory) for _ in range(count)]
    live: list[tuple[PymunkSwarmWorld, int, torch.Generator]] = []

    def begin(world: PymunkSwarmWorld) -> None:
        item = next(pending, None)
        if item is not None:
            world.reset(item[1])
            live.append((world, item[0], _episode_sampler(spec.seed, item[0])))

    for world in worlds:
        begin(world)
    played: list[tuple[int, EpisodeRecord]] = []
    with torch.no_grad():
        while live:
            logits = net(_stack([world.observe() for world, _, _ in live])).logits
            stepping, live = live, []
            for (world, index, sampler), own in zip(stepping, logits, strict=True):
                actions = own.argmax(-1) if spec.greedy else sample_actions(own[None], sampler)
                world.step(actions.reshape(-1))
                if not world.done:
                    live.append((world, index, sampler))
                    continue
                record = EpisodeRecord(
                    reward=world.episode_reward,
                    length=int(world.state.step[0]),
                    success=world.success,
                    captures=world.episode_captures,
                )
                played.append((index, record))
                begin(world)
    return played


def evaluate(policy: Path | str, spec: EvalSpec, workers: int = 1) -> dict[str, Any]:
    """The metrics of a policy file on `spec`, as the JSON that results/ holds."""
    net, record = load_policy(policy)
    if spec.neighbours_k is not None:  # another K than the file's
        net.config = replace(net.config, neighbours_k=spec.neighbours_k)
    trained = record.get("task", {})
    if trained.get("name") != spec.task:
        raise PolicyFileError(
            f"{policy}: trained on task {trained.get('name')!r}, evaluated on {spec.task!r}"
        )
    episodes = run_episodes(net, spec, workers)
    metrics = summarize(episodes)
    trained_with = trained_latency(record)
    return {
        "policy": str(policy),
        "method": net.config.method,
        "backend": spec.backend,
        "trained_on": trained,
        **({"trained_latency": trained_with.record()} if trained_with.active else {}),
        "spec": spec.record(),
        "metrics": _json_safe(metrics),
        "captures_per_episode": sum(e.captures for e in episodes) / len(episodes),
        "fingerprint": fingerprint(net, spec),
    }


def fingerprint(net: SwarmPolicy, spec: EvalSpec) -> dict[str, Any]:
    """The outcomes (success, length, captures) of the spec's first episodes, one per
    environment, played in float64: what a weights file and the evaluation code give back
    exactly, on any CPU. (In float32 another CPU's rounding flips a few sampled actions: an AMD
    EPYC without AVX-512 solved 416 of transfer-wolves-12-4's 500 episodes where 403 shipped;
    float64 moves the logits by ~1e-16, and no draw lands that close to a boundary.)"""
    short = replace(spec, episodes=min(spec.num_envs, spec.episodes))
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        episodes = run_episodes(copy.deepcopy(net).double(), short)
    finally:
        torch.set_default_dtype(previous)
    outcomes = ";".join(f"{int(e.success)},{e.length},{e.captures}" for e in episodes)
    digest = hashlib.sha256(outcomes.encode()).hexdigest()
    return {"episodes": len(episodes), "dtype": "float64", "sha256": digest}


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_metrics(result: dict[str, Any]) -> str:
    m = result["metrics"]

    def show(key: str, digits: int) -> str:
        mean, half = m[key]["mean"], m[key]["ci95"]
        if mean is None:
            return f"{key} n/a"
        text = f"{key} {mean:.{digits}f}"
        return text + (f" ± {half:.{digits}f}" if half is not None else "")

    spec = result["spec"]
    head = f"{result['method']} on {spec['task']} n={spec['n_agents']}"
    if spec["task"] == "wolves":
        head += f" m={spec['n_sheep']} l={spec['n_obstacles']}"
    head += f" ({spec.get('backend', 'mpe')})"
    latency = LatencyConfig.from_record(spec)
    if latency.active:
        lo, hi = latency.delay_ticks
        head += f", delay {lo:g}" + (f"-{hi:g}" if hi > lo else "")
        head += f", drop {latency.drop_vectors:g}" if latency.drop_vectors else ""
        head += f", pose noise {latency.pose_noise:g}" if latency.pose_noise else ""
        head += f", velocity noise {latency.velocity_noise:g}" if latency.velocity_noise else ""
    if spec.get("max_steps", C.MAX_EPISODE_STEPS) != C.MAX_EPISODE_STEPS:
        head += f", at most {spec['max_steps']} steps"
    if spec.get("neighbours_k") is not None:
        head += f", K = {spec['neighbours_k']}"
    if spec["task"] == "wolves":
        return f"{head}, {m['S%']['count']} episodes: {show('Score', 3)}, {show('S%', 1)}"
    shown = ", ".join([show("S%", 1), show("MER", 2), show("MEL", 2)])
    return f"{head}, {m['S%']['count']} episodes: {shown}"


def add_latency_arguments(parser: argparse.ArgumentParser) -> None:
    """--delay, --drop-vectors, --pose-noise, --velocity-noise (spsp_sim.latency): the episodes
    played with a command delay, dropped neighbour links and noisy poses."""
    parser.add_argument(
        "--delay",
        type=float,
        nargs="+",
        default=[0.0],
        metavar="TICKS",
        help="command delay in ticks: one value (fixed), or MIN MAX drawn per episode "
        "(fractions split the step where the command arrives; default 0: none)",
    )
    for name in ("drop_vectors", "pose_noise", "velocity_noise"):
        flag = "--" + name.replace("_", "-")
        parser.add_argument(flag, type=float, default=0.0, help=LATENCY_HELP[name])


def latency_options(args: argparse.Namespace) -> dict[str, Any]:
    """The EvalSpec fields of `add_latency_arguments`' flags."""
    if len(args.delay) not in (1, 2):
        raise SystemExit(f"error: --delay takes one value or MIN MAX, got {args.delay}")
    return {
        "delay_ticks": (args.delay[0], args.delay[-1]),
        "drop_vectors": args.drop_vectors,
        "pose_noise": args.pose_noise,
        "velocity_noise": args.velocity_noise,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True, help="policy .safetensors (with its .json)")
    parser.add_argument("--task", choices=["food", "wolves"], required=True)
    parser.add_argument("--n", type=int, required=True, help="learners: sheep or wolves")
    parser.add_argument("--m", type=int, default=1, help="wolves task: prey sheep")
    parser.add_argument("--l", type=int, default=2, help="wolves task: obstacles")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--num-envs", type=int, default=50)
    parser.add_argument("--greedy", action="store_true", help="argmax actions, no sampling")
    parser.add_argument(
        "--max-steps",
        type=int,
        default=C.MAX_EPISODE_STEPS,
        help=f"an episode's step limit (the paper's: {C.MAX_EPISODE_STEPS})",
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="mpe",
        help="mpe: the training physics; pymunk: the ROS sim node's world (same episodes)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="pymunk backend: processes (same result)"
    )
    parser.add_argument(
        "--neighbours-k",
        type=int,
        help="K of the observations (0: all) in place of the policy file's: K sets no "
        "parameter, so this asks how a policy does with more (or fewer) neighbours",
    )
    add_latency_arguments(parser)
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args(argv)
    configure_simulation_process(1)
    spec = EvalSpec(
        task=args.task,
        n_agents=args.n,
        n_sheep=args.m,
        n_obstacles=args.l,
        episodes=args.episodes,
        seed=args.seed,
        num_envs=args.num_envs,
        greedy=args.greedy,
        max_steps=args.max_steps,
        neighbours_k=args.neighbours_k,
        backend=args.backend,
        **latency_options(args),
    )
    started = time.perf_counter()
    try:
        result = evaluate(args.policy, spec, args.workers)
    except PolicyFileError as err:
        raise SystemExit(f"error: {err}") from None
    wall = time.perf_counter() - started
    print(f"{format_metrics(result)} [{wall:.1f} s, {spec.episodes / wall:.1f} episodes/s]")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
