"""`ros2 topic pub` and `ros2 topic info`, with ros2topic's options and output.

pub fills the message from YAML with `set_message_fields`, rosidl_runtime_py's rules (which is
not on PyPI): each value is converted by calling the field's type on it, nested messages and
sequences of messages recursively, and `now` (a builtin_interfaces/Time) or `auto` (a
std_msgs/Header) become setters that stamp each message with the node clock's time as it is
published. It publishes with the `--qos-profile` preset and the `--qos-*` overrides, without
adapting to the subscribers, like ros2cli.

info answers from the graph once discovery has settled on the topic; `-v` prints rclpy's
TopicEndpointInfo of each endpoint, which is what ros2cli prints.
"""

from __future__ import annotations

import argparse
import array
import importlib
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy
import rclpy
import yaml
from rclpy.node import Node
from rosidl_parser.definition import AbstractNestedType, NamespacedType

from . import graph

DEFAULT_WAIT_TIME = 0.1


# --- set_message_fields --------------------------------------------------------------------


def _message_class(namespaced: NamespacedType) -> Any:
    return getattr(importlib.import_module(".".join(namespaced.namespaces)), namespaced.name)


def set_message_fields(
    msg: Any,
    values: dict[str, Any],
    expand_header_auto: bool = False,
    expand_time_now: bool = False,
) -> list[Callable[[Any], None]]:
    """Sets `msg`'s fields from `values` as rosidl_runtime_py does; returns the stamp setters.

    The same conversions, quirks and exceptions as the original, so that a value that ros2cli
    takes (or refuses, with which message) is taken (or refused) here too.
    """
    setters: list[Callable[[Any], None]] = []

    def fill(msg: Any, values: Any) -> None:
        try:
            items = values.items()
        except AttributeError:
            raise TypeError(
                f"Value '{values}' is expected to be a dictionary but is a {type(values).__name__}"
            ) from None
        for field_name, field_value in items:
            field = getattr(msg, field_name)
            field_type = type(field)
            qualified_class_name = f"{field_type.__module__}.{field_type.__name__}"
            if field_type is array.array:
                value: Any = field_type(field.typecode, field_value)
            elif field_type is numpy.ndarray:
                value = numpy.array(field_value, dtype=field.dtype)
            elif type(field_value) is field_type:
                value = field_value
            elif (
                qualified_class_name == "std_msgs.msg._header.Header"
                and field_value == "auto"
                and expand_header_auto
            ):
                setters.append(partial(setattr, field, "stamp"))
                continue
            elif (
                qualified_class_name == "builtin_interfaces.msg._time.Time"
                and field_value == "now"
                and expand_time_now
            ):
                setters.append(partial(setattr, msg, field_name))
                continue
            else:
                try:
                    value = field_type(field_value)
                except TypeError:
                    value = field_type()
                    fill(value, field_value)
            slot = dict(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True))[
                field_name
            ]
            if isinstance(slot, AbstractNestedType) and isinstance(
                slot.value_type, NamespacedType
            ):
                element_class = _message_class(slot.value_type)
                for n in range(len(value)):
                    submsg = element_class()
                    fill(submsg, value[n])
                    value[n] = submsg
            setattr(msg, field_name, value)

    fill(msg, values)
    return setters


# --- argument types, with ros2cli's names (argparse shows them) and messages ----------------


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("Expects a floating point number") from None
    if value <= 0.0:
        raise argparse.ArgumentTypeError("Value must be positive")
    return value


def nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise ValueError("Value must be positive or zero")  # argparse shows its own message
    return value


# --- pub -----------------------------------------------------------------------------------


def _load_values(args: argparse.Namespace) -> dict[str, Any]:
    text = sys.stdin.buffer.read() if args.stdin else args.values
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as e:  # ros2cli ends with a traceback here
        raise RuntimeError(f"The passed value is not valid YAML: {e}") from None
    if not isinstance(values, dict):
        raise RuntimeError("The passed value needs to be a dictionary in YAML format")
    return values


def _wait_for_subscriptions(pub: Any, wanted: int, max_wait_time: float | None) -> None:
    """Sleeps until `wanted` subscriptions match, reporting once a second, as ros2cli does."""
    times_since_last_log = 0
    total_wait_time = 0.0
    while pub.get_subscription_count() < wanted:
        if not times_since_last_log:
            print(f"Waiting for at least {wanted} matching subscription(s)...", flush=True)
        if max_wait_time is not None and max_wait_time <= total_wait_time:
            raise RuntimeError(
                f"Timed out waiting for subscribers: Expected {wanted} subcribers but only got "
                f"{pub.get_subscription_count()} subscribers"
            )
        times_since_last_log = (times_since_last_log + 1) % 10
        time.sleep(DEFAULT_WAIT_TIME)
        total_wait_time += DEFAULT_WAIT_TIME


def _spin_for(node: Node, seconds: float) -> None:
    """DirectNode's discovery spin before the verb starts."""
    deadline = time.monotonic() + seconds
    while rclpy.ok() and (left := deadline - time.monotonic()) > 0:
        rclpy.spin_once(node, timeout_sec=min(left, graph.POLL_S))


