"""Table 1: every cell evaluated, then laid out as the paper prints it, a row per backend and
the sim-to-sim gap beside the paper's row.

Each method gets the paper's row (where the paper has one), a row per backend (`mpe`, the
training physics; `pymunk`, the ROS sim node's world, on the same episodes) and, when both ran,
their difference.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spsp_policy.reports.cells import gap, mean, number
from spsp_policy.reports.evaluations import Evaluator
from spsp_policy.reports.paper import (
    NOT_TRAINED,
    OBSTACLES,
    PAPER_TABLE1,
    TABLE1_COLUMNS,
    Column,
)

_FOOD_KEYS = (("S%", 1), ("MER", 2), ("MEL", 2))


def food_cell(result: dict[str, Any], base: dict[str, Any] | None = None) -> str:
    """S%/MER/MEL of a result; with `base`, the difference result - base."""
    if base is None:
        return "/".join(number(mean(result, key), d) for key, d in _FOOD_KEYS)
    return "/".join(number(gap(result, base, key), d, signed=True) for key, d in _FOOD_KEYS)


def wolves_cell(
    results: Sequence[dict[str, Any]], bases: Sequence[dict[str, Any]] | None = None
) -> str:
    """Scores of the generalization columns; with `bases`, the differences."""
    if bases is None:
        return "/".join(number(mean(r, "Score"), 3) for r in results)
    pairs = zip(results, bases, strict=True)
    return "/".join(number(gap(r, b, "Score"), 3, signed=True) for r, b in pairs)


def evaluate_table1(
    weights: Path, methods: list[str], backends: Sequence[str], run: Evaluator
) -> dict[str, dict[str, Any]]:
    """{stem: {backend: result}} (food) or {stem: {"m=<k>": {backend: result}}} (wolves) for
    every cell of Table 1; None where the policy file is not shipped."""
    table: dict[str, dict[str, Any]] = {"food": {}, "wolves": {}}
    for column in TABLE1_COLUMNS:
        for method in methods:
            stem, path = column.stem(method), weights / f"{column.stem(method)}.safetensors"
            if not path.is_file():
                table[column.task][stem] = None
            elif column.task == "food":
                table["food"][stem] = {
                    b: run(path, method, "food", column.n, backend=b) for b in backends
                }
            else:
                table["wolves"][stem] = {
                    f"m={k}": {b: run(path, method, "wolves", column.n, k, b) for b in backends}
                    for k in column.tested_sheep
                }
    return table


_TITLES = {
    "food": "Sheep food collection: S% / MER / MEL",
    "wolves": f"Wolves predation, l = {OBSTACLES}: mean score, tested with m - 1 / m / m + 1 "
    "sheep (m - 1 = 0 has no prey)",
}


def _cell(task: str, cell: dict[str, Any], column: Column, backend: str | None) -> str:
    """A measured cell: `backend`'s values, or (None) the pymunk - mpe gap."""
    if task == "food":
        return food_cell(cell[backend]) if backend else food_cell(cell["pymunk"], cell["mpe"])
    tests = [cell[f"m={k}"] for k in column.tested_sheep]
    if backend:
        return wolves_cell([t[backend] for t in tests])
    return wolves_cell([t["pymunk"] for t in tests], [t["mpe"] for t in tests])


def table1_markdown(
    table: dict[str, dict[str, Any]], methods: list[str], backends: Sequence[str]
) -> list[str]:
    """Table 1 as two markdown tables (food, wolves) of five columns each, rows per method:
    the paper's values, each backend's, and the pymunk - mpe gap when both ran."""
    both = "pymunk" in backends and "mpe" in backends
    lines: list[str] = []
    for task, title in _TITLES.items():
        columns = [c for c in TABLE1_COLUMNS if c.task == task]
        lines += [f"## {title}", ""]
        lines.append("| method | source | " + " | ".join(c.header for c in columns) + " |")
        lines.append("|---|---|" + "---|" * len(columns))
        lines.append("| | | " + " | ".join(c.subheader for c in columns) + " |")
        for method in methods:
            label = method.upper()
            if method in PAPER_TABLE1[task]:
                digits = (1, 2, 2) if task == "food" else (3, 3, 3)
                printed = PAPER_TABLE1[task][method]
                paper = [
                    "/".join(number(v, d) for v, d in zip(printed[c.n], digits, strict=False))
                    for c in columns
                ]
                lines.append(f"| {label} | paper | " + " | ".join(paper) + " |")
            rows = [(b, b) for b in backends] + ([("pymunk - mpe", None)] if both else [])
            for source, backend in rows:
                cells = []
                for column in columns:
                    cell = table[task][column.stem(method)]
                    cells.append(
                        NOT_TRAINED if cell is None else _cell(task, cell, column, backend)
                    )
                lines.append(f"| {label} | {source} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines
