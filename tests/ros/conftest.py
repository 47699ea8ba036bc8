"""Fixtures of the real-process ROS tests: the `ros2` launcher, and processes to wait on."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from cli_process import ROS2, Process


@pytest.fixture(scope="module", autouse=True)
def launcher() -> None:
    """The `ros2` launcher tools/bootstrap.sh writes: every test here runs it."""
    if not ROS2.exists():
        pytest.fail(f"run tools/bootstrap.sh first: no launcher at {ROS2}")


@pytest.fixture
def spawn(ros_env: dict[str, str]) -> Iterator[Callable[..., Process]]:
    """Starts processes in the test's ROS environment; stops any still running at the end."""
    started: list[Process] = []

    def start(*args: str) -> Process:
        process = Process(list(args), ros_env)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()
