"""The ROS graph as the verbs see it: a short-lived node, topic discovery, types and QoS.

ros2cli answers graph queries from its daemon, which has been listening all along; ros2lite has
no daemon, so each command's node first spins until discovery has settled (DirectNode's
`--spin-time`, here 1 s by default, extended while the graph keeps changing).
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import rclpy
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSPresetProfiles,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.validate_full_topic_name import validate_full_topic_name

# ros2cli's DirectNode spins 0.5 s; discovery takes 0.2-1.2 s on a loaded 2-core machine here.
DEFAULT_SPIN_TIME = 1.0
SETTLE_S = 0.4  # the graph must stay unchanged this long before a listing is trusted
SETTLE_CAP_S = 3.0  # but discovery gets at most this much longer than the spin time
POLL_S = 0.05


@contextmanager
def cli_node(name: str | None = None, *, signal_handlers: bool = True) -> Iterator[Node]:
    """rclpy initialized and one node, both torn down on exit.

    The node is hidden (`_ros2cli_<pid>`, like ros2cli's own) unless given a name.
    """
    options = SignalHandlerOptions.ALL if signal_handlers else SignalHandlerOptions.NO
    rclpy.init(signal_handler_options=options)
    try:
        node = rclpy.create_node(name or f"_ros2cli_{os.getpid()}", start_parameter_services=False)
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def settled_topics(
    node: Node, spin_time: float = DEFAULT_SPIN_TIME
) -> list[tuple[str, list[str]]]:
    """Topic names and types once discovery has run `spin_time` and then stopped changing."""
    start = time.monotonic()
    last = node.get_topic_names_and_types()
    changed_at = start
    while rclpy.ok():
        now = time.monotonic()
        if now - start >= spin_time and (
            now - changed_at >= SETTLE_S or now - start >= spin_time + SETTLE_CAP_S
        ):
            break
        rclpy.spin_once(node, timeout_sec=POLL_S)
        current = node.get_topic_names_and_types()
        if current != last:
            last, changed_at = current, time.monotonic()
    return last


def visible(
    names_and_types: list[tuple[str, list[str]]], include_hidden: bool
) -> list[tuple[str, list[str]]]:
    """Drops hidden topics (a path part starting with `_`) unless asked for."""
    if include_hidden:
        return names_and_types
    return [(n, t) for n, t in names_and_types if not topic_or_service_is_hidden(n)]


def full_topic_name(node: Node, topic: str) -> str:
    """`chatter` as `/chatter`, validated, with ros2cli's errors."""
    try:
        expanded = expand_topic_name(topic, node.get_name(), node.get_namespace())
    except ValueError as e:
        raise RuntimeError(e) from None
    try:
        validate_full_topic_name(expanded)
    except rclpy.exceptions.InvalidTopicNameException as e:
        raise RuntimeError(e) from None
    return expanded


def topic_type(node: Node, topic: str) -> str | None:
    """The one type of a topic in the graph now; None when it is not there."""
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            if len(types) > 1:
                raise RuntimeError(
                    f"Cannot echo topic '{topic}', as it contains more than one type: "
                    f"[{', '.join(types)}]"
                )
            return types[0]
    return None


def wait_for_topic_type(node: Node, topic: str, grace: float = DEFAULT_SPIN_TIME) -> str | None:
    """Waits until `topic` is in the graph and returns its type (None if rclpy shut down).

    Like ros2cli's `get_msg_class(blocking=True)`: warns once, then waits, when the topic has
    not shown up within the discovery grace time.
    """
    deadline = time.monotonic() + grace
    warned = False
    while rclpy.ok():
        found = topic_type(node, topic)
        if found is not None:
            return found
        if not warned and time.monotonic() >= deadline:
            print(f"WARNING: topic [{topic}] does not appear to be published yet", flush=True)
            warned = True
        rclpy.spin_once(node, timeout_sec=POLL_S if not warned else 0.1)
    return None


def wait_for_publishers(node: Node, topic: str, seconds: float) -> None:
    """Gives discovery up to `seconds` to report a publisher of `topic`, for the QoS choice."""
    deadline = time.monotonic() + seconds
    while rclpy.ok() and time.monotonic() < deadline:
        if node.get_publishers_info_by_topic(topic):
            return
        rclpy.spin_once(node, timeout_sec=POLL_S)


def message_class(type_name: str) -> Any:
    """`pkg/msg/Name` (or `pkg/Name`) as its Python class; ValueError when it is not one."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != "msg":
        raise ValueError(f"invalid message type '{type_name}'")
    try:
        module = importlib.import_module(f"{parts[0]}.{parts[1]}")
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as e:
        raise ValueError(f"message type '{type_name}' not found: {e}") from None


def copy_profile(profile: QoSProfile) -> QoSProfile:
    """A copy: rclpy's presets are shared module-level objects."""
    return QoSProfile(
        history=profile.history,
        depth=profile.depth,
        reliability=profile.reliability,
        durability=profile.durability,
        lifespan=profile.lifespan,
        deadline=profile.deadline,
        liveliness=profile.liveliness,
        liveliness_lease_duration=profile.liveliness_lease_duration,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


def adapt_to_publishers(
    node: Node, topic: str, profile: QoSProfile, *, warn: bool = True
) -> QoSProfile:
    """Reliability and durability that match every publisher of `topic` (ros2cli's choose_qos).

    Reliable only if all publishers offer reliable, transient local only if all offer it; with no
    publisher the profile is returned as it is.
    """
    profile = copy_profile(profile)
    offers = node.get_publishers_info_by_topic(topic)
    if not offers:
        return profile
    reliable = sum(i.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE for i in offers)
    latched = sum(i.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for i in offers)
    if reliable == len(offers):
        profile.reliability = QoSReliabilityPolicy.RELIABLE
    else:
        if reliable and warn:
            print(
                "Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. "
                "Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect "
                "to all publishers"
            )
        profile.reliability = QoSReliabilityPolicy.BEST_EFFORT
    if latched == len(offers):
        profile.durability = QoSDurabilityPolicy.TRANSIENT_LOCAL
    else:
        if latched and warn:
            print(
                "Some, but not all, publishers are offering QoSDurabilityPolicy.TRANSIENT_LOCAL. "
                "Falling back to QoSDurabilityPolicy.VOLATILE as it will connect "
                "to all publishers"
            )
        profile.durability = QoSDurabilityPolicy.VOLATILE
    return profile


def preset(short_key: str) -> QoSProfile:
    """A copy of the rclpy preset named like `sensor_data`."""
    return copy_profile(QoSPresetProfiles.get_from_short_key(short_key))
