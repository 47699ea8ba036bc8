"""`ros2 daemon` (issue 35): one participant per domain that keeps the graph for the verbs.

Real processes on the test's private domain: `$VENV/bin/ros2`, a small rclpy node (NODE) and
the daemon the verbs spawn. Whether a verb asked the daemon is read from the daemon itself (its
count of requests served), not from timings. The daemon goes with the test (`ros_env`).
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from cli_process import ROS2, Process, ros2
from ros2lite import daemon, graph

TOPIC = "/ros2lite_daemon/info"
NODE_NAME = "/ros2lite_daemon/peer"
NODE = f"""
import contextlib
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

rclpy.init()
node = rclpy.create_node("peer", namespace="/ros2lite_daemon")
node.declare_parameter("gain", 1.5)
node.create_publisher(String, "{TOPIC}", 1)
print("ready", flush=True)
with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
"""


def start_peer(spawn: Callable[..., Process]) -> Process:
    process = spawn(sys.executable, "-c", NODE)
    process.wait_for_line(lambda line: line.strip() == "ready")
    return process


def status(env: dict[str, str]) -> dict:
    """The running daemon's status (a failure if none is running); its connection counts two
    requests (connect's check and this)."""
    client = daemon.connect(env)
    assert client is not None, "no daemon is running"
    try:
        return client.status()
    finally:
        client.close()


def requests(env: dict[str, str]) -> int:
    """How many requests the running daemon has served."""
    return int(status(env)["requests"])


def wait_until(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def test_start_status_stop_say_what_ros2cli_says(ros_env: dict[str, str]) -> None:
    texts = []
    for verb in ("status", "start", "start", "status", "stop", "status", "stop"):
        done = ros2(ros_env, "daemon", verb)
        assert done.returncode == 0, done.stderr
        texts.append(done.stdout)
    assert texts == [
        "The daemon is not running\n",
        "The daemon has been started\n",
        "The daemon is already running\n",
        "The daemon is running\n",
        "The daemon has been stopped\n",
        "The daemon is not running\n",
        "The daemon is not running\n",
    ]


def test_only_this_user_can_reach_the_daemon(ros_env: dict[str, str]) -> None:
    assert ros2(ros_env, "daemon", "start").returncode == 0
    path = daemon.socket_path(ros_env)
    assert stat.S_ISSOCK(path.stat().st_mode)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert ros2(ros_env, "daemon", "stop").returncode == 0
    assert not path.exists()


def test_a_directory_others_can_enter_is_refused_and_the_verbs_run_without(
    ros_env: dict[str, str], tmp_path: Path, spawn: Callable[..., Process]
) -> None:
    env = {**ros_env, "XDG_RUNTIME_DIR": str(tmp_path)}
    (tmp_path / "ros2lite").mkdir(mode=0o777)
    os.chmod(tmp_path / "ros2lite", 0o777)  # past the umask
    start = ros2(env, "daemon", "start")
    assert start.returncode == 1
    assert "must be a directory of this user's with mode 0700" in start.stderr, start.stderr
    start_peer(spawn)
    listing = ros2(env, "topic", "list")
    assert listing.returncode == 0, listing.stderr
    assert TOPIC in listing.stdout.split()
    assert not list((tmp_path / "ros2lite").iterdir())  # no daemon was spawned there
    (tmp_path / "a_file").write_text("")
    nowhere = ros2({**env, "XDG_RUNTIME_DIR": str(tmp_path / "a_file")}, "daemon", "start")
    assert nowhere.returncode == 1
    assert nowhere.stderr.startswith("no directory for the ros2 daemon's socket: "), nowhere


def test_graph_verbs_start_the_daemon_and_then_ask_it(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    start_peer(spawn)
    assert TOPIC in ros2(ros_env, "topic", "list", "--no-daemon").stdout.split()
    assert not daemon.is_running(ros_env)  # --no-daemon spawns none
    first = ros2(ros_env, "node", "list")  # its own node answers; a daemon starts beside it
    assert first.returncode == 0, first.stderr
    assert NODE_NAME in first.stdout.split()
    assert wait_until(lambda: daemon.is_running(ros_env), 10), "no daemon after a graph verb"

    before = requests(ros_env)
    outputs = [
        ros2(ros_env, *verb).stdout
        for verb in (
            ("topic", "list"),
            ("node", "list"),
            ("topic", "info", TOPIC),
            ("node", "info", NODE_NAME),
            ("param", "list"),
            ("param", "get", NODE_NAME, "gain"),
        )
    ]
    served = requests(ros_env) - before
    assert served >= 2 * len(outputs), served  # a status and a query at least, per verb
    assert TOPIC in outputs[0].split()
    assert NODE_NAME in outputs[1].split()
    assert "Publisher count: 1\n" in outputs[2]
    assert f"    {TOPIC}: std_msgs/msg/String\n" in outputs[3]
    assert f"{NODE_NAME}:\n  gain\n" in outputs[4]
    assert outputs[5] == "Double value is: 1.5\n"

    before = requests(ros_env)
    assert TOPIC in ros2(ros_env, "topic", "list", "--no-daemon").stdout.split()
    assert requests(ros_env) - before == 2  # those of this check's own connection only


def test_the_daemon_sees_nodes_that_come_after_it(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    assert ros2(ros_env, "daemon", "start").returncode == 0
    time.sleep(2.0)  # its first discovery is over: what follows is news to it
    start_peer(spawn)
    # as ros2cli's, the daemon answers with what it has seen: a node that has just started may
    # not be in it yet (seen under load), but comes within discovery's time
    assert wait_until(lambda: NODE_NAME in ros2(ros_env, "node", "list").stdout.split(), 20)
    info = ros2(ros_env, "topic", "info", TOPIC)
    assert info.stdout == "Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 0\n"


def test_param_timeout_means_what_ros2cli_s_means(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    """0 looks once, < 0 waits for ever (ros2cli's wait_for), on a settled daemon's graph."""
    assert ros2(ros_env, "daemon", "start").returncode == 0
    started = float(status(ros_env)["started"])
    # past the discovery grace of a fresh graph: the daemon knows the node is not there
    time.sleep(max(0.0, started + graph.DEFAULT_SPIN_TIME + graph.SETTLE_CAP_S - time.monotonic()))
    missing = ros2(ros_env, "param", "get", NODE_NAME, "gain", "--timeout", "0")
    assert (missing.returncode, missing.stderr) == (1, "Node not found\n")
    waiting = spawn(str(ROS2), "param", "get", NODE_NAME, "gain", "--timeout", "-1")
    time.sleep(3.0)  # longer than --timeout 1 would wait
    assert waiting.popen.poll() is None, waiting.finish()
    start_peer(spawn)
    code, out, err = waiting.finish()
    assert (code, out) == (0, "Double value is: 1.5\n"), err


def test_the_daemon_exits_when_idle(ros_env: dict[str, str]) -> None:
    env = {**ros_env, "ROS2LITE_DAEMON_TIMEOUT": "1.5"}
    assert ros2(env, "daemon", "start").returncode == 0
    path = daemon.socket_path(env)
    assert path.exists()
    # asking keeps it up: status every 0.5 s for 3 s, twice its idle timeout
    for _ in range(6):
        assert daemon.is_running(env)
        time.sleep(0.5)
    assert wait_until(lambda: not path.exists(), 10), "the idle daemon did not exit"
    assert ros2(env, "daemon", "status").stdout == "The daemon is not running\n"


def test_a_killed_daemon_is_replaced(
    ros_env: dict[str, str], spawn: Callable[..., Process]
) -> None:
    assert ros2(ros_env, "daemon", "start").returncode == 0
    pid = int(status(ros_env)["pid"])
    os.kill(pid, signal.SIGKILL)
    assert wait_until(lambda: not os.path.exists(f"/proc/{pid}/status"), 5) or zombie(pid)
    assert daemon.socket_path(ros_env).exists()  # left behind: never trusted
    assert ros2(ros_env, "daemon", "status").stdout == "The daemon is not running\n"
    start_peer(spawn)
    listing = ros2(ros_env, "topic", "list")  # answers itself, spawns a new daemon
    assert TOPIC in listing.stdout.split(), listing.stderr
    assert wait_until(lambda: daemon.is_running(ros_env), 10)
    assert int(status(ros_env)["pid"]) != pid


def zombie(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status").read_text()
    return "State:\tZ" in status


def test_two_verbs_at_once_start_one_daemon(ros_env: dict[str, str]) -> None:
    started = [
        subprocess.Popen(
            [str(ROS2), "daemon", "start"],
            env=ros_env,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(4)
    ]
    outs = sorted(p.communicate(timeout=30)[0] for p in started)
    assert all(p.returncode == 0 for p in started)
    assert outs.count("The daemon has been started\n") >= 1
    time.sleep(1.0)
    found = [
        pid
        for pid in os.listdir("/proc")
        if pid.isdigit() and is_daemon_of(int(pid), ros_env["ROS_LOG_DIR"])
    ]
    assert len(found) == 1, found


def is_daemon_of(pid: int, log_dir: str) -> bool:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return (
        b"ros2lite.daemon" in cmdline
        and f"ROS_LOG_DIR={log_dir}".encode() in environ
        and "State:\tZ" not in state
    )


@pytest.fixture(autouse=True)
def _quiet(ros_env: dict[str, str]) -> None:
    """Nothing of another test's: the domain's daemon starts in each test."""
    assert not daemon.is_running(ros_env)
