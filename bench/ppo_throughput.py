"""Full PPO loop throughput: environment steps per second for both networks at n = 3 and 12.

One update is a rollout of 32 environments x 128 steps (4096 environment steps, all agents)
and the optimization epochs on it, exactly as `python -m spsp_policy.ppo` runs them with its
defaults. Each cell times `--updates` updates after one warm-up update.

    python bench/ppo_throughput.py [--updates 3] [--threads 1] [--methods ...] [--sizes ...]
    python bench/ppo_throughput.py --markdown docs/benchmarks.md   # also rewrite its section
    python bench/ppo_throughput.py --parallel   # seconds per update: ranks x threads
    python bench/ppo_throughput.py --precision  # float32 against bf16 autocast, this machine
    python bench/ppo_throughput.py --neighbours-k 0 8 --sizes 12 24 48  # K = all against K = 8
    python bench/ppo_throughput.py --profile --methods spsp-rt --sizes 24 --neighbours-k 16
        # where one update's time goes: rollout and optimization, the costliest operators
    python bench/ppo_throughput.py --compile --methods spsp-rt --sizes 6 --neighbours-k 16
        # seconds per update with and without torch.compile of the dense modules
"""

from __future__ import annotations

import argparse
import os
import socket
import tempfile
import time
from dataclasses import replace

import report
import torch
import torch.multiprocessing as mp

from spsp_policy.networks import METHODS as NETWORKS
from spsp_policy.ppo import Args, Dist, Trainer
from spsp_policy.ppo.distributed import end_rank
from spsp_sim.runtime import native_bf16

REFERENCE = 1180  # TRANSFER's own trainer, its defaults, n = 3, on these 2-core machines
METHODS = ("transfer", "spsp")
SIZES = (3, 12, 24)
TARGETS = {  # env steps/s per core (issue 11): 1 process, 1 thread, idle machine
    ("transfer", 3): 12_000,
    ("transfer", 12): 2_500,
    ("transfer", 24): 700,
    ("spsp", 3): 4_000,
    ("spsp", 12): 1_000,
    ("spsp", 24): 300,
}


def make_trainer(
    method: str,
    n: int,
    threads: int,
    run_dir: str,
    neighbours_k: int = 0,
    num_steps: int = 0,
    dist: Dist | None = None,
) -> Trainer:
    """The trainer `python -m spsp_policy.ppo` would build with its defaults and these (with
    `dist`: one rank of its world, a shard each)."""
    args = replace(
        Args(),
        method=method,
        n_agents=n,
        threads=threads,
        run_dir=run_dir,
        progress=False,
        tensorboard=False,
        neighbours_k=neighbours_k,
    )
    args = replace(args, num_steps=num_steps or args.num_steps)
    if dist is None:
        return Trainer(args)
    return Trainer(replace(args, shards=dist.world), dist)


def env_steps_per_s(
    method: str,
    n: int,
    updates: int,
    threads: int,
    bf16: bool | None = None,
    neighbours_k: int = 0,
    num_steps: int | None = None,
) -> float:
    """bf16: None, the trainer's choice for this machine; True or False, forced. neighbours_k:
    the topological neighbourhoods' K (0: all); num_steps: steps per environment per rollout
    (None: the trainer's default)."""
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = make_trainer(method, n, threads, run_dir, neighbours_k, num_steps or 0)
        args = trainer.args
        if bf16 is not None:
            trainer.bf16 = bf16
        trainer.train_one_update()
        start = time.perf_counter()
        for _ in range(updates):
            trainer.train_one_update()
        return updates * args.batch_env_steps / (time.perf_counter() - start)


def measure(args: argparse.Namespace) -> None:
    defaults = Args()
    print(
        f"PPO, {defaults.num_envs} envs x {defaults.num_steps} steps per update, "
        f"{defaults.update_epochs} epochs x {defaults.num_minibatches} minibatches, hidden "
        f"{defaults.hidden}, {args.threads} thread(s); TRANSFER's reference trainer: "
        f"{REFERENCE} env steps/s at n = 3\n"
    )
    print(
        "| network | n | env steps/s | s per update | vs reference | target | met |\n"
        "|---|---|---|---|---|---|---|"
    )
    for method in args.methods:
        for n in args.sizes:
            rate = env_steps_per_s(method, n, args.updates, args.threads)
            target = TARGETS.get((method, n))
            goal, met = (
                (f">= {target:,}", "yes" if rate >= target else "no") if target else ("", "")
            )
            print(
                f"| {method} | {n} | {rate:,.0f} | {defaults.batch_env_steps / rate:.2f} | "
                f"{rate / REFERENCE:.1f}x | {goal} | {met} |",
                flush=True,
            )


# --parallel: the same update on several cores, as (ranks, threads per rank); each row in fresh
# processes. Targets: seconds per update with 2 threads on an idle 2-core machine (the issue).
PARALLEL_ROWS = ((1, 1), (2, 1), (1, 2))
PARALLEL_TARGET = {("transfer", 12): 3.7, ("spsp", 12): 8.8}


