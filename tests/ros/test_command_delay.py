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


def test_the_realtime_sim_measures_the_command_delay(spawn, tmp_path: Path) -> None:
    """Robot 0 answers each tick at once, robot 1 after 150 ms of a 100 ms tick: each of robot
    1's commands misses the step after its tick and acts from the one after that."""
    stats = tmp_path / "stats.json"
    robots = spawn(sys.executable, str(LATE_ROBOTS), "0", "150")
    sim = spawn(
        str(ROS2),
        "run",
        "spsp_sim",
        "sim_node",
        "--ros-args",
        "-p",
        "n_agents:=2",
        "-p",
        "mode:=realtime",
        "-p",
        "rate_hz:=10.0",
        "-p",
        "episodes:=1",
        "-p",
        f"stats_path:={stats}",
    )
    code, _, err = sim.finish(timeout=120)  # one episode: 50 ticks, 5 s
    robots.stop()
    assert code == 0, err
    delay = json.loads(stats.read_text())["command_delay"]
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
