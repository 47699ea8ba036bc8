"""Print where training runs stand, from their checkpoints (no TensorBoard needed).

python -m spsp_policy.progress training/runs/*
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from spsp_policy.ppo import CHECKPOINT

MILESTONES = (0.95, 0.99)  # success rates whose first update is reported (training rollouts)


def summary(run_dir: Path, every: int) -> str:
    path = run_dir / CHECKPOINT
    if not path.is_file():
        return f"{run_dir}: no checkpoint"
    state = torch.load(path, map_location="cpu", weights_only=True)
    history = json.loads(state["history"])
    lines = [f"{run_dir}: update {state['update']}, {state['env_steps']:,} env steps, "
             f"{state['wall_seconds'] / 60:.1f} min"]  # fmt: skip
    lines.append("   env steps   success   episode reward   length   env steps/s")
    rows = history[::every] + ([history[-1]] if history and len(history) % every != 1 else [])
    for h in rows:
        lines.append(
            f"  {int(h['env_steps']):>10,}  {_fmt(h, 'success_rate', '8.2f')}  "
            f"{_fmt(h, 'episode_reward', '15.2f')}  {_fmt(h, 'episode_length', '7.1f')}  "
            f"{_fmt(h, 'env_steps_per_s', '12.0f')}"
        )
    for target in MILESTONES:
        first = next((h for h in history if (h.get("success_rate") or 0) >= target), None)
        if first is not None:
            lines.append(
                f"  training success >= {target:.0%} first at {int(first['env_steps']):,} env "
                f"steps, {first['wall_seconds'] / 60:.1f} min"
            )
    return "\n".join(lines)


def _fmt(row: dict, key: str, spec: str) -> str:
    return format(row[key], spec) if row.get(key) is not None else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--every", type=int, default=25, help="show every k-th update")
    args = parser.parse_args()
    for run in args.runs:
        if run.is_dir():
            print(summary(run, args.every))


if __name__ == "__main__":
    main()