def _timed_rank(rank: int, world: int, port: int, job: tuple, results) -> None:
    """One rank of a timed run (spawned): `updates` updates after a warm-up one."""
    method, n, updates, threads = job
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(world),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    dist = Dist.from_environment("cpu")
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = make_trainer(method, n, threads, run_dir, dist=dist)
        trainer.train_one_update()
        dist.any(False, trainer.device)  # start together
        start = time.perf_counter()
        for _ in range(updates):
            trainer.train_one_update()
        if dist.main:
            results.put((time.perf_counter() - start) / updates)  # a SimpleQueue: written now
    end_rank()  # see there: a rank's plain exit may abort


def seconds_per_update(method: str, n: int, updates: int, ranks: int, threads: int) -> float:
    results = mp.get_context("spawn").SimpleQueue()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    job = (method, n, updates, threads)
    mp.start_processes(
        _timed_rank, args=(ranks, port, job, results), nprocs=ranks, start_method="spawn"
    )
    return results.get()


def _load() -> str:
    load = report.load_average()
    return "unknown" if load is None else f"{load:.2f}"


def measure_parallel(args: argparse.Namespace) -> None:
    defaults = Args()
    print(
        f"PPO seconds per update ({defaults.num_envs} envs x {defaults.num_steps} steps, "
        f"{defaults.update_epochs} epochs x {defaults.num_minibatches} minibatches), one run on "
        f"1 or 2 cores; 2 ranks: 2 shards (`python -m spsp_policy.ppo`'s default on 2 cores)\n"
    )
    head = " | ".join(
        f"{r} rank{'s' * (r > 1)} x {t} thread{'s' * (t > 1)}" for r, t in PARALLEL_ROWS
    )
    print(f"1-minute load average at the start: {_load()}\n")
    print(f"| network | n | {head} | target (2 ranks) |\n|---|---|---|---|---|---|")
    for method in args.methods:
        for n in args.sizes:
            cells = [seconds_per_update(method, n, args.updates, r, t) for r, t in PARALLEL_ROWS]
            target = PARALLEL_TARGET.get((method, n))
            goal = f"<= {target} s (2 threads, idle)" if target else "<= 1 rank x 2 threads"
            row = " | ".join(f"{c:.2f} s" for c in cells)
            print(f"| {method} | {n} | {row} | {goal} |", flush=True)
    print(f"\n1-minute load average at the end: {_load()}")


def measure_precision(args: argparse.Namespace) -> None:
    """float32 against bf16 autocast, interleaved, on this machine: whether `--bf16`'s choice
    (bf16 only where the CPU multiplies it natively) is the faster one here."""
    default_bf16 = Args().bf16 and native_bf16(torch.device("cpu"))  # as the Trainer decides
    print(
        f"PPO env steps/s, float32 and bfloat16 autocast, {args.threads} thread(s); "
        f"this machine's default: {'bf16' if default_bf16 else 'float32'}\n"
    )
    print(f"1-minute load average at the start: {_load()}\n")
    print("| network | n | float32 | bf16 | bf16 / float32 | target |\n|---|---|---|---|---|---|")
    for method in args.methods:
        for n in args.sizes:
            fp32, bf16 = (
                env_steps_per_s(method, n, args.updates, args.threads, bf16=b)
                for b in (False, True)
            )
            met = "yes" if (bf16 > fp32) == default_bf16 else "no"
            goal = f"default is the faster ({met})"
            print(
                f"| {method} | {n} | {fp32:,.0f} | {bf16:,.0f} | {bf16 / fp32:.2f}x | {goal} |",
                flush=True,
            )
    print(f"\n1-minute load average at the end: {_load()}")


def profile(args: argparse.Namespace, top: int = 12) -> None:
    """One update after a warm-up, timed: the rollout (`Trainer.collect`: the policy's forwards
    and the simulator) against the rest (GAE and the optimization epochs); then the same update
    again under torch.profiler, its costliest operators by their own CPU time."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    for method in args.methods:
        for n in args.sizes:
            for k in args.neighbours_k or [0]:
                with tempfile.TemporaryDirectory() as run_dir:
                    trainer = make_trainer(method, n, args.threads, run_dir, k)
                    trainer.train_one_update()
                    collect, spent = trainer.collect, {}

                    def timed(collect=collect, spent=spent):
                        start = time.perf_counter()
                        out = collect()
                        spent["rollout"] = time.perf_counter() - start
                        return out

                    trainer.collect = timed
                    start = time.perf_counter()
                    trainer.train_one_update()
                    total = time.perf_counter() - start
                    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
                        trainer.train_one_update()
                rollout = spent["rollout"]
                print(
                    f"{method}, n = {n}, K = {k or 'all'}, {args.threads} thread(s), "
                    f"{'bf16' if trainer.bf16 else 'float32'}: one update {total:.1f} s, the "
                    f"rollout {rollout:.1f} s ({100 * rollout / total:.0f}%), GAE and the "
                    f"optimization {total - rollout:.1f} s\n",
                    flush=True,
                )
                table = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=top)
                print(f"```\n{table}```\n", flush=True)


def measure_neighbours(args: argparse.Namespace) -> None:
    """Env steps/s for each K of --neighbours-k, side by side: the cells of one network and n
    run one after the other, so that they share the machine's state."""
    num_steps = args.num_steps or Args().num_steps
    ks = args.neighbours_k
    names = ["all" if k == 0 else str(k) for k in ks]
    print(
        f"PPO env steps/s by K of the topological neighbourhoods, {Args().num_envs} envs x "
        f"{num_steps} steps per update, {args.updates} timed update(s) after a warm-up one, "
        f"{args.threads} thread(s)\n"
    )
    print(f"1-minute load average at the start: {_load()}\n")
    ratios = " | ".join(f"K = {name} / K = {names[0]}" for name in names[1:])
    head = " | ".join(f"K = {name}" for name in names)
    print(f"| network | n | {head} | {ratios} |")
    print("|---|---|" + "---|" * (2 * len(ks) - 1))
    for method in args.methods:
        for n in args.sizes:
            rates = [
                env_steps_per_s(method, n, args.updates, args.threads, None, k, num_steps)
                for k in ks
            ]
            cells = " | ".join(f"{r:,.0f}" for r in rates)
            gains = " | ".join(f"{r / rates[0]:.2f}x" for r in rates[1:])
            print(f"| {method} | {n} | {cells} | {gains} |", flush=True)
    print(f"\n1-minute load average at the end: {_load()}")


