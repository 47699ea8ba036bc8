"""`netlab.runs.progress`: what a base station's recording says about a swarm run over links.

A robot's silence is what the lossy-link tests bound; it counts from the recorder's discovery of
every robot's commands (before it, a command the recorder has not matched reads as silence), and
a robot never heard from is silent the whole run.
"""

from __future__ import annotations

import json
from pathlib import Path

from netlab.runs import progress


def recording(path: Path, lines: list[dict]) -> Path:
    path.write_text("".join(json.dumps({"wall": 100.0 + r["t"], **r}) + "\n" for r in lines))
    return path


def ticks(times: list[float]) -> list[dict]:
    return [{"t": t, "states": k + 1, "episode": 1} for k, t in enumerate(times)]


def test_silences_count_from_when_the_recorder_heard_every_robot(tmp_path: Path) -> None:
    lines = [
        *ticks([0.0, 0.1, 0.2, 0.3, 2.0, 2.1, 2.2]),
        {"t": 1.9, "matched": True},
        *({"t": t, "robot": 0, "tick": 1} for t in (2.0, 2.1, 2.2)),
        *({"t": t, "robot": 1, "tick": 1} for t in (0.1, 0.2, 2.1, 2.2)),
    ]
    run = progress(recording(tmp_path / "r.jsonl", lines), 2)
    assert run.ticks == 7 and abs(run.wall_s - 2.2) < 1e-9
    assert abs(run.states_gap_s - 1.7) < 1e-9
    # robot 0 before the match is not counted; robot 1's gap after it is
    assert abs(run.silent_s[0] - 0.1) < 1e-9
    assert abs(run.silent_s[1] - 0.2) < 1e-9


def test_a_robot_never_matched_is_silent_the_whole_run(tmp_path: Path) -> None:
    lines = [*ticks([0.0, 1.0, 2.0]), *({"t": t, "robot": 0, "tick": 1} for t in (0.5, 1.5))]
    run = progress(recording(tmp_path / "r.jsonl", lines), 2)
    assert run.silent_s == {0: 1.0, 1: 2.0}
