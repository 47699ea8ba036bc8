"""The paper's Table 1 and Fig. 3 from the shipped weights, beside the paper's printed values.

Policy files are found by name in `--weights`; a method is `transfer`, `spsp` or any SPSP
variant of `spsp_policy.networks.METHODS` (e.g. `spsp-skip`), which gets rows of its own:

    <method>-food-<n>.safetensors          food collection, trained with n sheep
    <method>-wolves-<n>-<m>.safetensors    wolves predation, trained with n wolves, m sheep

Table 1 always has the paper's ten columns, so a missing policy shows as "not trained" instead
of a column silently disappearing: food n = 3, 6, 12, 18, 24 (S% / MER / MEL on the trained
size) and wolves n = 3, 6, 9, 12, 15 with m = n / 3 sheep and l = 2 obstacles (Score tested
with m - 1, m and m + 1 sheep; m - 1 = 0 has no prey, so n = 3 has two, as in the paper). Each
method gets the paper's row, a row per backend (`--backends`: `mpe`, the training physics;
`pymunk`, the ROS sim node's world, on the same episodes) and their difference, the sim-to-sim
gap. Fig. 3 tests the food policies trained at n = 3, 6, 12, 18, 24 on n = 3, 6, 9, 12, 18, 24,
30 (mpe). Writes table1.md, fig3.md, fig3.png, targets.md (issue 12's targets, each met or
missed) and results.json to `--out`; `--page RESULTS.md` also puts them in that page's
generated section.

An evaluation already in `--out`'s results.json is reused when its policy file (by sha256), its
spec and the learning core's source (the simulators, networks and sampling it ran) are all the
same, so a rerun after shipping one policy evaluates only that one; `--fresh` evaluates all.
Each new evaluation goes to `--out`'s evaluations.jsonl as it finishes: a run that is stopped
(Ctrl-C, the end of a session) continues where it stopped when started again.

    python -m spsp_policy.paper_tables --weights weights --out results --episodes 500
    python -m spsp_policy.paper_tables --out /tmp/tables --episodes 50 --backends mpe  # quick
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

import spsp_policy
import spsp_sim
from spsp_policy import pages
from spsp_policy.evaluate import (
    BACKENDS,
    EvalSpec,
    add_latency_arguments,
    evaluate,
    format_metrics,
    latency_options,
)
from spsp_policy.networks import METHODS
from spsp_sim.runtime import configure_simulation_process

PAPER_METHODS = ("transfer", "spsp")  # the paper's rows; shipped variants follow them
FOOD_SIZES = (3, 6, 12, 18, 24)  # Table 1's food columns, and Fig. 3's trained sizes
WOLVES_SIZES = (3, 6, 9, 12, 15)  # Table 1's wolves columns, with m = n / 3 sheep
FIG3_TESTED = (3, 6, 9, 12, 18, 24, 30)
OBSTACLES = 2  # l in every wolves column of the paper
NOT_TRAINED = "not trained"

# Table 1 as printed in the paper (../shared/paper/spsp-paper.txt, section 4.2, "Table 1.
# Simulation test performance of our method and baseline method ..."; its en dashes are minus
# signs). Food: n -> (S%, MER, MEL). Wolves: n -> Score tested with m - 1, m, m + 1 sheep,
# m = n / 3 (n = 3: m = 1 and 2 only).
PAPER_TABLE1: dict[str, dict[str, dict[int, tuple[float, ...]]]] = {
    "food": {
        "transfer": {
            3: (97.6, -3.92, 14.01),
            6: (99.4, -2.01, 12.69),
            12: (98.6, -1.24, 13.65),
            18: (98.2, -0.92, 16.08),
            24: (97.2, -0.87, 18.99),
        },
        "spsp": {
            3: (99.2, -3.80, 13.62),
            6: (100.0, -1.91, 12.02),
            12: (100.0, -1.11, 12.51),
            18: (100.0, -0.72, 13.34),
            24: (99.4, -0.64, 15.58),
        },
    },
    "wolves": {
        "transfer": {
            3: (-0.067, -0.092),
            6: (-0.599, -0.520, -0.479),
            9: (-0.887, -0.752, -0.692),
            12: (-1.082, -0.967, -0.872),
            15: (-1.282, -1.158, -1.083),
        },
        "spsp": {
            3: (0.129, -0.010),
            6: (-0.287, -0.166, 0.018),
            9: (-0.464, -0.359, -0.252),
            12: (-0.523, -0.466, -0.397),
            15: (-0.775, -0.710, -0.641),
        },
    },
}

_POLICY_NAME = re.compile(r"^(?P<method>.+)-(?:food-\d+|wolves-\d+-\d+)$")


@dataclass(frozen=True)
class Column:
    """One of Table 1's ten columns: the size a policy is trained on, and what it is tested on."""

    task: str  # "food" or "wolves"
    n: int

    @property
    def m(self) -> int:
        """Sheep the wolves are trained with (the paper: n / 3); 0 for food."""
        return self.n // 3 if self.task == "wolves" else 0

    def stem(self, method: str) -> str:
        """The policy file's name without its suffix."""
        if self.task == "food":
            return f"{method}-food-{self.n}"
        return f"{method}-wolves-{self.n}-{self.m}"

    @property
    def tested_sheep(self) -> tuple[int, ...]:
        """Wolves: the sheep counts of the generalization columns; food: none."""
        if self.task == "food":
            return ()
        return tuple(k for k in (self.m - 1, self.m, self.m + 1) if k >= 1)

    @property
    def header(self) -> str:
        if self.task == "food":
            return f"n = {self.n}"
        return f"n = {self.n}, l = {OBSTACLES} (m = {self.m})"

    @property
    def subheader(self) -> str:
        """What a cell holds, as the paper's second header row says it."""
        if self.task == "food":
            return "S%/MER/MEL"
        return "/".join(f"m = {k}" for k in self.tested_sheep)