# the modules around the fused kernels (C calls that dynamo cannot trace: graph breaks)
COMPILED = ("hgat_disentangled", "hgat_mixture", "interaction", "mixture")


def measure_compile(args: argparse.Namespace) -> None:
    """Seconds per update side by side in one process: `--updates` plain, then with the
    network's dense modules under torch.compile (its first, compiling, update apart)."""
    for method in args.methods:
        for n in args.sizes:
            for k in args.neighbours_k or [0]:
                with tempfile.TemporaryDirectory() as run_dir:
                    trainer = make_trainer(method, n, args.threads, run_dir, k)
                    trainer.train_one_update()  # warm-up

                    def seconds(trainer=trainer) -> list[float]:
                        out = []
                        for _ in range(args.updates):
                            start = time.perf_counter()
                            trainer.train_one_update()
                            out.append(time.perf_counter() - start)
                        return out

                    plain = seconds()
                    parts = [m for m in COMPILED if hasattr(trainer.net, m)]
                    for name in parts:
                        module = getattr(trainer.net, name)
                        setattr(trainer.net, name, torch.compile(module, dynamic=True))
                    start = time.perf_counter()
                    trainer.train_one_update()
                    first = time.perf_counter() - start
                    compiled = seconds()
                print(
                    f"{method} n={n} K={k or 'all'}: plain {fmt(plain)} s; compiled "
                    f"({', '.join(parts)}) first {first:.1f} s, then {fmt(compiled)} s",
                    flush=True,
                )


def fmt(values: list[float]) -> str:
    return " ".join(f"{v:.1f}" for v in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--methods", nargs="+", choices=sorted(NETWORKS), default=list(METHODS))
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="n agents")
    parser.add_argument(
        "--parallel",
        action="store_true",
        help="seconds per update as 1 rank x 1 thread, 2 ranks x 1 thread, 1 rank x 2 threads",
    )
    parser.add_argument(
        "--precision",
        action="store_true",
        help="float32 against bfloat16 autocast, side by side (the --bf16 choice)",
    )
    parser.add_argument(
        "--neighbours-k",
        type=int,
        nargs="+",
        metavar="K",
        help="compare these K of the topological neighbourhoods (0: all), side by side",
    )
    parser.add_argument(
        "--num-steps",
        type=int,
        default=None,
        help="steps per environment per rollout with --neighbours-k (default: the trainer's)",
    )
    parser.add_argument(
        "--profile",
        action="store_true",
        help="where one update's time goes (with --neighbours-k: at each K), printed only",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="seconds per update with and without torch.compile of the dense modules",
    )
    report.add_markdown_option(parser)
    args = parser.parse_args()
    if args.compile:
        if args.markdown or args.parallel or args.precision or args.profile:
            parser.error("--compile prints its own output; give it alone")
        measure_compile(args)
        return
    if args.profile:
        if args.markdown or args.parallel or args.precision:
            parser.error("--profile prints its own output; give it alone")
        profile(args)
        return
    if args.neighbours_k:
        if args.markdown or args.parallel or args.precision:
            parser.error("--neighbours-k prints its own table; give it alone")
        measure_neighbours(args)
        return
    if args.precision:
        if args.markdown:
            parser.error("--precision prints its table; it has no section to --markdown")
        measure_precision(args)
        return
    if args.parallel:  # printed only: docs/training.md keeps its rows, with the machine's load
        if args.markdown:
            parser.error("--parallel prints its table; it has no section to --markdown")
        measure_parallel(args)
        return
    run = report.Run("ppo_throughput", threads=f"{args.threads} thread(s)")
    with run.capture():
        measure(args)
    run.write(args.markdown)


if __name__ == "__main__":
    main()
