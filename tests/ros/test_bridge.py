"""The hardware bridge over real DDS: a swarm of policy nodes drives fake robots through it,
and its safety rules hold against a live probe node."""

from __future__ import annotations

import importlib
import math
import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import rclpy
import yaml
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import NodeNameNonExistentError

from spsp_msgs.msg import EpisodeStatus, ForceCommand, RobotStateArray, StaticEntities
from spsp_ros import qos, topics
from spsp_ros.endpoints import RECORDER_NODE

WEIGHTS = Path(__file__).parents[2] / "weights" / "transfer-food-3.safetensors"
POSE, CMD_VEL = "/mocap/{name}/pose", "/{name}/cmd_vel"  # a fleet's names, not the defaults


@pytest.mark.parametrize(
    "faults", [[], ["--latency-ms", "50", "--pose-noise-m", "0.005"]], ids=["clean", "late-noisy"]
)
def test_policy_nodes_complete_the_food_task_through_bridge_and_fake_robots(
    ros_env, faults: list[str]
) -> None:
    """3 policy nodes + bridge + 3 fake robots, 7 processes, started by the launcher."""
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
            *faults,
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    log = done.stdout + done.stderr
    assert done.returncode == 0, log
    assert "episode 1: S=1" in done.stdout, log
    assert "all robots ready: run starts" in log
    # a command of the latest tick drives its robot as it arrives, a fraction into the tick
    # (sent at the next control tick, as once, it acted a whole tick late: a mean of 1 or more)
    (line,) = re.findall(r"command delay over \d+ robot-steps: [^\n]*", log)
    assert "under 1 tick" in line, line
    assert float(re.search(r"mean ([\d.]+) ticks", line)[1]) < 1.0, line


