"""`ros2 bag record`: subscribes with `raw=True` and writes each message's CDR bytes as received.

The bag is rosbag2's (Jazzy), MCAP storage (`bag_writer`). Each topic is subscribed once it has
a publisher: with reliable only if every publisher offers it, transient local only if every
publisher offers it (rosbag2's rule), keep-last RECORD_DEPTH (rosbag2 asks for 10; a Python
recorder is slower, so it buffers more). SIGINT and SIGTERM stop it: the messages already
received are taken, then the bag is closed (MCAP summary, metadata). A write that fails (a full
disk) stops the recording with the error; the bag is closed with every message written before
it. Messages DDS reports lost (a recorder stalled for longer than a keep-last publisher's
history lasts) are warned about as they happen and counted at the end, as rosbag2's
lost-message events are: a bag never misses messages silently.
"""

from __future__ import annotations

import argparse
import re
import signal
import time
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from . import graph
from .bag_log import log
from .bag_writer import BagWriter, TypeRegistry

NODE_NAME = "rosbag2_recorder"
RECORD_DEPTH = 1000
DISCOVERY_PERIOD_S = 0.1  # rosbag2's default --topic-polling-interval
DRAIN_QUIET_SPINS = 5  # after a stop, spins with no message before the bag is closed
DRAIN_CAP_S = 5.0


def _log(level: str, text: str) -> None:
    """A line to stderr in rclpy's console format, as rosbag2's recorder node logs."""
    log(level, text, NODE_NAME)


def record_qos(offers: list[QoSProfile]) -> QoSProfile:
    """The subscription QoS that connects to every offer and keeps what they keep."""
    reliable = all(o.reliability == QoSReliabilityPolicy.RELIABLE for o in offers)
    latched = all(o.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    if not reliable and any(o.reliability == QoSReliabilityPolicy.RELIABLE for o in offers):
        _log("WARN", "some, not all, publishers offer reliable: recording best effort")
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=QoSReliabilityPolicy.RELIABLE
        if reliable
        else QoSReliabilityPolicy.BEST_EFFORT,
        durability=(
            QoSDurabilityPolicy.TRANSIENT_LOCAL if latched else QoSDurabilityPolicy.VOLATILE
        ),
    )


class Recorder:
    """Subscribes to the wanted topics as they appear and writes what arrives."""

    def __init__(self, node: Node, writer: BagWriter, args: argparse.Namespace) -> None:
        self.node, self.writer = node, writer
        self.use_sim_time = bool(args.use_sim_time)
        self.all = args.all or args.all_topics
        self.include_hidden = args.include_hidden_topics
        self.regex = re.compile(args.regex) if args.regex else None
        self.exclude = re.compile(args.exclude_regex) if args.exclude_regex else None
        self.wanted = {graph.full_topic_name(node, t) for t in args.topics}
        self.types = TypeRegistry()
        self.subscribed: set[str] = set()
        self.error: OSError | None = None  # a failed write: the recording stops
        self.skipped: set[str] = set()
        self.received = 0
        self.lost: dict[str, int] = {}  # topic -> messages DDS reported lost
        self._subscriptions: list[Any] = []

    @property
    def discovering(self) -> bool:
        return self.all or self.regex is not None or bool(self.wanted - self.subscribed)

    def _wants(self, topic: str) -> bool:
        if topic in self.subscribed or topic in self.skipped:
            return False
        if self.exclude is not None and self.exclude.search(topic):
            return False
        if topic in self.wanted:
            return True
        if not self.include_hidden and topic_or_service_is_hidden(topic):
            return False
        return self.all or (self.regex is not None and self.regex.search(topic) is not None)

    def discover(self) -> None:
        """Subscribes to every wanted topic that now has a publisher."""
        for topic, types in self.node.get_topic_names_and_types():
            if not self._wants(topic):
                continue
            if len(types) != 1:
                _log("WARN", f"Topic '{topic}' has several types {types}: not recorded")
                self.skipped.add(topic)
                continue
            offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if offers:
                self._subscribe(topic, types[0], offers)
        if not self.discovering:
            _log("INFO", "All requested topics are subscribed. Stopping discovery...")

    def _subscribe(self, topic: str, type_name: str, offers: list[QoSProfile]) -> None:
        try:
            cls = graph.message_class(type_name)
            self.types.ensure(type_name)
        except Exception as e:  # any unusable type: skip that topic, keep recording the others
            _log("WARN", f"Topic '{topic}' of type '{type_name}' is not recorded: {e}")
            self.skipped.add(topic)
            return
        self.writer.add_topic(topic, type_name, self.types.store, offers)
        self.subscribed.add(topic)
        self._subscriptions.append(
            self.node.create_subscription(
                cls,
                topic,
                partial(self._on_message, topic),
                record_qos(offers),
                raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    message_lost=partial(self._on_lost, topic)
                ),
            )
        )
        _log("INFO", f"Subscribed to topic '{topic}'")

    def _on_lost(self, topic: str, status: Any) -> None:
        """DDS reports samples that will never arrive (a publisher's history overwrote them
        before this reader got them): the bag is incomplete there, so say so."""
        self.lost[topic] = self.lost.get(topic, 0) + int(status.total_count_change)
        _log(
            "WARN",
            f"Topic '{topic}': {status.total_count_change} messages lost "
            f"({status.total_count} in all)",
        )

    def _on_message(self, topic: str, data: bytes, info: dict[str, int]) -> None:
        """rosbag2's stamps: log time = receive time (the node clock's with --use-sim-time,
        nothing written before the first /clock), publish time = the sender's timestamp."""
        if self.error is not None:
            return
        if self.use_sim_time:
            log_ns = self.node.get_clock().now().nanoseconds
            if log_ns == 0:
                return
        else:
            log_ns = int(info["received_timestamp"])
        try:
            self.writer.write(topic, data, log_ns, int(info["source_timestamp"]))
        except OSError as e:
            self.error = e
            return
        self.received += 1

    def drain(self) -> None:
        """Takes what has already arrived, until the subscriptions stay quiet for a moment."""
        quiet, deadline = 0, time.monotonic() + DRAIN_CAP_S
        while quiet < DRAIN_QUIET_SPINS and time.monotonic() < deadline:
            before = self.received
            rclpy.spin_once(self.node, timeout_sec=0.02)
            quiet = quiet + 1 if self.received == before else 0
        for subscription in self._subscriptions:
            self.node.destroy_subscription(subscription)


