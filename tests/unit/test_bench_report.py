"""The benchmark page's generated sections (bench/report.py): each run replaces its own section
of docs/benchmarks.md and leaves everything else alone, and every bench script writes one."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = (
    "sim_throughput",
    "ppo_throughput",
    "swarm_latency",
    "cdr_codec",
    "policy_memory",
    "ros2_verbs",
    "bridge_delay",
)


def _load_report():
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "bench" / "report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while building
    spec.loader.exec_module(module)
    return module


report = _load_report()

PAGE = """# Benchmarks

Hand-written prose about the first benchmark.

<!-- bench:alpha -->

| old | table |
|---|---|
| 1 | 2 |

<!-- /bench:alpha -->

Prose between the sections, kept.

<!-- bench:beta -->

beta's table, not to be touched

<!-- /bench:beta -->

Closing words.
"""


def test_an_existing_section_is_replaced_and_nothing_else_changes() -> None:
    new = report.replace_section(PAGE, "alpha", "| new | table |\n|---|---|\n| 3 | 4 |\n")
    before, rest = PAGE.split("<!-- bench:alpha -->")
    _, after = rest.split("<!-- /bench:alpha -->")
    assert new == (
        before + "<!-- bench:alpha -->\n\n| new | table |\n|---|---|\n| 3 | 4 |\n\n"
        "<!-- /bench:alpha -->" + after
    )
    assert "old" not in new
    assert new.count("<!-- bench:alpha -->") == 1


def test_replacing_again_keeps_only_the_latest_run() -> None:
    once = report.replace_section(PAGE, "alpha", "run 1")
    twice = report.replace_section(once, "alpha", "run 2")
    assert twice == report.replace_section(PAGE, "alpha", "run 2")
    assert "run 1" not in twice
    assert len(twice.splitlines()) == len(once.splitlines())


def test_a_missing_section_is_added_at_the_end() -> None:
    new = report.replace_section(PAGE, "gamma", "gamma's table")
    assert new.startswith(PAGE)
    assert new[len(PAGE) :] == "\n<!-- bench:gamma -->\n\ngamma's table\n\n<!-- /bench:gamma -->\n"
    assert report.replace_section("", "gamma", "x") == (
        "<!-- bench:gamma -->\n\nx\n\n<!-- /bench:gamma -->\n"
    )
    assert report.replace_section("no newline", "gamma", "x").startswith("no newline\n\n<!--")


def test_other_sections_are_untouched() -> None:
    new = report.replace_section(PAGE, "beta", "new beta")
    assert new.split("<!-- /bench:alpha -->")[0] == PAGE.split("<!-- /bench:alpha -->")[0]
    assert new.endswith("<!-- /bench:beta -->\n\nClosing words.\n")
    assert "new beta" in new and "not to be touched" not in new


@pytest.mark.parametrize(
    ("page", "error"),
    [
        ("<!-- bench:alpha -->\nno end\n", "without"),
        ("no begin\n<!-- /bench:alpha -->\n", "without"),
        ("<!-- bench:alpha --><!-- /bench:alpha -->\n" * 2, "2 times"),
    ],
)
def test_broken_markers_are_refused(page: str, error: str) -> None:
    with pytest.raises(ValueError, match=error):
        report.replace_section(page, "alpha", "x")


def test_write_section_creates_and_rewrites_a_page(tmp_path: Path) -> None:
    path = tmp_path / "benchmarks.md"
    report.write_section(path, "alpha", "first")
    report.write_section(path, "beta", "second")
    report.write_section(path, "alpha", "third")
    text = path.read_text()
    assert "first" not in text
    assert text.index("third") < text.index("second")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmarks.md"]


def test_a_run_records_its_output_command_date_and_machine(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(sys, "argv", [str(ROOT / "bench" / "x.py"), "--quick"])
    run = report.Run("alpha", threads="1 thread(s)")
    with run.capture():
        print("| n | rate |\n|---|---|\n| 3 | 1,000 |")
    assert capsys.readouterr().out == "| n | rate |\n|---|---|\n| 3 | 1,000 |\n"  # still printed
    path = tmp_path / "page.md"
    path.write_text(PAGE)
    run.write(path)
    section = path.read_text().split("<!-- bench:alpha -->")[1].split("<!-- /bench:alpha -->")[0]
    assert "`python bench/x.py --quick`" in section
    assert f"- date: {run.started:%Y-%m-%d}" in section
    machine = section.split("- machine: ")[1].splitlines()[0]
    assert f"{report.cpu_model()}, " in machine
    assert "torch " in machine and "1 thread(s)" in machine and "load average" in machine
    assert section.rstrip().endswith("| 3 | 1,000 |")


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_bench_script_writes_its_own_section(name: str) -> None:
    """Each script takes --markdown and names its section after itself."""
    tree = ast.parse((ROOT / "bench" / f"{name}.py").read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)]
    called = {ast.unparse(c.func) for c in calls}
    assert "report.add_markdown_option" in called
    runs = [c for c in calls if ast.unparse(c.func) == "report.Run"]
    assert [ast.literal_eval(c.args[0]) for c in runs] == [name]
