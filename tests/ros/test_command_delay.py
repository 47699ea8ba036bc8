"""The real-time sim node measures how late the commands act, in training's --delay-ticks
terms (spsp_sim.delay_meter): robots that answer within the tick act with delay 0, robots
whose answers come after the next step act a tick late; the stats file, the log line and the
launcher's summary say so."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cli_process import ROS2

LATE_ROBOTS = Path(__file__).with_name("late_robots.py")


def sim_node(mode: str, episodes: int, *params: str) -> list[str]:
    """`ros2 run` of a 2-robot food sim at 10 Hz in `mode` for `episodes`, with `params`."""
    settings = ["n_agents:=2", f"mode:={mode}", "rate_hz:=10.0", f"episodes:={episodes}", *params]
    argv = [str(ROS2), "run", "spsp_sim", "sim_node", "--ros-args"]
    return argv + [a for setting in settings for a in ("-p", setting)]


def realtime_delay(spawn, tmp_path: Path, *robot_args: str) -> tuple[dict, str]:
    """One real-time episode of 2 robots played by late_robots.py `robot_args`: the sim's
    command delay stats and its log."""
    stats = tmp_path / "stats.json"
    robots = spawn(sys.executable, str(LATE_ROBOTS), *robot_args)
    # startup_timeout_s: then it starts without the robots not ready
    sim = spawn(*sim_node("realtime", 1, f"stats_path:={stats}", "startup_timeout_s:=15.0"))
    code, _, err = sim.finish(timeout=120)  # one episode: 50 ticks, 5 s
    robots.stop()
    assert code == 0, err
    return json.loads(stats.read_text())["command_delay"], err


def test_the_realtime_sim_measures_the_command_delay(spawn, tmp_path: Path) -> None:
    """Robot 0 answers each tick at once, robot 1 after 150 ms of a 100 ms tick: each of robot
    1's commands misses the step after its tick and acts from the one after that."""
    delay, err = realtime_delay(spawn, tmp_path, "0", "150")
    steps = delay["delay_ticks"]
    total = sum(steps.values())
    assert total >= 2 * 40, delay  # both robots, most of the 50 steps
    # robot 0's half at 0 ticks, robot 1's at 1 (a late timer may shift a few either way)
    assert 0.4 <= steps.get("0", 0) / total <= 0.6, delay
    assert 0.4 <= steps.get("1", 0) / total <= 0.6, delay
    assert 0.4 <= delay["mean_delay_ticks"] <= 0.6, delay
    assert 140 <= delay["latency_ms"]["p99"] <= 400, delay  # robot 1's 150 ms wait
    assert delay["latency_ms"]["p50"] <= 160, delay
    assert delay["text"] in err and "command delay over" in delay["text"], err


def test_an_older_command_after_a_newer_one_is_not_obeyed(spawn, tmp_path: Path) -> None:
    """Both robots answer at once and then send their previous tick's command again (a sample
    the reliable reader held back, handed over after the twin reader had its successor): the
    sim keeps obeying the newest, so the commands act without delay."""
    delay, _ = realtime_delay(spawn, tmp_path, "0", "0", "--resend")
    steps = delay["delay_ticks"]
    total = sum(steps.values())
    assert total >= 2 * 40, delay
    assert steps.get("0", 0) / total >= 0.9, delay  # the resent older ones would make it 1


def test_the_realtime_sim_hears_commands_through_its_twin_reader(spawn, tmp_path: Path) -> None:
    """Robots whose commands go out best effort, which no reliable reader matches: the sim's
    best-effort twin of each command reader (spsp_ros.qos.on_time) hears them, so they are
    ready and their commands act."""
    delay, err = realtime_delay(spawn, tmp_path, "0", "0", "--best-effort")
    assert "starting without robots" not in err, err
    assert sum(delay["delay_ticks"].values()) >= 2 * 40, delay


def episodes_of_entities(spawn, tmp_path: Path, mode: str) -> list[int]:
    """The episode of every /swarm/entities message of a 2-episode run of `mode`, as `ros2
    topic echo` hears them (2 robots played by late_robots.py)."""
    echo = spawn(str(ROS2), "topic", "echo", "/swarm/entities", "--field", "episode")
    robots = spawn(sys.executable, str(LATE_ROBOTS), "0", "0")
    sim = spawn(*sim_node(mode, 2))
    code, _, err = sim.finish(timeout=120)
    robots.stop()
    assert code == 0, err
    _, out, _ = echo.stop()
    return [int(line) for line in out.split() if line.isdigit()]


def test_in_real_time_each_episodes_entities_are_said_three_times(spawn, tmp_path) -> None:
    """A robot cannot act on a new episode's states without its entities: in real time the
    sim sends them with the episode's first three states, so one lost copy costs a tick, not
    a resend (up to Fast DDS's 3 s heartbeat). Lockstep waits for every robot: once."""
    # episode 2's, sent mid-run: every copy heard (the echo may match after episode 1's first)
    realtime = episodes_of_entities(spawn, tmp_path, "realtime")
    assert realtime.count(2) == 3, realtime
    lockstep = episodes_of_entities(spawn, tmp_path, "lockstep")
    assert lockstep.count(2) == 1, lockstep
