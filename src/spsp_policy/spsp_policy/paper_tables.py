"""The paper's Table 1, the wolves generalization columns and Fig. 3, from shipped weights.

Policy files are found by name in `--weights`:

    <method>-food-<n>.safetensors          food collection, trained with n sheep
    <method>-wolves-<n>-<m>.safetensors    wolves predation, trained with n wolves, m sheep

For each: Table 1 evaluates it on the size it was trained on (food: S%/MER/MEL; wolves: Score
for m - 1, m, m + 1 sheep, the paper's generalization columns); Fig. 3 evaluates every food
policy on every trained size. Missing files are reported and skipped. Writes `table1.md`,
`fig3.png` and `results.json` to `--out`.

    python -m spsp_policy.paper_tables --weights weights --out results --episodes 500
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

from spsp_policy.evaluate import EvalSpec, evaluate
from spsp_sim.runtime import configure_simulation_process

METHODS = ("transfer", "spsp")
FOOD_SIZES = (3, 6, 12, 18, 24)
_FOOD = re.compile(r"^(?P<method>\w+)-food-(?P<n>\d+)$")
_WOLVES = re.compile(r"^(?P<method>\w+)-wolves-(?P<n>\d+)-(?P<m>\d+)$")


def find_policies(weights: Path) -> tuple[dict[tuple[str, int], Path], dict[tuple, Path]]:
    food, wolves = {}, {}
    for path in sorted(weights.glob("*.safetensors")):
        if match := _FOOD.match(path.stem):
            food[(match["method"], int(match["n"]))] = path
        elif match := _WOLVES.match(path.stem):
            wolves[(match["method"], int(match["n"]), int(match["m"]))] = path
    return food, wolves


def _cell(result: dict[str, Any], keys: tuple[str, ...]) -> str:
    parts = []
    for key in keys:
        mean = result["metrics"][key]["mean"]
        parts.append("n/a" if mean is None else f"{mean:.1f}" if key == "S%" else f"{mean:.2f}")
    return "/".join(parts)


def build(weights: Path, out: Path, episodes: int, seed: int) -> dict[str, Any]:
    food, wolves = find_policies(weights)
    results: dict[str, Any] = {"food": {}, "food_generalization": {}, "wolves": {}}
    food_sizes = sorted({n for _, n in food})
    for (method, n), path in food.items():
        results["food"][f"{method}-{n}"] = evaluate(
            path, EvalSpec("food", n, episodes=episodes, seed=seed)
        )
        for tested in food_sizes:
            spec = EvalSpec("food", tested, episodes=episodes, seed=seed)
            key = f"{method}-{n}-on-{tested}"
            results["food_generalization"][key] = (
                results["food"][f"{method}-{n}"] if tested == n else evaluate(path, spec)
            )
    for (method, n, m), path in wolves.items():
        for tested_m in (m - 1, m, m + 1):
            if tested_m < 1:
                continue
            spec = EvalSpec("wolves", n, n_sheep=tested_m, episodes=episodes, seed=seed)
            results["wolves"][f"{method}-{n}-{m}-on-{tested_m}"] = evaluate(path, spec)

    lines = ["# Table 1 (measured)", "", f"{episodes} episodes per cell, seed {seed}.", ""]
    if food_sizes:
        lines += ["Sheep food collection, S% / MER / MEL", ""]
        lines += ["| method | " + " | ".join(f"n = {n}" for n in food_sizes) + " |"]
        lines += ["|---|" + "---|" * len(food_sizes)]
        for method in METHODS:
            row = [
                _cell(results["food"][f"{method}-{n}"], ("S%", "MER", "MEL"))
                if f"{method}-{n}" in results["food"] else "missing"
                for n in food_sizes
            ]  # fmt: skip
            lines.append(f"| {method.upper()} | " + " | ".join(row) + " |")
        lines.append("")
    wolf_sizes = sorted({(n, m) for _, n, m in wolves})
    if wolf_sizes:
        lines += [
            "Wolves predation, mean score (trained with m sheep; tested with m-1 / m / m+1)",
            "",
        ]
        lines += ["| method | " + " | ".join(f"n = {n}, m = {m}" for n, m in wolf_sizes) + " |"]
        lines += ["|---|" + "---|" * len(wolf_sizes)]
        for method in METHODS:
            row = []
            for n, m in wolf_sizes:
                cells = [
                    _cell(results["wolves"][key], ("Score",))
                    for tested in (m - 1, m, m + 1)
                    if (key := f"{method}-{n}-{m}-on-{tested}") in results["wolves"]
                ]
                row.append(" / ".join(cells) if cells else "missing")
            lines.append(f"| {method.upper()} | " + " | ".join(row) + " |")
        lines.append("")
    missing = [
        f"{method}-food-{n}" for method in METHODS for n in food_sizes if (method, n) not in food
    ]
    if missing:
        lines += ["Missing policy files: " + ", ".join(missing), ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "table1.md").write_text("\n".join(lines))
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    if food_sizes:
        plot_generalization(results["food_generalization"], food_sizes, out / "fig3.png")
    return results


def plot_generalization(results: dict[str, Any], sizes: list[int], path: Path) -> None:
    """Fig. 3: success rate of each food policy (rows: trained n) on each tested n (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, len(METHODS), figsize=(4.2 * len(METHODS), 3.8), squeeze=False)
    for ax, method in zip(axes[0], METHODS, strict=True):
        grid = np.full((len(sizes), len(sizes)), np.nan)
        for r, trained in enumerate(sizes):
            for c, tested in enumerate(sizes):
                result = results.get(f"{method}-{trained}-on-{tested}")
                if result is not None and result["metrics"]["S%"]["mean"] is not None:
                    grid[r, c] = result["metrics"]["S%"]["mean"]
        image = ax.imshow(grid, vmin=0, vmax=100, cmap="viridis")
        for r in range(len(sizes)):
            for c in range(len(sizes)):
                if np.isfinite(grid[r, c]):
                    ax.text(c, r, f"{grid[r, c]:.0f}", ha="center", va="center", color="w")
        ax.set_xticks(range(len(sizes)), [str(s) for s in sizes])
        ax.set_yticks(range(len(sizes)), [str(s) for s in sizes])
        ax.set_xlabel("tested n")
        ax.set_ylabel("trained n")
        ax.set_title(f"{method.upper()}: S% (food collection)")
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=Path("weights"))
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args(argv)
    configure_simulation_process(1)
    build(args.weights, args.out, args.episodes, args.seed)
    print((args.out / "table1.md").read_text())


if __name__ == "__main__":
    main()
