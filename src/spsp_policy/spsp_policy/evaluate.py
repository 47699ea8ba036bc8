"""Evaluate a policy file on a task: S%, MER, MEL (food) or Score (wolves), with 95% intervals.

Episodes run in a batched simulator with fixed seeds: environment e of the batch is seeded from
`--seed` and plays `episodes / num_envs` episodes, so results do not depend on which episodes
happen to finish first.

    python -m spsp_policy.evaluate --policy weights/spsp-food-3.safetensors --task food --n 3 \\
        --episodes 500 --json results/spsp-food-3.json
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from spsp_policy.networks import SwarmPolicy
from spsp_policy.policy_io import PolicyFileError, load_policy
from spsp_policy.ppo import sample_actions
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.metrics import EpisodeRecord, summarize
from spsp_sim.runtime import configure_simulation_process
from spsp_sim.tasks import Task, make_task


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

    def make_task(self, num_actions: int) -> Task:
        noop = num_actions == 5
        return make_task(self.task, self.n_agents, self.n_sheep, self.n_obstacles, noop)


def run_episodes(net: SwarmPolicy, spec: EvalSpec) -> list[EpisodeRecord]:
    """Play spec.episodes episodes; each environment of the batch contributes an equal quota."""
    num_envs = min(spec.num_envs, spec.episodes)
    if spec.episodes % num_envs:
        raise ValueError(f"episodes ({spec.episodes}) must be a multiple of num_envs ({num_envs})")
    quota = spec.episodes // num_envs
    env = BatchedSwarmEnv(spec.make_task(net.config.num_actions), num_envs, seed=spec.seed)
    sampler = torch.Generator().manual_seed(spec.seed)
    obs = env.reset()
    done_count = torch.zeros(num_envs, dtype=torch.long)
    records: list[list[EpisodeRecord]] = [[] for _ in range(num_envs)]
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
    return [r for env_records in records for r in env_records]


def evaluate(policy: Path | str, spec: EvalSpec) -> dict[str, Any]:
    net, record = load_policy(policy)
    trained = record.get("task", {})
    if trained.get("name") != spec.task:
        raise PolicyFileError(
            f"{policy}: trained on task {trained.get('name')!r}, evaluated on {spec.task!r}"
        )
    episodes = run_episodes(net, spec)
    metrics = summarize(episodes)
    return {
        "policy": str(policy),
        "method": net.config.method,
        "trained_on": trained,
        "spec": spec.__dict__,
        "metrics": _json_safe(metrics),
        "captures_per_episode": sum(e.captures for e in episodes) / len(episodes),
    }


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
        return f"{head}, {m['S%']['count']} episodes: {show('Score', 3)}, {show('S%', 1)}"
    shown = ", ".join([show("S%", 1), show("MER", 2), show("MEL", 2)])
    return f"{head}, {m['S%']['count']} episodes: {shown}"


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
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args(argv)
    configure_simulation_process(1)
    spec = EvalSpec(
        task=args.task, n_agents=args.n, n_sheep=args.m, n_obstacles=args.l,
        episodes=args.episodes, seed=args.seed, num_envs=args.num_envs, greedy=args.greedy,
    )  # fmt: skip
    try:
        result = evaluate(args.policy, spec)
    except PolicyFileError as err:
        raise SystemExit(f"error: {err}") from None
    print(format_metrics(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
