"""Throughput of peer simulators on MPE ``simple_spread``, to put our own simulator in context.

Two reference points, each measured in agent-steps per second (one agent advanced by one step,
observations included, since both peers build observations inside ``step``):

- VMAS: batched torch simulator, so ``num_envs`` environments advance in one ``step`` call.
- PettingZoo MPE (package ``mpe2``; MPE left PettingZoo itself): one numpy environment per
  object, so a batch is a Python loop over independent environments.

Both peers are bench-only extras (``requirements-bench.txt``), imported lazily so this module
imports without them. Neither function sets the torch thread count: the caller decides it
(``torch.set_num_threads``) so that every simulator in one benchmark runs under the same setting.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

# Random actions are drawn ahead of time and cycled, so that the timed loop measures the
# simulator, not the random number generator.
_ACTION_POOL = 64
_WARMUP_STEPS = 5

# PettingZoo environments are independent objects stepped one after the other, so the cost is
# linear in their number and the agent-steps/s of one environment is the figure that matters.
# Building hundreds of them only costs set-up time, hence this cap on the live environments.
PETTINGZOO_MAX_ENVS = 16
# Long enough that truncation is rare in the timed loop; the loop still resets when it happens.
PETTINGZOO_MAX_CYCLES = 1_000_000


def vmas_simple_spread_steps_per_s(
    n_agents: int, num_envs: int, seconds: float = 2.0, seed: int = 0
) -> float:
    """Agent-steps/s of VMAS ``simple_spread`` on the CPU with random discrete actions.

    Runs ``_WARMUP_STEPS`` untimed steps (first-call overheads), then steps for about
    ``seconds`` and returns ``num_envs * n_agents * steps / elapsed``. Environments that report
    done are reset in place; ``simple_spread`` never does without ``max_steps``. The torch
    thread count is left as the caller set it.
    """
    import vmas  # bench-only extra

    env = vmas.make_env(
        "simple_spread",
        num_envs=num_envs,
        device="cpu",
        continuous_actions=False,
        seed=seed,
        n_agents=n_agents,
    )
    env.reset()
    n_actions = int(env.action_space[0].n)
    gen = torch.Generator().manual_seed(seed)
    pool = [
        list(torch.randint(n_actions, (n_agents, num_envs), generator=gen).unbind(0))
        for _ in range(_ACTION_POOL)
    ]

    def step(i: int) -> None:
        _obs, _rews, dones, _info = env.step(pool[i % _ACTION_POOL])
        if dones.any():
            for idx in dones.nonzero().flatten().tolist():
                env.reset_at(idx)

    for i in range(_WARMUP_STEPS):
        step(i)
    steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        step(steps)
        steps += 1
        now = time.perf_counter()
        if now >= deadline:
            break
    return num_envs * n_agents * steps / (now - start)


def pettingzoo_simple_spread_steps_per_s(
    n_agents: int, num_envs: int, seconds: float = 2.0, seed: int = 0
) -> float:
    """Agent-steps/s of PettingZoo MPE ``simple_spread_v3`` (parallel API), random actions.

    PettingZoo is not batched, so ``min(num_envs, PETTINGZOO_MAX_ENVS)`` independent
    environments are stepped round-robin in a Python loop; each environment step counts
    ``n_agents`` agent-steps. Since the cost is linear in the number of environments, the cap
    changes set-up time, not the figure. An environment is reset when any agent terminates or is
    truncated. After a short untimed warm-up, runs for about ``seconds`` and returns
    ``n_agents * env_steps / elapsed``. Thread settings are left to the caller.
    """
    # mpe2 imports pygame, whose import banner would land in the caller's output.
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    from mpe2 import simple_spread_v3  # bench-only extra

    live = max(1, min(num_envs, PETTINGZOO_MAX_ENVS))
    envs = [
        simple_spread_v3.parallel_env(
            N=n_agents, max_cycles=PETTINGZOO_MAX_CYCLES, continuous_actions=False
        )
        for _ in range(live)
    ]
    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
    agents = list(envs[0].possible_agents)
    n_actions = int(envs[0].action_space(agents[0]).n)
    rng = np.random.default_rng(seed)
    pool = [
        dict(zip(agents, row, strict=True))
        for row in rng.integers(n_actions, size=(_ACTION_POOL, n_agents)).tolist()
    ]

    def step(i: int) -> None:
        env = envs[i % live]
        _obs, _rews, terms, truncs, _infos = env.step(pool[i % _ACTION_POOL])
        if any(terms.values()) or any(truncs.values()):
            env.reset()

    for i in range(_WARMUP_STEPS * live):
        step(i)
    env_steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        step(env_steps)
        env_steps += 1
        now = time.perf_counter()
        if now >= deadline:
            break
    return n_agents * env_steps / (now - start)


def main() -> None:
    """Print a small table of both peers for a few sizes, under a thread count set here."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per cell")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads value")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    peers = {
        "vmas": vmas_simple_spread_steps_per_s,
        "pettingzoo": pettingzoo_simple_spread_steps_per_s,
    }
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, {args.seconds} s/cell")
    print(f"{'simulator':<12}{'n_agents':>9}{'num_envs':>10}{'agent-steps/s':>16}")
    for name, fn in peers.items():
        for n_agents in (3, 24):
            for num_envs in (1, 256):
                rate = fn(n_agents, num_envs, seconds=args.seconds)
                print(f"{name:<12}{n_agents:>9}{num_envs:>10}{rate:>16,.0f}", flush=True)


if __name__ == "__main__":
    main()
