"""Fixtures shared by every test: an isolated ROS 2 environment per test.

Each test that starts ROS processes gets its own ROS_DOMAIN_ID, held with a file lock so that
concurrent test runs on one machine (two checkouts, CI beside a developer) never share a domain.
A process a test leaves running (an orphaned recorder, a robot whose launcher died) is found by
the test's ROS_LOG_DIR in its environment, killed, and named in an error of that test: left
alone it would sit on the next test's domain and fail that one instead.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import durations
import pytest
from process_leaks import processes_with
from ros2lite import daemon as ros2_daemon

TESTS = Path(__file__).resolve().parent


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--record-durations",
        action="store_true",
        help="write each test's seconds (set-up, call, teardown) into tests/durations.json, "
        "the order in which `-n` hands tests out (longest first)",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Marks by tier, so that `-m "not ros"` (or `not workspace`) selects without a path: every
    test under tests/ros/ is `ros` (real processes over DDS), under tests/workspace/ is
    `workspace` (colcon builds of a copy). `slow` is set by the tests themselves.

    On a pytest-xdist worker (whose collection the scheduler hands out in order) the tests are
    also put longest first (tests/durations.py); a run without `-n` keeps the files' order."""
    for item in items:
        tier = Path(item.fspath).resolve().relative_to(TESTS).parts[0]
        if tier in ("ros", "workspace"):
            item.add_marker(getattr(pytest.mark, tier))
    if hasattr(config, "workerinput"):
        tests = [(item.nodeid, _group(item)) for item in items]
        order = durations.longest_first(tests, durations.load())
        items[:] = [items[index] for index in order]


def _group(item: pytest.Item) -> str | None:
    """The item's xdist group, named as xdist's worker names it (`xdist.remote`)."""
    names = sorted(
        str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
        for mark in item.iter_markers("xdist_group")
    )
    return "_".join(names) if names else None


_measured: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    _measured[report.nodeid] = _measured.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    config = session.config
    if config.getoption("--record-durations") and not hasattr(config, "workerinput"):
        durations.save(_measured)  # the controller: it has every worker's reports


# Domains 0-101 are safe for Fast DDS ports; 0 is the default a user's own nodes would be on.
_DOMAIN_RANGE = range(60, 101)
_LOCK_DIR = Path(tempfile.gettempdir()) / "spsp-test-domains"


def _last_used(domain: int) -> float:
    lock = _LOCK_DIR / f"{domain}.lock"
    return lock.stat().st_mtime if lock.exists() else 0.0


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test on this machine holds, for the duration of one test: of the
    free ones, the one released longest ago. A process killed by the previous test on a domain
    leaves its endpoints in the others' discovery until its lease runs out (Fast DDS: 20 s):
    a test reusing that domain at once would see a phantom subscriber or a latched message."""
    _LOCK_DIR.mkdir(exist_ok=True)
    for domain in sorted(_DOMAIN_RANGE, key=_last_used):
        handle = open(_LOCK_DIR / f"{domain}.lock", "w")  # noqa: SIM115 - held for the test
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            os.utime(handle.fileno())  # released now: the last domain the next test takes
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    pytest.fail(f"no free ROS_DOMAIN_ID in {_DOMAIN_RANGE}")


@pytest.fixture
def ros_env(ros_domain_id: int, tmp_path: Path) -> Iterator[dict[str, str]]:
    """Environment for child processes: private domain, loopback-only discovery, local logs.
    At the end, any process still running with it is killed and reported as this test's leak."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(ros_domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"  # a hung child killed by SIGABRT prints its threads' stacks
    env.pop("ROS_LOCALHOST_ONLY", None)
    yield env
    # a graph verb started the domain's ros2 daemon (as ros2cli's do): it goes with the test
    ros2_daemon.shutdown(env)
    entry = f"ROS_LOG_DIR={env['ROS_LOG_DIR']}"
    deadline = time.monotonic() + 10.0  # a child that was just stopped may still be exiting
    while (leaked := processes_with(entry)) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid in leaked:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    if leaked:
        pytest.fail(f"the test left processes running on its domain (killed now): {leaked}")
