"""Full PPO loop throughput: environment steps per second for both networks at n = 3 and 12.

One update is a rollout of 32 environments x 128 steps (4096 environment steps, all agents)
and the optimization epochs on it, exactly as `python -m spsp_policy.ppo` runs them with its
defaults. Each cell times `--updates` updates after one warm-up update.

    python bench/ppo_throughput.py [--updates 3] [--threads 1] [--methods ...] [--sizes ...]
    python bench/ppo_throughput.py --markdown docs/benchmarks.md   # also rewrite its section
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import report

from spsp_policy.ppo import Args, Trainer

REFERENCE = 1180  # TRANSFER's own trainer, its defaults, n = 3, on these 2-core machines
METHODS = ("transfer", "spsp")
SIZES = (3, 12)


def env_steps_per_s(method: str, n: int, updates: int, threads: int) -> float:
    with tempfile.TemporaryDirectory() as run_dir:
        args = replace(
            Args(), method=method, n_agents=n, threads=threads, run_dir=run_dir,
            progress=False, tensorboard=False,
        )  # fmt: skip
        trainer = Trainer(args)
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
    print("| network | n | env steps/s | vs reference |\n|---|---|---|---|")
    for method in args.methods:
        for n in args.sizes:
            rate = env_steps_per_s(method, n, args.updates, args.threads)
            print(f"| {method} | {n} | {rate:,.0f} | {rate / REFERENCE:.1f}x |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="n agents")
    report.add_markdown_option(parser)
    args = parser.parse_args()
    run = report.Run("ppo_throughput", threads=f"{args.threads} thread(s)")
    with run.capture():
        measure(args)
    run.write(args.markdown)


if __name__ == "__main__":
    main()
