"""Longest tests first under `pytest -n`: the suite's wall time is bound by the tests that start
last (a 3-minute test handed out near the end keeps one worker busy while the others idle), so
the workers take the tests in order of their measured time, longest first.

The times live in tests/durations.json, written by `--record-durations` (see docs/workspace.md);
a test it does not know counts as a median one. Only the order changes, never what runs.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path

FILE = Path(__file__).resolve().parent / "durations.json"


def longest_first(
    tests: Sequence[tuple[str, str | None]], seconds: Mapping[str, float]
) -> list[int]:
    """The order (indices into `tests`) in which to hand the tests out.

    `tests` holds (node id, xdist group or None). The tests of one group run on one worker in
    their written order (they share a module fixture and may build on each other), so a group
    moves as one block, weighed by its total time. The sort is stable: equal times keep the
    collection order."""
    default = statistics.median(seconds.values()) if seconds else 1.0
    group_total: dict[str, float] = {}
    for node_id, group in tests:
        if group is not None:
            group_total[group] = group_total.get(group, 0.0) + seconds.get(node_id, default)

    def weight(index: int) -> float:
        node_id, group = tests[index]
        return group_total[group] if group is not None else seconds.get(node_id, default)

    return sorted(range(len(tests)), key=lambda index: -weight(index))


def load(path: Path = FILE) -> dict[str, float]:
    """The recorded seconds per node id; none when the file is missing or unreadable (the
    order then stays the collection's)."""
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(recorded, dict):
        return {}
    return {k: float(v) for k, v in recorded.items() if isinstance(v, (int, float))}


def save(measured: Mapping[str, float], path: Path = FILE) -> None:
    """Writes this run's times into the file, one line per test, sorted, so that its diffs read.
    A file this run ran has exactly this run's tests; the other files' entries are kept (a
    partial run updates only what it ran), but not those of a file that no longer exists."""
    root = path.resolve().parent.parent
    ran = {_file(node_id) for node_id in measured}
    kept = {
        node_id: seconds
        for node_id, seconds in load(path).items()
        if _file(node_id) not in ran and (root / _file(node_id)).is_file()
    }
    merged = {**kept, **{k: round(v, 1) for k, v in measured.items()}}
    text = json.dumps(dict(sorted(merged.items())), indent=0)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text + "\n")
    tmp.replace(path)


def _file(node_id: str) -> str:
    return node_id.split("::", 1)[0]
