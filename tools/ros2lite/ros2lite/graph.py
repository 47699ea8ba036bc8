"""The ROS graph as the verbs see it: the daemon's or a short-lived node's, discovery, types, QoS.

A graph verb asks the daemon (`ros2lite.daemon`), which has been discovering since it started,
or with `--no-daemon` (or before the first daemon is up) a node of its own (`graph_node`:
ros2cli's NodeStrategy). Either way a listing waits until discovery has run `--spin-time` (from
the daemon's start, or the node's) and the graph (topics, services, nodes; hidden ones left
out) has not changed for SETTLE_S, at most SETTLE_CAP_S longer: on a daemon's settled graph, no
wait. SETTLE_S covers Fast DDS's participant announcement period (3 s) and a margin: a fresh
node's first contact with a peer already running came at once in 53 of 115 starts here and
1.2-3.3 s late in the rest (under load), at the peer's periodic announcement; with 3.2 s, CI's
listings without a daemon twice missed a peer entirely. A listing taken at the first quiet
moment missed whole robots (11 of 20 listings of a 6-robot swarm under load with a 0.4 s
window). Waiting for a named topic ends as soon as it is there.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import rclpy
from rclpy.duration import Duration
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSPresetProfiles,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.validate_full_topic_name import validate_full_topic_name

from . import daemon

# ros2cli's DirectNode spins 0.5 s; discovery takes 0.2-1.2 s on a loaded 2-core machine here.
DEFAULT_SPIN_TIME = 1.0
SETTLE_S = 4.0  # the graph must stay unchanged this long before it is trusted
SETTLE_CAP_S = 6.0  # but discovery gets at most this much longer than the spin time
POLL_S = 0.05
TARGET_SETTLE_S = 0.5  # a node or topic asked for must look the same this long once there
T = TypeVar("T")


def add_direct_arguments(parser: argparse.ArgumentParser) -> None:
    """ros2cli's DirectNode options: the discovery spin time and simulation time."""
    parser.add_argument(
        "--spin-time",
        type=float,
        default=DEFAULT_SPIN_TIME,
        help="Spin time in seconds to wait for discovery (only applies when not using an "
        "already running daemon)",
    )
    parser.add_argument(
        "-s", "--use-sim-time", action="store_true", help="Enable ROS simulation time"
    )


def add_strategy_arguments(parser: argparse.ArgumentParser) -> None:
    """ros2cli's NodeStrategy options: DirectNode's and --no-daemon."""
    add_direct_arguments(parser)
    parser.add_argument(
        "--no-daemon", action="store_true", help="Do not spawn nor use an already running daemon"
    )


class Direct:
    """A verb's own node as the graph it asks: discovery starts when it is made."""

    daemon = None

    def __init__(self, node: Node) -> None:
        self.node = node
        self.queries = daemon.node_queries(node)  # the same calls as the daemon's
        self.discovery_started = time.monotonic()

    def __getattr__(self, name: str) -> Any:
        return self.queries[name] if name in self.queries else getattr(self.node, name)

    def spin(self, timeout: float) -> None:
        rclpy.spin_once(self.node, timeout_sec=timeout)

    def ok(self) -> bool:
        return rclpy.ok()

    def last_change(self) -> float:
        return self.discovery_started


class FromDaemon:
    """The daemon's graph (`ros2lite.daemon`), asked like a node: it has been discovering since
    the daemon started, and knows when its graph last changed."""

    node = None

    def __init__(self, client: daemon.DaemonClient) -> None:
        self.daemon = client
        self.discovery_started = float(client.status()["started"])

    def __getattr__(self, name: str) -> Any:
        if name not in daemon.GRAPH_METHODS and name not in daemon.ACTION_METHODS:
            raise AttributeError(name)
        return lambda *args: self.daemon.request(name, *args)

    def spin(self, timeout: float) -> None:
        time.sleep(timeout)

    def ok(self) -> bool:
        return True

    def last_change(self) -> float:
        return float(self.daemon.status()["changed"])


GraphSource = Direct | FromDaemon


@contextmanager
def graph_node(args: argparse.Namespace) -> Iterator[GraphSource]:
    """ros2cli's NodeStrategy: the running daemon's graph unless `--no-daemon`; else the verb's
    own node, and a daemon spawned for the next verb."""
    if not getattr(args, "no_daemon", False):
        client = daemon.connect()
        if client is not None:
            try:
                yield FromDaemon(client)
            finally:
                client.close()
            return
        with contextlib.suppress(OSError, RuntimeError):  # no daemon: this verb still runs
            daemon.spawn()
    with cli_node(use_sim_time=getattr(args, "use_sim_time", False)) as node:
        yield Direct(node)


