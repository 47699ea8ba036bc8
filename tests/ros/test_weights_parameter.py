"""`weights` as a live parameter (issue 15): a running swarm's policy nodes (real processes over
DDS) get a new policy file through the rcl_interfaces SetParameters service, as `ros2 param set`
sends it. A good file drives the robot from the tick its node logs, tick by tick the actions of
an in-process rollout that swaps there; a bad one, and every read-only parameter, is refused
with the reason, and the old policy runs on untouched (the whole run keeps the actions of a
rollout without a swap). Whole swarms switch, one process per robot, in containers, and through
the launcher. A test without DDS traffic pins down the mid-tick case: a node in this process
given a file in the middle of a tick's rounds (`Exchange.use` alone: tests/unit/
test_policy_exchange.py)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import rclpy
import torch
from builtin_interfaces.msg import Time
from cli_process import ROS2
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import serialize_message
from sim_landmarks import world_landmarks
from test_swarm import ROBOTS, Swarm

from spsp_bringup.swarm import container, plan_policies, robot_groups
from spsp_msgs.msg import EpisodeStatus, ForceCommand, RobotStateArray, SemanticVector
from spsp_policy.deployment import RobotBrain, swarm_rollout_actions
from spsp_policy.policy_io import load_policy
from spsp_ros import qos, topics
from spsp_ros.convert import reports_from_message, states_message
from spsp_sim import constants as C
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.reports import assemble_state
from spsp_sim.tasks import FoodCollection

WEIGHTS = Path(__file__).resolve().parents[2] / "weights"
OLD, NEW = WEIGHTS / "transfer-food-3.safetensors", WEIGHTS / "transfer-food-6.safetensors"
SEED, EPISODES = 3, 12  # about 150 lockstep ticks (2 s on an idle machine); a swap lands
# soon after tick 5
# how long a robot waits for its neighbours' vectors: longer than the mid-run swap test holds
# two robots stopped (a load, a warm-up and two service calls, on a loaded machine; with 10 s,
# CI's robot once went on without them and left the rollout's actions)
HELD_S = 60.0
SWAPPED = re.compile(r"tick (\d+): (?:robots \[[\d, ]+\] )?now running (\w+) from (\S+) \(was")

Schedule = dict[int, list[tuple[int, Path]]]  # robot -> (first tick, policy file), in order


class ParameterProbe:
    """A node of this test process that sets and reads the swarm's parameters over the
    rcl_interfaces services, as `ros2 param set` and `get` do."""

    def __init__(self, env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
            monkeypatch.setenv(key, env[key])
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("weights_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients: dict[str, AsyncParameterClient] = {}
        self.episodes: list[int] = []  # the episodes /swarm/episode said were done
        self.tick = 0  # the latest tick of /swarm/states
        self.node.create_subscription(EpisodeStatus, topics.EPISODE, self.on_episode, qos.EPISODE)
        self.node.create_subscription(RobotStateArray, topics.STATES, self.on_states, qos.STATES)
        self.commanded: dict[int, int] = {}  # robot -> the latest tick it commanded
        self.started: dict[int, int] = {}  # robot -> the latest tick of its vectors
        for i in range(ROBOTS):
            self.node.create_subscription(
                ForceCommand,
                topics.robot_topic(i, topics.COMMAND),
                lambda msg: self.commanded.__setitem__(msg.id, msg.tick),
                qos.COMMAND,
            )
            vectors = topics.robot_topic(i, topics.SEMANTIC)
            self.node.create_subscription(SemanticVector, vectors, self.on_vector, qos.SEMANTIC)

    def on_states(self, msg: RobotStateArray) -> None:
        self.tick = msg.tick

    def on_vector(self, msg: SemanticVector) -> None:
        self.started[msg.sender_id] = max(msg.tick, self.started.get(msg.sender_id, 0))

    def on_episode(self, msg: EpisodeStatus) -> None:
        if msg.done:
            self.episodes.append(msg.episode)

    def client(self, node: str) -> AsyncParameterClient:
        if node not in self.clients:
            self.clients[node] = AsyncParameterClient(self.node, node)
        return self.clients[node]

    def wait_for(self, nodes: list[str], timeout: float = 120.0) -> None:
        for node in nodes:
            assert self.client(node).wait_for_services(timeout_sec=timeout), node

    def spin_until(self, done, timeout: float = 120.0) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def set(self, nodes: list[str], name: str, value: object) -> dict[str, SetParametersResult]:
        """Set `name` on every node at once (the requests go out together): each one's result."""
        futures = {n: self.client(n).set_parameters([Parameter(name, value=value)]) for n in nodes}
        assert self.spin_until(lambda: all(f.done() for f in futures.values())), name
        return {n: f.result().results[0] for n, f in futures.items()}

    def get(self, node: str, name: str) -> object:
        future = self.client(node).get_parameters([name])
        assert self.spin_until(future.done), (node, name)
        return parameter_value_to_python(future.result().values[0])

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def probe(ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> Iterator[ParameterProbe]:
    probe = ParameterProbe(ros_env, monkeypatch)
    try:
        yield probe
    finally:
        probe.close()


class PlannedSwarm(Swarm):
    """test_swarm's lockstep swarm (sim, command recorder), its policy processes started as the
    launcher plans them (`plan_policies`: the same argv, so the same node names); the sim only
    once `probe` reaches their parameter services, so that a lockstep run (70 ticks a second)
    is not half over before the probe can set anything."""

    def __init__(
        self, env: dict[str, str], weights: Path, processes: int, probe: ParameterProbe
    ) -> None:
        groups = robot_groups(ROBOTS, processes)
        children = plan_policies(ROBOTS, processes, str(weights), {"neighbour_timeout_s": HELD_S})
        self.planned = {g[0]: c for g, c in zip(groups, children, strict=True)}
        self.nodes = [
            f"/{container(g)}" if processes < ROBOTS else f"/robot_{g[0]}/policy" for g in groups
        ]
        self.probe = probe
        super().__init__(env, weights, seed=SEED, episodes=EPISODES, command_timeout_s=2 * HELD_S)

    def start_robot(self, i: int) -> None:
        if i in self.planned:
            child = self.planned[i]
            self.procs[child.name] = subprocess.Popen(
                child.argv,
                env=self.env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        if i == ROBOTS - 1:  # all started (Swarm starts the sim next)
            self.probe.wait_for([*self.nodes, "/robot_0/policy"])


@dataclass
class Rollout:
    actions: dict[int, dict[int, int]] = field(default_factory=dict)  # tick -> robot -> action
    visible: dict[int, int] = field(default_factory=dict)  # robot -> first tick its swap shows
    episodes: list[tuple[int, bool]] = field(default_factory=list)  # (length, success)


def reference(schedule: Schedule, episodes: int, seed: int = SEED) -> Rollout:
    """The sim's world (seed, resets, tick numbers: an episode's outcome takes a tick) played
    in this process, each robot by the policy `schedule` gives it at each tick: the actions of
    every tick, for each robot that swaps the first tick its action differs from what its old
    policy would have done (the swap shows there), and the episodes' outcomes."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # beside the swarm's processes, 2 threads ran 5 times slower
    try:
        return _reference(schedule, episodes, seed)
    finally:
        torch.set_num_threads(threads)


def _reference(schedule: Schedule, episodes: int, seed: int) -> Rollout:
    nets = {path: load_policy(path)[0] for plan in schedule.values() for _, path in plan}

    def brains(tick: int, swapped: bool) -> dict[int, RobotBrain]:
        """Each robot's brain at `tick` (not `swapped`: its first policy's)."""
        chosen = {
            i: [p for t, p in plan if t <= tick][-1] if swapped else plan[0][1]
            for i, plan in schedule.items()
        }
        return {i: RobotBrain(nets[p], i, C.ROLE_SHEEP) for i, p in chosen.items()}

    world = PymunkSwarmWorld(FoodCollection(ROBOTS), seed=seed)
    out = Rollout()
    tick = 1
    while len(out.episodes) < episodes:
        reports = reports_from_message(states_message(world.state, tick, Time()))
        state, slot_ids = assemble_state(reports, world_landmarks(world), C.ROLE_SHEEP)
        actions = out.actions[tick] = swarm_rollout_actions(brains(tick, True), state, slot_ids)
        moved = [i for i, plan in schedule.items() if plan[-1][0] <= tick and i not in out.visible]
        if moved:  # what the robots would have done without a swap, until it shows
            old = swarm_rollout_actions(brains(tick, False), state, slot_ids)
            out.visible.update({i: tick for i in moved if old[i] != actions[i]})
        world.step(torch.tensor([actions[i] for i in range(ROBOTS)]))
        tick += 1
        if world.done:
            out.episodes.append((int(world.state.step[0]), bool(world.success)))
            world.reset()
            tick += 1  # the terminal states took a tick
    return out


def swap_ticks(log: str, path: Path) -> list[int]:
    """The ticks a node's log says it started running `path` at."""
    return [int(m[1]) for m in SWAPPED.finditer(log) if Path(m[3]).resolve() == path.resolve()]


def assert_parity(actions: dict, expected: dict) -> None:
    """The run's actions are the rollout's, tick by tick (the first tick that differs, if any:
    an episode of another length shifts every later tick)."""
    for tick in sorted(set(actions) | set(expected)):
        run, rollout = actions.get(tick), expected.get(tick)
        assert run == rollout, (tick, run, rollout)


def node_pids(procs: list[subprocess.Popen]) -> list[int]:
    """The policy node processes `ros2 run` started for `procs` (its children: a SIGSTOP, which
    it cannot pass on, stops `ros2 run` alone)."""
    pids = []
    for proc in procs:
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        assert len(children) == 1, (proc.args, children)
        pids.append(int(children[0]))
    return pids


def hold_between_ticks(probe: ParameterProbe, nodes: list[int]) -> None:
    """SIGSTOP `nodes` (robots 0 and 2) between two of their ticks: each has commanded a tick,
    the sim has those commands (it sent the next tick's states) and they sent no vector of the
    next. A stop that lands later (they took the next states and sent vectors first, and robot 1
    may finish that tick with them), or too early (a command this probe heard but the sim did
    not yet: a stopped writer cannot resend it, and the sim would step without it at its
    command timeout), is undone and tried again."""
    held = (0, 2)
    for _ in range(10):
        assert probe.spin_until(
            lambda: min(probe.commanded.get(i, 0) for i in held) >= max(probe.tick, 5)
        )
        for pid in nodes:
            os.kill(pid, signal.SIGSTOP)
        last = max(probe.commanded.get(i, 0) for i in held)
        probe.spin_until(lambda last=last: probe.tick > last, timeout=5.0)  # the sim has them
        probe.spin_until(lambda: False, timeout=0.5)  # what they sent before the stop arrives
        commanded = [probe.commanded.get(i, 0) for i in held]
        started = [probe.started.get(i, 0) for i in held]
        between = all(s <= c for s, c in zip(started, commanded, strict=True))
        if probe.tick > max(commanded) and between:
            return
        for pid in nodes:
            os.kill(pid, signal.SIGCONT)
        probe.spin_until(lambda last=last: probe.tick > last)  # the next try: a later tick
    raise AssertionError(
        f"never stopped between ticks: {probe.started}, {probe.commanded}, tick {probe.tick}"
    )


def test_a_good_file_set_mid_run_drives_the_robot_from_the_next_tick(ros_env, probe) -> None:
    """transfer-food-3 -> transfer-food-6 on robot 1 alone, mid-run, while its neighbours'
    processes are stopped and it waits in a tick's rounds for their vectors: accepted, logged
    with the tick in progress, which finishes first, and the tick it takes effect at, the
    next one, and from that tick on robot 1's commands are the new network's (the run's
    actions are those of a rollout that swaps robot 1 there, and differ from the old
    one's)."""
    # UDP only: a process stopped in a shared-memory transfer can hold up its readers' ports,
    # which stalled the sim at random points; over UDP a stopped process is merely silent
    ros_env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    swarm = PlannedSwarm(ros_env, OLD, ROBOTS, probe)
    held = node_pids([swarm.procs["robot_0"], swarm.procs["robot_2"]])
    try:
        hold_between_ticks(probe, held)

        def in_rounds() -> bool:  # robot 1 started a tick that no robot commanded
            return probe.started.get(1, 0) > max(probe.commanded.get(i, 0) for i in range(ROBOTS))

        # robots 0 and 2 sent no vector of the next tick: robot 1 starts it and waits in its
        # first round for theirs (HELD_S, then a round without them)
        assert probe.spin_until(in_rounds), (probe.started, probe.commanded)
        waiting = probe.started[1]
        result = probe.set(["/robot_1/policy"], "weights", str(NEW))["/robot_1/policy"]
        current = probe.get("/robot_1/policy", "weights")
    finally:
        for pid in held:
            os.kill(pid, signal.SIGCONT)
    try:
        log = swarm.wait_sim(timeout=300)
    finally:
        actions, states = swarm.stop()
    assert (result.successful, result.reason) == (True, ""), result
    assert current == str(NEW)
    robot = swarm.logs["robot_1"]
    for name in ("robot_0", "robot_1", "robot_2"):  # each waited for its neighbours throughout
        assert "left out" not in swarm.logs[name], swarm.logs[name]
    accepted = re.search(
        rf"weights {NEW} accepted \(transfer\): it runs from the next tick, in "
        rf"place of transfer from {OLD}( \(which finishes tick (\d+) first\))?\n",
        robot,
    )
    assert accepted, robot
    (tick,) = swap_ticks(robot, NEW)
    assert f"episode {EPISODES}:" in log and "silent" not in log, log
    assert all(s["ids"] == [0, 1, 2] for s in states), states[-3:]
    for other in ("robot_0", "robot_2"):
        assert "now running" not in swarm.logs[other], swarm.logs[other]
    expected = reference({0: [(1, OLD)], 1: [(1, OLD), (tick, NEW)], 2: [(1, OLD)]}, EPISODES)
    assert tick < max(expected.actions) - 10, tick  # mid-run, with ticks to show it
    # set in that tick's rounds: they finished on the old network, the swap came after
    assert accepted[2] is not None and int(accepted[2]) == waiting, (accepted[0], waiting)
    assert tick == min(t for t in expected.actions if t > int(accepted[2])), accepted[0]
    assert 1 in expected.visible, "both policies chose alike after the swap: no evidence"
    assert_parity(actions, expected.actions)


def test_a_swap_set_in_the_middle_of_a_tick_waits_for_the_next(
    ros_env, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A policy node in this process, fed its messages one by one (as the bytes its raw
    subscriptions take), is given the new file in the middle of tick 1's rounds: the call
    succeeds, tick 1's remaining rounds and its command are the old network's (vector for
    vector), and tick 2 is the new network's from its round 0."""
    from spsp_policy.nodes.policy_node import PolicyNode
    from spsp_ros.convert import entities_message, landmarks_from_message

    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    args = ["-r", "__ns:=/robot_1", "-p", "robot_id:=1", "-p", f"weights:={OLD}"]
    rclpy.init(args=["--ros-args", *args, "-p", "neighbour_timeout_s:=60.0"])  # the node's own
    node = None
    try:
        node = PolicyNode()
        published: list[tuple[int, int, torch.Tensor]] = []  # (tick, round, vector)
        commands: list[tuple[int, int]] = []
        node.publish_vector = lambda v: published.append((v.tick, v.round, v.values))
        node.publish_command = lambda tick, action: commands.append((tick, action))
        node.readiness.ready_sent = True  # in the swarm (the ready handshake needs peers)
        world = PymunkSwarmWorld(FoodCollection(ROBOTS), seed=SEED)
        entities = entities_message(world.state, 1, Time())
        node.on_entities(entities)
        nets = {path: load_policy(path)[0] for path in (OLD, NEW)}

        def tick_of(tick: int, robot_1: Path) -> tuple[list[dict], int]:
            """Every robot's vector of each round (the last: the output) and robot 1's action."""
            msg = states_message(world.state, tick, Time())
            state, ids = assemble_state(
                reports_from_message(msg), landmarks_from_message(entities), C.ROLE_SHEEP
            )
            brains = {
                i: RobotBrain(nets[robot_1 if i == 1 else OLD], i, C.ROLE_SHEEP)
                for i in range(ROBOTS)
            }
            seen = {i: b.perceive(state, ids) for i, b in brains.items()}
            rounds = [{i: brains[i].encode(p)["message"] for i, p in seen.items()}]
            for r in range(brains[1].rounds):
                heard = {i: [rounds[r][j] for j in p.neighbours] for i, p in seen.items()}
                rounds.append({i: brains[i].interact(r, rounds[r][i], heard[i]) for i in seen})
            return rounds, brains[1].act(rounds[-1][1])[0]

        def neighbours_send(tick: int, round_: int, vectors: dict) -> None:
            for j in (0, 2):
                vector = SemanticVector(
                    tick=tick, round=round_, sender_id=j, h_o=vectors[j].tolist()
                )
                node.on_semantic(serialize_message(vector))

        old, old_action = tick_of(1, OLD)
        new, _ = tick_of(1, NEW)
        node.on_states(serialize_message(states_message(world.state, 1, Time())))
        neighbours_send(1, 0, old[0])  # round 0 done: robot 1 waits for round 1's vectors
        assert node.exchange.waiting_for() == [0, 2]
        (result,) = node.set_parameters([Parameter("weights", value=str(NEW))])
        assert result.successful, result
        for r in range(1, len(old) - 1):
            neighbours_send(1, r, old[r])
        assert [(t, r) for t, r, _ in published] == [(1, r) for r in range(len(old) - 1)]
        for (_, r, vector), expected in zip(published, old, strict=False):
            assert torch.equal(vector, expected[1]), f"round {r}"
        assert not torch.equal(published[1][2], new[1][1])  # what a mid-tick swap would send
        assert commands == [(1, old_action)]
        world.step(torch.tensor([0, old_action, 0]))
        published.clear()
        node.on_states(serialize_message(states_message(world.state, 2, Time())))
        swapped, _ = tick_of(2, NEW)
        assert published and torch.equal(published[0][2], swapped[0][1])
    finally:
        if node is not None:  # a failure's traceback would keep it on this domain
            node.destroy_node()
        rclpy.shutdown()


BAD = [
    ("missing.safetensors", "missing.safetensors: no such weights file"),
    ("garbage.safetensors", "garbage.safetensors: not a readable safetensors file"),
    ("no_config.safetensors", "no_config.json is missing beside it"),
    (
        str(WEIGHTS / "transfer-wolves-3-1.safetensors"),
        "was trained on the wolves task; this node runs a food policy for sheep robots",
    ),
    ("", "weights is empty"),
]
READ_ONLY = [
    ("robot_id", 2),
    ("role", "wolf"),
    ("interaction_radius", 9.0),
    ("observation_radius", 0.1),
    ("neighbour_timeout_s", 0.01),
    ("previous_vectors", True),
    ("on_time_readers", True),
    ("stats_path", "/tmp/x.json"),
]


def test_bad_files_and_fixed_parameters_are_refused_and_the_old_policy_runs_on(
    ros_env, probe, tmp_path: Path
) -> None:
    """Mid-run, robot 1 is given files it cannot run (missing, not a safetensors file, no
    config, a wolves policy on a food swarm, none), a number for a file, and new values of
    every parameter it reads only at start: each is refused with the reason, the refusals of
    files are logged, its parameters keep their values, and the whole run keeps, tick by
    tick, the actions of the old policy."""
    (tmp_path / "garbage.safetensors").write_bytes(b"not a safetensors file")
    (tmp_path / "garbage.json").write_text((WEIGHTS / "transfer-food-3.json").read_text())
    (tmp_path / "no_config.safetensors").write_bytes(NEW.read_bytes())
    bad = [(str(tmp_path / f) if f and "/" not in f else f, why) for f, why in BAD]
    swarm = PlannedSwarm(ros_env, OLD, ROBOTS, probe)
    node = "/robot_1/policy"
    try:
        assert swarm.wait_for_states(5, timeout=120)
        files = {f: probe.set([node], "weights", f)[node] for f, _ in bad}
        typed = probe.set([node], "weights", 5)[node]
        fixed = {n: probe.set([node], n, v)[node] for n, v in READ_ONLY}
        kept = {n: probe.get(node, n) for n in ("weights", "robot_id", "interaction_radius")}
        running = swarm.procs["sim"].poll() is None  # all that happened mid-run
        log = swarm.wait_sim(timeout=300)
    finally:
        actions, _ = swarm.stop()
    for (file, why), result in zip(bad, files.values(), strict=True):
        assert not result.successful and why in result.reason, (file, result)
        assert f"weights {file} refused: " in swarm.logs["robot_1"], swarm.logs["robot_1"]
    assert not typed.successful and "Wrong parameter type" in typed.reason, typed
    for name, result in fixed.items():
        assert not result.successful and result.reason == (
            f"Trying to set a read-only parameter: {name}."
        ), (name, result)
    assert kept == {"weights": str(OLD), "robot_id": 1, "interaction_radius": 2.0}, kept
    assert running and "now running" not in swarm.logs["robot_1"], swarm.logs["robot_1"]
    assert f"episode {EPISODES}:" in log and "silent" not in log, log
    expected = reference({i: [(1, OLD)] for i in range(ROBOTS)}, EPISODES)
    assert_parity(actions, expected.actions)


@pytest.mark.parametrize("processes", [ROBOTS, 2], ids=["P=N", "P=2"])
def test_the_whole_swarm_switches_policy_mid_run(ros_env, probe, processes: int) -> None:
    """Every policy process of the swarm (a node per robot, or the launcher's two containers)
    is set to the new file at once, mid-run: each takes it at its next tick start (a container
    for all its robots at the same tick), the run finishes with every robot, and its actions are
    tick by tick those of a rollout in which each robot swaps at the tick its process logged.
    In containers, a hosted robot's own `weights` is refused, naming its container, and says
    the new file after the swap."""
    swarm = PlannedSwarm(ros_env, OLD, processes, probe)
    try:
        assert swarm.wait_for_states(5, timeout=120)
        if processes < ROBOTS:
            hosted = probe.set(["/robot_0/policy"], "weights", str(NEW))["/robot_0/policy"]
        results = probe.set(swarm.nodes, "weights", str(NEW))
        log = swarm.wait_sim(timeout=300)
        robot_0 = probe.get("/robot_0/policy", "weights")
    finally:
        actions, states = swarm.stop()
    assert all(r.successful for r in results.values()), results
    assert f"episode {EPISODES}:" in log and "silent" not in log, log
    assert all(s["ids"] == [0, 1, 2] for s in states), states[-3:]
    assert robot_0 == str(NEW)
    schedule: Schedule = {}
    for group, child in zip(robot_groups(ROBOTS, processes), swarm.planned.values(), strict=True):
        (tick,) = swap_ticks(swarm.logs[child.name], NEW)
        schedule |= {i: [(1, OLD), (tick, NEW)] for i in group}
    if processes < ROBOTS:
        assert not hosted.successful, hosted
        assert hosted.reason == (
            "robot 0 shares one network with robots [0, 1] in /policy_container_0_1: set "
            "weights there (ros2 param set /policy_container_0_1 weights FILE)"
        ), hosted.reason
    expected = reference(schedule, EPISODES)
    assert max(plan[-1][0] for plan in schedule.values()) < max(expected.actions) - 10
    assert expected.visible, "both policies chose alike after the swap: no evidence"
    assert_parity(actions, expected.actions)


def test_the_launcher_switches_its_containers_from_spsp_to_transfer(ros_env, probe) -> None:
    """`ros2 run spsp_bringup swarm --processes 2`, switched mid-run from SPSP to TRANSFER (one
    interaction round to three) on both its containers, without a restart: both take it, the
    launcher finishes its episodes and exits 0, and each episode before the switch is the
    in-process SPSP rollout's (length and success), each after it the TRANSFER rollout's."""
    # the lockstep swarm plays on while the containers load the new file: under load that
    # took 9 of 16 episodes once, so the run is long and the check asks for 4 episodes after
    episodes, spsp = 32, WEIGHTS / "spsp-food-3.safetensors"
    launcher = subprocess.Popen(
        [
            "ros2",
            "run",
            "spsp_bringup",
            "swarm",
            "--robots",
            str(ROBOTS),
            "--processes",
            "2",
            "--weights",
            str(spsp),
            "--episodes",
            str(episodes),
            "--seed",
            "1",
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    nodes = ["/policy_container_0_1", "/policy_container_2_2"]
    try:
        probe.wait_for(nodes)
        assert probe.spin_until(lambda: len(probe.episodes) >= 2, timeout=180), probe.episodes
        results = probe.set(nodes, "weights", str(OLD))
        out, _ = launcher.communicate(timeout=400)
    finally:
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGINT)
            launcher.communicate(timeout=60)
    assert all(r.successful for r in results.values()), results
    assert launcher.returncode == 0, out[-5000:]
    # none dropped (a tick missed while a container loads falls in the episode of the switch,
    # which no rollout is asked for)
    assert "all 3 robots ready" in out and "silent for" not in out, out[-5000:]
    assert f"swarm: {episodes} episodes" in out, out[-5000:]
    swaps = [int(m[1]) for m in SWAPPED.finditer(out) if m[2] == "transfer"]
    assert len(swaps) == 2, out[-5000:]  # one line per container, naming its robots
    assert "it exchanges 128 values in 3 rounds, the old one 128 in 1" in out, out[-5000:]
    lines = re.findall(r"^episode (\d+): S=(\d) .* length=(\d+)$", out, re.MULTILINE)
    played = [(int(s), int(n)) for _, s, n in sorted(lines, key=lambda line: int(line[0]))]
    assert len(played) == episodes, out[-5000:]
    first, before, after = 1, [], []  # an episode's first tick; those all SPSP, all TRANSFER
    for e, (_, length) in enumerate(played):
        if first + length <= min(swaps):
            before.append(e)
        elif first >= max(swaps):
            after.append(e)
        first += length + 1  # its outcome took a tick
    assert len(before) >= 2 and len(after) >= 4, (swaps, played)
    for weights, which in ((spsp, before), (OLD, after)):
        rollout = reference({i: [(1, weights)] for i in range(ROBOTS)}, max(which) + 1, seed=1)
        expected = [(int(rollout.episodes[e][1]), rollout.episodes[e][0]) for e in which]
        assert [played[e] for e in which] == expected, (weights.name, swaps, played)


def test_ros2_param_set_swaps_a_running_policy_node_or_says_why_not(
    ros_env: dict[str, str], spawn, tmp_path: Path
) -> None:
    """The user's own command: `ros2 param set /robot_0/policy weights FILE` (ros2lite's)."""
    from cli_process import ros2

    node = spawn(
        str(ROS2),
        "run",
        "spsp_policy",
        "policy_node",
        "--ros-args",
        "-r",
        "__ns:=/robot_0",
        "-p",
        "robot_id:=0",
        "-p",
        f"weights:={OLD}",
    )
    node.wait_for("err", lambda line: "transfer policy from" in line)
    good = ros2(ros_env, "param", "set", "/robot_0/policy", "weights", str(NEW))
    assert (good.returncode, good.stdout) == (0, "Set parameter successful\n"), good.stderr
    got = ros2(ros_env, "param", "get", "/robot_0/policy", "weights")
    assert got.stdout == f"String value is: {NEW}\n", got.stderr
    wolves = WEIGHTS / "transfer-wolves-3-1.safetensors"
    bad = ros2(ros_env, "param", "set", "/robot_0/policy", "weights", str(wolves))
    assert bad.returncode == 0  # ros2cli reports a refusal, it does not fail
    assert bad.stderr.startswith("Setting parameter failed: "), bad.stderr
    assert "wolves task" in bad.stderr
    fixed_id = ros2(ros_env, "param", "set", "/robot_0/policy", "robot_id", "4")
    assert "read-only" in fixed_id.stderr, fixed_id.stderr
    assert ros2(ros_env, "param", "get", "/robot_0/policy", "weights").stdout == got.stdout