def _record(args: argparse.Namespace) -> int:
    if args.storage != "mcap":
        raise RuntimeError(f"Storage '{args.storage}' is not available: ros2lite writes mcap")
    if not (args.topics or args.all or args.all_topics or args.regex):
        raise RuntimeError(
            "Need to specify at least one option out of --all, --all-topics, --regex or topics"
        )
    output = Path(args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    if output.exists():
        raise RuntimeError(f"[ERROR] [ros2bag]: Output folder '{output}' already exists.")

    stop = False

    def request_stop(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    with graph.cli_node(NODE_NAME, signal_handlers=False, use_sim_time=args.use_sim_time) as node:
        try:
            writer = BagWriter(output)
        except OSError as e:
            message = f"[ERROR] [ros2bag]: Could not create the bag '{output}': {e}"
            raise RuntimeError(message) from None
        recorder = Recorder(node, writer, args)
        try:
            _log("INFO", f"Recording to '{output}'")
            _log("INFO", "Listening for topics...")
            next_discovery = 0.0
            while not stop and recorder.error is None:
                if recorder.discovering and time.monotonic() >= next_discovery:
                    recorder.discover()
                    next_discovery = time.monotonic() + DISCOVERY_PERIOD_S
                rclpy.spin_once(node, timeout_sec=DISCOVERY_PERIOD_S)
            if recorder.error is None:
                recorder.drain()
        finally:
            try:
                writer.close()
            except OSError as e:
                recorder.error = recorder.error or e
    if recorder.error is not None:
        _log(
            "ERROR",
            f"Writing '{output}' failed: {recorder.error}; recording stopped after "
            f"{recorder.received} messages",
        )
        return 1
    _log("INFO", f"Recorded {recorder.received} messages to '{output}'")
    if recorder.lost:
        worst = ", ".join(
            f"{t} {n}" for t, n in sorted(recorder.lost.items(), key=lambda kv: -kv[1])[:3]
        )
        _log(
            "WARN",
            f"{sum(recorder.lost.values())} messages were lost before reaching the "
            f"recorder, on {len(recorder.lost)} topics (most: {worst}): the bag "
            "misses them",
        )
    return 0


def add_parser(verbs: Any) -> None:
    """`ros2 bag record`, with ros2bag's option names (those ros2lite has) and defaults."""
    p = verbs.add_parser("record", help="Record ROS data to a bag")
    p.add_argument("topics", nargs="*", default=[], help="List of topics to record.")
    p.add_argument(
        "-a", "--all", action="store_true", help="Record all topics (hidden ones excluded)."
    )
    p.add_argument("--all-topics", action="store_true", help="Record all topics.")
    p.add_argument(
        "-e", "--regex", default="", help="Record only topics matching the regular expression."
    )
    p.add_argument(
        "-x",
        "--exclude-regex",
        default="",
        help="Exclude topics matching the regular expression.",
    )
    p.add_argument(
        "--include-hidden-topics",
        action="store_true",
        help="Record hidden topics as well (with --all or --regex).",
    )
    p.add_argument(
        "-o",
        "--output",
        help="Destination of the bagfile to create, defaults to a timestamped folder in the "
        "current directory; it must not exist yet.",
    )
    p.add_argument(
        "-s",
        "--storage",
        default="mcap",
        help="Storage identifier to be used, defaults to 'mcap' (the only one ros2lite has).",
    )
    p.add_argument(
        "--use-sim-time",
        action="store_true",
        help="Use simulation time for message timestamps by subscribing to the /clock topic. "
        "Until first /clock message is received, no messages will be written to bag.",
    )
    p.set_defaults(handler=_record)
