"""Publisher process for the ros2lite tests: the far end of `ros2 topic` and `ros2 bag record`.

`latched TOPIC`: one SemanticVector sample (msg_samples), transient local, then spins.
`rate TOPIC HZ`: std_msgs/String at HZ until stopped.
`counts TOPIC_A N_A TOPIC_B N_B`: waits until each publisher is matched (by the recorder), sends
N_A SemanticVector (tick = 0..N_A-1) and N_B std_msgs/String messages, waits until every one is
acknowledged, prints `done`, then spins.
`readers TOPIC`: waits (10 s at most) for a ros2cli node's subscription to TOPIC and prints
its `reliability durability`, then runs on.
Every mode prints `ready` once its publishers exist and runs until SIGINT.
"""

from __future__ import annotations

import contextlib
import sys
import time

import rclpy
from msg_samples import sample_message
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from spin import spin
from std_msgs.msg import String

from spsp_msgs.msg import SemanticVector

MATCH_TIMEOUT_S = 30.0


def latched(node: Node, topic: str) -> None:
    qos = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    node.create_publisher(SemanticVector, topic, qos).publish(sample_message(SemanticVector))
    print("ready", flush=True)


def rate(node: Node, topic: str, hz: str) -> None:
    publisher = node.create_publisher(String, topic, 10)
    count = 0

    def tick() -> None:
        nonlocal count
        publisher.publish(String(data=f"tick {count}"))
        count += 1

    node.create_timer(1.0 / float(hz), tick)
    print("ready", flush=True)


def counts(node: Node, topic_a: str, n_a: str, topic_b: str, n_b: str) -> None:
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    pub_a = node.create_publisher(SemanticVector, topic_a, qos)
    pub_b = node.create_publisher(String, topic_b, qos)
    print("ready", flush=True)
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while pub_a.get_subscription_count() < 1 or pub_b.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print("timed out waiting for a subscriber", file=sys.stderr, flush=True)
            return
        rclpy.spin_once(node, timeout_sec=0.05)
    for i in range(max(int(n_a), int(n_b))):
        if i < int(n_a):
            msg = sample_message(SemanticVector)
            msg.tick = i
            pub_a.publish(msg)
        if i < int(n_b):
            pub_b.publish(String(data=f"message {i}"))
        time.sleep(0.002)  # a steady stream, not one burst
    for pub in (pub_a, pub_b):
        if not pub.wait_for_all_acked(Duration(seconds=10)):
            print("not every message was acknowledged", file=sys.stderr, flush=True)
            return
    print("done", flush=True)


def readers(node: Node, topic: str) -> None:
    print("ready", flush=True)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        found = [
            i
            for i in node.get_subscriptions_info_by_topic(topic)
            if i.node_name.startswith("_ros2cli")
        ]
        if found:
            qos = found[0].qos_profile
            print(f"{qos.reliability.short_key} {qos.durability.short_key}", flush=True)
            return
    print("no reader", flush=True)


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("ros2lite_peer")
    try:
        {"latched": latched, "rate": rate, "counts": counts, "readers": readers}[sys.argv[1]](
            node, *sys.argv[2:]
        )
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            spin(node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
