"""The ablation table of RESULTS.md, from the campaign's ablation runs.

    python training/ablations.py --episodes 500   # -> results/ablations/: table.md, ...

(a folder of its own: results/*.json are the shipped policies' evaluations, one per weights
file, and tests/unit/test_shipped_results.py re-evaluates each)

Each variant trained food n = 3 from scratch, then n = 6 from that policy, with the same
budgets (training/campaign.py); its n = 6 policy, at the snapshot taken at the budget, is
evaluated on n = 6, 9 and 12 the way the shipped policies are (same episodes and seed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from spsp_policy.evaluate import EvalSpec, evaluate
from spsp_policy.reports.progress import plot_curves
from spsp_sim.runtime import configure_simulation_process

sys.path.insert(0, str(Path(__file__).resolve().parent))
from campaign import ABLATIONS, ROOT, SECOND_SEED, plan

TESTED = (6, 9, 12)
CHANGES = {
    "spsp": "the paper's network (K = 8)",
    "spsp-k16": "K = 16 semantic factors",
    "spsp-k32": "K = 32 semantic factors",
    "spsp-skip": "skip from HGAT_m's output into h_o",
    "spsp-novae": "beta-VAE term off (beta_4 = 0)",
    "spsp-nomix": "mixture module off (h_o from Z_d)",
    "transfer": "TRANSFER, the baseline",
}


def first_at(history: list[dict[str, Any]], level: float) -> int | None:
    """Env steps of the first update whose training success reached `level`."""
    return next(
        (int(h["env_steps"]) for h in history if (h.get("success_rate") or 0) >= level), None
    )


def training_record(run_dir: Path) -> dict[str, Any]:
    import torch

    state = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=True)
    history = json.loads(state["history"])
    return {"env_steps": state["env_steps"], "first_95": first_at(history, 0.95)}


def build(episodes: int, out: Path) -> dict[str, Any]:
    runs = plan()
    results: dict[str, Any] = {}
    rows = [(v, "") for v in ABLATIONS] + [(v, "-seed2") for v in SECOND_SEED]
    for variant, seed in rows:
        n3, n6 = runs[f"ablate-{variant}-food-3{seed}"], runs[f"ablate-{variant}-food-6{seed}"]
        variant = variant + (" (seed 2)" if seed else "")
        policy = ROOT / n6.snapshot(n6.updates)
        if not policy.is_file():
            print(f"{variant}: {policy.relative_to(ROOT)} missing (run not finished); skipped")
            continue
        row: dict[str, Any] = {
            "policy": str(policy.relative_to(ROOT)),
            "n3": training_record(ROOT / n3.dir),
            "n6": training_record(ROOT / n6.dir),
        }
        for n in TESTED:
            result = evaluate(policy, EvalSpec("food", n, episodes=episodes))
            row[f"on-{n}"] = {k: result["metrics"][k] for k in ("S%", "MEL")}
            print(f"{variant} on n = {n}: S% {row[f'on-{n}']['S%']['mean']:.1f}", flush=True)
        results[variant] = row
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(table(results, episodes))
    plot_curves(
        [ROOT / Path(row["policy"]).parents[1] for row in results.values()], out / "curves.png"
    )
    return results


def table(results: dict[str, Any], episodes: int) -> str:
    def steps(value: int | None) -> str:
        return "not reached" if value is None else f"{value / 1e6:.2f}M"

    head = "| variant | change | n = 3: 95% at | " + " | ".join(
        f"on n = {n}: S% / MEL" for n in TESTED
    )
    lines = [head + " |", "|" + "---|" * (3 + len(TESTED))]

    def number(value: float | None, digits: int = 1) -> str:
        return "-" if value is None else f"{value:.{digits}f}"  # MEL: no episode solved

    for variant, row in results.items():
        cells = [
            f"{number(row[f'on-{n}']['S%']['mean'])} ± {number(row[f'on-{n}']['S%']['ci95'])} / "
            f"{number(row[f'on-{n}']['MEL']['mean'])}"
            for n in TESTED
        ]
        lines.append(
            f"| `{variant}` | {CHANGES[variant.split()[0]]} | {steps(row['n3']['first_95'])} | "
            + " | ".join(cells)
            + " |"
        )
    lines.append("")
    lines.append(
        f"{episodes} episodes per cell, seed 12345, 95% intervals; `python training/ablations.py "
        f"--episodes {episodes}`."
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "ablations")
    args = parser.parse_args()
    configure_simulation_process(1)
    build(args.episodes, args.out)


if __name__ == "__main__":
    main()
