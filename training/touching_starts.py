"""Why the wolves' Score is higher in pymunk: episodes that start with a wolf on a sheep.

    python training/touching_starts.py --episodes 500   # the shipped wolves policies

The layouts place agents clear of the obstacles but not of each other (MPE's simple_tag draws
them uniformly too), so some episodes start with a wolf already touching a sheep. Both backends
play the same starts (the mpe evaluation's). After the first step MPE's soft spring has mostly
pushed such a pair apart, while pymunk's rigid contact leaves it touching: a catch at step 1, an
episode of length 1 and a large per-step Score. This prints, per policy and prey count, how many
starts touch, the catches in the first step in each backend, and the Score with and without
those episodes, so the gap can be told apart from the physics of the rest.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from spsp_policy.evaluate import EvalSpec, mpe_episodes_and_starts, run_pymunk_episodes
from spsp_policy.networks import SwarmPolicy
from spsp_policy.policy_io import load_policy
from spsp_sim.metrics import EpisodeRecord
from spsp_sim.runtime import configure_simulation_process
from spsp_sim.state import SwarmState
from spsp_sim.tasks import Task

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "weights").glob("*-wolves-*.safetensors"))


def touching(task: Task, start: SwarmState) -> bool:
    """Whether a wolf already catches a sheep in this state, by the task's own catch rule."""
    return bool(task.outcome(start).captures.sum() > 0)


def score(records: list[EpisodeRecord], keep: np.ndarray) -> float:
    """The mean per-step episode reward (Table 1's Score) over the episodes in `keep`."""
    kept = [r for r, k in zip(records, keep, strict=True) if k]
    return float(np.mean([r.reward / max(r.length, 1) for r in kept]))


def prey_counts(trained: int) -> list[int]:
    """The prey counts each policy is shown with: its trained count and one fewer (at least 1)."""
    return sorted({max(1, trained - 1), trained})


def row(policy: Path, net: SwarmPolicy, spec: EvalSpec) -> str:
    task = spec.make_task(net.config.num_actions)
    mpe, starts = mpe_episodes_and_starts(net, spec)
    pymunk = run_pymunk_episodes(net, replace(spec, backend="pymunk"), starts)
    touch = np.array([touching(task, s) for s in starts])
    first = [sum(r.length == 1 for r in rs) for rs in (mpe, pymunk)]
    every = np.ones(len(starts), dtype=bool)
    return (
        f"| {policy.stem} | {spec.n_sheep} | {touch.sum()} of {len(starts)} | {first[0]} / "
        f"{first[1]} | {score(mpe, every):.3f} / {score(pymunk, every):.3f} | "
        f"{score(mpe, ~touch):.3f} / {score(pymunk, ~touch):.3f} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("policies", nargs="*", type=Path, default=SHIPPED)
    args = parser.parse_args(argv)
    configure_simulation_process(1)
    print(
        "| policy | sheep | starts touching | episodes over in one step, mpe / pymunk | "
        "Score, mpe / pymunk | Score without the touching starts, mpe / pymunk |"
    )
    print("|---|---|---|---|---|---|")
    for policy in args.policies:
        net, record = load_policy(policy)
        trained = record["task"]  # the counts it was trained with
        for sheep in prey_counts(trained["n_sheep"]):
            spec = EvalSpec(
                "wolves",
                trained["n_agents"],
                n_sheep=sheep,
                n_obstacles=trained["n_obstacles"],
                episodes=args.episodes,
                seed=args.seed,
            )
            print(row(policy, net, spec), flush=True)
    print(f"[{len(args.policies)} policies]", file=sys.stderr)


if __name__ == "__main__":
    main()
