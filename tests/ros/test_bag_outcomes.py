"""A recorded run holds its own results: each episode's outcome, recomputed from the bag alone
with tools other than the project's (the `mcap` library's ROS 2 decoder, scipy's Hungarian
matching), agrees with what /swarm/episode reported: the sim's episodes and the bridge's run."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from cli_process import ROS2
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.optimize import linear_sum_assignment

ROOT = Path(__file__).parents[2]
WEIGHTS = ROOT / "weights" / "transfer-food-3.safetensors"
SPSP_WEIGHTS = ROOT / "weights" / "spsp-food-3.safetensors"  # sends semantic vectors
RECORD_COMMANDS = Path(__file__).with_name("record_commands.py")
HELD_STATES = 200  # states published while the recorder is stopped: more than its buffers hold
EPISODES = 6
SUCCESS_DISTANCE = 0.1  # m: every matched sheep-food distance below it (the paper's rule)
KIND_FOOD = 0  # StaticEntity.KIND_FOOD


def decode(bag: Path) -> dict[str, list]:
    """Every message of the bag's MCAP files by topic, decoded with mcap_ros2."""
    messages: dict[str, list] = defaultdict(list)
    for path in sorted(bag.glob("*.mcap")):
        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages():
                messages[channel.topic].append(msg)
    return messages


def solved(sheep: list[tuple[float, float]], food: list[tuple[float, float]]) -> bool:
    """Food collection's success: the assignment of sheep to food with the least total
    distance leaves every pair closer than SUCCESS_DISTANCE."""
    if len(sheep) < len(food):  # robots not yet tracked (the bridge's first states)
        return False
    cost = np.array([[math.dist(s, f) for f in food] for s in sheep])
    rows, cols = linear_sum_assignment(cost)
    return len(rows) == len(food) and bool((cost[rows, cols] < SUCCESS_DISTANCE).all())


