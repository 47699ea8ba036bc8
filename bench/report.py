"""Benchmark results as generated sections of a markdown page (docs/benchmarks.md).

Every benchmark script owns one section of the page, between two marker comments:

    <!-- bench:sim_throughput -->
    ... generated: command, date, machine, then the tables exactly as printed ...
    <!-- /bench:sim_throughput -->

Run with `--markdown PATH` (what `make bench` passes), a script tees what it prints and, once
it has finished without an error, replaces its own section with the new output
(`spsp_policy.reports.pages`: the latest run only; the text outside the markers stays byte for
byte).

The machine line says what the figures depend on: the CPU model and core count, torch's version
and thread count, and the other load: the 1-minute load average when the run started, and the
CPU time that other processes took while it ran (all CPU time on the machine, from /proc/stat,
minus this process's and its children's own).
"""

from __future__ import annotations

import argparse
import datetime
import io
import os
import re
import shlex
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from spsp_policy.reports import pages

ROOT = Path(__file__).resolve().parents[1]
_NAME = re.compile(r"[a-z0-9_]+")


def _key(name: str) -> str:
    if not _NAME.fullmatch(name):
        raise ValueError(f"bad section name {name!r}: use a-z, 0-9 and _")
    return f"bench:{name}"


def begin_marker(name: str) -> str:
    return pages.begin_marker(_key(name))


def end_marker(name: str) -> str:
    return pages.end_marker(_key(name))


def replace_section(page: str, name: str, body: str) -> str:
    """`page` with the benchmark `name`'s section holding `body`: replaced, else appended."""
    return pages.replace_section(page, _key(name), body)


def write_section(path: Path, name: str, body: str) -> None:
    """Rewrite the benchmark `name`'s section of the page at `path`, atomically."""
    pages.write_section(path, _key(name), body)


def add_markdown_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--markdown",
        type=Path,
        metavar="PATH",
        help="after the run, rewrite this benchmark's section of this markdown page "
        "(make bench: docs/benchmarks.md)",
    )


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine() or "unknown CPU"


def load_average() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def machine_cpu_seconds() -> float | None:
    """CPU seconds every process on the machine has used since boot (/proc/stat), or None."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    ticks = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal
    busy = sum(ticks) - ticks[3] - ticks[4]
    return busy / os.sysconf("SC_CLK_TCK")


def own_cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have been waited for."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def command_line(argv: list[str] | None = None) -> str:
    """The command that ran, as typed from the repository root: `python bench/x.py ...`."""
    argv = sys.argv if argv is None else argv
    script = Path(argv[0]).resolve()
    try:
        shown = str(script.relative_to(ROOT))
    except ValueError:
        shown = argv[0]
    return shlex.join(["python", shown, *argv[1:]])


@dataclass(frozen=True)
class Machine:
    cpu: str
    cores: int
    torch: str
    threads: str
    load_at_start: float | None
    other_cores: float | None  # other processes' average CPU use during the run, in cores

    def line(self) -> str:
        load = "unknown" if self.load_at_start is None else f"{self.load_at_start:.2f}"
        text = (
            f"{self.cpu}, {self.cores} cores; torch {self.torch}, {self.threads}; "
            f"other load: 1-min load average {load} at the start"
        )
        if self.other_cores is not None:
            text += f", other processes used {self.other_cores:.2f} cores on average while it ran"
        return text


class _Tee(io.TextIOBase):
    def __init__(self, out: io.TextIOBase) -> None:
        self.out, self.buffer = out, io.StringIO()

    def write(self, text: str) -> int:
        self.buffer.write(text)
        return self.out.write(text)

    def flush(self) -> None:
        self.out.flush()


class Run:
    """One benchmark run: what it printed, and the facts its section of the page records."""

    def __init__(self, name: str, threads: str) -> None:
        if not _NAME.fullmatch(name):
            raise ValueError(f"bad section name {name!r}")
        self.name, self.threads = name, threads
        self.command = command_line()
        self.started = datetime.datetime.now(datetime.UTC)
        self.load_at_start = load_average()
        self.output = ""
        self.other_cores: float | None = None
        self._wall0 = time.monotonic()
        self._machine0: float | None = None
        self._own0 = 0.0

    @contextmanager
    def capture(self) -> Iterator[None]:
        """Print as usual, and keep a copy of everything printed."""
        tee, real = _Tee(sys.stdout), sys.stdout
        self._wall0 = time.monotonic()
        self._machine0, self._own0 = machine_cpu_seconds(), own_cpu_seconds()
        sys.stdout = tee
        try:
            yield
        finally:
            sys.stdout = real
            self.output = tee.buffer.getvalue()
            self.other_cores = self._other_cores()

    def _other_cores(self) -> float | None:
        total = machine_cpu_seconds()
        if total is None or self._machine0 is None:
            return None
        wall = time.monotonic() - self._wall0
        other = (total - self._machine0) - (own_cpu_seconds() - self._own0)
        return max(0.0, other / wall) if wall > 0 else None

    def machine(self) -> Machine:
        import torch

        return Machine(
            cpu_model(),
            os.cpu_count() or 0,
            torch.__version__,
            self.threads,
            self.load_at_start,
            self.other_cores,
        )

    def section(self) -> str:
        date = self.started.strftime("%Y-%m-%d %H:%M UTC")
        return (
            f"Generated by `{self.command}` (do not edit between the markers: the next run "
            f"replaces it).\n\n"
            f"- date: {date}\n"
            f"- machine: {self.machine().line()}\n\n"
            f"{self.output.strip()}\n"
        )

    def write(self, path: Path | None) -> None:
        """Rewrite this benchmark's section of `path` (nothing when None)."""
        if path is None:
            return
        write_section(path, self.name, self.section())
        print(f"bench: wrote section {self.name!r} of {path}", file=sys.stderr)