def source_of(node: Node | GraphSource) -> GraphSource:
    return node if isinstance(node, Direct | FromDaemon) else Direct(node)


@contextmanager
def cli_node(
    name: str | None = None, *, signal_handlers: bool = True, use_sim_time: bool = False
) -> Iterator[Node]:
    """rclpy initialized and one node, both torn down on exit.

    The node is hidden (`_ros2cli_<pid>`, like ros2cli's own) unless given a name; with
    `use_sim_time` its clock follows /clock.
    """
    options = SignalHandlerOptions.ALL if signal_handlers else SignalHandlerOptions.NO
    rclpy.init(signal_handler_options=options)
    try:
        node = rclpy.create_node(
            name or f"_ros2cli_{os.getpid()}",
            start_parameter_services=False,
            parameter_overrides=[Parameter("use_sim_time", value=bool(use_sim_time))],
        )
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def shown_graph(node: Node | GraphSource) -> tuple:
    """The graph's topics, services and nodes, hidden ones left out: a change of these means
    discovery is still under way. Every verb with a node of its own (`_ros2cli_<pid>`: echo,
    pub, bag record, any with --no-daemon) comes and goes, and would keep a listing waiting."""

    def shown(names_and_types: list) -> list:
        return [(n, t) for n, t in names_and_types if not topic_or_service_is_hidden(n)]

    return (
        shown(node.get_topic_names_and_types()),
        shown(node.get_service_names_and_types()),
        [(n, ns) for n, ns in node.get_node_names_and_namespaces() if n[:1] != "_"],
    )


def whole_graph(node: Node | GraphSource) -> Callable[[], tuple]:
    """Snapshots of the graph as `settle` watches it (`shown_graph`)."""
    return lambda: shown_graph(node)


def settled(
    node: Node | GraphSource,
    snapshot: Callable[[], T],
    spin_time: float,
    ready: Callable[[T], bool] | None = None,
    ready_quiet_s: float = TARGET_SETTLE_S,
) -> T:
    """`snapshot()` once discovery has settled, bounded by `spin_time` + SETTLE_CAP_S.

    A listing (no `ready`) waits `spin_time` at least, then until the snapshot has not changed
    for SETTLE_S, as `topic list` does. A lookup returns once `ready(snapshot)` has held,
    with the snapshot unchanged, for `ready_quiet_s` (TARGET_SETTLE_S: the endpoints of a node
    come with it; 0: at once).
    """
    g = source_of(node)
    start = time.monotonic()
    origin = min(start, g.discovery_started)  # the daemon's discovery began before this verb
    last = snapshot()
    changed_at = min(start, g.last_change())
    while g.ok():
        now = time.monotonic()
        if now - start >= spin_time + SETTLE_CAP_S:
            break
        if ready is None:
            if now - origin >= spin_time and now - changed_at >= SETTLE_S:
                break
        elif ready(last) and now - changed_at >= ready_quiet_s:
            break
        g.spin(POLL_S)
        current = snapshot()
        if current != last:
            last, changed_at = current, time.monotonic()
    return last


def settle(
    node: Node, spin_time: float = DEFAULT_SPIN_TIME, done: Callable[[], bool] | None = None
) -> None:
    """Spins until the whole graph is unchanged for SETTLE_S, `spin_time` at least and
    SETTLE_CAP_S longer at most; or until `done()` (say, the wanted topic has a publisher)."""
    ready = None if done is None else (lambda _: done())
    settled(node, whole_graph(node), spin_time, ready, ready_quiet_s=0.0)


