"""The world nodes' start-up wait for a recorder (spsp_ros.endpoints.RecorderGate).

Seeing the recorder's subscription in the graph is not enough to start: its writer must also
have matched it and had tick 0's latched states acknowledged, or tick 1's states (depth 1)
replace them before they are sent, and the bag starts at tick 1 (a CI run of
test_bag_outcomes.py's late-recorder test recorded ticks [1, 2, ...]). That moment cannot be
held open on demand over DDS, so the gate's rule is checked here on a node whose publishers
report it, and `undelivered_latched_topics` once on a real rclpy node.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy

from spsp_msgs.msg import RobotStateArray
from spsp_ros import qos, topics
from spsp_ros.endpoints import RECORDER_NODE, RecorderGate, undelivered_latched_topics


class FakePublisher:
    """An rclpy Publisher's matching and acknowledgement, as the test sets them."""

    def __init__(self, topic: str, latched: bool) -> None:
        self.topic_name, self.matched, self.acked = topic, 1, True
        durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
        self.qos_profile = SimpleNamespace(durability=durability)

    def get_subscription_count(self) -> int:
        return self.matched

    def wait_for_all_acked(self, timeout: object) -> bool:
        return self.acked


class FakeNode:
    """A sim node's view of a graph where the recorder subscribes to every topic."""

    def __init__(self) -> None:
        self.states = FakePublisher(topics.STATES, latched=True)
        self.markers = FakePublisher("/swarm/markers", latched=False)
        self.publishers = [self.states, self.markers]
        self.logs: list[str] = []
        logger = SimpleNamespace(info=self.logs.append, warning=self.logs.append)
        self.get_logger = lambda: logger

    def get_name(self) -> str:
        return "sim"

    def get_namespace(self) -> str:
        return "/"

    def get_publisher_names_and_types_by_node(self, name: str, namespace: str) -> list:
        return [(p.topic_name, ["t"]) for p in self.publishers]

    def get_subscriber_names_and_types_by_node(self, name: str, namespace: str) -> list:
        return []

    def get_publishers_info_by_topic(self, topic: str) -> list:
        return [SimpleNamespace(node_name="sim")]

    def get_subscriptions_info_by_topic(self, topic: str) -> list:
        return [SimpleNamespace(node_name=RECORDER_NODE)]

    def count_subscribers(self, topic: str) -> int:
        return 1


@pytest.mark.parametrize("state", ["unmatched", "unacknowledged"])
def test_tick_1_waits_until_the_latched_states_reach_the_recorder(state: str) -> None:
    node = FakeNode()
    gate = RecorderGate(node, RECORDER_NODE)
    if state == "unmatched":
        node.states.matched = 0  # in the graph, not matched by the writer yet
    else:
        node.states.acked = False  # matched, tick 0 not acknowledged yet
    assert gate.pending([], now=0.0, may_wait=True)
    assert "waiting until every subscriber has received ['/swarm/states']" in node.logs
    node.states.matched, node.states.acked = 1, True
    assert not gate.pending([], now=1.0, may_wait=True)
    assert node.logs[-1] == f"{RECORDER_NODE} subscribed to all 2 topics"
    assert not gate.pending([], now=2.0, may_wait=True)  # stays open for the run


def test_an_unacknowledged_volatile_topic_does_not_hold_the_start() -> None:
    node = FakeNode()
    node.markers.acked = False  # volatile: a late reader gets nothing old from it anyway
    assert not RecorderGate(node, RECORDER_NODE).pending([], now=0.0, may_wait=True)


def test_the_gate_gives_up_at_the_start_up_timeout_and_says_so() -> None:
    node = FakeNode()
    node.states.acked = False
    assert not RecorderGate(node, RECORDER_NODE).pending([], now=0.0, may_wait=False)
    assert "received ['/swarm/states']: the bag may miss" in node.logs[-1]


def test_undelivered_latched_topics_on_a_real_node(ros_env: dict, monkeypatch) -> None:
    """The rclpy calls it makes: a latched publisher with one message, and a subscription of
    another node in another context (participant), is delivered within seconds."""
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        monkeypatch.setenv(key, ros_env[key])
    contexts = [rclpy.Context(), rclpy.Context()]
    for context in contexts:
        rclpy.init(context=context)
    nodes = []  # destroyed at the end whatever happens: a failure's traceback keeps them alive,
    # and with them their latched message on this domain
    try:
        sim = rclpy.create_node("sim", context=contexts[0])
        nodes.append(sim)
        publisher = sim.create_publisher(RobotStateArray, topics.STATES, qos.STATES)
        publisher.publish(RobotStateArray())
        assert undelivered_latched_topics(sim) == []  # nobody subscribes yet
        recorder = rclpy.create_node(RECORDER_NODE, context=contexts[1])
        nodes.append(recorder)
        received: list[RobotStateArray] = []
        recorder.create_subscription(RobotStateArray, topics.STATES, received.append, qos.STATES)
        executor = SingleThreadedExecutor(context=contexts[1])
        executor.add_node(recorder)
        deadline = time.monotonic() + 20.0
        while sim.count_subscribers(topics.STATES) == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert sim.count_subscribers(topics.STATES) == 1
        while undelivered_latched_topics(sim) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert undelivered_latched_topics(sim) == []
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(received) == 1  # the latched message, sent to the late subscriber
    finally:
        for node in nodes:
            node.destroy_node()
        for context in contexts:
            rclpy.shutdown(context=context)
