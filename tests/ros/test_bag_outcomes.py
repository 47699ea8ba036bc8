"""A recorded run holds its own results: each episode's outcome, recomputed from the bag alone
with tools other than the project's (the `mcap` library's ROS 2 decoder, scipy's Hungarian
matching), agrees with what /swarm/episode reported: the sim's episodes and the bridge's run."""

from __future__ import annotations

import math
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.optimize import linear_sum_assignment

ROOT = Path(__file__).parents[2]
WEIGHTS = ROOT / "weights" / "transfer-food-3.safetensors"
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
        ["ros2", "run", "spsp_bringup", "swarm", "--robots", "3", "--weights", str(WEIGHTS),
         "--episodes", str(EPISODES), "--seed", "2", "--record", str(bag)],
        env=ros_env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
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
        ["ros2", "run", "spsp_bringup", "swarm", "--backend", "bridge", "--robots", "3",
         "--weights", str(WEIGHTS), "--seed", "2", "--record", str(bag)],
        env=ros_env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    messages = decode(bag)
    [status] = [m for m in messages["/swarm/episode"] if m.done]
    assert status.success, done.stdout  # the run the bridge test solves: a solved state to find
    [terminal] = [m for m in messages["/swarm/states"] if m.terminal]
    assert terminal is messages["/swarm/states"][-1] and terminal.tick == status.step + 1
    food = [(e.position.x, e.position.y) for e in messages["/swarm/entities"][-1].entities
            if e.kind == KIND_FOOD]  # fmt: skip
    sheep = [(r.position.x, r.position.y) for r in terminal.states if r.alive]
    assert solved(sheep, food)
    assert not any(solved([(r.position.x, r.position.y) for r in m.states if r.alive], food)
                   for m in messages["/swarm/states"][:-1])  # fmt: skip
