"""RESULTS.md's shipped-policy tables and the README's results tables quote weights/ and results/.

They are written by hand (their "trained" column is prose), so a figure left from an older file,
or a shipped policy missing from them, would go unseen: each quoted figure must be the one its
files hold, at the precision the page prints, and every shipped policy must have its row. The
touching-starts table is pasted from training/touching_starts.py; its Scores over every start
are Table 1's cells, so they are checked against results/results.json.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "training"))
import touching_starts  # a script of training/, not a package

from spsp_policy.reports.cells import with_ci  # Table 1's 'mean ± ci'

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "weights").glob("*.safetensors"))
README_METHODS = {
    "SPSP": "spsp",
    "TRANSFER": "transfer",
    "SPSP-SKIP (variant)": "spsp-skip",
    "SPSP-RT (for robots)": "spsp-rt",  # food only
}


def table_rows(page: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in page.splitlines()
        if line.startswith("| ")
    ]


def records(name: str) -> tuple[dict, dict]:
    """The policy file's training record and its evaluation."""
    training = json.loads((ROOT / "weights" / f"{name}.json").read_text())["training"]
    return training, json.loads((ROOT / "results" / f"{name}.json").read_text())


def steps(training: dict) -> str:
    """5.01M from scratch, +0.73M for a stage that starts from another policy."""
    return ("+" if training["init_from"] else "") + f"{training['env_steps'] / 1e6:.2f}M"


def shipped_rows() -> dict[str, list[str]]:
    rows = {}
    for row in table_rows((ROOT / "RESULTS.md").read_text()):
        match = re.fullmatch(r"`weights/([a-z0-9-]+)`", row[0])
        if match:
            assert match[1] not in rows, f"two rows for {match[1]}"
            rows[match[1]] = row
    return rows


def test_every_shipped_policy_has_its_row_in_results_md() -> None:
    assert SHIPPED
    assert sorted(shipped_rows()) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_results_md_row_quotes_the_policy_and_its_evaluation(name: str) -> None:
    rows = shipped_rows()
    assert name in rows, f"RESULTS.md has no row for weights/{name}"
    row = rows[name]
    training, result = records(name)
    plus = "+" if training["init_from"] else ""
    assert row[2:5] == [
        steps(training),
        f"{training['updates']:,}",
        f"{plus}{training['wall_seconds'] / 60:.1f} min",
    ], name
    if "-wolves-" in name:
        quoted = [with_ci(result, "Score", 3), with_ci(result, "S%", 1)]
    else:
        quoted = [with_ci(result, k, d) for k, d in (("S%", 1), ("MER", 2), ("MEL", 2))]
    assert row[5:] == quoted, name


def readme_cells() -> list[tuple[str, str]]:
    """(policy name, cell) for every cell of the README's two results tables."""
    cells, header = [], []
    for row in table_rows((ROOT / "README.md").read_text()):
        if row[0].startswith(("food,", "wolves,")):
            header = row
        elif row[0] in README_METHODS and header:
            task = header[0].split(",")[0]
            for column, cell in zip(header[1:], row[1:], strict=True):
                size = re.match(r"n = (\d+)|\((\d+), (\d+)\)", column)
                assert size, column
                counts = size[1] if size[1] else f"{size[2]}-{size[3]}"
                cells.append((f"{README_METHODS[row[0]]}-{task}-{counts}", cell))
        else:  # another table's header: its rows are not these tables'
            header = []
    return cells


def test_the_readme_results_tables_quote_the_shipped_files() -> None:
    cells = readme_cells()
    assert len(cells) == (4 + 3) * 5  # food: four methods, wolves three; five sizes each
    for name, cell in cells:
        if name not in SHIPPED:
            assert cell == "training", f"{name}: {cell!r} but nothing is shipped"
            continue
        training, result = records(name)
        metrics = result["metrics"]
        if "-wolves-" in name:
            value = f"{metrics['Score']['mean']:.3f} ({metrics['S%']['mean']:.1f})"
        else:
            value = f"{metrics['S%']['mean']:.1f} / {metrics['MEL']['mean']:.2f}"
        assert cell.startswith(value), f"{name}: {cell!r}, its files say {value}"
        budget = re.search(r"\(?(\+?[0-9.]+M)( env steps)?\)?$", cell)
        assert budget and budget[1] == steps(training), f"{name}: {cell!r}"


def test_the_readme_delay_table_quotes_both_evaluations() -> None:
    """Each cell: S% of results/<name>.json (no delay) / of results/delay1/<name>.json."""
    cells, header = [], []
    for row in table_rows((ROOT / "README.md").read_text()):
        if row[0].startswith("food with a one-tick delay"):
            header = row
        elif header and row[0] in README_METHODS:
            cells += [
                (f"{README_METHODS[row[0]]}-food-{c[4:]}", v)
                for c, v in zip(header[1:], row[1:], strict=True)
            ]
        elif header:
            header = []
    assert len(cells) == 4 * 5, cells
    for name, cell in cells:
        quoted = []
        for folder in (ROOT / "results", ROOT / "results" / "delay1"):
            result = json.loads((folder / f"{name}.json").read_text())
            assert result["policy"] == f"weights/{name}.safetensors", folder / name
            quoted.append(f"{result['metrics']['S%']['mean']:.1f}")
        assert cell == " / ".join(quoted), f"{name}: {cell!r}, its files say {quoted}"
    delayed = json.loads((ROOT / "results" / "delay1" / "spsp-rt-food-6.json").read_text())
    assert delayed["spec"]["delay_ticks"] == [1.0, 1.0], delayed["spec"]


def touching_starts_rows() -> dict[tuple[str, int], list[str]]:
    """RESULTS.md's table from training/touching_starts.py, by (policy, sheep)."""
    rows = {}
    for row in table_rows((ROOT / "RESULTS.md").read_text()):
        if re.fullmatch(r"[a-z-]+-wolves-\d+-\d+", row[0]):
            assert len(row) == 6, row
            assert (row[0], int(row[1])) not in rows, f"two touching-starts rows for {row[:2]}"
            rows[row[0], int(row[1])] = row
    return rows


def test_the_touching_starts_table_quotes_table_1() -> None:
    """Its Scores over every start are Table 1's cells, for each shipped wolves policy."""
    table1 = json.loads((ROOT / "results" / "results.json").read_text())["table1"]["wolves"]
    rows = touching_starts_rows()
    wanted = []
    for name in (n for n in SHIPPED if "-wolves-" in n):
        trained = json.loads((ROOT / "weights" / f"{name}.json").read_text())["task"]
        wanted += [(name, sheep) for sheep in touching_starts.prey_counts(trained["n_sheep"])]
    assert sorted(rows) == sorted(wanted)
    for (name, sheep), row in rows.items():
        cells = table1[name][f"m={sheep}"]
        quoted = " / ".join(
            f"{cells[b]['metrics']['Score']['mean']:.3f}" for b in ("mpe", "pymunk")
        )
        assert row[4] == quoted, f"{name} on {sheep} sheep: {row[4]!r}, Table 1 says {quoted}"
