"""Issue 12's targets, each met or missed: food S% >= 99 and MEL at or below the paper's at the
large sizes, SPSP's wolves Score above TRANSFER's, and SPSP (or a variant) at or above TRANSFER
in food S%, on Table 1's columns and Fig. 3's generalization cells."""

from __future__ import annotations

from typing import Any

from spsp_policy.reports.cells import mean, with_ci
from spsp_policy.reports.paper import (
    FIG3_TESTED,
    FOOD_SIZES,
    NOT_TRAINED,
    PAPER_METHODS,
    PAPER_TABLE1,
    TABLE1_COLUMNS,
    Column,
)

TARGET_FOOD_SIZES = (12, 18, 24)  # issue 12: S% >= 99 and MEL at or below the paper's here
TARGET_S_PERCENT = 99.0


def _verdict(met: bool | None) -> str:
    return NOT_TRAINED if met is None else ("met" if met else "**missed**")


def targets_markdown(
    table: dict[str, dict[str, Any]],
    fig3: dict[str, dict[str, Any] | None],
    methods: list[str],
    backend: str,
) -> list[str]:
    """Issue 12's targets, each met or missed by the means of `backend`'s evaluations (95%
    intervals shown): food S% and MEL at the large sizes, SPSP (or a variant) against TRANSFER
    in wolves Score, food S% and Fig. 3's generalization cells where TRANSFER is below 99."""
    spsp_family = [m for m in methods if m != "transfer"]
    verdicts: list[bool] = []

    def food(method: str, n: int) -> dict[str, Any] | None:
        cell = table["food"].get(Column("food", n).stem(method))
        return None if cell is None else cell[backend]

    def judge(met: bool | None, method: str = "spsp") -> str:
        """The verdict; counted in the summary for the paper's methods (a variant's own rows in
        the first two tables are shown beside them, not counted)."""
        if met is not None and method in PAPER_METHODS:
            verdicts.append(met)
        return _verdict(met)

    lines = ["## Food collection: S% >= 99 and MEL at or below the paper's", ""]
    lines.append("| method | n | S% | MEL | paper MEL | S% >= 99 | MEL <= paper |")
    lines.append("|---|---|---|---|---|---|---|")
    for method in methods:
        paper = PAPER_TABLE1["food"].get(method, PAPER_TABLE1["food"]["spsp"])
        for n in TARGET_FOOD_SIZES:
            result = food(method, n)
            s, mel = mean(result, "S%"), mean(result, "MEL")
            lines.append(
                f"| {method.upper()} | {n} | {with_ci(result, 'S%', 1)} | "
                f"{with_ci(result, 'MEL', 2)} | {paper[n][2]:.2f} | "
                f"{judge(None if s is None else s >= TARGET_S_PERCENT, method)} | "
                f"{judge(None if mel is None else mel <= paper[n][2], method)} |"
            )
    lines += ["", "## Wolves: SPSP's Score above TRANSFER's (trained prey count)", ""]
    lines.append("| method | n, m | Score | TRANSFER | above TRANSFER |")
    lines.append("|---|---|---|---|---|")
    for method in spsp_family:
        for column in (c for c in TABLE1_COLUMNS if c.task == "wolves"):
            cells = [table["wolves"].get(column.stem(x)) for x in (method, "transfer")]
            ours, theirs = (None if c is None else c[f"m={column.m}"][backend] for c in cells)
            a, b = mean(ours, "Score"), mean(theirs, "Score")
            lines.append(
                f"| {method.upper()} | {column.n}, {column.m} | {with_ci(ours, 'Score', 3)} | "
                f"{with_ci(theirs, 'Score', 3)} | "
                f"{judge(None if a is None or b is None else a > b, method)} |"
            )
    lines += ["", "## Food: SPSP (or a variant) at or above TRANSFER in S%", ""]
    lines.append(
        "Table 1's food columns (trained = tested), then Fig. 3's generalization cells where "
        "TRANSFER is below 99 (tested on another n than trained). Best: the SPSP method "
        "with the highest S% there."
    )
    lines += ["", "| trained n | tested n | best | S% | TRANSFER | at or above |"]
    lines.append("|---|---|---|---|---|---|")
    cells = [(n, n) for n in FOOD_SIZES] + [
        (trained, tested) for trained in FOOD_SIZES for tested in FIG3_TESTED if tested != trained
    ]
    for trained, tested in cells:
        key = f"n={tested}"
        base_row = fig3.get(Column("food", trained).stem("transfer"))
        base = None if base_row is None else base_row[key]
        base_s = mean(base, "S%")
        if trained != tested and base_s is not None and base_s >= TARGET_S_PERCENT:
            continue  # TRANSFER is at 99 or above: no target in this cell
        ours = [
            (m, fig3[stem][key])
            for m in spsp_family
            if fig3.get(stem := Column("food", trained).stem(m)) is not None
        ]
        best_method, best = max(ours, key=lambda x: mean(x[1], "S%") or 0.0, default=("-", None))
        best_s = mean(best, "S%")
        met = None if best_s is None or base_s is None else best_s >= base_s
        lines.append(
            f"| {trained} | {tested} | {best_method if best is not None else '-'} | "
            f"{with_ci(best, 'S%', 1)} | {with_ci(base, 'S%', 1)} | {judge(met)}"
            f"{' (equal)' if met and best_s == base_s else ''} |"
        )
    summary = (
        f"{sum(verdicts)} of {len(verdicts)} targets met, by the means of the {backend} "
        "evaluations (Fig. 3: mpe). Not counted: a target whose policies are not all trained, "
        "and a variant's own rows in the first two tables (shown for comparison). 'equal': "
        "met with the same S% (e.g. both 0.0)."
    )
    return ["# Targets (issue 12)", "", summary, "", *lines, ""]