def test_every_episode_outcome_is_in_the_bag(ros_env, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    done = subprocess.run(
        [
            "ros2",
            "run",
            "spsp_bringup",
            "swarm",
            "--robots",
            "3",
            "--weights",
            str(WEIGHTS),
            "--episodes",
            str(EPISODES),
            "--seed",
            "2",
            "--record",
            str(bag),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "rosbag2_recorder subscribed to all" in done.stderr, done.stderr  # --record's wait
    messages = decode(bag)
    reported = {m.episode: m.success for m in messages["/swarm/episode"] if m.done}
    food = {
        m.episode: [(e.position.x, e.position.y) for e in m.entities if e.kind == KIND_FOOD]
        for m in messages["/swarm/entities"]
    }
    terminal = [m for m in messages["/swarm/states"] if m.terminal]
    assert sorted(reported) == list(range(1, EPISODES + 1)), reported
    assert [m.episode for m in terminal] == sorted(reported), [m.episode for m in terminal]
    recomputed = {}
    for m in terminal:
        sheep = [(r.position.x, r.position.y) for r in m.states if r.alive]
        recomputed[m.episode] = solved(sheep, food[m.episode])
    assert recomputed == reported, (recomputed, reported)
    assert any(reported.values()), reported  # a trained policy solves some: both cases checked
    # the terminal states come after the episode's last acted-on tick and before the next one's
    ticks = [(m.episode, m.tick, m.terminal) for m in messages["/swarm/states"]]
    for episode, tick, _ in [t for t in ticks if t[2]]:
        assert all(t < tick for e, t, _ in ticks if e == episode and not _), episode
        assert all(t > tick for e, t, _ in ticks if e > episode), episode


def test_the_bridge_run_outcome_is_in_the_bag(ros_env, tmp_path: Path) -> None:
    """One run through the bridge and fake robots: its last states are terminal and solved."""
    bag = tmp_path / "bag"
    done = subprocess.run(
        [
            "ros2",
            "run",
            "spsp_bringup",
            "swarm",
            "--backend",
            "bridge",
            "--robots",
            "3",
            "--weights",
            str(WEIGHTS),
            "--seed",
            "2",
            "--record",
            str(bag),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "rosbag2_recorder subscribed to all" in done.stderr, done.stderr  # --record's wait
    messages = decode(bag)
    [status] = [m for m in messages["/swarm/episode"] if m.done]
    assert status.success, done.stdout  # the run the bridge test solves: a solved state to find
    [terminal] = [m for m in messages["/swarm/states"] if m.terminal]
    assert terminal is messages["/swarm/states"][-1] and terminal.tick == status.step + 1
    food = [
        (e.position.x, e.position.y)
        for e in messages["/swarm/entities"][-1].entities
        if e.kind == KIND_FOOD
    ]
    sheep = [(r.position.x, r.position.y) for r in terminal.states if r.alive]
    assert solved(sheep, food)
    assert not any(
        solved([(r.position.x, r.position.y) for r in m.states if r.alive], food)
        for m in messages["/swarm/states"][:-1]
    )


def test_a_late_recorder_still_gets_the_whole_run(spawn, tmp_path: Path) -> None:
    """With wait_for_recorder (the launcher's --record sets it), tick 1 waits for the recorder:
    one started seconds after every robot reported ready still records every state, command
    and semantic vector of the episode, from tick 1. Without the wait the sim would have
    played most of the episode before the recorder heard of it."""
    sim = spawn(
        str(ROS2),
        "run",
        "spsp_sim",
        "sim_node",
        "--ros-args",
        "-p",
        "n_agents:=3",
        "-p",
        "episodes:=1",
        "-p",
        "seed:=3",
        "-p",
        "wait_for_recorder:=rosbag2_recorder",
    )
    robots = spawn(
        str(ROS2),
        "run",
        "spsp_policy",
        "policy_container",
        "--ros-args",
        "-p",
        "robot_ids:=[0, 1, 2]",
        "-p",
        f"weights:={SPSP_WEIGHTS}",
    )
    sim.wait_for("err", lambda line: "all 3 robots ready" in line, timeout=120)
    time.sleep(3.0)  # an ungated lockstep sim plays this episode in about a second
    bag = tmp_path / "bag"
    recorder = spawn(str(ROS2), "bag", "record", "-a", "-o", str(bag))
    code, _, err = sim.finish(timeout=120)
    assert code == 0, err
    assert "rosbag2_recorder subscribed to all" in err, err
    robots.stop()
    recorder.stop()
    messages = decode(bag)
    ticks = [m.tick for m in messages["/swarm/states"] if m.episode == 1 and not m.terminal]
    assert ticks == list(range(0, len(ticks))) and len(ticks) > 1, ticks
    last = ticks[-1]
    for topic in ("cmd_force", "semantic"):
        for robot in range(3):
            sent = [m.tick for m in messages[f"/robot_{robot}/{topic}"] if m.tick > 0]
            assert sent == list(range(1, last + 1)), (topic, robot, sent)


def states_tick(line: str) -> int | None:
    """The tick of a `record_commands.py` states line, else None."""
    record = json.loads(line)
    return record.get("states")


def test_a_stalled_recorder_says_what_its_bag_misses(spawn, tmp_path: Path) -> None:
    """A recorder paused (as an overloaded machine might stall it) while the sim publishes far
    more states than their keep-last history holds: it warns of lost messages on
    /swarm/states, and the states in the bag plus those it counts lost are exactly the states
    the sim published. The pause lasts until a second subscriber has seen those states, not a
    fixed time, which a slow machine might fill with too few ticks."""
    bag, stats = tmp_path / "bag", tmp_path / "stats.json"
    probe = spawn(sys.executable, str(RECORD_COMMANDS), "3")  # prints every states tick
    probe.wait_for_line(lambda line: '"ready"' in line)
    recorder = spawn(str(ROS2), "bag", "record", "-a", "-o", str(bag))
    recorder.wait_for("err", lambda line: "Listening for topics" in line)
    sim = spawn(
        str(ROS2),
        "run",
        "spsp_sim",
        "sim_node",
        "--ros-args",
        "-p",
        "n_agents:=3",
        "-p",
        "seed:=3",
        "-p",
        "wait_for_recorder:=rosbag2_recorder",
        "-p",
        f"stats_path:={stats}",
    )
    robots = spawn(
        str(ROS2),
        "run",
        "spsp_policy",
        "policy_container",
        "--ros-args",
        "-p",
        "robot_ids:=[0, 1, 2]",
        "-p",
        f"weights:={WEIGHTS}",
    )
    sim.wait_for("err", lambda line: "rosbag2_recorder subscribed to all" in line, timeout=120)
    probe.wait_for_line(lambda line: (states_tick(line) or 0) > 1, timeout=120)
    recorder.popen.send_signal(signal.SIGSTOP)  # the lockstep swarm plays on meanwhile
    stopped_at = states_tick(probe.wait_for_line(lambda line: states_tick(line) is not None))
    probe.wait_for_line(
        lambda line: (states_tick(line) or 0) >= stopped_at + HELD_STATES, timeout=120
    )
    recorder.popen.send_signal(signal.SIGCONT)
    time.sleep(1.0)
    assert sim.stop()[0] == 0
    robots.stop()
    code, _, err = recorder.stop()
    assert code == 0, err
    recorded = len(decode(bag)["/swarm/states"])
    lost = sum(int(n) for n in re.findall(r"'/swarm/states': (\d+) messages lost", err))
    assert lost > 0, err
    assert recorded + lost == json.loads(stats.read_text())["states_published"], (recorded, err)
    assert "messages were lost before reaching the recorder" in err, err
