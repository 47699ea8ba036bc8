"""`ros2 param list | get | set`, through the rcl_interfaces services of the target node.

As ros2param: the node is looked up in the graph first (`Node not found`), then its parameter
services get 5 s to show up, then one request each; set guesses the value's type from YAML with
rclpy's get_parameter_value, the function ros2param uses.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from typing import Any

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
)
from rclpy.parameter import get_parameter_value

from . import daemon, graph
from .node import (
    NodeName,
    absolute_node_name,
    node_names,
    wait_for_node,
)

SERVICE_TIMEOUT_S = 5.0

_TYPE_STRINGS = {
    ParameterType.PARAMETER_BOOL: "boolean",
    ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "boolean array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array",
    ParameterType.PARAMETER_NOT_SET: "not set",
}


class ServiceMissing(RuntimeError):
    """A node's parameter service did not show up within SERVICE_TIMEOUT_S."""


class ServiceFailed(RuntimeError):
    """A call that got no response: ros2param's text for get and set, `reason` for list's."""

    def __init__(self, node_name: str, reason: object) -> None:
        super().__init__(f"Exception while calling service of node {node_name}: {reason}")
        self.reason = reason


def _request(g: graph.GraphSource, node_name: str, service: str, srv: Any, request: Any) -> Any:
    """One call of the node's parameter service `service`: through the daemon's node (which
    has discovered it already), or the verb's own; its response, ServiceMissing or
    ServiceFailed."""
    name = f"{node_name}/{service}"
    if g.daemon is not None:
        try:
            return g.daemon.call(name, srv, request, SERVICE_TIMEOUT_S)
        except daemon.DaemonError as e:
            if e.kind == "LookupError":
                raise ServiceMissing(node_name) from None
            raise ServiceFailed(node_name, e) from None
    client = g.node.create_client(srv, name)
    try:
        if not client.wait_for_service(timeout_sec=SERVICE_TIMEOUT_S):
            raise ServiceMissing(node_name)
        future = client.call_async(request)
        rclpy.spin_until_future_complete(g.node, future)
        if future.result() is None:
            raise ServiceFailed(node_name, future.exception())
        return future.result()
    finally:
        g.node.destroy_client(client)


def _call(g: graph.GraphSource, node_name: str, service: str, srv: Any, request: Any) -> Any:
    """`_request`, with ros2param's error when the service is not there."""
    try:
        return _request(g, node_name, service, srv, request)
    except ServiceMissing:
        raise RuntimeError(
            f"Wait for service timed out waiting for parameter services for node {node_name}"
        ) from None


def _require_node(g: graph.GraphSource, args: argparse.Namespace, timeout: float) -> None:
    """Waits for the node asked for to be in the graph: ros2cli's --timeout (0: look once, < 0:
    for ever), plus what is left of the time discovery from scratch may take (none on a
    daemon's settled graph: it has seen the node already)."""
    full_name = absolute_node_name(args.node_name) or ""
    discovering = time.monotonic() - g.discovery_started
    grace = max(0.0, args.spin_time + graph.SETTLE_CAP_S - discovering)
    timeout = -1.0 if timeout < 0 else grace + timeout
    if not wait_for_node(g, full_name, args.include_hidden_nodes, timeout):
        raise RuntimeError("Node not found")


# --- list ----------------------------------------------------------------------------------


def _list(args: argparse.Namespace) -> int:
    full_name = absolute_node_name(args.node_name)
    with graph.graph_node(args) as g:
        if full_name is None:  # every node: a listing, so discovery must have settled
            names = graph.settled(
                g, lambda: sorted(node_names(g, args.include_hidden_nodes)), args.spin_time
            )
        else:
            _require_node(g, args, timeout=0)  # list has no --timeout: discovery's grace
            found = node_names(g, args.include_hidden_nodes)
            names = [n for n in found if n.full_name == full_name]
        regex = re.compile(args.filter[0]) if args.filter is not None else None

        responses: dict[NodeName, Any] = {}
        request = ListParameters.Request(prefixes=args.param_prefixes)
        for name in names:
            try:
                responses[name] = _request(
                    g, name.full_name, "list_parameters", ListParameters, request
                )
            except ServiceMissing:
                responses[name] = None
            except ServiceFailed as e:
                responses[name] = e

        for name in sorted(responses):
            response = responses[name]
            if response is None:
                print(  # ros2param prints the NodeName tuple here
                    f"Wait for service timed out waiting for parameter services for node {name}"
                )
                continue
            if isinstance(response, ServiceFailed):
                print(  # list's text quotes the name
                    f"Exception while calling service of node '{name.full_name}': "
                    f"{response.reason}",
                    file=sys.stderr,
                )
                continue
            sorted_names = sorted(response.result.names)
            if regex is not None:
                sorted_names = [n for n in sorted_names if regex.match(n)]
            if not args.node_name and sorted_names:
                print(f"{name.full_name}:")
            types: dict[str, str] = {}
            if args.param_type:
                described = _call(
                    g,
                    name.full_name,
                    "describe_parameters",
                    DescribeParameters,
                    DescribeParameters.Request(names=sorted_names),
                )
                types = {d.name: _TYPE_STRINGS[d.type] for d in described.descriptors}
            for parameter in sorted_names:
                if args.param_type:
                    print(f"  {parameter} (type: {types[parameter]})")
                else:
                    print(f"  {parameter}")
    return 0


