"""The order in which `pytest -n` hands tests out: longest first, groups kept whole."""

from __future__ import annotations

from pathlib import Path

import durations


def test_the_longest_tests_go_first_and_unknown_ones_count_as_median() -> None:
    tests = [("a", None), ("b", None), ("new", None), ("c", None)]
    seconds = {"a": 1.0, "b": 90.0, "c": 30.0}  # median 30: "new" ties with "c", before it
    assert [tests[i][0] for i in durations.longest_first(tests, seconds)] == ["b", "new", "c", "a"]


def test_a_group_moves_as_one_block_in_its_own_order() -> None:
    tests = [("g1", "g"), ("x", None), ("g2", "g"), ("y", None)]
    seconds = {"g1": 5.0, "g2": 50.0, "x": 40.0, "y": 60.0}  # the group weighs 55
    order = [tests[i][0] for i in durations.longest_first(tests, seconds)]
    assert order == ["y", "g1", "g2", "x"]


def test_no_file_keeps_the_collection_order(tmp_path: Path) -> None:
    assert durations.load(tmp_path / "missing.json") == {}
    (tmp_path / "bad.json").write_text("{not json")
    assert durations.load(tmp_path / "bad.json") == {}
    tests = [("a", None), ("b", None)]
    assert durations.longest_first(tests, {}) == [0, 1]


def test_a_partial_run_updates_only_what_it_ran(tmp_path: Path) -> None:
    (tmp_path / "tests").mkdir()
    path = tmp_path / "tests" / "durations.json"
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text("")
    durations.save({"a.py::x": 1.04, "a.py::old": 3.0, "b.py::y": 2.0, "gone.py::z": 1.0}, path)
    durations.save({"a.py::x": 7.26}, path)  # ran a.py alone: its old test is gone
    assert durations.load(path) == {"a.py::x": 7.3, "b.py::y": 2.0}
