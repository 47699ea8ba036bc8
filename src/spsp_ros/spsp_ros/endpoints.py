"""Which processes (DDS participants) a topic's endpoints belong to.

A robot's first vectors are lost unless each neighbour's process both hears its topic and is
heard on it (a reliable, volatile writer sends nothing to a reader it has not matched yet).
Counting subscriptions does not tell: a recorder's or an echo's subscription counts as one. An
endpoint's GID begins with its participant's 12-byte GUID prefix, so the set of participants
says who exactly listens.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from spsp_ros import topics

GUID_PREFIX_BYTES = 12
RECORDER_NODE = "rosbag2_recorder"  # `ros2 bag record`'s node name (rosbag2's and ros2lite's)


def participants(endpoints: Iterable[Any]) -> set[bytes]:
    """The participants of rclpy `TopicEndpointInfo`s (the GUID prefixes of their GIDs)."""
    return {bytes(e.endpoint_gid[:GUID_PREFIX_BYTES]) for e in endpoints}


def unheard_topics(node: Any, topic_names: Iterable[str], listener: str) -> list[str]:
    """The topics among `topic_names` that have a publisher but no subscription of a node
    named `listener` (a recorder: `rosbag2_recorder`, in any namespace) in `node`'s view of the
    graph: what such a listener would not record yet."""
    return [
        topic
        for topic in topic_names
        if node.get_publishers_info_by_topic(topic)  # else nothing to record there
        and not any(s.node_name == listener for s in node.get_subscriptions_info_by_topic(topic))
    ]


def undelivered_latched_topics(node: Any) -> list[str]:
    """The topics of `node`'s latched (transient local) publishers whose history some
    subscription has not acknowledged yet, or that have a subscription in the graph that their
    writer has not matched yet. A late reader gets a latched topic's history only after its
    writer matches it and sends it; seeing the subscription in the graph is not enough: a
    keep-last writer's next message (tick 1's states) would replace the one it has not sent."""
    return [
        pub.topic_name
        for pub in node.publishers
        if pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        and (
            pub.get_subscription_count() < node.count_subscribers(pub.topic_name)
            or not pub.wait_for_all_acked(Duration(seconds=0))  # a poll: it does not block
        )
    ]


def deliver_reliable(node: Any, timeout_s: float) -> list[str]:
    """Waits, `timeout_s` at most in all, until every subscriber has acknowledged what `node`'s
    reliable publishers sent; the topics still unacknowledged then. A process that exits at
    once takes its writers' unacknowledged samples with it: a sample whose first delivery failed
    (a full reader queue under load) is repaired only after the reader's next request, and a
    recorder would then miss the run's last states without knowing them lost."""
    deadline = time.monotonic() + timeout_s
    waiting = []
    for pub in node.publishers:
        if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            continue
        left = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            waiting.append(pub.topic_name)
    return waiting


def own_topics(node: Any) -> list[str]:
    """The topics `node` itself publishes (its /rosout and /parameter_events included) or
    subscribes to (its inputs: the robots' commands, the bridge's pose topics), each once."""
    name, namespace = node.get_name(), node.get_namespace()
    both = node.get_publisher_names_and_types_by_node(name, namespace)
    both += node.get_subscriber_names_and_types_by_node(name, namespace)
    return list(dict.fromkeys(topic for topic, _ in both))


class RecorderGate:
    """A world node's (sim, bridge) start-up wait for a recorder: tick 1 waits until the
    recorder node subscribes to the topics the node publishes and reads (the bridge's pose
    inputs among them) and to the ready robots' semantic vectors, and until every subscriber
    has received the node's latched messages (tick 0's states), so the bag holds the run from
    its first tick (a latched topic keeps only its last few messages for a late reader, a
    best-effort pose none). An empty recorder name waits for nothing."""

    CHECK_PERIOD_S = 0.25  # a graph query per topic: not at every timer wake-up

    def __init__(self, node: Any, recorder: str) -> None:
        self.node, self.recorder = node, recorder
        self.next_check = self.next_log = 0.0

    def pending(self, robots: Iterable[int], now: float, may_wait: bool) -> bool:
        """Whether tick 1 still waits for the recorder to hear the node's topics and those of
        the `robots` (ready ones); once it does not, the gate stays open for the run."""
        if not self.recorder:
            return False
        if now < self.next_check:
            return True
        self.next_check = now + self.CHECK_PERIOD_S
        wanted = own_topics(self.node) + [
            topics.robot_topic(i, topics.SEMANTIC) for i in sorted(robots)
        ]  # the commands are among the node's inputs
        unheard = unheard_topics(self.node, wanted, self.recorder)
        undelivered = [] if unheard else undelivered_latched_topics(self.node)
        log = self.node.get_logger()
        if (unheard or undelivered) and may_wait:
            if now >= self.next_log:
                self.next_log = now + 5.0
                if unheard:
                    log.info(
                        f"waiting for {self.recorder} to subscribe to {len(unheard)} of "
                        f"{len(wanted)} topics ({unheard[0]}, ...)"
                    )
                else:
                    log.info(f"waiting until every subscriber has received {undelivered}")
            return True
        if unheard or undelivered:
            log.warning(
                f"starting before {self.recorder} subscribed to {unheard} and received "
                f"{undelivered}: the bag may miss their first messages"
            )
        else:
            log.info(f"{self.recorder} subscribed to all {len(wanted)} topics")
        self.recorder = ""
        return False
