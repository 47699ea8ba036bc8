"""The trainer tests' tiny run (TINY), and the exact-resume check they share: a run stopped after
its first update and resumed, beside the same run uninterrupted."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch

from spsp_policy.ppo import Args, Trainer, train

# a run of a few seconds: 3 updates of 8 environments x 16 steps, 2 agents, a checkpoint each
TINY = Args(
    method="transfer",
    task="food",
    n_agents=2,
    hidden=16,
    num_envs=8,
    num_steps=16,
    num_minibatches=2,
    update_epochs=2,
    progress=False,
    tensorboard=False,
    checkpoint_every=1,
    total_env_steps=3 * 8 * 16,
)


def straight_and_resumed(args: Args, root: Path) -> tuple[Trainer, Trainer]:
    """`args` trained in root/straight, and in root/split stopped after one update and resumed;
    fails unless both end with the same weights, bit for bit. Returns (straight, resumed)."""
    straight = train(replace(args, run_dir=str(root / "straight")))
    train(replace(args, run_dir=str(root / "split"), stop_after_updates=1))
    resumed = train(replace(args, run_dir=str(root / "split")))
    resumed_state = resumed.net.state_dict()
    for name, value in straight.net.state_dict().items():
        assert torch.equal(value, resumed_state[name]), name
    return straight, resumed
