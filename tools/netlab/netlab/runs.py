"""What a swarm run over the switch did, read from the base station's log and the recording
`netlab.recorder` wrote: the episodes, the progress and stalls, the robots the sim dropped."""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Episode:
    number: int
    success: bool
    length: int


EPISODE = re.compile(r"episode (\d+): success=(True|False) reward=\S+ length=(\d+)")
DROPPED = re.compile(r"\[(\d+\.\d+)\] \[sim\]: robot (\d+) silent for \d+ ticks: treated as gone")


def episodes(log: str) -> list[Episode]:
    """The episodes a sim or bridge log reports (`episode k: success=... length=...`)."""
    return [Episode(int(n), s == "True", int(k)) for n, s, k in EPISODE.findall(log)]


@dataclass
class Progress:
    """The swarm's progress as the base station's recorder saw it."""

    ticks: int  # distinct states ticks (from 1)
    wall_s: float  # first to last of them
    states_gap_s: float  # longest wait between two successive ticks
    silent_s: dict[int, float]  # per robot: longest it sent no command while ticks went on
    started_wall: float  # when the first tick arrived (wall clock, as in the nodes' logs)


def progress(path: Path, robots: int) -> Progress:
    """Read a recording. A robot's silences run from the first tick (or, if later, from when
    the recorder had discovered every robot's commands) to its first command, from command to
    command, and from its last command to the last tick: a robot that never commanded was
    silent the whole run."""
    states: dict[tuple[int, int], float] = {}  # first arrival of each (episode, tick)
    commands: dict[int, list[float]] = {i: [] for i in range(robots)}
    started_wall = matched = math.inf
    for line in path.read_text().splitlines() if path.exists() else []:
        r = json.loads(line)
        if "matched" in r:
            matched = r["t"]
        elif "states" in r and r["states"] > 0:
            states.setdefault((r["episode"], r["states"]), r["t"])
            started_wall = min(started_wall, r["wall"])
        elif r.get("tick", 0) > 0 and r["robot"] in commands:
            commands[r["robot"]].append(r["t"])
    times = sorted(states.values())
    if not times:
        return Progress(0, 0.0, 0.0, {i: 0.0 for i in range(robots)}, started_wall)

    def longest(marks: list[float]) -> float:
        return max((b - a for a, b in itertools.pairwise(marks)), default=0.0)

    first, last = times[0], times[-1]
    # never matched (a robot that never came up): silent the whole run
    heard = max(first, matched) if matched <= last else first
    silent = {
        i: longest([heard, *sorted(t for t in c if heard <= t <= last), last])
        for i, c in commands.items()
    }
    return Progress(len(times), last - first, longest(times), silent, started_wall)


@dataclass
class SwarmRun:
    """What one swarm run over the switch did."""

    log: str  # the base station node's output
    outputs: dict[str, str]  # every process's output, by name
    episodes: list[Episode]
    counters: dict[str, float]  # the switch's
    timed_out: bool  # the base node had not finished within the run's timeout
    progress: Progress
    rx_bytes: list[int] = field(default_factory=list)  # per robot host, after the run

    def stall_s(self) -> float:
        """The longest the swarm went without progress: no new tick, or a robot silent."""
        return max([self.progress.states_gap_s, *self.progress.silent_s.values()])

    def drops(self) -> list[tuple[float, int]]:
        """(wall clock, robot) of each time the sim gave up on a robot (it may have rejoined)."""
        return [(float(t), int(i)) for t, i in DROPPED.findall(self.log)]

    def dropped(self) -> int:
        return len(self.drops())

    def startup_drops(self, window_s: float = 1.0) -> list[int]:
        """Robots dropped within `window_s` of the first tick: before their first commands
        could reach the sim (states, the exchange and a command take about 250 ms over
        LOSSY's links, a repair 100 ms more; the sim drops a robot after 3 ticks, 300 ms)."""
        start = self.progress.started_wall
        return [i for t, i in self.drops() if t - start < window_s]

    def summary(self) -> str:
        """For assertion messages: the switch, the progress, the base log's end."""
        return (
            f"timed_out={self.timed_out} stall={self.stall_s():.2f} s {self.progress}\n"
            f"switch={self.counters}\n{self.log[-3000:]}"
        )