TABLE1_COLUMNS = tuple(Column("food", n) for n in FOOD_SIZES) + tuple(
    Column("wolves", n) for n in WOLVES_SIZES
)


def find_methods(weights: Path) -> tuple[list[str], list[str]]:
    """The methods to show (the paper's, then the variants with a file in `weights`) and the
    policy files that fit no method (reported, not evaluated)."""
    variants, unknown = set(), []
    for path in sorted(weights.glob("*.safetensors")):
        match = _POLICY_NAME.match(path.stem)
        if match and match["method"] in METHODS:
            variants.add(match["method"])
        else:
            unknown.append(path.name)
    return list(PAPER_METHODS) + sorted(variants - set(PAPER_METHODS)), unknown


# The source an evaluation runs: both core packages but their ROS nodes, this module's
# reporting neighbours (changing a table's layout must not re-run its evaluations) and the
# trainer's own modules (an evaluation samples actions with ppo/algorithm.py alone; changing
# how a run trains must not re-run the evaluations of the policies it trained). Names match a
# path component, paths with a / the whole relative path; tests/unit/test_paper_tables.py
# traces an evaluation and finds none of these run.
_NOT_EVALUATION_CODE = {
    "nodes", "paper_tables.py", "progress.py", "pages.py",
    "ppo/__main__.py", "ppo/args.py", "ppo/checkpoint.py", "ppo/distributed.py",
    "ppo/rollout.py", "ppo/shards.py", "ppo/train.py",
}  # fmt: skip


def _not_evaluation_code(relative: Path) -> bool:
    return bool(_NOT_EVALUATION_CODE & {*relative.parts, relative.as_posix()})


