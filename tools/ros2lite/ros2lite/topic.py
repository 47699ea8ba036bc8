"""`ros2 topic list | echo | hz`, with ros2cli's options and output.

echo prints `yaml_format.echo_text` per message; its QoS follows ros2cli's rule: the
`--qos-profile` preset (sensor_data), with reliability and durability adapted to what every
publisher offers unless a `--qos-*` override is given. hz prints ros2cli's rate blocks,
measured on the node clock (ROS time) or, with --wall-time, the system clock.

One file (over 400 lines) because echo and hz share the QoS rule, the subscription helpers and
the clock handling, and list is a few lines on top.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections import deque
from typing import Any

import rclpy
import yaml
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import (
    QoSProfile,
    qos_profile_sensor_data,
)
from rclpy.task import Future

from . import graph
from .yaml_format import (
    DEFAULT_TRUNCATE_LENGTH,
    echo_text,
    message_to_csv,
    select_field,
    split_field_path,
)

DEFAULT_WINDOW_SIZE = 10000


def _bounded(kind: type, low: float, strict: bool, message: str) -> Any:
    """An argparse type: `kind` values above `low` (at or above it unless `strict`), with
    ros2cli's error text."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(message) from None
        if value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(message)
        return value

    return parse


_unsigned_int = _bounded(int, 0, False, "value must be non-negative integer")
_positive_int = _bounded(int, 0, True, "value must be a positive integer")
_positive_float = _bounded(float, 0.0, True, "value must be a positive float")


def qos_from_args(node: Node, topic: str, args: argparse.Namespace) -> QoSProfile:
    """The subscription QoS: the preset with the user's overrides, or adapted to publishers."""
    if not _overridden(args):
        return graph.adapt_to_publishers(node, topic, graph.preset(args.qos_profile))
    return graph.configured_profile(args)


# --- list ----------------------------------------------------------------------------------


def _list(args: argparse.Namespace) -> int:
    with graph.graph_node(args) as node:
        topics = graph.visible(graph.settled_topics(node, args.spin_time), args.include_hidden)
        counts = {
            name: (node.count_publishers(name), node.count_subscribers(name)) for name, _ in topics
        }
    if args.count_topics:
        print(len(topics))
        return 0
    if not topics:
        return 0
    if args.verbose:
        for is_publisher in (True, False):
            role = "publisher" if is_publisher else "subscriber"
            lines = ["Published topics:" if is_publisher else "Subscribed topics:"]
            for name, types in topics:
                count = counts[name][0 if is_publisher else 1]
                if count:
                    plural = "s" if count > 1 else ""
                    lines.append(f" * {name} [{', '.join(types)}] {count} {role}{plural}")
            print("\n".join(lines) + "\n")
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


# --- echo ----------------------------------------------------------------------------------


class _Echo:
    """The subscription callback of echo: filter, format, print, and --once / --timeout."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.field = split_field_path(args.field) if args.field is not None else None
        self.truncate_length = None if args.full_length else args.truncate_length
        self.no_arr, self.no_str, self.flow_style = args.no_arr, args.no_str, args.flow_style
        self.raw = args.raw
        self.csv = args.csv
        self.once = args.once
        self.include_info = args.include_message_info
        self.filter = compile(args.filter_expr, "<filter>", "eval") if args.filter_expr else None
        self.future: Future | None = Future() if (args.once or args.timeout) else None

    def on_message(self, msg: Any, info: Any) -> None:
        value = msg if self.raw or not self.field else select_field(msg, self.field)
        if self.filter is not None and not eval(self.filter, {}, {"m": value}):
            return
        if self.future is not None and self.once:
            self.future.set_result(True)
        if self.raw:
            if self.include_info:
                print("---Got new message, message info:---")
                print(info)
                print("---Message data:---")
            sys.stdout.write(f"{value}\n---\n")
        elif self.csv and hasattr(value, "get_fields_and_field_types"):
            text = message_to_csv(
                value, truncate_length=self.truncate_length, no_arr=self.no_arr, no_str=self.no_str
            )
            if self.include_info:
                text = f"{','.join(str(x) for x in info.values())},{text}"
            sys.stdout.write(text + "\n")
        else:
            if self.include_info:
                sys.stdout.write(yaml.dump(info) + "---\n")
            sys.stdout.write(
                echo_text(
                    value,
                    truncate_length=self.truncate_length,
                    no_arr=self.no_arr,
                    no_str=self.no_str,
                    flow_style=self.flow_style,
                )
            )
        sys.stdout.flush()

    def timed_out(self) -> None:
        if self.future is not None and not self.future.done():
            self.future.set_result(True)


def _on_message_lost(status: Any) -> None:
    print(
        "A message was lost!!!\n\ttotal count change:"
        f"{status.total_count_change}\n\ttotal count: {status.total_count}",
        end="---\n",
        flush=True,
    )


def _discovered_class(type_name: str) -> Any:
    """The class of a type found on the graph, with ros2cli's error when it is not importable."""
    try:
        return graph.message_class(type_name)
    except ValueError:
        raise RuntimeError(f"The message type '{type_name}' is invalid") from None