def _pub(args: argparse.Namespace) -> int:
    qos = graph.configured_profile(args)
    times = 1 if args.once else args.times
    wanted = args.wait_matching_subscriptions
    if wanted is None:
        wanted = int(times != 0)
    try:
        cls = graph.message_class(args.message_type)
    except ValueError:
        raise RuntimeError("The passed message type is invalid") from None
    values = _load_values(args)
    msg = cls()
    try:  # ros2cli fills the message after waiting for subscriptions: the same errors, sooner
        stamp_setters = set_message_fields(
            msg, values, expand_header_auto=True, expand_time_now=True
        )
    except Exception as e:
        raise RuntimeError(f"Failed to populate field: {e}") from None

    if wanted == 0 and args.max_wait_time_secs is not None:  # ros2cli: once its node is up
        raise RuntimeError(
            "--max-wait-time-secs option is only effective with "
            "--wait-matching-subscriptions, --once or --times"
        )

    with graph.cli_node(args.node_name, use_sim_time=args.use_sim_time) as node:
        graph.full_topic_name(node, args.topic_name)  # ros2cli's errors, not a traceback
        _spin_for(node, args.spin_time)
        pub = node.create_publisher(cls, args.topic_name, qos)
        _wait_for_subscriptions(pub, wanted, args.max_wait_time_secs)
        print("publisher: beginning loop", flush=True)
        count = 0

        def publish() -> None:
            nonlocal count
            stamp = node.get_clock().now().to_msg()
            for setter in stamp_setters:
                setter(stamp)
            count += 1
            if args.print and count % args.print == 0:
                print(f"publishing #{count}: {msg!r}\n", flush=True)
            pub.publish(msg)

        publish()
        if times != 1:
            timer = node.create_timer(1.0 / args.rate, publish)
            while times == 0 or count < times:
                rclpy.spin_once(node)
            time.sleep(args.keep_alive)  # for the last messages to reach the wire
            node.destroy_timer(timer)
        else:
            time.sleep(args.keep_alive)
    return 0


# --- info ----------------------------------------------------------------------------------


def _info(args: argparse.Namespace) -> int:
    topic = args.topic_name

    def snapshot() -> tuple[list[str] | None, list[str], list[str]]:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types is None:
            return None, [], []
        publishers = sorted(str(i) for i in node.get_publishers_info_by_topic(topic))
        subscriptions = sorted(str(i) for i in node.get_subscriptions_info_by_topic(topic))
        return types, publishers, subscriptions

    with graph.graph_node(args) as node:
        # counts are only right once discovery has settled: the topic being there is not
        # enough (under load its endpoints arrive over seconds, `graph.SETTLE_S`)
        types, _, _ = graph.settled(node, snapshot, args.spin_time)
        if types is None:
            raise RuntimeError(f"Unknown topic '{topic}'")
        end = "\n\n" if args.verbose else "\n"
        print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
        print(f"Publisher count: {node.count_publishers(topic)}", end=end)
        if args.verbose:
            for info in node.get_publishers_info_by_topic(topic):
                print(info, end=end)
        print(f"Subscription count: {node.count_subscribers(topic)}", end=end)
        if args.verbose:
            for info in node.get_subscriptions_info_by_topic(topic):
                print(info, end=end)
    return 0


# --- parser --------------------------------------------------------------------------------


def add_verbs(verbs: Any) -> None:
    """`ros2 topic info` and `ros2 topic pub`, added to topic's verbs."""
    p = verbs.add_parser("info", help="Print information about a topic")
    graph.add_strategy_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to get info (e.g. '/chatter')")
    p.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="Prints detailed information like the node name, node namespace, topic type, "
        "topic type hash, GUID, and QoS Profile of the publishers and subscribers to this topic",
    )
    p.set_defaults(handler=_info)

    p = verbs.add_parser("pub", help="Publish a message to a topic")
    p.add_argument("topic_name", help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument("message_type", help="Type of the ROS message (e.g. 'std_msgs/String')")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "values",
        nargs="?",
        default="{}",
        help="Values to fill the message with in YAML format (e.g. 'data: Hello World'), "
        "otherwise the message will be published with default values",
    )
    group.add_argument("--stdin", action="store_true", help="Read values from standard input")
    p.add_argument(
        "-r",
        "--rate",
        metavar="N",
        type=positive_float,
        default=1.0,
        help="Publishing rate in Hz (default: 1)",
    )
    p.add_argument(
        "-p",
        "--print",
        metavar="N",
        type=int,
        default=1,
        help="Only print every N-th published message (default: 1)",
    )
    group = p.add_mutually_exclusive_group()
    group.add_argument("-1", "--once", action="store_true", help="Publish one message and exit")
    group.add_argument(
        "-t",
        "--times",
        type=nonnegative_int,
        default=0,
        help="Publish this number of times and then exit",
    )
    p.add_argument(
        "-w",
        "--wait-matching-subscriptions",
        type=nonnegative_int,
        default=None,
        help="Wait until finding the specified number of matching subscriptions. Defaults to 1 "
        'when using "-1"/"--once"/"--times", otherwise defaults to 0.',
    )
    p.add_argument(
        "--max-wait-time-secs",
        type=positive_float,
        default=None,
        help="This sets the maximum wait time in seconds if "
        "--wait-until-matching-subscriptions is set. By default, this flag is not set meaning "
        "the subscriber will wait endlessly.",
    )
    p.add_argument(
        "--keep-alive",
        metavar="N",
        type=positive_float,
        default=0.1,
        help="Keep publishing node alive for N seconds after the last msg (default: 0.1)",
    )
    p.add_argument("-n", "--node-name", help="Name of the created publishing node")
    graph.add_qos_arguments(p, "publish", "default")
    graph.add_direct_arguments(p)
    p.set_defaults(handler=_pub)