def source_digest(roots: Sequence[Path]) -> str:
    """sha256 of the .py and .c files under `roots` (names and contents), but for
    `_NOT_EVALUATION_CODE`."""
    digest = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*")):
            relative = path.relative_to(root)
            if path.suffix not in (".py", ".c") or _not_evaluation_code(relative):
                continue
            digest.update(f"{root.name}/{relative.as_posix()}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def code_fingerprint() -> str:
    """The digest of the learning core's source (simulators, networks, sampling)."""
    return source_digest([Path(p.__file__).parent for p in (spsp_sim, spsp_policy)])


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _reuse_key(policy_sha256: str, spec: dict[str, Any], code_sha256: str) -> str:
    return json.dumps([policy_sha256, spec, code_sha256], sort_keys=True)


def _recorded_key(node: dict[str, Any]) -> str:
    """The reuse key of a recorded evaluation (results.json's or the journal's)."""
    return _reuse_key(node["policy_sha256"], node["spec"], node["code_sha256"])


JOURNAL = "evaluations.jsonl"  # in --out: each new evaluation, as it finishes


def journal_results(path: Path) -> dict[str, dict[str, Any]]:
    """The evaluations an interrupted run appended to its journal, by their reuse key; a line
    cut short by the interruption is skipped."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        return {}
    found: dict[str, dict[str, Any]] = {}
    for number, line in enumerate(lines, 1):
        try:
            node = json.loads(line)
            found[_recorded_key(node)] = node
        except (ValueError, KeyError, TypeError):
            print(f"{path}:{number}: not a whole evaluation, skipped", file=sys.stderr)
    return found


def previous_results(path: Path) -> dict[str, dict[str, Any]]:
    """The evaluations of an earlier results.json that can be reused, by their reuse key; none
    (with a warning, the file left as it is until it is rewritten) if it cannot be read."""
    try:
        earlier = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as error:
        print(f"{path}: not reused, evaluating everything ({error})", file=sys.stderr)
        return {}
    found: dict[str, dict[str, Any]] = {}

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if {"policy_sha256", "code_sha256", "spec", "metrics"} <= node.keys():
                found[_recorded_key(node)] = node
                return
            for value in node.values():
                walk(value)

    walk(earlier.get("table1") if isinstance(earlier, dict) else None)
    walk(earlier.get("fig3") if isinstance(earlier, dict) else None)
    return found


@dataclass
class Evaluator:
    """Evaluates each (policy file, spec) once: Fig. 3's diagonal is Table 1's food row; an
    identical evaluation in `previous` (same file contents, spec and core source) is reused.
    Each new one is appended to `journal` at once, so an interrupted run loses none."""

    episodes: int
    seed: int
    workers: int = 1
    previous: dict[str, dict[str, Any]] = field(default_factory=dict)
    journal: Path | None = None
    latency: dict[str, Any] = field(default_factory=dict)  # EvalSpec's latency fields
    cache: dict[tuple[Path, EvalSpec], dict[str, Any]] = field(default_factory=dict)
    code_sha256: str = field(default_factory=lambda: code_fingerprint())
    evaluated: int = 0
    reused: int = 0

    def __call__(
        self, path: Path, method: str, task: str, n: int, m: int = 1, backend: str = "mpe"
    ) -> dict[str, Any]:
        spec = EvalSpec(
            task, n, n_sheep=m, n_obstacles=OBSTACLES, episodes=self.episodes, seed=self.seed,
            backend=backend, **self.latency,
        )  # fmt: skip
        if (path, spec) in self.cache:
            return self.cache[(path, spec)]
        policy_sha256 = _file_sha256(path)
        earlier = self.previous.get(_reuse_key(policy_sha256, spec.record(), self.code_sha256))
        if earlier is not None and earlier.get("method") == method:
            result = dict(earlier, policy=str(path))
            self.reused += 1
        else:
            started = time.perf_counter()
            result = evaluate(path, spec, self.workers)
            if result["method"] != method:
                raise ValueError(f"{path}: holds a {result['method']} policy, not {method}")
            wall = time.perf_counter() - started
            print(f"{path.name}: {format_metrics(result)} [{wall:.1f} s]", file=sys.stderr)
            result.update(policy_sha256=policy_sha256, code_sha256=self.code_sha256)
            self.evaluated += 1
            if self.journal is not None:
                with self.journal.open("a") as f:
                    f.write(json.dumps(result) + "\n")
                    f.flush()
                    os.fsync(f.fileno())  # on disk: minutes of work, kept across a power cut
        self.cache[(path, spec)] = result
        return result


def _mean(result: dict[str, Any] | None, key: str) -> float | None:
    return None if result is None else result["metrics"][key]["mean"]


def _number(value: float | None, digits: int, signed: bool = False) -> str:
    if value is None:
        return "n/a"
    value = round(value, digits) + 0.0  # no "-0.00"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def _gap(result: dict[str, Any], base: dict[str, Any], key: str) -> float | None:
    a, b = _mean(result, key), _mean(base, key)
    return None if a is None or b is None else a - b


_FOOD_KEYS = (("S%", 1), ("MER", 2), ("MEL", 2))


def food_cell(result: dict[str, Any], base: dict[str, Any] | None = None) -> str:
    """S%/MER/MEL of a result; with `base`, the difference result - base."""
    if base is None:
        return "/".join(_number(_mean(result, key), d) for key, d in _FOOD_KEYS)
    return "/".join(_number(_gap(result, base, key), d, signed=True) for key, d in _FOOD_KEYS)


def wolves_cell(
    results: Sequence[dict[str, Any]], bases: Sequence[dict[str, Any]] | None = None
) -> str:
    """Scores of the generalization columns; with `bases`, the differences."""
    if bases is None:
        return "/".join(_number(_mean(r, "Score"), 3) for r in results)
    pairs = zip(results, bases, strict=True)
    return "/".join(_number(_gap(r, b, "Score"), 3, signed=True) for r, b in pairs)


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
                table["food"][stem] = {b: run(path, method, "food", column.n, backend=b)
                                       for b in backends}  # fmt: skip
            else:
                table["wolves"][stem] = {
                    f"m={k}": {b: run(path, method, "wolves", column.n, k, b) for b in backends}
                    for k in column.tested_sheep
                }
    return table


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


def table1_markdown(
    table: dict[str, dict[str, Any]], methods: list[str], backends: Sequence[str]
) -> list[str]:
    """Table 1 as two markdown tables (food, wolves) of five columns each, rows per method:
    the paper's values, each backend's, and the pymunk - mpe gap when both ran."""
    gap = "pymunk" in backends and "mpe" in backends
    lines: list[str] = []
    for task, title in (
        ("food", "Sheep food collection: S% / MER / MEL"),
        ("wolves", f"Wolves predation, l = {OBSTACLES}: mean score, tested with m - 1 / m / "
                   "m + 1 sheep (m - 1 = 0 has no prey)"),
    ):  # fmt: skip
        columns = [c for c in TABLE1_COLUMNS if c.task == task]
        lines += [f"## {title}", ""]
        lines.append("| method | source | " + " | ".join(c.header for c in columns) + " |")
        lines.append("|---|---|" + "---|" * len(columns))
        lines.append("| | | " + " | ".join(c.subheader for c in columns) + " |")
        for method in methods:
            label = method.upper()
            if method in PAPER_TABLE1[task]:
                digits = (1, 2, 2) if task == "food" else (3, 3, 3)
                paper = [
                    "/".join(
                        _number(v, d)
                        for v, d in zip(PAPER_TABLE1[task][method][c.n], digits, strict=False)
                    )
                    for c in columns
                ]
                lines.append(f"| {label} | paper | " + " | ".join(paper) + " |")
            rows = [(b, b) for b in backends] + ([("pymunk - mpe", None)] if gap else [])
            for source, backend in rows:
                cells = []
                for column in columns:
                    cell = table[task][column.stem(method)]
                    if cell is None:
                        cells.append(NOT_TRAINED)
                    elif task == "food":
                        cells.append(
                            food_cell(cell[backend]) if backend
                            else food_cell(cell["pymunk"], cell["mpe"])
                        )  # fmt: skip
                    else:
                        tests = [cell[f"m={k}"] for k in column.tested_sheep]
                        cells.append(
                            wolves_cell([t[backend] for t in tests]) if backend
                            else wolves_cell([t["pymunk"] for t in tests],
                                             [t["mpe"] for t in tests])
                        )  # fmt: skip
                lines.append(f"| {label} | {source} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def fig3_grid(fig3: dict[str, dict[str, Any] | None], method: str) -> np.ndarray:
    """[trained, tested] S% of a method's food policies; NaN rows where not trained."""
    grid = np.full((len(FOOD_SIZES), len(FIG3_TESTED)), np.nan)
    for r, trained in enumerate(FOOD_SIZES):
        row = fig3.get(Column("food", trained).stem(method))
        for c, tested in enumerate(FIG3_TESTED):
            value = _mean(row[f"n={tested}"], "S%") if row is not None else None
            if value is not None:
                grid[r, c] = value
    return grid


def fig3_markdown(grids: dict[str, np.ndarray]) -> list[str]:
    """One table per method; the trained size's own column in bold."""
    lines = ["# Fig. 3 (measured): S% of each food policy, trained n in rows, tested n in columns",
             ""]  # fmt: skip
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
                ax.text(grid.shape[1] / 2 - 0.5, r, NOT_TRAINED, ha="center", va="center",
                        color="0.35", fontsize=9)  # fmt: skip
                continue
            for c, value in enumerate(grid[r]):
                ax.text(c, r, f"{value:.0f}", ha="center", va="center", fontsize=9,
                        color="k" if value > 60 else "w")  # fmt: skip
        ax.set_xticks(range(len(FIG3_TESTED)), [str(t) for t in FIG3_TESTED])
        ax.set_yticks(range(len(FOOD_SIZES)), [str(s) for s in FOOD_SIZES])
        ax.set_xlabel("tested n")
        ax.set_ylabel("trained n")
        ax.set_title(f"{method.upper()}: S% (food collection)")
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.9, label="S%")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return drawn


