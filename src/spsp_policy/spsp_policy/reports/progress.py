"""Print where training runs stand, from their checkpoints (no TensorBoard needed).

python -m spsp_policy.reports.progress training/runs/*
python -m spsp_policy.reports.progress training/runs/* --plot results/training_curves.png
python -m spsp_policy.reports.progress training/runs/spsp-food-* --plot curves.png --curriculum
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from spsp_policy.policy_io import PolicyFileError, config_path, read_policy_config
from spsp_policy.ppo import CHECKPOINT, POLICY
from spsp_sim import constants as C

MILESTONES = (0.95, 0.99)  # success rates whose first update is reported (training rollouts)


def summary(run_dir: Path, every: int) -> str:
    path = run_dir / CHECKPOINT
    if not path.is_file():
        return f"{run_dir}: no checkpoint"
    state = torch.load(path, map_location="cpu", weights_only=True)
    history = json.loads(state["history"])
    lines = [
        f"{run_dir}: update {state['update']}, {state['env_steps']:,} env steps, "
        f"{state['wall_seconds'] / 60:.1f} min"
    ]
    lines.append("   env steps   success   episode reward   length   env steps/s")
    rows = history[::every] + ([history[-1]] if history and len(history) % every != 1 else [])
    for h in rows:
        lines.append(
            f"  {int(h['env_steps']):>10,}  {_fmt(h, 'success_rate', '8.2f')}  "
            f"{_fmt(h, 'episode_reward', '15.2f')}  {_fmt(h, 'episode_length', '7.1f')}  "
            f"{_fmt(h, 'env_steps_per_s', '12.0f')}"
        )
    real = [h for h in history if on_real_task(h)]
    if len(real) < len(history):
        lines.append(
            f"  curriculum: the real task from {int(real[0]['env_steps']):,} env steps"
            if real
            else "  curriculum: still ramping to the real task"
        )
    for target in MILESTONES:
        first = next((h for h in real if (h.get("success_rate") or 0) >= target), None)
        if first is not None:
            lines.append(
                f"  training success >= {target:.0%} first at {int(first['env_steps']):,} env "
                f"steps, {first['wall_seconds'] / 60:.1f} min"
            )
    return "\n".join(lines)


def on_real_task(row: dict) -> bool:
    """Whether an update trained on the real task, past any curriculum ramp (milestones count
    only those)."""
    full = C.COLLISION_PENALTY
    return row.get("collision_penalty", full) >= full and row.get("prey_accel_scale", 1.0) >= 1.0


def _fmt(row: dict, key: str, spec: str) -> str:
    return format(row[key], spec) if row.get(key) is not None else "-"


def trained_before(policy: str | Path | None, root: Path = Path(".")) -> int:
    """The env steps behind a policy file, summed along its --init-from chain (each file's
    record names the file it started from; 0 for None): where a run that started from it sits
    on a curriculum's axis. Raises ValueError naming the file whose record cannot be read."""
    steps, seen = 0, set()
    while policy:
        weights = root / policy
        record = config_path(weights)
        if record in seen:
            raise ValueError(f"{record}: its --init-from chain comes back to itself")
        seen.add(record)
        try:
            training = read_policy_config(weights)["training"]
            steps += int(training["env_steps"])
        except (PolicyFileError, OSError, KeyError, TypeError) as error:
            raise ValueError(
                f"{record}: no training record to place its run ({error!r})"
            ) from None
        policy = training.get("init_from")
    return steps


def run_offset(run: Path, root: Path = Path(".")) -> int:
    """Env steps before a run's first update along its curriculum (0 from scratch)."""
    try:
        init_from = read_policy_config(run / POLICY)["training"].get("init_from")
    except (PolicyFileError, OSError, KeyError) as error:
        raise ValueError(f"{run}: no {POLICY} training record ({error!r})") from None
    return trained_before(init_from, root)


def plot_curves(runs: list[Path], out: Path, curriculum: bool = False) -> dict[str, list[float]]:
    """Training success rate and episode reward against env steps, one line per run; with
    `curriculum`, each run shifted by the env steps behind the policy it started from, so a
    curriculum's stages follow each other on one axis. Returns each run's x values drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    drawn: dict[str, list[float]] = {}
    for run in runs:
        path = run / CHECKPOINT
        if not path.is_file():
            continue
        history = json.loads(torch.load(path, map_location="cpu", weights_only=True)["history"])
        offset = run_offset(run) if curriculum else 0
        steps = [(offset + h["env_steps"]) / 1e6 for h in history]
        drawn[run.name] = steps
        (line,) = top.plot(steps, [h.get("success_rate") or 0.0 for h in history], label=run.name)
        bottom.plot(steps, [h.get("episode_reward") or float("nan") for h in history])
        real = next(((offset + h["env_steps"]) / 1e6 for h in history if on_real_task(h)), None)
        if real is not None and real > steps[0]:  # a curriculum: dotted where the real task starts
            for ax in (top, bottom):
                ax.axvline(real, color=line.get_color(), linestyle=":", linewidth=1)
    top.set_ylabel("training success rate")
    top.legend(fontsize=8)
    bottom.set_ylabel("mean episode reward")
    start = (
        "from scratch, along each run's --init-from chain"
        if curriculum
        else "--init-from runs: from their own start"
    )
    bottom.set_xlabel(f"env steps, millions ({start}; dotted: a curriculum ramp's end)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return drawn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--every", type=int, default=25, help="show every k-th update")
    parser.add_argument("--plot", type=Path, help="also write the training curves to this PNG")
    parser.add_argument(
        "--curriculum",
        action="store_true",
        help="plot each run from the env steps behind its --init-from policy (a curriculum's "
        "stages one after another)",
    )
    args = parser.parse_args()
    runs = [run for run in args.runs if run.is_dir()]
    for run in runs:
        print(summary(run, args.every))
    if args.plot:
        try:
            plot_curves(runs, args.plot, args.curriculum)
        except ValueError as error:
            parser.error(str(error))
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
