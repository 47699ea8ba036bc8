"""A swarm of real processes over DDS: lockstep parity with an in-process rollout, and a robot
killed mid-episode."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest
import torch
from ament_index_python.packages import get_package_prefix

from spsp_policy.deployment import RobotBrain, swarm_rollout_actions
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy
from spsp_ros.convert import Landmark, RobotReport, reports_from_message, states_message
from spsp_sim import constants as C
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.reports import assemble_state
from spsp_sim.tasks import FoodCollection

RECORDER = Path(__file__).with_name("record_commands.py")
ROBOTS = 3


def executable(package: str, name: str) -> str:
    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def policy_file(tmp_path: Path, method: str) -> Path:
    torch.manual_seed(5)
    net = build_network(NetworkConfig(method=method, hidden=32))
    return save_policy(tmp_path / f"{method}.safetensors", net, {"task": {"name": "food"}})


class Swarm:
    """sim node + policy nodes + command recorder, each its own process."""

    def __init__(
        self,
        env: dict[str, str],
        weights: Path,
        seed: int,
        episodes: int,
        neighbour_timeout_s: float = 10.0,
        **sim: object,
    ) -> None:
        self.env, self.procs, self.recorded = env, {}, ""
        self.recorder = subprocess.Popen(
            [sys.executable, str(RECORDER), str(ROBOTS)], env=env, stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        assert json.loads(self.recorder.stdout.readline()) == {"ready": True}
        for i in range(ROBOTS):
            self.procs[f"robot_{i}"] = subprocess.Popen(
                [executable("spsp_policy", "policy_node"), "--ros-args", "-r",
                 f"__ns:=/robot_{i}", "-p", f"robot_id:={i}", "-p", f"weights:={weights}",
                 "-p", f"neighbour_timeout_s:={neighbour_timeout_s}"],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            )  # fmt: skip
        # the sim starts once the recorder hears every robot, so it records from tick 1
        assert json.loads(self.recorder.stdout.readline()) == {"connected": True}
        params = {"n_agents": ROBOTS, "seed": seed, "episodes": episodes, **sim}
        sim_args = [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
        self.procs["sim"] = subprocess.Popen(
            [executable("spsp_sim", "sim_node"), "--ros-args", *sim_args], env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip

    def wait_for_states(self, tick: int, timeout: float) -> bool:
        """Read the recorder until it has seen the states of `tick` or later; False on timeout.

        Reads the pipe's file descriptor with a deadline (a blocking readline would wait forever
        if the swarm finished first); what it reads is kept for stop()."""
        fd, pending = self.recorder.stdout.fileno(), ""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([fd], [], [], left)[0]:
                break
            chunk = os.read(fd, 65536).decode()
            if not chunk:
                break
            self.recorded += chunk
            *lines, pending = (pending + chunk).split("\n")
            for line in lines:
                if json.loads(line).get("states", 0) >= tick:
                    return True
        return False

    def wait_sim(self, timeout: float) -> str:
        out, _ = self.procs["sim"].communicate(timeout=timeout)
        return out

    def stop(self) -> tuple[dict[int, dict[int, int]], list[dict]]:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.recorder.send_signal(signal.SIGINT)
        out, _ = self.recorder.communicate(timeout=20)
        out = self.recorded + out
        actions: dict[int, dict[int, int]] = defaultdict(dict)
        states = []
        for line in out.splitlines():
            record = json.loads(line)
            if "action" in record:
                actions[record["tick"]][record["id"]] = record["action"]
            elif "states" in record:
                states.append(record)
        return dict(actions), states


def reference_actions(weights: Path, seed: int, ticks: int) -> dict[int, dict[int, int]]:
    """The same pymunk world and policy, every robot computed in this process."""
    net, _ = load_policy(weights)
    world = PymunkSwarmWorld(FoodCollection(ROBOTS), seed=seed)
    brains = {i: RobotBrain(net, i, C.ROLE_SHEEP) for i in range(ROBOTS)}
    from builtin_interfaces.msg import Time

    out = {}
    for tick in range(1, ticks + 1):
        reports = reports_from_message(states_message(world.state, tick, Time()))
        landmarks = _landmarks(world)
        state, slot_ids = assemble_state(reports, landmarks, C.ROLE_SHEEP)
        actions = swarm_rollout_actions(brains, state, slot_ids)
        out[tick] = actions
        world.step(torch.tensor([actions[i] for i in range(ROBOTS)]))
        if world.done:
            break
    return out


def _landmarks(world: PymunkSwarmWorld):
    s = world.state
    return [
        Landmark(
            int(s.landmark_kind[0, k]),
            *s.landmark_pos[0, k].tolist(),
            float(s.landmark_radius[0, k]),
        )
        for k in range(s.landmark_pos.shape[1])
    ]


@pytest.mark.parametrize("method", ["spsp", "transfer"])
def test_lockstep_swarm_matches_in_process_rollout(ros_env, tmp_path: Path, method: str) -> None:
    weights = policy_file(tmp_path, method)
    swarm = Swarm(ros_env, weights, seed=3, episodes=1, command_timeout_s=30.0)
    try:
        log = swarm.wait_sim(timeout=240)
    finally:
        actions, _ = swarm.stop()
    assert "episode 1:" in log, log
    expected = reference_actions(weights, seed=3, ticks=C.MAX_EPISODE_STEPS)
    assert len(expected) >= 10
    assert sorted(actions) == sorted(expected)
    for tick, per_robot in expected.items():
        assert actions[tick] == per_robot, f"tick {tick}"


def test_killed_robot_is_dropped_and_the_rest_carry_on(ros_env, tmp_path: Path) -> None:
    weights = policy_file(tmp_path, "spsp")
    # neighbours give up on the dead robot's vector long before the sim gives up on its command
    # four episodes: the kill must land while the swarm still runs, and an untrained policy's
    # 50-tick episodes pass in well under a second each on an idle machine
    swarm = Swarm(
        ros_env, weights, seed=1, episodes=4, neighbour_timeout_s=0.3, command_timeout_s=8.0,
        drop_after_missed=3,
    )  # fmt: skip
    try:
        # let the swarm run a few ticks (a loaded machine may skip some: states keep only the last)
        assert swarm.wait_for_states(8, timeout=120)
        swarm.procs["robot_2"].send_signal(signal.SIGKILL)
        log = swarm.wait_sim(timeout=240)
    finally:
        actions, states = swarm.stop()
    assert "robot 2 silent for 3 ticks: treated as gone" in log, log
    assert "episode 4:" in log, log
    assert "robot 0 silent" not in log and "robot 1 silent" not in log, log
    assert states[-1]["ids"] == [0, 1], (log, states[-3:])
    killed_at = max(t for t in actions if 2 in actions[t])  # a fast swarm may pass tick 20 first
    late = [tick for tick in actions if tick > killed_at]
    assert late and all(set(actions[t]) == {0, 1} for t in late)


def _swarm_command(weights: Path, *extra: str) -> list[str]:
    return ["ros2", "run", "spsp_bringup", "swarm", "--robots", "2", "--weights", str(weights),
            "--episodes", "1", *extra]  # fmt: skip


def test_launcher_runs_a_realtime_swarm_and_exits_cleanly(ros_env, tmp_path: Path) -> None:
    weights = policy_file(tmp_path, "spsp")
    done = subprocess.run(
        _swarm_command(weights, "--mode", "realtime", "--rate-hz", "20"),
        env=ros_env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "episode 1: S=" in done.stdout and "swarm: 1 episodes" in done.stdout


def test_launcher_reports_a_failed_child(ros_env, tmp_path: Path) -> None:
    broken = tmp_path / "broken.safetensors"
    policy_file(tmp_path, "spsp").rename(broken)  # weights without their .json config
    done = subprocess.run(
        _swarm_command(broken), env=ros_env, capture_output=True, text=True, timeout=240
    )
    assert done.returncode != 0
    assert "robot_0 exited with 2" in done.stderr, done.stderr


def test_nan_states_are_left_out_of_observations() -> None:
    good = RobotReport(0, C.ROLE_SHEEP, True, 0.1, 0.2, 0.0, 0.0, 0.05)
    bad = RobotReport(1, C.ROLE_SHEEP, True, float("nan"), 0.2, 0.0, 0.0, 0.05)
    state, ids = assemble_state([good, bad], [], C.ROLE_SHEEP)
    assert ids == [0] and state.num_learners == 1 and torch.isfinite(state.pos).all()


def test_malformed_neighbour_vectors_are_recognised() -> None:
    from spsp_policy.deployment import vector_problem

    assert vector_problem([0.0] * 4, 4) is None
    assert "has 3 values" in vector_problem([0.0] * 3, 4)
    assert "NaN" in vector_problem([0.0, float("nan"), 0.0, 0.0], 4)
    assert "NaN or infinite" in vector_problem([float("inf")] * 4, 4)
