"""A training run stopped after its first update and resumed, beside the same run uninterrupted:
the exact-resume check that the trainer's tests share."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch

from spsp_policy.ppo import Args, Trainer, train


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
