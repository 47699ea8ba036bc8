"""Simulator throughput: spsp's batched simulator beside VMAS and PettingZoo, in one run.

Prints agent-steps per second (one agent advanced one step, rewards and observations included)
for n in {3, 6, 12, 24, 48} agents and B in {1, 32, 256, 1024} environments, for:
- spsp food collection (n sheep, n food; Hungarian-matched reward) and wolves predation
  (n wolves, max(1, n // 3) Voronoi-escaping sheep, 2 obstacles), auto-reset included;
- VMAS simple_spread and PettingZoo (mpe2) simple_spread, the peers a user would otherwise pick.
Then the pymunk world's environment steps per second at n = 3 and n = 24.

Every simulator runs in this one process, under the same torch thread count (default 1: with 2
threads torch slows down many times over whenever another process holds a core of these 2-core
machines) and the same allocator setting (spsp_sim.runtime).

    make bench     # or: python bench/sim_throughput.py [--seconds 0.5] [--rounds 3] [--threads 1]
    python bench/sim_throughput.py --markdown docs/benchmarks.md   # also rewrite its section
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import report
import torch
from peers import pettingzoo_simple_spread_steps_per_s, vmas_simple_spread_steps_per_s

from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.runtime import configure_simulation_process
from spsp_sim.tasks import FoodCollection, Task, WolvesPredation

SIZES = (3, 6, 12, 24, 48)
BATCHES = (1, 32, 256, 1024)
_POOL = 64  # pre-drawn action sets, cycled: the loop times the simulator, not the RNG


def wolves_task(n: int) -> WolvesPredation:
    return WolvesPredation(n, max(1, n // 3), 2)


def spsp_steps_per_s(task: Task, num_envs: int, seconds: float) -> float:
    env = BatchedSwarmEnv(task, num_envs, seed=0)
    n = env.state.num_learners
    gen = torch.Generator().manual_seed(0)
    pool = torch.randint(0, task.num_actions, (_POOL, num_envs, n), generator=gen)
    for k in range(3):
        env.step(pool[k])
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        env.step(pool[steps % _POOL])
        steps += 1
    return num_envs * n * steps / elapsed


def pymunk_steps_per_s(task: Task, seconds: float) -> float:
    world = PymunkSwarmWorld(task, seed=0)
    n = world.state.num_learners
    gen = torch.Generator().manual_seed(0)
    pool = torch.randint(0, task.num_actions, (_POOL, n), generator=gen)
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        if world.done:
            world.reset()
        world.step(pool[steps % _POOL])
        steps += 1
    return steps / elapsed


def interleaved_medians(
    columns: dict[str, Callable[[int, int], float]], n: int, b: int, rounds: int
) -> dict[str, float]:
    """Median rate of each simulator over `rounds` rounds that take turns: load spikes on a
    noisy machine then hit every simulator alike instead of whichever ran at that moment."""
    samples: dict[str, list[float]] = {name: [] for name in columns}
    for _ in range(rounds):
        for name, fn in columns.items():
            samples[name].append(fn(n, b))
    return {name: statistics.median(values) for name, values in samples.items()}


def measure(args: argparse.Namespace) -> None:
    columns: dict[str, Callable[[int, int], float]] = {
        "spsp food": lambda n, b: spsp_steps_per_s(FoodCollection(n), b, args.seconds),
        "spsp wolves": lambda n, b: spsp_steps_per_s(wolves_task(n), b, args.seconds),
        "VMAS simple_spread": lambda n, b: vmas_simple_spread_steps_per_s(n, b, args.seconds),
        "PettingZoo simple_spread": lambda n, b: pettingzoo_simple_spread_steps_per_s(
            n, b, args.seconds
        ),
    }
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), median of "
        f"{args.rounds} interleaved rounds of {args.seconds} s per cell"
    )
    print("agent-steps per second (observations and rewards included)\n")
    header = ["n", "B", *columns, "food / VMAS"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for n in args.sizes:
        for b in args.batches:
            rates = interleaved_medians(columns, n, b, args.rounds)
            ratio = rates["spsp food"] / rates["VMAS simple_spread"]
            cells = [f"{rate:,.0f}" for rate in rates.values()]
            print(f"| {n} | {b} | " + " | ".join(cells) + f" | {ratio:.1f}x |", flush=True)

    print("\npymunk world (one environment), environment steps per second\n")
    print("| n | food | wolves |\n|---|---|---|")
    for n in (3, 24):
        food = pymunk_steps_per_s(FoodCollection(n), args.seconds * args.rounds)
        wolves = pymunk_steps_per_s(wolves_task(n), args.seconds * args.rounds)
        print(f"| {n} | {food:,.0f} | {wolves:,.0f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.5, help="timed seconds per round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds per cell")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    parser.add_argument("--batches", type=int, nargs="+", default=BATCHES)
    report.add_markdown_option(parser)
    args = parser.parse_args()
    configure_simulation_process(args.threads)
    run = report.Run("sim_throughput", threads=f"{torch.get_num_threads()} thread(s)")
    with run.capture():
        measure(args)
    run.write(args.markdown)


if __name__ == "__main__":
    main()