# --- get -----------------------------------------------------------------------------------


def _label_and_value(pvalue: Any) -> tuple[str, Any]:
    """ros2param get's label for the value's type, and the value as it prints it."""
    kinds = {
        ParameterType.PARAMETER_BOOL: ("Boolean value is:", lambda v: v.bool_value),
        ParameterType.PARAMETER_INTEGER: ("Integer value is:", lambda v: v.integer_value),
        ParameterType.PARAMETER_DOUBLE: ("Double value is:", lambda v: v.double_value),
        ParameterType.PARAMETER_STRING: ("String value is:", lambda v: v.string_value),
        ParameterType.PARAMETER_BYTE_ARRAY: ("Byte values are:", lambda v: v.byte_array_value),
        ParameterType.PARAMETER_BOOL_ARRAY: (
            "Boolean values are:",
            lambda v: v.bool_array_value,
        ),
        ParameterType.PARAMETER_INTEGER_ARRAY: (
            "Integer values are:",
            lambda v: v.integer_array_value.tolist(),
        ),
        ParameterType.PARAMETER_DOUBLE_ARRAY: (
            "Double values are:",
            lambda v: v.double_array_value.tolist(),
        ),
        ParameterType.PARAMETER_STRING_ARRAY: (
            "String values are:",
            lambda v: v.string_array_value,
        ),
        ParameterType.PARAMETER_NOT_SET: ("Parameter not set.", lambda v: None),
    }
    if pvalue.type not in kinds:
        raise RuntimeError(f"Unknown parameter type '{pvalue.type}'")
    label, value = kinds[pvalue.type]
    return label, value(pvalue)


def _get(args: argparse.Namespace) -> int:
    with graph.graph_node(args) as g:
        _require_node(g, args, args.timeout)
        request = GetParameters.Request(names=[args.parameter_name])
        # the name as given: ros2param's messages show it so
        response = _call(g, args.node_name, "get_parameters", GetParameters, request)
    if not response.values:
        raise RuntimeError("Parameter not set")
    label, value = _label_and_value(response.values[0])
    if args.hide_type:
        print(value)
    elif value is not None:
        print(label, value)
    else:
        print(label)
    return 0


# --- set -----------------------------------------------------------------------------------


def _set(args: argparse.Namespace) -> int:
    parameter = ParameterMsg(name=args.parameter_name, value=get_parameter_value(args.value))
    with graph.graph_node(args) as g:
        _require_node(g, args, args.timeout)
        request = SetParameters.Request(parameters=[parameter])
        # the name as given: ros2param's messages show it so
        response = _call(g, args.node_name, "set_parameters", SetParameters, request)
    if len(response.results) != 1:
        raise RuntimeError(f"Expected one result, got {len(response.results)}")
    result = response.results[0]
    if result.successful:
        print("Set parameter successful" + (f": {result.reason}" if result.reason else ""))
    else:
        print(
            "Setting parameter failed" + (f": {result.reason}" if result.reason else ""),
            file=sys.stderr,
        )
    return 0


# --- parser --------------------------------------------------------------------------------


def _add_node_arguments(p: argparse.ArgumentParser) -> None:
    graph.add_strategy_arguments(p)
    p.add_argument("node_name", help="Name of the ROS node")
    p.add_argument(
        "--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well"
    )


def _add_timeout(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--timeout",
        metavar="N",
        type=int,
        default=1,
        help="Wait for N seconds until node becomes available (default %(default)s sec)",
    )


def add_parser(subparsers: Any) -> None:
    """`ros2 param` and its verbs."""
    from .command import add_command

    _, verbs = add_command(subparsers, "param", "Various param related sub-commands")

    p = verbs.add_parser("get", help="Get parameter")
    _add_node_arguments(p)
    p.add_argument("parameter_name", help="Name of the parameter")
    p.add_argument("--hide-type", action="store_true", help="Hide the type information")
    _add_timeout(p)
    p.set_defaults(handler=_get)

    p = verbs.add_parser("list", help="Output a list of available parameters")
    graph.add_strategy_arguments(p)
    p.add_argument("node_name", nargs="?", help="Name of the ROS node")
    p.add_argument(
        "--filter",
        nargs=1,
        help="Only parameters matching the regex expression will be showed. Supports `re` "
        "regex syntax.",
    )
    p.add_argument(
        "--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well"
    )
    p.add_argument(
        "--param-prefixes",
        nargs="+",
        default=[],
        help="Only list parameters with the provided prefixes",
    )
    p.add_argument(
        "--param-type", action="store_true", help="Print parameter types with parameter names"
    )
    p.set_defaults(handler=_list)

    p = verbs.add_parser("set", help="Set parameter")
    _add_node_arguments(p)
    p.add_argument("parameter_name", help="Name of the parameter")
    p.add_argument("value", help="Value of the parameter")
    _add_timeout(p)
    p.set_defaults(handler=_set)
