"""Fig. 3: each food policy (trained n = 3, 6, 12, 18, 24) tested on n = 3 ... 48 (mpe), as a
markdown table and as heat maps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from spsp_policy.reports.cells import mean
from spsp_policy.reports.evaluations import Evaluator
from spsp_policy.reports.paper import FIG3_TESTED, FOOD_SIZES, NOT_TRAINED, Column


def evaluate_fig3(
    weights: Path, methods: list[str], run: Evaluator
) -> dict[str, dict[str, Any] | None]:
    """{stem: {"n=<tested>": result}} of every food policy of Fig. 3; None where not shipped."""
    fig3: dict[str, dict[str, Any] | None] = {}
    for method in methods:
        for trained in FOOD_SIZES:
            stem = Column("food", trained).stem(method)
            path = weights / f"{stem}.safetensors"
            fig3[stem] = (
                {f"n={t}": run(path, method, "food", t) for t in FIG3_TESTED}
                if path.is_file()
                else None
            )
    return fig3


def fig3_grid(fig3: dict[str, dict[str, Any] | None], method: str) -> np.ndarray:
    """[trained, tested] S% of a method's food policies; NaN rows where not trained."""
    grid = np.full((len(FOOD_SIZES), len(FIG3_TESTED)), np.nan)
    for r, trained in enumerate(FOOD_SIZES):
        row = fig3.get(Column("food", trained).stem(method))
        for c, tested in enumerate(FIG3_TESTED):
            value = mean(row[f"n={tested}"], "S%") if row is not None else None
            if value is not None:
                grid[r, c] = value
    return grid


def fig3_markdown(grids: dict[str, np.ndarray]) -> list[str]:
    """One table per method; the trained size's own column in bold."""
    title = "# Fig. 3 (measured): S% of each food policy, trained n in rows, tested n in columns"
    lines = [title, ""]
    for method, grid in grids.items():
        lines += [f"## {method.upper()}", ""]
        lines.append("| trained \\ tested | " + " | ".join(str(t) for t in FIG3_TESTED) + " |")
        lines.append("|---|" + "---|" * len(FIG3_TESTED))
        for r, trained in enumerate(FOOD_SIZES):
            if np.isnan(grid[r]).all():
                lines.append(f"| {trained} ({NOT_TRAINED}) |" + " - |" * len(FIG3_TESTED))
                continue
            cells = [
                f"**{v:.1f}**" if tested == trained else f"{v:.1f}"
                for tested, v in zip(FIG3_TESTED, grid[r], strict=True)
            ]
            lines.append(f"| {trained} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def plot_fig3(grids: dict[str, np.ndarray], path: Path) -> list[np.ndarray]:
    """Fig. 3 as heat maps, one panel per method; constrained layout keeps each panel's axis
    labels clear of its neighbour. Returns the matrices drawn, one per panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(grids), figsize=(4.8 * len(grids) + 1.0, 3.8), layout="constrained", squeeze=False
    )
    image, drawn = None, []
    for ax, (method, grid) in zip(axes[0], grids.items(), strict=True):
        image = ax.imshow(np.ma.masked_invalid(grid), vmin=0, vmax=100, cmap="viridis")
        drawn.append(np.ma.filled(image.get_array(), np.nan))
        ax.set_facecolor("0.85")  # rows not trained show the background
        for r in range(grid.shape[0]):
            if np.isnan(grid[r]).all():
                middle = grid.shape[1] / 2 - 0.5
                ax.text(middle, r, NOT_TRAINED, ha="center", va="center", color="0.35", fontsize=9)
                continue
            for c, value in enumerate(grid[r]):
                color = "k" if value > 60 else "w"
                ax.text(c, r, f"{value:.0f}", ha="center", va="center", fontsize=9, color=color)
        ax.set_xticks(range(len(FIG3_TESTED)), [str(t) for t in FIG3_TESTED])
        ax.set_yticks(range(len(FOOD_SIZES)), [str(s) for s in FOOD_SIZES])
        ax.set_xlabel("tested n")
        ax.set_ylabel("trained n")
        ax.set_title(f"{method.upper()}: S% (food collection)")
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.9, label="S%")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return drawn
