"""Ctrl-C at random moments to a bridge that is driving robots on a loaded machine (issue 13):
it must exit 0 and leave every robot with a zero velocity as the last cmd_vel it received.

Issue 13 saw `bridge_node` exit 1 with "RuntimeError: Unable to convert call argument '0' to
Python object" from `take_message` inside `rclpy.spin_once`: the KeyboardInterrupt that Ctrl-C
raised landed while a message was being converted. The window is narrow, so the test signals
RUNS fresh bridges, after seeded random delays, while busy loops compete for its core. The
bridge before the shared lifecycle (0a5a053^) fails it: exit 1 with that error, and zeros lost
when the node went right after publishing them.
"""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import pytest
import rclpy
import yaml
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import SingleThreadedExecutor
from ros2lite.run import resolve

from spsp_msgs.msg import ForceCommand, RobotStateArray
from spsp_ros import qos, topics

ROBOTS = 3
RUNS = 14  # 20 until the suite neared its 15 minutes: the busy loops take both cores
SEED = 13
RATE_HZ = 20.0  # faster than the default 10 Hz: more commands in flight when the signal lands
DELAY_S = (0.0, 0.6)  # the signal comes this long after every robot is being driven
START_S = 60.0  # for a bridge to start driving, on a loaded machine
EXIT_S = 20.0  # for a signalled bridge to exit (its teardown is capped at 5 s)
SETTLE_S = 0.3  # spun after a bridge's publishers are gone
BUSY_LOOPS = 2
# The bridges and the busy loops share one core: the bridge gets a third of it, preempted all
# the time, and the other core is left to the suite's other tests (with both taken, lockstep
# swarm tests beside this one missed their timeouts and failed)
CORE = max(os.sched_getaffinity(0))


def on_one_core() -> None:
    os.sched_setaffinity(0, {CORE})  # in the child before exec: every thread it makes inherits


# a busy loop that never outlives the test, however the test ends: the kernel kills it with
# its parent (PR_SET_PDEATHSIG, even while it is stopped), and it ends once reparented
BUSY = """
import ctypes, os, signal
parent = os.getppid()
ctypes.CDLL(None).prctl(1, signal.SIGKILL)
while os.getppid() == parent:
    pass
"""
POSITIONS = [(-0.6, -0.6), (0.0, -0.6), (0.6, -0.6)]  # metres, far from the food and fences
FORCES = [(3.0, 0.0), (0.0, 3.0), (-3.0, 0.0)]  # arena units: every robot drives


class CpuLoad:
    """Busy loops competing with the bridge for its core, as the policy nodes and the drivers
    do on a robot's computer. `pause` while a bridge starts: its imports would take many
    seconds more; the load is on from driving through the signal to its node's end."""

    def __init__(self, workers: int) -> None:
        self.procs = [
            subprocess.Popen([sys.executable, "-c", BUSY], preexec_fn=on_one_core)
            for _ in range(workers)
        ]

    def pause(self) -> None:
        for proc in self.procs:
            proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        for proc in self.procs:
            proc.send_signal(signal.SIGCONT)

    def close(self) -> None:
        for proc in self.procs:
            proc.kill()  # a stopped process dies of SIGKILL too
        for proc in self.procs:
            proc.wait(timeout=10)


@contextmanager
def cpu_load(workers: int) -> Iterator[CpuLoad]:
    load = CpuLoad(workers)
    try:
        yield load
    finally:
        load.close()


