"""The nodes' shared process life (`spsp_ros.lifecycle`), in child processes: the last words
(`on_stop`) on SIGTERM and after the body, the one-line error exit, and the bounded teardown."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

NODE = """
import sys
from rclpy.node import Node
from spsp_ros.lifecycle import ros_node, spin_until

class Probe(Node):
    def __init__(self):
        if sys.argv[1] == "bad":
            raise ValueError("no such thing")
        super().__init__("lifecycle_probe")

    def destroy_node(self):
        print("destroyed", flush=True)
        super().destroy_node()

def last_words(node, executor):
    import rclpy
    executor.spin_once(timeout_sec=0.01)  # it may spin: the context is still valid
    print("on_stop", rclpy.ok(), flush=True)

with ros_node("probe", Probe, (ValueError,), on_stop=last_words) as (node, executor):
    print("spinning", flush=True)
    if sys.argv[1] == "spin":
        spin_until(executor)
"""


def run_node(env: dict[str, str], mode: str, stop: signal.Signals | None = None) -> tuple:
    proc = subprocess.Popen(
        [sys.executable, "-c", NODE, mode],
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    if stop is not None:
        assert proc.stdout.readline() == "spinning\n"
        proc.send_signal(stop)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, [line for line in out.splitlines() if not line.startswith("[")]


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_ends_spinning_and_the_last_words_come_before_the_node_goes(
    ros_env, stop: signal.Signals
) -> None:
    code, lines = run_node(ros_env, "spin", stop)
    assert (code, lines[-2:]) == (0, ["on_stop True", "destroyed"]), lines


def test_the_last_words_also_follow_a_body_that_returns(ros_env) -> None:
    assert run_node(ros_env, "return") == (0, ["spinning", "on_stop True", "destroyed"])


def test_a_bad_parameter_is_one_line_and_exit_2_without_last_words(ros_env) -> None:
    assert run_node(ros_env, "bad") == (2, ["probe: error: no such thing"])


STUCK = """
import ctypes, sys
from spsp_ros.lifecycle import exit_after
disarm = exit_after(0.3, int(sys.argv[1]))
if sys.argv[2] == "disarm":
    disarm()
ctypes.PyDLL(None).sleep(3)  # a C call that keeps the GIL, as the stuck DDS teardown does
print("outlived the timer", flush=True)
"""


@pytest.mark.parametrize("status", [0, 2])
def test_exit_after_ends_a_process_stuck_in_c_holding_the_gil(status: int) -> None:
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", STUCK, str(status), "keep"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == status and "outlived" not in done.stdout, done
    assert time.monotonic() - start < 2.5  # the sleep alone takes 3 s


def test_a_disarmed_exit_timer_lets_the_process_live() -> None:
    done = subprocess.run(
        [sys.executable, "-c", STUCK, "2", "disarm"], capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 0 and "outlived the timer" in done.stdout, done