TARGET_FOOD_SIZES = (12, 18, 24)  # issue 12: S% >= 99 and MEL at or below the paper's here
TARGET_S_PERCENT = 99.0


def _with_ci(result: dict[str, Any] | None, key: str, digits: int) -> str:
    metric = None if result is None else result["metrics"][key]
    if metric is None or metric["mean"] is None:
        return "n/a"
    ci = f" ± {metric['ci95']:.{digits}f}" if metric["ci95"] is not None else ""
    return f"{metric['mean']:.{digits}f}{ci}"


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
            s, mel = _mean(result, "S%"), _mean(result, "MEL")
            lines.append(
                f"| {method.upper()} | {n} | {_with_ci(result, 'S%', 1)} | "
                f"{_with_ci(result, 'MEL', 2)} | {paper[n][2]:.2f} | "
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
            a, b = _mean(ours, "Score"), _mean(theirs, "Score")
            lines.append(
                f"| {method.upper()} | {column.n}, {column.m} | {_with_ci(ours, 'Score', 3)} | "
                f"{_with_ci(theirs, 'Score', 3)} | "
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
        base_s = _mean(base, "S%")
        if trained != tested and base_s is not None and base_s >= TARGET_S_PERCENT:
            continue  # TRANSFER is at 99 or above: no target in this cell
        ours = [
            (m, fig3[stem][key])
            for m in spsp_family
            if fig3.get(stem := Column("food", trained).stem(m)) is not None
        ]
        best_method, best = max(ours, key=lambda x: _mean(x[1], "S%") or 0.0, default=("-", None))
        best_s = _mean(best, "S%")
        met = None if best_s is None or base_s is None else best_s >= base_s
        lines.append(
            f"| {trained} | {tested} | {best_method if best is not None else '-'} | "
            f"{_with_ci(best, 'S%', 1)} | {_with_ci(base, 'S%', 1)} | {judge(met)}"
            f"{' (equal)' if met and best_s == base_s else ''} |"
        )
    summary = (
        f"{sum(verdicts)} of {len(verdicts)} targets met, by the means of the {backend} "
        "evaluations (Fig. 3: mpe). Not counted: a target whose policies are not all trained, "
        "and a variant's own rows in the first two tables (shown for comparison). 'equal': "
        "met with the same S% (e.g. both 0.0)."
    )
    return ["# Targets (issue 12)", "", summary, "", *lines, ""]


def _demote(lines: list[str], by: int = 2) -> list[str]:
    """Headings `by` levels lower, for a page that holds the files' text under its own."""
    return ["#" * by + line if line.startswith("#") else line for line in lines]


def build(
    weights: Path,
    out: Path,
    episodes: int = 500,
    seed: int = 12345,
    backends: Sequence[str] = BACKENDS,
    workers: int = 1,
    fresh: bool = False,
    page: Path | None = None,
    command: str = "python -m spsp_policy.paper_tables",
    latency: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate every shipped policy of Table 1 and Fig. 3; write the five files to `out`, and
    with `page`, the same tables into its `paper_tables` section (`spsp_policy.pages`).
    `latency`: EvalSpec's latency fields (`evaluate.latency_options`) for every cell.
    Evaluations in `out`'s results.json are reused where nothing they depend on changed, unless
    `fresh`."""
    unknown_backends = [b for b in backends if b not in BACKENDS]
    if unknown_backends or not backends:
        raise ValueError(f"backends {list(backends)}: choose from {', '.join(BACKENDS)}")
    methods, unknown = find_methods(weights)
    journal = out / JOURNAL
    if fresh:
        journal.unlink(missing_ok=True)
    previous = {} if fresh else previous_results(out / "results.json") | journal_results(journal)
    out.mkdir(parents=True, exist_ok=True)
    latency = latency or {}
    run = Evaluator(episodes, seed, workers, previous, journal, latency)
    played_with = EvalSpec("food", 1, **latency).record()
    with_latency = {k: v for k, v in played_with.items() if k in latency}
    if with_latency and "pymunk" in backends:
        raise ValueError("latency options play the mpe backend only: give --backends mpe")
    table = evaluate_table1(weights, methods, backends, run)
    fig3 = evaluate_fig3(weights, methods, run)
    grids = {method: fig3_grid(fig3, method) for method in methods}

    head = [
        "# Table 1 (measured)",
        "",
        f"{episodes} episodes per cell, seed {seed}, backends {', '.join(backends)} (the same "
        "episodes in each); means, 95% intervals in results.json. 'paper': the paper's printed "
        f"values. Policies from `{weights}`.",
        "",
    ]
    if with_latency:
        shown = ", ".join(f"{k} {v}" for k, v in with_latency.items())
        head[2] += f" Every episode played with latency (spsp_sim.latency): {shown}."
    if unknown:
        head += ["Not a policy name of the paper's layout, not evaluated: " + ", ".join(unknown),
                 ""]  # fmt: skip
    table1 = head + table1_markdown(table, methods, backends)
    figure = fig3_markdown(grids)
    targets = targets_markdown(table, fig3, methods, "mpe" if "mpe" in backends else backends[0])
    (out / "table1.md").write_text("\n".join(table1))
    (out / "fig3.md").write_text("\n".join(figure))
    (out / "targets.md").write_text("\n".join(targets))
    plot_fig3(grids, out / "fig3.png")
    if page is not None:
        picture = Path(os.path.relpath(out / "fig3.png", page.resolve().parent)).as_posix()
        body = [
            f"Generated by `{command}` on {datetime.now(UTC):%Y-%m-%d %H:%M UTC} (do not edit "
            "between the markers: the next run replaces it).",
            "",
            *_demote(table1),
            "",
            *_demote(figure),
            f"![Fig. 3]({picture})",
            "",
            *_demote(targets),
        ]
        pages.write_section(page, "paper_tables", "\n".join(body))
    results = {
        "episodes": episodes,
        "seed": seed,
        "backends": list(backends),
        **({"latency": with_latency} if with_latency else {}),
        "paper": PAPER_TABLE1,
        "table1": table,
        "fig3": fig3,
    }
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    journal.unlink(missing_ok=True)  # what it held is in results.json now
    print(f"{run.evaluated} evaluations run, {run.reused} reused from the previous results.json"
          f" and {JOURNAL}", file=sys.stderr)  # fmt: skip
    return results


def _backends(text: str) -> tuple[str, ...]:
    chosen = tuple(dict.fromkeys(b.strip() for b in text.split(",") if b.strip()))
    if not chosen or any(b not in BACKENDS for b in chosen):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma list of {', '.join(BACKENDS)}")
    return chosen


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=Path("weights"))
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument(
        "--backends", type=_backends, default=BACKENDS,
        help="comma list: mpe (training physics), pymunk (the ROS sim node's world)",
    )  # fmt: skip
    parser.add_argument("--workers", type=int, default=1, help="processes per pymunk evaluation")
    parser.add_argument(
        "--fresh", action="store_true", help="evaluate everything, reusing no earlier result"
    )
    parser.add_argument(
        "--page", type=Path, metavar="PATH",
        help="also write the tables into this markdown page's paper_tables section (RESULTS.md)",
    )  # fmt: skip
    add_latency_arguments(parser)
    args = parser.parse_args(argv)
    command = shlex.join(
        ["python", "-m", "spsp_policy.paper_tables", *(sys.argv[1:] if argv is None else argv)]
    )
    configure_simulation_process(1)
    started = time.perf_counter()
    build(
        args.weights, args.out, args.episodes, args.seed, args.backends, args.workers, args.fresh,
        args.page, command, latency_options(args),
    )  # fmt: skip
    print((args.out / "table1.md").read_text())
    print((args.out / "fig3.md").read_text())
    print(f"[{time.perf_counter() - started:.0f} s]", file=sys.stderr)


if __name__ == "__main__":
    main()