class Fleet:
    """The mocap, the policy nodes and the robots' drivers in one live node: poses and force
    commands go to the bridge, every cmd_vel that comes back is recorded."""

    def __init__(self, env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
            monkeypatch.setenv(key, env[key])
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("fleet", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        # commands are latched: a new bridge gets an old one's, so ticks only ever grow here
        # (the bridge refuses a tick older than one it obeyed)
        self.tick = 0
        self.twists: dict[int, list[tuple[float, float, float]]] = {i: [] for i in range(ROBOTS)}
        node, pattern = self.node, topics.robot_pattern
        self.pose_pubs = [
            node.create_publisher(PoseStamped, pattern(topics.POSE_PATTERN, i), qos.POSE)
            for i in range(ROBOTS)
        ]
        self.command_pubs = [
            node.create_publisher(ForceCommand, topics.robot_topic(i, topics.COMMAND), qos.COMMAND)
            for i in range(ROBOTS)
        ]
        self.cmd_vel_subs = [
            node.create_subscription(
                Twist, pattern(topics.CMD_VEL_PATTERN, i), partial(self.on_twist, i), qos.CMD_VEL
            )
            for i in range(ROBOTS)
        ]
        self.node.create_subscription(RobotStateArray, topics.STATES, self.on_states, qos.STATES)
        self.node.create_timer(0.02, self.publish_poses)

    def on_twist(self, robot: int, msg: Twist) -> None:
        self.twists[robot].append((msg.linear.x, msg.linear.y, msg.angular.z))

    def publish_poses(self) -> None:
        stamp = self.node.get_clock().now().to_msg()
        for pub, (x, y) in zip(self.pose_pubs, POSITIONS, strict=True):
            msg = PoseStamped()
            msg.header.stamp = stamp
            msg.pose.position.x, msg.pose.position.y = x, y
            msg.pose.orientation.w = 1.0  # facing east: body frame = world frame
            pub.publish(msg)

    def on_states(self, msg: RobotStateArray) -> None:
        """Ready reports at tick 0, then every robot's force for each tick, as policies do."""
        for i, pub in enumerate(self.command_pubs):
            if msg.tick == 0:
                pub.publish(ForceCommand(id=i, tick=0, action=-1))
                continue
            self.tick += 1
            cmd = ForceCommand(id=i, tick=self.tick, action=-1)
            cmd.force.x, cmd.force.y = FORCES[i]
            pub.publish(cmd)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, done: Callable[[], bool], seconds: float) -> bool:
        end = time.monotonic() + seconds
        while not done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        return bool(done())

    def publishers(self) -> int:
        """The cmd_vel publishers matched now: the bridge's, while its node lives."""
        return sum(sub.get_publisher_count() for sub in self.cmd_vel_subs)

    def received(self) -> int:
        return sum(len(t) for t in self.twists.values())

    def settle(self) -> None:
        """Spin `SETTLE_S`, and on while cmd_vel messages still arrive: late deliveries of a
        bridge that is gone still count."""
        self.spin(SETTLE_S)
        count = -1
        while count != self.received():
            count = self.received()
            self.spin(0.2)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def driving(twists: list[tuple[float, float, float]]) -> bool:
    return any(math.hypot(*t) > 0.05 for t in twists)


def start_bridge(params_file: Path, log: Path, env: dict[str, str]) -> subprocess.Popen:
    """The program `ros2 run spsp_bridge bridge_node` execs (ros2lite's own lookup), started
    directly: the same process and signals, one interpreter start less per run."""
    program = resolve("spsp_bridge", "bridge_node")
    argv = [str(program), "--ros-args", "--params-file", str(params_file)]
    with log.open("w") as out:  # a file, not a pipe nobody reads while the test spins
        return subprocess.Popen(
            argv, env=env, stdout=out, stderr=subprocess.STDOUT, preexec_fn=on_one_core
        )


@dataclass
class Run:
    """One bridge's life; judged once its process has exited."""

    index: int
    delay: float
    bridge: subprocess.Popen
    log: Path
    timings: str = ""
    driving: bool = False  # every robot's last cmd_vel before the signal was not zero
    last: dict[int, tuple[float, float, float]] = field(default_factory=dict)

    def exited(self) -> bool:
        return self.bridge.poll() is not None

    def verdict(self) -> str | None:
        """Why this Ctrl-C went wrong, or None: exit 0, no traceback, every robot's last
        command zero. Called once the process has exited; one still running is killed."""
        code = self.bridge.poll()
        if code is None:
            self.bridge.kill()
            code = f"none in {EXIT_S:g} s (killed: {self.bridge.wait(timeout=10)})"
        log = self.log.read_text()
        moving = {i: twist for i, twist in self.last.items() if twist != (0.0, 0.0, 0.0)}
        if code == 0 and not moving and "Traceback" not in log:
            return None
        tail = "\n".join(log.splitlines()[-15:])
        return (
            f"run {self.index} (SIGINT {self.delay:.3f} s after driving, {self.timings}): "
            f"exit {code}, last cmd_vel not zero: {moving}\n{tail}"
        )


def test_ctrl_c_at_random_moments_under_load_exits_0_with_every_robot_stopped(
    ros_env, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    layout = tmp_path / "arena.yaml"
    layout.write_text(
        "food:\n  - {position: [1.2, 1.2]}\n  - {position: [-1.2, 1.2]}\n"
        "  - {position: [0.0, 1.5]}\nobstacles: []\n"
    )
    # lenient watchdogs: a starved fleet node must not zero the commands before the signal
    params = {
        "n_agents": ROBOTS,
        "entities_file": str(layout),
        "rate_hz": RATE_HZ,
        "arena_side_m": 4.0,
        "command_timeout_s": 2.0,
        "pose_timeout_s": 2.0,
    }
    params_file = tmp_path / "fleet.yaml"
    params_file.write_text(yaml.safe_dump({"bridge": {"ros__parameters": params}}))
    rng = random.Random(SEED)
    delays = [rng.uniform(*DELAY_S) for _ in range(RUNS)]
    failures: list[str] = []
    runs: list[Run] = []
    fleet = Fleet(ros_env, monkeypatch)
    try:
        with cpu_load(BUSY_LOOPS) as load:
            for index, delay in enumerate(delays):
                for twists in fleet.twists.values():
                    twists.clear()
                log = tmp_path / f"bridge_{index}.log"
                load.pause()
                t0 = time.monotonic()
                run = Run(index, delay, start_bridge(params_file, log, ros_env), log)
                runs.append(run)
                if not fleet.spin_until(
                    lambda: all(driving(t) for t in fleet.twists.values()), START_S
                ):
                    pytest.fail(
                        f"run {index}: the bridge never drove every robot\n{log.read_text()}"
                    )
                t1 = time.monotonic()
                load.resume()
                fleet.spin(delay)
                run.bridge.send_signal(signal.SIGINT)
                run.driving = all(math.hypot(*t[-1]) > 0 for t in fleet.twists.values())
                t2 = time.monotonic()
                # the next bridge may start once this one's cmd_vel publishers are gone (its
                # node destroyed: it sends nothing more), while its interpreter still exits
                fleet.spin_until(lambda: fleet.publishers() == 0, EXIT_S)
                t3 = time.monotonic()
                fleet.settle()
                run.last = {i: t[-1] for i, t in fleet.twists.items()}
                run.timings = f"driving {t1 - t0:.1f} s after start, gone {t3 - t2:.1f} s after"
                print(f"run {index}: {run.timings}, driving at SIGINT: {run.driving}", flush=True)
                if len(runs) > 1:  # the previous bridge had all this one's life to exit
                    fleet.spin_until(runs[-2].exited, EXIT_S)
                    failures.append(runs[-2].verdict())
            fleet.spin_until(runs[-1].exited, EXIT_S)
            failures.append(runs[-1].verdict())
    finally:
        for run in runs:
            if run.bridge.poll() is None:
                run.bridge.kill()
                run.bridge.wait(timeout=10)
        fleet.close()
    failures = [f for f in failures if f is not None]
    assert not failures, (
        f"{len(failures)} of {RUNS} Ctrl-C went wrong (seed {SEED}, delays "
        f"{[round(d, 3) for d in delays]}):\n" + "\n".join(failures)
    )
    # the signal must have found the robots driving (not held by a watchdog): else the zeros
    # at the end prove nothing
    driven = sum(run.driving for run in runs)
    assert driven >= RUNS // 2, f"only {driven} of {RUNS} bridges were driving at the signal"