class _Subscription:
    """echo's subscription, made again with the publishers' reliability and durability if
    they show up only after it was made (with no publisher seen, the preset was a guess: a
    transient-local publisher found later would never be heard by a volatile subscription)."""

    def __init__(
        self,
        node: Node,
        topic: str,
        cls: Any,
        echo: _Echo,
        args: argparse.Namespace,
        qos: QoSProfile,
    ) -> None:
        self.node, self.topic, self.cls, self.echo, self.args = node, topic, cls, echo, args
        self.qos = qos
        self.adapting = not node.get_publishers_info_by_topic(topic) and not _overridden(args)
        self.handle = self._create()
        if self.adapting:
            self.timer = node.create_timer(0.1, self._check_publishers)

    def _create(self) -> Any:
        events = None
        if not self.args.no_lost_messages:
            events = SubscriptionEventCallbacks(message_lost=_on_message_lost)
        try:
            return self.node.create_subscription(
                self.cls,
                self.topic,
                self.echo.on_message,
                self.qos,
                event_callbacks=events,
                raw=self.args.raw,
            )
        except UnsupportedEventTypeError:
            return self.node.create_subscription(
                self.cls, self.topic, self.echo.on_message, self.qos, raw=self.args.raw
            )

    def _check_publishers(self) -> None:
        if not self.node.get_publishers_info_by_topic(self.topic):
            return
        self.node.destroy_timer(self.timer)
        adapted = graph.adapt_to_publishers(self.node, self.topic, self.qos)
        if (adapted.reliability, adapted.durability) != (
            self.qos.reliability,
            self.qos.durability,
        ):
            self.node.destroy_subscription(self.handle)
            self.qos = adapted
            self.handle = self._create()


def _overridden(args: argparse.Namespace) -> bool:
    """Whether a --qos-* option other than the preset was given (then no adapting)."""
    return any(
        o is not None
        for o in (
            args.qos_reliability,
            args.qos_durability,
            args.qos_depth,
            args.qos_history,
            args.qos_liveliness,
            args.qos_liveliness_lease_duration_seconds,
        )
    )


def _echo(args: argparse.Namespace) -> int:
    echo = _Echo(args)
    with graph.cli_node(use_sim_time=args.use_sim_time) as node:
        topic = graph.full_topic_name(node, args.topic_name)
        if args.message_type is None:
            type_name = graph.wait_for_topic_type(node, topic, args.spin_time)
            if type_name is None:
                return 0
            cls = _discovered_class(type_name)
        else:
            try:
                cls = graph.message_class(args.message_type)
            except ValueError:
                raise RuntimeError("The passed message type is invalid") from None
            graph.wait_for_publishers(node, topic, args.spin_time)
        qos = qos_from_args(node, topic, args)
        subscription = _Subscription(node, topic, cls, echo, args, qos)
        if args.timeout is not None:
            node.create_timer(args.timeout, echo.timed_out)
        if echo.future is not None:
            rclpy.spin_until_future_complete(node, echo.future)
        else:
            rclpy.spin(node)
        del subscription
    return 0


# --- hz ------------------------------------------------------------------------------------


class RateMeter:
    """Receive intervals of one topic, and ros2cli's report of them once a second."""

    def __init__(self, clock: Clock, window_size: int, filter_expr: str | None = None) -> None:
        self.clock = clock
        self.lock = threading.Lock()
        self.times: deque[int] = deque(maxlen=window_size)
        self.msg_t0 = -1
        self.msg_tn = 0
        self.last_printed_tn = 0
        self.filter = compile(filter_expr, "<filter>", "eval") if filter_expr else None

    def on_message(self, msg: Any) -> None:
        if self.filter is not None and not eval(self.filter, {}, {"m": msg}):
            return
        with self.lock:
            now = self.clock.now().nanoseconds
            if now == 0:  # ROS time not started (or reset)
                if self.times:
                    print("time has reset, resetting counters", flush=True)
                    self.times.clear()
                return
            if self.msg_t0 < 0 or self.msg_t0 > now:
                self.msg_t0 = self.msg_tn = now
                self.times.clear()
            else:
                self.times.append(now - self.msg_tn)
                self.msg_tn = now

    def report(self) -> tuple[float, int, int, float, int] | None:
        """(rate, min, max, std dev, window) in ns, at most once a second of received time."""
        if not self.times:
            return None
        if self.last_printed_tn == 0:
            self.last_printed_tn = self.msg_tn
            return None
        if self.msg_tn < self.last_printed_tn + 1e9:
            return None
        with self.lock:
            times = list(self.times)
            n = len(times)
            mean = sum(times) / n
            rate = 1.0 / mean if mean > 0.0 else 0.0
            std_dev = math.sqrt(sum((x - mean) ** 2 for x in times) / n)
            self.last_printed_tn = self.msg_tn
        return rate, min(times), max(times), std_dev, n


