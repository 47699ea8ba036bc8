"""The ros2lite tests' processes: `$VENV/bin/ros2` and its peers, run as users run them.

One `Process` class for every ros2lite test file: its stdout and stderr lines are collected by
threads, so a test can wait for a line, for a count of lines, or for the exit. The `spawn`
fixture (tests/ros/conftest.py) starts them in the test's private ROS environment.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import IO

import pytest

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(os.environ.get("VIRTUAL_ENV", ROOT / ".venv"))
ROS2 = VENV / "bin" / "ros2"
STEP_TIMEOUT_S = 30.0


class Process:
    """A child process whose stdout and stderr lines are collected, to wait on them."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.popen = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: dict[str, list[str]] = {"out": [], "err": []}
        self.taken = 0  # stdout lines wait_for_line has gone past
        self._changed = threading.Condition()
        self._readers = [
            threading.Thread(target=self._read, args=(self.popen.stdout, "out"), daemon=True),
            threading.Thread(target=self._read, args=(self.popen.stderr, "err"), daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream: IO[str], name: str) -> None:
        for line in stream:
            with self._changed:
                self.lines[name].append(line)
                self._changed.notify_all()

    def _ended(self) -> bool:
        return self.popen.poll() is not None and not any(r.is_alive() for r in self._readers)

    def wait_for_line(self, match: Callable[[str], bool], timeout: float = STEP_TIMEOUT_S) -> str:
        """The first stdout line after those already taken that matches (taken with it)."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                out = self.lines["out"]
                while self.taken < len(out):
                    self.taken += 1
                    if match(out[self.taken - 1]):
                        return out[self.taken - 1]
                left = deadline - time.monotonic()
                if left <= 0 or self._ended():
                    pytest.fail(f"no matching line from {self.popen.args} in {timeout} s: {out}")
                self._changed.wait(min(left, 0.2))

    def wait_for(
        self, stream: str, match: Callable[[str], bool], count: int = 1, timeout: float = 0
    ) -> None:
        """Until `count` lines of `stream` ("out", "err") match; fails the test on timeout."""
        deadline = time.monotonic() + (timeout or STEP_TIMEOUT_S)
        with self._changed:
            while sum(map(match, self.lines[stream])) < count:
                left = deadline - time.monotonic()
                if left <= 0 or self._ended():
                    pytest.fail(f"{self.popen.args}: not {count} matching lines: {self.lines}")
                self._changed.wait(min(left, 0.2))

    def finish(self, timeout: float = STEP_TIMEOUT_S) -> tuple[int, str, str]:
        """Waits for the exit (aborts it after `timeout`, so that a Python child's stderr holds
        its stacks, then kills it); returns (exit code, the stdout not taken by
        wait_for_line, stderr)."""
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:  # hung: SIGABRT first, for faulthandler's stacks
            self.popen.send_signal(signal.SIGABRT)
            try:
                self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        for reader in self._readers:
            reader.join(timeout=5)
        return (
            self.popen.returncode,
            "".join(self.lines["out"][self.taken :]),
            "".join(self.lines["err"]),
        )

    def stop(
        self, sig: int = signal.SIGINT, timeout: float = STEP_TIMEOUT_S
    ) -> tuple[int, str, str]:
        """Sends `sig` unless it has exited, then `finish`."""
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        return self.finish(timeout)


def ros2(
    env: dict[str, str], *args: str, stdin: str | None = None, timeout: float = STEP_TIMEOUT_S
) -> subprocess.CompletedProcess:
    """One `ros2` command to its end."""
    return subprocess.run(
        [str(ROS2), *args], env=env, input=stdin, capture_output=True, text=True, timeout=timeout
    )


AT_ONCE = 4  # `ros2_each`'s commands in flight: each mostly waits on its own discovery


def ros2_each(
    env: dict[str, str], commands: Sequence[Sequence[str]], timeout: float = STEP_TIMEOUT_S
) -> list[subprocess.CompletedProcess]:
    """Independent `ros2` commands (each its own process and participant), AT_ONCE at a time,
    their results in the order given: a test repeating a verb N times waits N / AT_ONCE
    discoveries instead of N."""
    with ThreadPoolExecutor(AT_ONCE) as pool:
        return list(pool.map(lambda args: ros2(env, *args, timeout=timeout), commands))