class Probe:
    """A live node standing in for the mocap and the policy node of robot 0."""

    def __init__(self, env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
            monkeypatch.setenv(key, env[key])
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pose = (0.0, 0.0, 0.0)  # x, y, yaw
        self.force: tuple[float, float] | None = (5.0, 0.0)  # None: send no commands
        self.tick = 0
        self.twists: list[tuple[float, float]] = []
        self.entities: list[tuple[int, float, float]] = []
        self.pose_pub = self.node.create_publisher(PoseStamped, "/mocap/alpha/pose", qos.POSE)
        self.command_pub = self.node.create_publisher(
            ForceCommand, topics.robot_topic(0, topics.COMMAND), qos.COMMAND
        )
        self.node.create_subscription(Twist, "/alpha/cmd_vel", self.on_twist, qos.CMD_VEL)
        self.node.create_subscription(RobotStateArray, topics.STATES, self.on_states, qos.STATES)
        self.food_pub = self.node.create_publisher(PoseStamped, "/mocap/food_1/pose", qos.POSE)
        self.node.create_subscription(
            StaticEntities, topics.ENTITIES, self.on_entities, qos.ENTITIES
        )
        self.node.create_timer(0.02, self.publish_pose)

    def publish_pose(self) -> None:
        msg = PoseStamped()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y = self.pose[0], self.pose[1]
        msg.pose.orientation.z = math.sin(self.pose[2] / 2)
        msg.pose.orientation.w = math.cos(self.pose[2] / 2)
        self.pose_pub.publish(msg)
        food = PoseStamped()  # a tracked food marker
        food.pose.position.x, food.pose.position.y = -0.3, 0.4
        self.food_pub.publish(food)

    def on_entities(self, msg: StaticEntities) -> None:
        self.entities = [(e.kind, e.position.x, e.position.y) for e in msg.entities]

    def on_states(self, msg: RobotStateArray) -> None:
        if msg.tick == 0:
            self.command_pub.publish(ForceCommand(id=0, tick=0, action=-1))  # ready
        elif msg.tick > self.tick and self.force is not None:
            cmd = ForceCommand(id=0, tick=msg.tick, action=-1)
            cmd.force.x, cmd.force.y = self.force
            self.command_pub.publish(cmd)
        self.tick = max(self.tick, msg.tick)

    def on_twist(self, msg: Twist) -> None:
        self.twists.append((msg.linear.x, msg.linear.y))

    def spin(self, seconds: float) -> list[tuple[float, float]]:
        """The twists received over the next `seconds`."""
        start = len(self.twists)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        return self.twists[start:]

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def estop(action: str, env: dict[str, str], probe: Probe) -> None:
    """`ros2 run spsp_bridge estop ACTION`, the probe spinning meanwhile (poses keep coming)."""
    argv = ["ros2", "run", "spsp_bridge", "estop", action]
    proc = subprocess.Popen(
        argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        probe.spin(0.1)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0 and f"estop: {action}d" in out, out


def start_bridge(params: dict, env: dict[str, str], tmp_path: Path) -> subprocess.Popen:
    """The bridge, its parameters from a file, as a user configures a real fleet."""
    params_file = tmp_path / "fleet.yaml"
    params_file.write_text(yaml.safe_dump({"bridge": {"ros__parameters": params}}))
    argv = ["ros2", "run", "spsp_bridge", "bridge_node", "--ros-args", "--params-file"]
    return subprocess.Popen(
        [*argv, params_file], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def test_bridge_safety_rules_over_ros(ros_env, tmp_path: Path, monkeypatch) -> None:
    layout = tmp_path / "arena.yaml"
    layout.write_text(
        "food:\n  - {position: [1.0, 1.0]}\n  - {pose_topic: /mocap/food_1/pose}\n"
        "obstacles:\n  - {position: [-1.0, 0.0]}\n"
    )
    params = {
        "n_agents": 1,
        "entities_file": str(layout),
        "rate_hz": 20.0,
        "arena_side_m": 4.0,
        "command_timeout_s": 0.4,
        "pose_timeout_s": 0.4,
        "geofence_inset_m": 0.1,
        "robot_names": ["alpha"],
        "pose_pattern": POSE,
        "cmd_vel_pattern": CMD_VEL,
    }
    bridge = start_bridge(params, ros_env, tmp_path)
    probe = Probe(ros_env, monkeypatch)
    try:
        deadline = time.monotonic() + 90
        while probe.tick < 3 and time.monotonic() < deadline:
            probe.spin(0.2)
        assert probe.tick >= 3, "the bridge never started its run"
        # the layout in arena units: the arena is 4 m wide, so 2 m per unit
        flat = [v for entity in probe.entities for v in entity]
        assert flat == pytest.approx([0, 0.5, 0.5, 0, -0.15, 0.2, 1, -0.5, 0.0])

        def moving(twists) -> bool:
            return any(math.hypot(*t) > 0.05 for t in twists)

        def still(twists) -> bool:
            return bool(twists) and all(t == (0.0, 0.0) for t in twists)

        assert moving(probe.spin(1.0))  # commanded +x: drives east

        probe.force = None  # the policy falls silent: the watchdog stops the robot
        probe.spin(0.6)
        assert still(probe.spin(0.5))
        probe.force = (5.0, 0.0)
        assert moving(probe.spin(1.0))

        estop("engage", ros_env, probe)  # one message latches the stop
        probe.spin(0.3)
        assert still(probe.spin(1.0)), "commands kept coming, the stop must hold"
        estop("clear", ros_env, probe)
        assert moving(probe.spin(1.0))

        probe.force = (float("nan"), 0.0)  # refused: the last good command ages out
        probe.spin(0.6)
        assert still(probe.spin(0.5))
        probe.force = (500.0, 0.0)
        probe.spin(0.6)
        assert still(probe.spin(0.5))

        probe.force = (5.0, 5.0)  # at the east fence (1.9 m): north only
        probe.pose = (1.9, 0.0, 0.0)
        probe.spin(1.0)
        twists = probe.spin(1.0)
        assert all(t[0] <= 1e-9 for t in twists) and moving(twists)

        probe.force = (5.0, 0.0)  # facing north, driving east is to the robot's right (-y)
        probe.pose = (0.0, 0.0, math.pi / 2)
        twists = probe.spin(2.0)
        x, y = twists[-1]  # settled (the turn from northwards decays through the damping)
        assert abs(x) < 0.01 and y < -1.0, twists[-5:]

        bridge.send_signal(signal.SIGINT)  # Ctrl-C while driving: the robot is left stopped
        deadline = time.monotonic() + 30
        while bridge.poll() is None and time.monotonic() < deadline:
            probe.spin(0.1)
        probe.spin(0.5)
        assert probe.twists[-1] == (0.0, 0.0)
    finally:
        probe.close()
        bridge.send_signal(signal.SIGINT)
        out, _ = bridge.communicate(timeout=30)
    assert "robot 0: no command, zero velocity" in out, out
    assert "EMERGENCY STOP" in out and "emergency stop cleared" in out, out
    assert "command refused: non-finite force" in out, out
    assert "command refused: force (500, 0) beyond the 10 N limit" in out, out
    assert bridge.returncode == 0, out


def test_bridge_steers_the_prey_away_and_counts_the_catch(
    ros_env, tmp_path: Path, monkeypatch
) -> None:
    """Wolves on real robots: the bridge runs the prey's escape and scores the catch."""
    layout = tmp_path / "arena.yaml"
    layout.write_text("food: []\nobstacles: []\n")
    params = {
        "task": "wolves",
        "n_agents": 1,
        "n_sheep": 1,
        "entities_file": str(layout),
        "robot_names": ["alpha", "bravo"],
        "pose_pattern": POSE,
        "cmd_vel_pattern": CMD_VEL,
    }
    bridge = start_bridge(params, ros_env, tmp_path)
    probe = Probe(ros_env, monkeypatch)  # alpha: the wolf, robot 0
    probe.pose, probe.force = (-0.5, 0.0, 0.0), (0.0, 0.0)
    sheep_pub = probe.node.create_publisher(PoseStamped, "/mocap/bravo/pose", qos.POSE)
    sheep_twists: list[tuple[float, float]] = []
    probe.node.create_subscription(
        Twist,
        "/bravo/cmd_vel",
        lambda m: sheep_twists.append((m.linear.x, m.linear.y)),
        qos.CMD_VEL,
    )
    statuses: list[EpisodeStatus] = []
    probe.node.create_subscription(EpisodeStatus, topics.EPISODE, statuses.append, qos.EPISODE)

    def sheep_pose() -> None:
        msg = PoseStamped()
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.pose.orientation.w = 1.0  # at the origin, facing east
        sheep_pub.publish(msg)

    probe.node.create_timer(0.02, sheep_pose)
    try:
        deadline = time.monotonic() + 90
        while probe.tick < 3 and time.monotonic() < deadline:
            probe.spin(0.2)
        assert probe.tick >= 3, "the bridge never started its run"
        probe.spin(1.0)
        assert sheep_twists and sheep_twists[-1][0] > 0.1, sheep_twists[-5:]  # flees east
        assert statuses and not statuses[-1].done and statuses[-1].captures == 0
        probe.pose = (0.05, 0.0, 0.0)  # the wolf touches the sheep
        deadline = time.monotonic() + 30
        while not (statuses and statuses[-1].done) and time.monotonic() < deadline:
            probe.spin(0.1)
        probe.spin(0.5)
        out, _ = bridge.communicate(timeout=30)  # a finished run ends the bridge by itself
    finally:
        probe.close()
        if bridge.poll() is None:
            bridge.send_signal(signal.SIGINT)
            out, _ = bridge.communicate(timeout=30)
    assert statuses[-1].done and statuses[-1].success and statuses[-1].captures == 1, out
    assert "robot 1 (prey) caught" in out, out
    assert sheep_twists[-1] == (0.0, 0.0)
    assert bridge.returncode == 0, out


class StandInRecorder:
    """A node named as `ros2 bag record`'s, in the probe's context, that subscribes to the
    bridge's topics as they appear, leaving out those `skip` matches: what the bridge's
    start-up gate sees of a recorder that has not reached some topics yet."""

    def __init__(self, probe: Probe) -> None:
        self.node = rclpy.create_node(RECORDER_NODE, context=probe.context)
        probe.executor.add_node(self.node)
        self.subscribed: set[str] = set()

    def subscribe(self, skip: Callable[[str], bool]) -> None:
        try:
            own = self.node.get_publisher_names_and_types_by_node("bridge", "/")
            own += self.node.get_subscriber_names_and_types_by_node("bridge", "/")
        except NodeNameNonExistentError:
            return  # not discovered yet
        for topic, [type_name] in own:
            if topic in self.subscribed or skip(topic):
                continue
            package, _, name = type_name.split("/")
            cls = getattr(importlib.import_module(f"{package}.msg"), name)
            self.node.create_subscription(cls, topic, lambda _: None, 10, raw=True)
            self.subscribed.add(topic)


def test_the_bridge_waits_for_a_recorder_to_hear_the_pose_topics(
    ros_env, tmp_path: Path, monkeypatch
) -> None:
    """With wait_for_recorder, the run starts only once the recorder also subscribes to the
    bridge's inputs: the robots' and tracked entities' poses (best effort: a late reader gets
    none of the earlier ones). Gated on the bridge's own topics alone, it would start here."""
    layout = tmp_path / "arena.yaml"
    layout.write_text("food:\n  - {pose_topic: /mocap/food_1/pose}\nobstacles: []\n")
    params = {
        "n_agents": 1,
        "entities_file": str(layout),
        "robot_names": ["alpha"],
        "pose_pattern": POSE,
        "cmd_vel_pattern": CMD_VEL,
        "wait_for_recorder": RECORDER_NODE,
    }
    bridge = start_bridge(params, ros_env, tmp_path)
    probe = Probe(ros_env, monkeypatch)
    probe.force = (0.0, 0.0)
    recorder = StandInRecorder(probe)
    try:
        deadline = time.monotonic() + 60
        while len(recorder.subscribed) < 6 and time.monotonic() < deadline:
            recorder.subscribe(skip=lambda topic: topic.startswith("/mocap/"))
            probe.spin(0.2)  # states, entities, episode, cmd_vel, cmd_force, rosout at least
        assert {topics.STATES, "/alpha/cmd_vel", "/robot_0/cmd_force"} <= recorder.subscribed
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            recorder.subscribe(skip=lambda topic: topic.startswith("/mocap/"))
            probe.spin(0.2)
        assert probe.tick == 0, "the run started before the recorder heard the pose topics"
        recorder.subscribe(skip=lambda topic: False)
        assert {"/mocap/alpha/pose", "/mocap/food_1/pose"} <= recorder.subscribed
        deadline = time.monotonic() + 30
        while probe.tick < 3 and time.monotonic() < deadline:
            probe.spin(0.2)
        assert probe.tick >= 3, "the run did not start once the recorder heard every topic"
    finally:
        probe.close()
        bridge.send_signal(signal.SIGINT)
        out, _ = bridge.communicate(timeout=30)
    assert f"waiting for {RECORDER_NODE} to subscribe to" in out, out
    assert f"{RECORDER_NODE} subscribed to all" in out, out