def format_hz(rate: float, min_delta: int, max_delta: int, std_dev: float, window: int) -> str:
    """One report block exactly as ros2cli prints it."""
    return (
        f"average rate: {rate * 1e9:.3f}\n\tmin: {min_delta * 1e-9:.3f}s "
        f"max: {max_delta * 1e-9:.3f}s std dev: {std_dev * 1e-9:.5f}s window: {window}"
    )


def _hz(args: argparse.Namespace) -> int:
    with graph.cli_node(use_sim_time=args.use_sim_time) as node:
        topic = graph.full_topic_name(node, args.topic_name)
        type_name = graph.wait_for_topic_type(node, topic, args.spin_time)
        if type_name is None:
            return 0
        cls = _discovered_class(type_name)
        clock = Clock(clock_type=ClockType.SYSTEM_TIME) if args.use_wtime else node.get_clock()
        meter = RateMeter(clock, args.window_size, args.filter_expr)
        node.create_subscription(
            cls, topic, meter.on_message, qos_profile_sensor_data, raw=args.filter_expr is None
        )
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            result = meter.report()
            if result is not None:
                print(format_hz(*result), flush=True)
    return 0


# --- parser --------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """`ros2 topic` and its verbs."""
    from .command import add_command

    _, verbs = add_command(subparsers, "topic", "Various topic related sub-commands")

    p = verbs.add_parser("list", help="Output a list of available topics")
    graph.add_strategy_arguments(p)
    p.add_argument(
        "-t", "--show-types", action="store_true", help="Additionally show the topic type"
    )
    p.add_argument(
        "-c",
        "--count-topics",
        "--count",
        action="store_true",
        help="Only display the number of topics discovered",
    )
    p.add_argument(
        "--include-hidden-topics",
        "-a",
        "--all",
        dest="include_hidden",
        action="store_true",
        help="Consider hidden topics as well",
    )
    p.add_argument(
        "-v", "--verbose", action="store_true", help="List full details about each topic"
    )
    p.set_defaults(handler=_list)

    p = verbs.add_parser("echo", help="Output messages from a topic")
    graph.add_strategy_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument(
        "message_type", nargs="?", help="Type of the ROS message (e.g. 'std_msgs/msg/String')"
    )
    graph.add_qos_arguments(p, "subscribe", "sensor_data")
    p.add_argument(
        "--csv",
        action="store_true",
        help="Output all recursive fields separated by commas (e.g. for plotting). If "
        "--include-message-info is also passed, the following fields are prepended: "
        "source_timestamp, received_timestamp, publication_sequence_number, "
        "reception_sequence_number.",
    )
    p.add_argument(
        "--field",
        type=str,
        default=None,
        help="Echo a selected field of a message. Use '.' to select sub-fields. For example, "
        "to echo the position field of a nav_msgs/msg/Odometry message: "
        "'ros2 topic echo /odom --field pose.pose.position'",
    )
    p.add_argument(
        "--full-length",
        "-f",
        action="store_true",
        help="Output all elements for arrays, bytes, and string with a length > "
        "'--truncate-length', by default they are truncated after '--truncate-length' elements "
        "with '...'",
    )
    p.add_argument(
        "--truncate-length",
        "-l",
        type=_unsigned_int,
        default=DEFAULT_TRUNCATE_LENGTH,
        help=f"The length to truncate arrays, bytes, and string to "
        f"(default: {DEFAULT_TRUNCATE_LENGTH})",
    )
    p.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="Don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="Print collections in the flow style")
    p.add_argument(
        "--no-lost-messages", action="store_true", help="Don't report when a message is lost"
    )
    p.add_argument("--raw", action="store_true", help="Echo the raw binary representation")
    p.add_argument(
        "--filter",
        dest="filter_expr",
        help="Python expression to filter messages that are printed. Expression can use "
        "Python builtins as well as m (the message).",
    )
    p.add_argument(
        "--once", action="store_true", help="Print the first message received and then exit."
    )
    p.add_argument(
        "--timeout",
        metavar="N",
        type=_positive_float,
        default=None,
        help="Set a timeout in seconds for waiting",
    )
    p.add_argument(
        "--include-message-info",
        "-i",
        action="store_true",
        help="Shows the associated message info.",
    )
    p.set_defaults(handler=_echo)

    p = verbs.add_parser("hz", help="Print the average receiving rate to screen")
    graph.add_direct_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument(
        "--window",
        "-w",
        dest="window_size",
        type=_positive_int,
        default=DEFAULT_WINDOW_SIZE,
        metavar="WINDOW",
        help=f"window size, in # of messages, for calculating rate "
        f"(default: {DEFAULT_WINDOW_SIZE})",
    )
    p.add_argument(
        "--filter",
        dest="filter_expr",
        default=None,
        metavar="EXPR",
        help="only measure messages matching the specified Python expression",
    )
    p.add_argument(
        "--wall-time",
        dest="use_wtime",
        action="store_true",
        help="calculates rate using wall time which can be helpful when clock is not published "
        "during simulation",
    )
    p.set_defaults(handler=_hz)
    __import__(__package__ + ".publish", fromlist=["add_verbs"]).add_verbs(verbs)
