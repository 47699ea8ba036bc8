"""`ros2 node list | info`, and the node lookups that `param` shares, as ros2node has them.

As ros2cli, they ask the daemon's graph (`ros2lite.daemon`), which has watched the graph all
along, or with `--no-daemon` (or before the first daemon is up) a node of their own. Either way
a listing waits until the graph has settled (`graph.settled`: at once on a daemon's settled
graph), and a lookup of one node returns as soon as that node shows up, giving up after a
bounded wait.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any, NamedTuple

from rclpy.node import HIDDEN_NODE_PREFIX, Node

from . import graph

INFO_NONUNIQUE_WARNING_TEMPLATE = (
    'There are {num_nodes} nodes in the graph with the exact name "{node_name}". '
    "You are seeing information about only one of them."
)


class NodeName(NamedTuple):
    """ros2node's NodeName: its repr shows up in one of ros2param's messages."""

    name: str
    namespace: str
    full_name: str


class TopicInfo(NamedTuple):
    name: str
    types: list[str]


# --- shared with the other verbs -----------------------------------------------------------


def absolute_node_name(node_name: str | None) -> str | None:
    """`talker` as `/talker` (ros2node's get_absolute_node_name)."""
    if not node_name:
        return None
    return node_name if node_name.startswith("/") else "/" + node_name


def parse_node_name(node_name: str) -> NodeName:
    """A full name split into base name and namespace."""
    full_name = absolute_node_name(node_name) or "/"
    namespace, name = full_name.rsplit("/", 1)
    return NodeName(name, namespace or "/", full_name)


def node_names(node: Node, include_hidden: bool = False) -> list[NodeName]:
    """The nodes in the graph now, hidden ones (`_name`) only if asked for."""
    return [
        NodeName(name, namespace, namespace + ("" if namespace.endswith("/") else "/") + name)
        for name, namespace in node.get_node_names_and_namespaces()
        if include_hidden or (name and not name.startswith(HIDDEN_NODE_PREFIX))
    ]


def wait_for_node(
    node: Node | graph.GraphSource, full_name: str, include_hidden: bool, timeout: float
) -> bool:
    """True as soon as `full_name` is in the graph; False after `timeout` seconds without it
    (ros2cli's wait_for: 0 looks once, a negative timeout waits for ever)."""
    g = graph.source_of(node)
    deadline = time.monotonic() + (timeout if timeout >= 0 else math.inf)
    while g.ok():
        if full_name in {n.full_name for n in node_names(g, include_hidden)}:
            return True
        if time.monotonic() >= deadline:
            return False
        g.spin(graph.POLL_S)
    return False


def _sorted_names(node: Node, include_hidden: bool) -> list[NodeName]:
    return sorted(node_names(node, include_hidden))


# --- list ----------------------------------------------------------------------------------


def _list(args: argparse.Namespace) -> int:
    with graph.graph_node(args) as node:
        names = graph.settled(node, lambda: _sorted_names(node, args.all), args.spin_time)
    if args.count_nodes:
        print(len(names))
    elif names:
        full_names = sorted(n.full_name for n in names)
        if len(set(full_names)) < len(full_names):
            print(
                "WARNING: Be aware that there are nodes in the graph that share an exact "
                "name, which can have unintended side effects.",
                file=sys.stderr,
            )
        print(*full_names, sep="\n")
    return 0


# --- info ----------------------------------------------------------------------------------


def _is_hidden_name(name: str) -> bool:
    return any(part.startswith(HIDDEN_NODE_PREFIX) for part in name.split("/"))


def _filtered(
    names_and_types: list[tuple[str, list[str]]], include_hidden: bool
) -> list[TopicInfo]:
    return [
        TopicInfo(name, types)
        for name, types in names_and_types
        if include_hidden or not _is_hidden_name(name)
    ]


def _endpoints(
    node: Node | graph.GraphSource, remote: NodeName, include_hidden: bool
) -> list[list[TopicInfo]]:
    """Subscribers, publishers, service servers and clients, action servers and clients."""
    g = graph.source_of(node)
    name, namespace = remote.name, remote.namespace
    queries = [
        g.get_subscriber_names_and_types_by_node,
        g.get_publisher_names_and_types_by_node,
        g.get_service_names_and_types_by_node,
        g.get_client_names_and_types_by_node,
        g.get_action_server_names_and_types_by_node,
        g.get_action_client_names_and_types_by_node,
    ]
    return [_filtered(query(name, namespace), include_hidden) for query in queries]


def _print_names_and_types(names_and_types: list[TopicInfo]) -> None:
    print(*[2 * "  " + s.name + ": " + ", ".join(s.types) for s in names_and_types], sep="\n")


def _info(args: argparse.Namespace) -> int:
    remote = parse_node_name(args.node_name)
    with graph.graph_node(args) as node:

        def snapshot() -> tuple[int, list[list[TopicInfo]]]:
            full_names = [n.full_name for n in node_names(node, args.include_hidden)]
            count = full_names.count(args.node_name)
            if not count:
                return 0, []
            try:
                return count, _endpoints(node, remote, args.include_hidden)
            except RuntimeError:  # NodeNameNonExistentError: it left again, or not seen yet
                return 0, []

        count, endpoints = graph.settled(node, snapshot, args.spin_time, ready=lambda s: s[0] > 0)
    if count > 1:
        print(
            INFO_NONUNIQUE_WARNING_TEMPLATE.format(num_nodes=count, node_name=args.node_name),
            file=sys.stderr,
        )
    if count == 0:
        raise RuntimeError(f"Unable to find node '{args.node_name}'")
    print(args.node_name)
    titles = [
        "Subscribers",
        "Publishers",
        "Service Servers",
        "Service Clients",
        "Action Servers",
        "Action Clients",
    ]
    for title, names_and_types in zip(titles, endpoints, strict=True):
        print(f"  {title}:")
        _print_names_and_types(names_and_types)
    return 0


# --- parser --------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """`ros2 node` and its verbs."""
    from .command import add_command

    _, verbs = add_command(subparsers, "node", "Various node related sub-commands")

    p = verbs.add_parser("info", help="Output information about a node")
    graph.add_strategy_arguments(p)
    p.add_argument("node_name", help="Node name to request information")
    p.add_argument(
        "--include-hidden",
        action="store_true",
        help="Display hidden topics, services, and actions as well",
    )
    p.set_defaults(handler=_info)

    p = verbs.add_parser("list", help="Output a list of available nodes")
    graph.add_strategy_arguments(p)
    p.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    p.add_argument(
        "-c",
        "--count-nodes",
        action="store_true",
        help="Only display the number of nodes discovered",
    )
    p.set_defaults(handler=_list)
