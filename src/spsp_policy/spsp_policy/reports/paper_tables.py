"""The paper's Table 1 and Fig. 3 from the shipped weights, beside the paper's printed values.

Policy files are found by name in `--weights`; a method is `transfer`, `spsp` or any SPSP
variant of `spsp_policy.networks.METHODS` (e.g. `spsp-skip`), which gets rows of its own:

    <method>-food-<n>.safetensors          food collection, trained with n sheep
    <method>-wolves-<n>-<m>.safetensors    wolves predation, trained with n wolves, m sheep

The columns and sizes are the paper's (`paper`); Table 1 has a row per backend (`--backends`:
`mpe`, the training physics; `pymunk`, the ROS sim node's world, on the same episodes) and
their difference, the sim-to-sim gap (`table1`); Fig. 3 is tested on mpe (`fig3`). Writes
table1.md, fig3.md, fig3.png, targets.md (issue 12's targets, each met or missed: `targets`)
and results.json to `--out`; `--page RESULTS.md` also puts them in that page's generated
section (`pages`).

An evaluation already in `--out`'s results.json is reused when its policy file (by sha256), its
spec and the source of the code an evaluation runs are all the same, so a rerun after shipping
one policy evaluates only that one; `--fresh` evaluates all. Each new evaluation goes to
`--out`'s evaluations.jsonl as it finishes: a run that is stopped (Ctrl-C, the end of a session)
continues where it stopped when started again (`evaluations`).

    python -m spsp_policy.reports.paper_tables --weights weights --out results --episodes 500
    python -m spsp_policy.reports.paper_tables --out /tmp/q --episodes 50 --backends mpe  # quick
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from spsp_policy.evaluate import BACKENDS, EvalSpec, add_latency_arguments, latency_options
from spsp_policy.reports import pages
from spsp_policy.reports.evaluations import (
    JOURNAL,
    Evaluator,
    journal_results,
    previous_results,
)
from spsp_policy.reports.fig3 import evaluate_fig3, fig3_grid, fig3_markdown, plot_fig3
from spsp_policy.reports.paper import PAPER_TABLE1, find_methods
from spsp_policy.reports.table1 import evaluate_table1, table1_markdown
from spsp_policy.reports.targets import targets_markdown
from spsp_sim.runtime import configure_simulation_process

COMMAND = "python -m spsp_policy.reports.paper_tables"


def _demote(lines: list[str], by: int = 2) -> list[str]:
    """Headings `by` levels lower, for a page that holds the files' text under its own."""
    return ["#" * by + line if line.startswith("#") else line for line in lines]


def page_section(with_latency: dict[str, Any]) -> str:
    """The page's section for these tables: one played with latency gets its own, so the page
    holds the tables without and with a delay side by side, neither overwriting the other."""
    return "paper_tables_latency" if with_latency else "paper_tables"


def build(
    weights: Path,
    out: Path,
    episodes: int = 500,
    seed: int = 12345,
    backends: Sequence[str] = BACKENDS,
    workers: int = 1,
    fresh: bool = False,
    page: Path | None = None,
    command: str = COMMAND,
    latency: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate every shipped policy of Table 1 and Fig. 3; write the five files to `out`, and
    with `page`, the same tables into its `paper_tables` section (`pages`; with latency, its
    `paper_tables_latency` section). `latency`: EvalSpec's latency fields
    (`evaluate.latency_options`) for every cell.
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
        head += [
            "Not a policy name of the paper's layout, not evaluated: " + ", ".join(unknown),
            "",
        ]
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
        pages.write_section(page, page_section(with_latency), "\n".join(body))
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
    print(
        f"{run.evaluated} evaluations run, {run.reused} reused from the previous results.json"
        f" and {JOURNAL}",
        file=sys.stderr,
    )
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
        "--backends",
        type=_backends,
        default=BACKENDS,
        help="comma list: mpe (training physics), pymunk (the ROS sim node's world)",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes per pymunk evaluation")
    parser.add_argument(
        "--fresh", action="store_true", help="evaluate everything, reusing no earlier result"
    )
    parser.add_argument(
        "--page",
        type=Path,
        metavar="PATH",
        help="also write the tables into this markdown page's paper_tables section (RESULTS.md)",
    )
    add_latency_arguments(parser)
    args = parser.parse_args(argv)
    command = shlex.join([*COMMAND.split(), *(sys.argv[1:] if argv is None else argv)])
    configure_simulation_process(1)
    started = time.perf_counter()
    build(
        args.weights,
        args.out,
        args.episodes,
        args.seed,
        args.backends,
        args.workers,
        args.fresh,
        args.page,
        command,
        latency_options(args),
    )
    print((args.out / "table1.md").read_text())
    print((args.out / "fig3.md").read_text())
    print(f"[{time.perf_counter() - started:.0f} s]", file=sys.stderr)


if __name__ == "__main__":
    main()
