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
from netlab.programs import executable
from sim_landmarks import world_landmarks

from spsp_bringup.swarm import robot_groups
from spsp_policy.deployment import RobotBrain, swarm_rollout_actions
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy
from spsp_policy.presets import LOCKSTEP_EXCHANGE, REALTIME_EXCHANGE
from spsp_ros import topics
from spsp_ros.convert import reports_from_message, states_message
from spsp_sim import constants as C
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.reports import assemble_state
from spsp_sim.tasks import FoodCollection

RECORDER = Path(__file__).with_name("record_commands.py")
GARBAGE = Path(__file__).with_name("garbage_peer.py")
ROBOTS = 3


# the test policies by name: a method, or one with command memory the method has not. An
# untrained SPSP takes one action whatever it sees, its remembered commands included; an
# untrained TRANSFER's actions turn on them (the parity test checks that they do)
POLICIES = {
    "spsp": ("spsp", {}),
    "transfer": ("transfer", {}),
    "spsp-rt": ("spsp-rt", {}),  # K = 8, command memory 2
    "transfer-memory": ("transfer", {"command_memory": 2}),
}


def policy_file(tmp_path: Path, name: str) -> Path:
    """An untrained policy of POLICIES (a method's name: that method's)."""
    method, fields = POLICIES.get(name, (name, {}))
    torch.manual_seed(5)
    net = build_network(NetworkConfig.for_method(method, hidden=32, **fields))
    return save_policy(tmp_path / f"{name}.safetensors", net, {"task": {"name": "food"}})


class Swarm:
    """sim node + policy nodes + command recorder, each its own process."""

    def __init__(
        self,
        env: dict[str, str],
        weights: Path,
        seed: int,
        episodes: int,
        neighbour_timeout_s: float = 10.0,
        late: tuple[int, ...] = (),
        processes: int | None = None,
        **sim: object,
    ) -> None:
        """`late` robots are not started: start_robot() starts them, after the sim. With
        `processes`, the robots run in that many policy_container processes (the launcher's
        groups), else one policy_node process each."""
        self.env, self.procs, self.recorded, self.pending = env, {}, "", ""
        self.logs: dict[str, str] = {}  # each process's output, once stopped
        self.weights, self.neighbour_timeout_s = weights, neighbour_timeout_s
        self.recorder = subprocess.Popen(
            [sys.executable, str(RECORDER), str(ROBOTS), *map(str, late)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert json.loads(self.recorder.stdout.readline()) == {"ready": True}
        if processes is None:
            for i in range(ROBOTS):
                if i not in late:
                    self.start_robot(i)
        else:
            for group in robot_groups(ROBOTS, processes):
                self.procs[f"robots_{group[0]}-{group[-1]}"] = subprocess.Popen(
                    [
                        executable("spsp_policy", "policy_container"),
                        "--ros-args",
                        "-p",
                        f"robot_ids:={group}",
                        "-p",
                        f"weights:={self.weights}",
                        "-p",
                        f"neighbour_timeout_s:={self.neighbour_timeout_s}",
                    ],
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                )
        # the sim starts once the recorder hears every robot, so it records from tick 1
        assert json.loads(self.recorder.stdout.readline()) == {"connected": True}
        params = {"n_agents": ROBOTS, "seed": seed, "episodes": episodes, **sim}
        sim_args = [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
        self.procs["sim"] = subprocess.Popen(
            [executable("spsp_sim", "sim_node"), "--ros-args", *sim_args],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def start_robot(self, i: int) -> None:
        self.procs[f"robot_{i}"] = subprocess.Popen(
            [
                executable("spsp_policy", "policy_node"),
                "--ros-args",
                "-r",
                f"__ns:=/robot_{i}",
                "-p",
                f"robot_id:={i}",
                "-p",
                f"weights:={self.weights}",
                "-p",
                f"neighbour_timeout_s:={self.neighbour_timeout_s}",
            ],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def wait_for_states(self, tick: int, timeout: float) -> bool:
        """Read the recorder until it has seen the states of `tick` or later; False on timeout."""
        return self.wait_for(lambda r: r.get("states", 0) >= tick, timeout)

    def wait_for(self, wanted, timeout: float) -> dict | None:
        """Read the recorder until a record satisfies `wanted`; that record, or None on timeout.

        Reads the pipe's file descriptor with a deadline (a blocking readline would wait forever
        if the swarm finished first); what it reads is kept for stop()."""
        fd = self.recorder.stdout.fileno()
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([fd], [], [], left)[0]:
                break
            chunk = os.read(fd, 65536).decode()
            if not chunk:
                break
            self.recorded += chunk
            *lines, self.pending = (self.pending + chunk).split("\n")
            for line in lines:
                if wanted(record := json.loads(line)):
                    return record
        return None

    def wait_sim(self, timeout: float) -> str:
        out, _ = self.procs["sim"].communicate(timeout=timeout)
        self.logs["sim"] = out
        return out

    def stop(self) -> tuple[dict[int, dict[int, int]], list[dict]]:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for name, proc in self.procs.items():
            try:
                self.logs[name] = proc.communicate(timeout=20)[0] or self.logs.get(name, "")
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


def reference_actions(
    weights: Path, seed: int, ticks: int, episodes: int = 1
) -> tuple[dict[int, dict[int, int]], int]:
    """The same pymunk world and policy over `episodes` episodes of at most `ticks` ticks, every
    robot computed in this process, ticks numbered as the sim does (an episode's terminal
    states take a tick that no command answers); and how many robot-ticks' actions the robots'
    remembered commands decided (robots that forgot them would differ there). Each robot's
    remembered commands are checked against the world's last actions."""
    net, _ = load_policy(weights)
    memory = net.config.command_memory
    world = PymunkSwarmWorld(FoodCollection(ROBOTS), seed=seed, command_memory=memory)
    brains = {i: RobotBrain(net, i, C.ROLE_SHEEP) for i in range(ROBOTS)}
    from builtin_interfaces.msg import Time

    out, decided, tick = {}, 0, 0
    for episode in range(1, episodes + 1):
        for step in range(ticks):
            tick += 1
            reports = reports_from_message(states_message(world.state, tick, Time(), episode))
            landmarks = world_landmarks(world)
            state, slot_ids = assemble_state(reports, landmarks, C.ROLE_SHEEP)
            if memory:
                remembered = world.observe().commands
                for i, brain in brains.items():
                    slot = slot_ids.index(i)
                    brain.memory.begin(episode)
                    seen = brain.perceive(state, slot_ids).observation.commands[0, slot]
                    assert torch.equal(seen, remembered[0, slot]), (tick, i)
                assert remembered.any() == (step > 0)
                forgetful = {i: RobotBrain(net, i, C.ROLE_SHEEP) for i in range(ROBOTS)}
                without = swarm_rollout_actions(forgetful, state, slot_ids)
            actions = swarm_rollout_actions(brains, state, slot_ids, episode)
            if memory:
                decided += sum(actions[i] != without[i] for i in actions)
            out[tick] = actions
            world.step(torch.tensor([actions[i] for i in range(ROBOTS)]))
            if world.done:
                break
        assert world.done
        tick += 1  # the terminal states
        world.reset()
    return out, decided


# every policy one process per robot (P = N, the nodes) and in two containers (P = 2: batched,
# and vectors between processes); all in one container for spsp alone (make check's swarm),
# which P = 2 covers for the others
PARITY = [(policy, layout) for policy in POLICIES for layout in ("P=N", "P=2")] + [("spsp", "P=1")]
LAYOUTS = {"P=N": None, "P=1": 1, "P=2": 2}


@pytest.mark.parametrize(
    ("policy", "processes"),
    [(policy, LAYOUTS[layout]) for policy, layout in PARITY],
    ids=[f"{policy}-{layout}" for policy, layout in PARITY],
)
def test_lockstep_swarm_matches_in_process_rollout(
    ros_env, tmp_path: Path, policy: str, processes: int | None
) -> None:
    """Tick by tick the actions of the robots computed alone: one process per robot (P = N),
    all in one policy_container (batched), or split over two. spsp-rt and transfer-memory
    remember their last two commands, over two episodes: the nodes' memories give the
    in-process rollout's actions too, where transfer-memory's commands decide some of them."""
    weights = policy_file(tmp_path, policy)
    # with command memory a second episode: its robots start with none remembered
    episodes = 2 if load_policy(weights)[0].config.command_memory else 1
    swarm = Swarm(
        ros_env, weights, seed=3, episodes=episodes, command_timeout_s=30.0, processes=processes
    )
    try:
        log = swarm.wait_sim(timeout=240)
    finally:
        actions, _ = swarm.stop()
    assert f"episode {episodes}:" in log, log
    expected, decided = reference_actions(weights, 3, C.MAX_EPISODE_STEPS, episodes)
    assert len(expected) >= 10
    assert decided > 0 or policy != "transfer-memory"
    assert sorted(actions) == sorted(expected)
    for tick, per_robot in expected.items():
        assert actions[tick] == per_robot, f"tick {tick}"


@pytest.mark.parametrize("processes", [None, 2], ids=["P=N", "P=2"])
def test_malformed_vectors_are_ignored_with_a_warning_and_the_actions_stay(
    ros_env, tmp_path: Path, processes: int | None
) -> None:
    """A raw publisher sends bytes that are no SemanticVector (truncated, a bad header, a
    string past the end, nothing) on robot 1's vector topic from the swarm's start on: the
    nodes that read it (raw, through the CDR codec) warn and drop each one, and every action of
    three episodes is still the in-process rollout's. TRANSFER: three rounds of vectors decide
    its actions."""
    weights = policy_file(tmp_path, "transfer")
    peer = subprocess.Popen(
        [sys.executable, str(GARBAGE), topics.robot_topic(1, topics.SEMANTIC), "SemanticVector"],
        env=ros_env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert json.loads(peer.stdout.readline()) == {"started": True}
        swarm = Swarm(
            ros_env,
            weights,
            seed=3,
            episodes=3,
            command_timeout_s=30.0,
            processes=processes,
        )
        try:
            # once the swarm plays (a robot waits for every publisher on a neighbour's topic
            # to listen to it before it reports ready: see garbage_peer.py)
            assert swarm.wait_for_states(1, timeout=120)
            peer.stdin.write("go\n")
            peer.stdin.flush()
            log = swarm.wait_sim(timeout=240)
        finally:
            actions, _ = swarm.stop()
        assert json.loads(peer.stdout.readline()) == {"ready": True}  # it was heard
    finally:
        peer.send_signal(signal.SIGINT)
        peer.communicate(timeout=20)
    assert "episode 3:" in log, log
    reader = "robot_0" if processes is None else "robots_2-2"  # hears robot 1 over DDS
    assert "malformed semantic vector ignored" in swarm.logs[reader], swarm.logs[reader]
    expected, _ = reference_actions(weights, 3, C.MAX_EPISODE_STEPS, episodes=3)
    assert sorted(actions) == sorted(expected)
    for tick, per_robot in expected.items():
        assert actions[tick] == per_robot, f"tick {tick}"


def test_killed_robot_is_dropped_and_the_rest_carry_on(ros_env, tmp_path: Path) -> None:
    weights = policy_file(tmp_path, "spsp")
    # neighbours give up on the dead robot's vector long before the sim gives up on its command
    # four episodes: the kill must land while the swarm still runs, and an untrained policy's
    # 50-tick episodes pass in well under a second each on an idle machine
    swarm = Swarm(
        ros_env,
        weights,
        seed=1,
        episodes=4,
        neighbour_timeout_s=0.3,
        command_timeout_s=8.0,
        drop_after_missed=3,
    )
    try:
        # let the swarm run a few ticks (a loaded machine may skip some: states keep only the last)
        assert swarm.wait_for_states(8, timeout=120)
        swarm.procs["robot_2"].send_signal(signal.SIGKILL)
        log = swarm.wait_sim(timeout=240)
    finally:
        actions, states = swarm.stop()
    assert "robot 2 silent for 3 ticks: treated as gone" in log, log
    # each tick it missed before, stepped without its command, said so
    for missed in (1, 2):
        assert f"no force this tick ({missed} of 3 missed ticks" in log, log
    assert "episode 4:" in log, log
    assert "robot 0 silent for" not in log and "robot 1 silent for" not in log, log
    assert states[-1]["ids"] == [0, 1], (log, states[-3:])
    killed_at = max(t for t in actions if 2 in actions[t])  # a fast swarm may pass tick 20 first
    late = [tick for tick in actions if tick > killed_at]
    assert late and all(set(actions[t]) == {0, 1} for t in late)


def test_with_every_robot_gone_the_sim_waits_and_then_stops_naming_them(
    ros_env, tmp_path: Path
) -> None:
    """Lockstep never steps a world with no robot in play: it waits under the start-up rule,
    goes on when a robot comes back, and stops with an error (exit 2) when none does."""
    weights = policy_file(tmp_path, "spsp")
    stats = tmp_path / "sim.json"
    swarm = Swarm(
        ros_env,
        weights,
        seed=1,
        episodes=0,
        neighbour_timeout_s=0.3,
        command_timeout_s=1.0,
        drop_after_missed=3,
        startup_timeout_s=20.0,  # a restarted robot's node is up within it, even under load
        stats_path=stats,
    )
    try:
        assert swarm.wait_for_states(8, timeout=120)
        for i in range(ROBOTS):
            swarm.procs[f"robot_{i}"].send_signal(signal.SIGKILL)
        time.sleep(6.0)  # dropped after 3 ticks of 1 s; the sim then waits for them
        swarm.start_robot(0)
        back = swarm.wait_for(lambda r: r.get("ids") == [0], timeout=120)
        assert back is not None
        swarm.wait_for_states(back["states"] + 5, timeout=120)
        swarm.procs["robot_0"].send_signal(signal.SIGKILL)
        log = swarm.wait_sim(timeout=180)
        code = swarm.procs["sim"].returncode
    finally:
        _, states = swarm.stop()
    assert code == 2, log
    waiting = "no robot in play: waiting for robots [0, 1, 2] to report ready"
    assert log.count(waiting) >= 2, log
    assert "robots [0] back after" in log, log
    assert "sim_node: error: no robot in play: robots [0, 1, 2] dropped out" in log, log
    assert all(r["ids"] for r in states), [r for r in states if not r["ids"]][:3]
    record = json.loads(stats.read_text())
    assert record["out_of_play"] == [0, 1, 2], record
    # the run ended at the tick its last robot dropped at: nothing was played after it
    assert record["ticks"] == max(tick for tick, _ in record["drops"]), record
    # robots 1 and 2 were out while robot 0 played on alone: those robot-ticks are counted
    assert record["absent_robot_ticks"] >= 2 * 5, record


def rejoin_tick(log: str, robot: int) -> int:
    """The tick the sim's log says `robot` rejoined at."""
    marker = f"robot {robot} rejoins at tick "
    assert marker in log, log
    return int(log.split(marker, 1)[1].split()[0])


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_robot_that_starts_late_joins_the_running_swarm(
    ros_env, tmp_path: Path, mode: str
) -> None:
    weights = policy_file(tmp_path, "spsp")
    # the sim gives up waiting for robot 2 after 15 s (0 and 1 are ready long before, even on
    # a loaded machine), starts with 0 and 1, and takes 2 in
    # once its node (started only then) reports ready
    swarm = Swarm(
        ros_env,
        weights,
        seed=1,
        episodes=0,
        late=(2,),
        startup_timeout_s=15.0,
        mode=mode,
        rate_hz=20.0,
        neighbour_timeout_s=0.5,
    )
    try:
        running = swarm.wait_for(lambda r: r.get("states", 0) >= 3, timeout=120)
        assert running is not None and 2 not in running["ids"], running
        swarm.start_robot(2)
        joined = swarm.wait_for(lambda r: 2 in r.get("ids", []), timeout=120)
        assert joined is not None
        # the recorder, too, matches robot 2's new publisher late: it may miss its first few
        # commands (a lockstep swarm plays tens of ticks a second), so wait for one to come
        acted = swarm.wait_for(lambda r: r.get("id") == 2 and "action" in r, timeout=120)
        swarm.wait_for_states(joined["states"] + 10, timeout=120)
    finally:
        actions, _ = swarm.stop()
    log = swarm.logs["sim"]
    assert "starting without robots [2]: not ready after" in log, log
    assert "robot 2 reported ready: joins at the next tick" in log, log
    tick = rejoin_tick(log, 2)
    assert all(2 not in actions.get(t, {}) for t in range(1, tick)), log
    assert acted is not None and acted["tick"] >= tick, (tick, acted)
    # not dropped once in: in lockstep every tick after the join waited for robot 2's command
    # (a tick a robot missed, "silent at tick", a loaded machine's first tick may cause)
    assert "silent for" not in log, log


def test_a_dropped_robot_rejoins_when_its_node_restarts(ros_env, tmp_path: Path) -> None:
    weights = policy_file(tmp_path, "spsp")
    swarm = Swarm(
        ros_env,
        weights,
        seed=1,
        episodes=0,
        neighbour_timeout_s=0.3,
        command_timeout_s=2.0,  # 1 s: robots 0 and 1 were dropped too once, under load
        drop_after_missed=3,
    )
    try:
        assert swarm.wait_for_states(8, timeout=120)
        swarm.procs["robot_2"].send_signal(signal.SIGKILL)
        swarm.procs["robot_2"].wait()
        gone = swarm.wait_for(lambda r: "ids" in r and 2 not in r["ids"], timeout=120)
        assert gone is not None
        swarm.start_robot(2)  # the node comes back: a new process, as after a crash
        back = swarm.wait_for(
            lambda r: r.get("states", 0) > gone["states"] and 2 in r["ids"], timeout=120
        )
        assert back is not None
        # the recorder may match the new node's publisher a few ticks late: wait for a command
        acted = swarm.wait_for(
            lambda r: r.get("id") == 2 and r.get("tick", 0) >= back["states"], timeout=120
        )
        swarm.wait_for_states(back["states"] + 10, timeout=120)
    finally:
        actions, _ = swarm.stop()
    log = swarm.logs["sim"]
    assert "robot 2 silent for 3 ticks: treated as gone" in log, log
    tick = rejoin_tick(log, 2)
    assert tick == back["states"], (tick, back)
    assert acted is not None and "action" in acted, (tick, actions)
    assert "robot 0 silent for" not in log and "robot 1 silent for" not in log, log


def _swarm_command(weights: Path, *extra: str) -> list[str]:
    return [
        "ros2",
        "run",
        "spsp_bringup",
        "swarm",
        "--robots",
        "2",
        "--weights",
        str(weights),
        "--episodes",
        "1",
        *extra,
    ]


def test_launcher_stops_cleanly_on_sigterm(spawn) -> None:
    """SIGTERM (a service manager's, or ros2 launch's after SIGINT) to `ros2 run ... swarm`
    stops it as Ctrl-C does: no traceback, every child stopped (ros_env fails the test on a
    leftover), exit 0 and no `[ros2run]: Process exited with failure` line."""
    weights = Path(__file__).parents[2] / "weights" / "transfer-food-3.safetensors"
    # the last --episodes counts: 0, until stopped
    swarm = spawn(*_swarm_command(weights, "--mode", "realtime", "--episodes", "0"))
    swarm.wait_for_line(lambda line: line.startswith("episode 1:"), timeout=120)
    code, out, err = swarm.stop(signal.SIGTERM, timeout=60)
    assert "Traceback" not in err and "[ros2run]" not in out, (out[-2000:], err[-3000:])
    assert code == 0 and "swarm: stopping" in err, (code, err[-3000:])


def test_a_100_robot_lockstep_episode_in_two_processes(ros_env, tmp_path: Path) -> None:
    """A large simulated swarm (issue 14): 100 robots in two policy_container processes play a
    whole food episode in lockstep, every robot answering every tick (none silent, none left
    out by a neighbour), and every robot's vector in the bag."""
    from rosbags.highlevel import AnyReader

    weights = policy_file(tmp_path, "spsp")
    bag = tmp_path / "bag"
    done = subprocess.run(
        [
            "ros2",
            "run",
            "spsp_bringup",
            "swarm",
            "--robots",
            "100",
            "--processes",
            "2",
            "--weights",
            str(weights),
            "--episodes",
            "1",
            "--record",
            str(bag),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-5000:]
    assert "all 100 robots ready" in out and "swarm: 1 episodes" in done.stdout, out[-5000:]
    assert f"length={C.MAX_EPISODE_STEPS}" in done.stdout, done.stdout  # untrained: time-up
    assert "silent for" not in out and "left out" not in out, out[-5000:]  # none dropped
    assert "rosbag2_recorder subscribed to all" in out, out[-5000:]  # tick 1 waited for it
    wait = LOCKSTEP_EXCHANGE["neighbour_timeout_s"]  # the launcher's lockstep preset
    assert out.count(f"a round waits {wait:g} s for a vector") == 100, out[-5000:]
    senders: dict[int, set[int]] = defaultdict(set)  # tick -> robots whose vector is recorded
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic.endswith("/semantic")]
        assert len(wanted) == 100
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            senders[msg.tick].add(msg.sender_id)
    assert sorted(senders) == list(range(1, C.MAX_EPISODE_STEPS + 1))
    missing = {t: sorted(set(range(100)) - ids) for t, ids in senders.items() if len(ids) < 100}
    assert not missing, (missing, [line for line in out.splitlines() if "lost" in line][:5])


@pytest.mark.parametrize("processes", [(), ("--processes", "1")], ids=["P=N", "P=1"])
def test_launcher_runs_a_realtime_swarm_and_exits_cleanly(
    ros_env, tmp_path: Path, processes: tuple[str, ...]
) -> None:
    """Every robot stays in play and moves: the sim starts ticking only once the policy nodes
    (seconds to load) report ready, where it once dropped them all before they were up. The
    robots use the real-time exchange (REALTIME_EXCHANGE), one process each or all in one."""
    from rosbags.highlevel import AnyReader

    weights = policy_file(tmp_path, "spsp")
    bag = tmp_path / "bag"
    done = subprocess.run(
        _swarm_command(
            weights, "--mode", "realtime", "--rate-hz", "20", "--record", str(bag), *processes
        ),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "episode 1: S=" in done.stdout and "swarm: 1 episodes" in done.stdout
    assert "all 2 robots ready" in out and "silent" not in out, out
    assert "swarm: command delay over" in done.stdout, out  # the sim's, in the summary
    wait = REALTIME_EXCHANGE["neighbour_timeout_s"]
    preset = f"a round waits {wait:g} s for a vector, then takes the neighbour's previous one"
    assert out.count(preset) == 2, out
    paths: dict[int, list[tuple[float, float]]] = defaultdict(list)
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == "/swarm/states"]
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            for r in msg.states:
                paths[r.id].append((r.position.x, r.position.y))
    assert sorted(paths) == [0, 1], out
    for robot, points in paths.items():
        (x0, y0), (x1, y1) = points[0], points[-1]
        assert len(points) >= 10 and abs(x1 - x0) + abs(y1 - y0) > 0.05, (robot, points[::10])


def test_launcher_reports_a_failed_child(ros_env, tmp_path: Path) -> None:
    broken = policy_file(tmp_path, "spsp")
    broken.write_bytes(b"not a safetensors file")  # its .json is fine: the launcher starts it
    done = subprocess.run(
        _swarm_command(broken), env=ros_env, capture_output=True, text=True, timeout=240
    )
    assert done.returncode != 0
    assert "robot_0 exited with 2" in done.stderr, done.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--task", "wolves"), "was trained on the food task, not wolves"),
        (("--robots", "0"), "--robots must be >= 1, got 0"),
        (("--processes", "3"), "--processes must be between 1 and --robots (2), got 3"),
    ],
)
def test_launcher_refuses_weights_or_counts_that_cannot_work(
    ros_env, tmp_path: Path, extra: tuple[str, ...], message: str
) -> None:
    weights = policy_file(tmp_path, "spsp")
    done = subprocess.run(
        [*_swarm_command(weights), *extra],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm: error: "), done.stderr
    assert lines[0].endswith(message), done.stderr


def test_policy_node_refuses_a_negative_robot_id(ros_env, tmp_path: Path) -> None:
    weights = policy_file(tmp_path, "spsp")
    done = subprocess.run(
        [
            executable("spsp_policy", "policy_node"),
            "--ros-args",
            "-p",
            "robot_id:=-3",
            "-p",
            f"weights:={weights}",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "policy_node: error: robot_id must be >= 0, got -3" in done.stdout, done.stdout


@pytest.mark.parametrize(
    ("ids", "message"),
    [
        ("[]", "parameter 'robot_ids' is empty"),
        ("[1, 1]", "robot_ids must be distinct and >= 0, got [1, 1]"),
        ("[-1, 2]", "robot_ids must be distinct and >= 0, got [-1, 2]"),
    ],
)
def test_policy_container_refuses_bad_robot_ids(
    ros_env, tmp_path: Path, ids: str, message: str
) -> None:
    weights = policy_file(tmp_path, "spsp")
    done = subprocess.run(
        [
            executable("spsp_policy", "policy_container"),
            "--ros-args",
            "-p",
            f"robot_ids:={ids}",
            "-p",
            f"weights:={weights}",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"policy_container: error: {message}" in done.stdout, done.stdout


def test_misconfigured_robots_exit_2_and_the_swarm_carries_on(ros_env, tmp_path: Path) -> None:
    """An id outside the swarm, an id taken by a running node, and weights of the other task:
    each such node says why in one line and exits 2, while robots 0 and 1 keep the swarm going."""
    weights = policy_file(tmp_path, "spsp")
    wolves = save_policy(
        tmp_path / "wolves.safetensors",
        build_network(NetworkConfig(method="spsp", hidden=32)),
        {"task": {"name": "wolves"}},
    )
    swarm = Swarm(
        ros_env,
        weights,
        seed=1,
        episodes=0,
        late=(2,),
        startup_timeout_s=15.0,
        neighbour_timeout_s=0.5,
    )
    bad: dict[str, subprocess.Popen] = {}
    try:
        assert swarm.wait_for_states(3, timeout=120)
        for name, robot, file in (
            ("outside", 7, weights),
            ("taken", 1, weights),
            ("wolf", 2, wolves),
        ):
            bad[name] = subprocess.Popen(
                [
                    executable("spsp_policy", "policy_node"),
                    "--ros-args",
                    "-r",
                    f"__ns:=/robot_{robot}",
                    "-p",
                    f"robot_id:={robot}",
                    "-p",
                    f"weights:={file}",
                ],
                env=ros_env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        outputs = {name: proc.communicate(timeout=90)[0] for name, proc in bad.items()}
        codes = {name: proc.returncode for name, proc in bad.items()}
        later = swarm.wait_for(lambda r: r.get("states", 0) > 0, timeout=5)
        after = swarm.wait_for(lambda r: r.get("states", 0) > later["states"] + 5, timeout=120)
    finally:
        for proc in bad.values():
            if proc.poll() is None:
                proc.kill()
        actions, _ = swarm.stop()
    assert codes == {"outside": 2, "taken": 2, "wolf": 2}, outputs
    assert "robot_id 7 is not in this swarm" in outputs["outside"], outputs["outside"]
    assert "robot_id 1 is taken: another node already publishes" in outputs["taken"]
    assert "the weights were trained for wolf robots, and this swarm has none" in outputs["wolf"]
    for out in outputs.values():
        assert len([line for line in out.splitlines() if "error" in line]) == 1, out
    assert after is not None and after["ids"] == [0, 1], swarm.logs
    # from when the bad nodes were gone: robots 0 and 1 act, no one else does (the recorder
    # may miss some commands of a fast lockstep swarm; the sim's log says it kept going)
    recent = [set(ids) for t, ids in actions.items() if t > later["states"]]
    assert recent and all(ids <= {0, 1} for ids in recent), recent
    assert recent.count({0, 1}) >= len(recent) // 2, recent


def test_the_launcher_fails_a_run_whose_dropped_robots_did_not_come_back(capsys) -> None:
    from spsp_bringup.swarm import EpisodePrinter, out_of_play_problem

    whole = {"out_of_play": [], "absent_robot_ticks": 12}  # robot 2 was out, then came back
    assert out_of_play_problem(whole) is None and out_of_play_problem(None) is None
    problem = out_of_play_problem({"out_of_play": [0, 3], "absent_robot_ticks": 240})
    assert problem == (
        "robots [0, 3] dropped out and did not come back (240 robot-ticks "
        "played without their robot)"
    )
    printer = EpisodePrinter()
    printer.results = [(1, True, -1.0, 15, 0), (2, False, -3.0, 50, 0)]
    printer.summary(whole)
    assert capsys.readouterr().out == (
        "swarm: 2 episodes, S% 50.0, mean reward -2.000, 12 robot-ticks without their robot\n"
    )