def settled_topics(
    node: Node, spin_time: float = DEFAULT_SPIN_TIME
) -> list[tuple[str, list[str]]]:
    """Topic names and types once discovery has settled (see `settle`)."""
    settle(node, spin_time)
    return node.get_topic_names_and_types()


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

    Like ros2cli's `get_msg_class(blocking=True)`: when the topic is not there after the whole
    discovery time (`grace` + SETTLE_CAP_S: a quiet graph is no proof here, a fresh
    participant can take seconds to answer on a loaded machine), warns once, then waits on.
    """
    deadline = time.monotonic() + grace + SETTLE_CAP_S
    while rclpy.ok() and time.monotonic() < deadline:
        found = topic_type(node, topic)
        if found is not None:
            return found
        rclpy.spin_once(node, timeout_sec=POLL_S)
    print(f"WARNING: topic [{topic}] does not appear to be published yet", flush=True)
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
        found = topic_type(node, topic)
        if found is not None:
            return found
    return None


def wait_for_publishers(node: Node, topic: str, seconds: float) -> None:
    """Gives discovery time (`settle`) to report a publisher of `topic`, for the QoS choice."""
    settle(node, seconds, done=lambda: bool(node.get_publishers_info_by_topic(topic)))


def message_class(type_name: str) -> Any:
    """A message type's Python class, found as rosidl_runtime_py's get_message finds it (which
    ros2cli's verbs use): `pkg/Name` is `pkg/msg/Name`, and a service's or action's messages
    are messages too (`pkg/srv/X_Request`, `X_Event`, `pkg/action/X_Goal`, `X_SendGoal_Request`,
    `X_FeedbackMessage`). ValueError when it is not one."""
    *namespaces, name = type_name.split("/")
    if len(namespaces) == 1:
        namespaces.append("msg")
    try:
        module = importlib.import_module(".".join(namespaces))
        if name.endswith("_FeedbackMessage"):  # get_message's special case: in the action's Impl
            action, _, impl_name = name.rpartition("_")
            cls = getattr(getattr(module, action).Impl, impl_name)
        else:
            cls = getattr(module, name)
    except (ImportError, AttributeError, TypeError, ValueError) as e:
        raise ValueError(f"message type '{type_name}' not found: {e}") from None
    if not hasattr(cls, "SLOT_TYPES"):  # a service, an action, or any other name
        raise ValueError(f"Expected the full name of a message, got '{type_name}'")
    return cls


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


def add_qos_arguments(
    parser: argparse.ArgumentParser, subscribe_or_publish: str, default_profile: str
) -> None:
    """ros2topic's --qos-* options, worded for `subscribe_or_publish`."""
    verb = subscribe_or_publish
    parser.add_argument(
        "--qos-profile",
        choices=QoSPresetProfiles.short_keys(),
        help=f"Quality of service preset profile to {verb} with (default: {default_profile})",
        default=default_profile,
    )
    history = preset(default_profile).history.short_key
    parser.add_argument(
        "--qos-depth",
        metavar="N",
        type=int,
        help=f"Queue size setting to {verb} with (overrides depth value of --qos-profile option)",
    )
    parser.add_argument(
        "--qos-history",
        choices=QoSHistoryPolicy.short_keys(),
        help=f"History of samples setting to {verb} with (overrides history value of "
        f"--qos-profile option, default: {history})",
    )
    parser.add_argument(
        "--qos-reliability",
        choices=QoSReliabilityPolicy.short_keys(),
        help=f"Quality of service reliability setting to {verb} with (overrides reliability "
        "value of --qos-profile option, default: Compatible profile with running endpoints )",
    )
    parser.add_argument(
        "--qos-durability",
        choices=QoSDurabilityPolicy.short_keys(),
        help=f"Quality of service durability setting to {verb} with (overrides durability "
        "value of --qos-profile option, default: Compatible profile with running endpoints )",
    )
    parser.add_argument(
        "--qos-liveliness",
        choices=QoSLivelinessPolicy.short_keys(),
        help=f"Quality of service liveliness setting to {verb} with (overrides liveliness value "
        "of --qos-profile option",
    )
    parser.add_argument(
        "--qos-liveliness-lease-duration-seconds",
        type=float,
        help=f"Quality of service liveliness lease duration setting to {verb} with (overrides "
        "liveliness lease duration value of --qos-profile option",
    )


def configured_profile(args: argparse.Namespace) -> QoSProfile:
    """The preset with the --qos-* overrides (ros2topic's profile_configure_short_keys)."""
    profile = preset(args.qos_profile)
    if args.qos_history:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_durability:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_reliability:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_liveliness:
        profile.liveliness = QoSLivelinessPolicy.get_from_short_key(args.qos_liveliness)
    lease = args.qos_liveliness_lease_duration_seconds
    if lease and lease >= 0:
        profile.liveliness_lease_duration = Duration(seconds=lease)
    if args.qos_depth and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    elif profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile
