"""`ros2 bag record` and `ros2 bag info`: rosbag2 bags with MCAP storage, written by rosbags.

record subscribes with `raw=True` and writes each message's CDR bytes as received, stamped with
the receive time on the node clock. Types are registered in a rosbags typestore from the
installed `.msg` files (`share/<package>/msg/*.msg`) of the recorded types' packages and of every
package those refer to, so the bag carries rosbag2's message definitions and RIHS01 hashes.
Each topic is subscribed once it has a publisher: with reliable only if every publisher offers
it, transient local only if every publisher offers it (rosbag2's rule), keep-last
RECORD_DEPTH (rosbag2 asks for 10; a Python recorder is slower, so it buffers more), and the
publishers' QoS is stored as the topic's offered_qos_profiles. SIGINT and SIGTERM stop it: the
messages already received are taken, then the writer closes (MCAP summary and metadata.yaml).

info prints rosbag2's summary layout (as in Jazzy, including its unpadded milliseconds) from
metadata.yaml.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from . import graph

RECORD_DEPTH = 1000
DISCOVERY_PERIOD_S = 0.1  # rosbag2's default --topic-polling-interval
DRAIN_QUIET_SPINS = 5  # after a stop, spins with no message before the bag is closed
DRAIN_CAP_S = 5.0
_MSG_TYPE = re.compile(r"^[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+$")


def _log(level: str, text: str) -> None:
    """A line to stderr in rclpy's console format, as rosbag2's recorder node logs."""
    print(f"[{level}] [{time.time():.9f}] [rosbag2_recorder]: {text}", file=sys.stderr, flush=True)


# --- types ---------------------------------------------------------------------------------


def _referenced_types(node: Any) -> Iterator[str]:
    """Every `pkg/msg/Type` name inside a rosbags field parse tree."""
    if isinstance(node, str):
        if _MSG_TYPE.match(node):
            yield node
    elif isinstance(node, (tuple, list)):
        for item in node:
            yield from _referenced_types(item)


class TypeRegistry:
    """A rosbags typestore filled, package by package, from the installed `.msg` files."""

    def __init__(self) -> None:
        self.store = get_typestore(Stores.EMPTY)
        self.packages: set[str] = set()

    def ensure(self, type_name: str) -> None:
        """Registers the package of `type_name` and everything it depends on; ValueError if not
        every one is installed with its .msg files."""
        pending, found = [type_name.split("/")[0]], {}
        seen = set(self.packages)
        while pending:
            package = pending.pop()
            if package in seen:
                continue
            seen.add(package)
            try:
                folder = Path(get_package_share_directory(package)) / "msg"
            except PackageNotFoundError:
                raise ValueError(f"package '{package}' is not installed") from None
            files = sorted(folder.glob("*.msg"))
            if not files:
                raise ValueError(f"package '{package}' has no .msg files in {folder}")
            for path in files:
                found.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
            pending.extend(
                name.split("/")[0] for defn in found.values() for name in _referenced_types(defn)
            )
        if type_name not in found and type_name not in self.store.fielddefs:
            raise ValueError(f"no .msg file defines '{type_name}'")
        self.store.register(found)
        self.packages = seen


# --- QoS -----------------------------------------------------------------------------------


def _qos_time(duration: Any) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags' record of it (the rmw enum values are the same)."""
    return Qos(
        QosHistory(int(profile.history)),
        profile.depth,
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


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


# --- record --------------------------------------------------------------------------------


class Recorder:
    """Subscribes to the wanted topics as they appear and writes what arrives."""

    def __init__(self, node: Node, writer: Writer, args: argparse.Namespace) -> None:
        self.node, self.writer = node, writer
        self.all = args.all or args.all_topics
        self.include_hidden = args.include_hidden_topics
        self.regex = re.compile(args.regex) if args.regex else None
        self.exclude = re.compile(args.exclude_regex) if args.exclude_regex else None
        self.wanted = {graph.full_topic_name(node, t) for t in args.topics}
        self.types = TypeRegistry()
        self.subscribed: dict[str, Connection] = {}
        self.skipped: set[str] = set()
        self.received = 0
        self._subscriptions: list[Any] = []

    @property
    def discovering(self) -> bool:
        return self.all or self.regex is not None or bool(self.wanted - self.subscribed.keys())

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
        connection = self.writer.add_connection(
            topic,
            type_name,
            typestore=self.types.store,
            offered_qos_profiles=[to_bag_qos(o) for o in offers],
        )
        self.subscribed[topic] = connection
        self._subscriptions.append(
            self.node.create_subscription(
                cls, topic, partial(self._on_message, connection), record_qos(offers), raw=True
            )
        )
        _log("INFO", f"Subscribed to topic '{topic}'")

    def _on_message(self, connection: Connection, data: bytes) -> None:
        self.writer.write(connection, self.node.get_clock().now().nanoseconds, data)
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
        raise RuntimeError("Need to specify at least one option out of --all, --all-topics, "
                           "--regex or topics")  # fmt: skip
    output = Path(args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    if output.exists():
        raise RuntimeError(f"[ERROR] [ros2bag]: Output folder '{output}' already exists.")

    stop = False

    def request_stop(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
    with graph.cli_node("rosbag2_recorder", signal_handlers=False) as node:
        recorder = Recorder(node, writer, args)
        writer.open()
        try:
            _log("INFO", f"Recording to '{output}'")
            _log("INFO", "Listening for topics...")
            next_discovery = 0.0
            while not stop:
                if recorder.discovering and time.monotonic() >= next_discovery:
                    recorder.discover()
                    next_discovery = time.monotonic() + DISCOVERY_PERIOD_S
                rclpy.spin_once(node, timeout_sec=DISCOVERY_PERIOD_S)
            recorder.drain()
        finally:
            writer.close()
    _log("INFO", f"Recorded {recorder.received} messages to '{output}'")
    return 0


# --- info ----------------------------------------------------------------------------------


def _split_ms(nanoseconds: int) -> tuple[int, str]:
    """Whole seconds and rosbag2's millisecond string (std::to_string of ms % 1000: unpadded)."""
    ms = int(nanoseconds) // 1_000_000
    return ms // 1000, str(ms % 1000)


def _format_time_point(nanoseconds: int) -> str:
    seconds, fraction = _split_ms(nanoseconds)
    local = time.localtime(seconds)
    date, clock = time.strftime("%b %e %Y", local), time.strftime("%H:%M:%S", local)
    return f"{date} {clock}.{fraction} ({seconds}.{fraction})"


def format_file_size(size_bytes: int) -> str:
    """1.5 KiB style, as rosbag2 prints the bag size."""
    size, index = float(size_bytes), 0
    units = ["B", "KiB", "MiB", "GiB", "TiB"]
    while size >= 1024 and index < 4:
        size /= 1024
        index += 1
    return f"{size:.{0 if index == 0 else 1}f} {units[index]}"


def _is_service_event(name: str, type_name: str) -> bool:
    return (
        name.endswith("/_service_event") and "/srv/" in type_name and type_name.endswith("_Event")
    )


def read_metadata(bag: Path) -> dict[str, Any]:
    """The `rosbag2_bagfile_information` mapping of a bag folder's metadata.yaml."""
    path = bag / "metadata.yaml"
    if not path.is_file():
        raise RuntimeError(f"Could not read metadata for {bag}: no file {path}")
    data = yaml.safe_load(path.read_text())
    return data["rosbag2_bagfile_information"]


def format_info(bag: Path) -> str:
    """`ros2 bag info` text (with its leading empty line, without the final newline)."""
    meta = read_metadata(bag)
    pad = " " * 19
    files = meta.get("relative_file_paths") or []
    size = sum((bag / f).stat().st_size for f in files if (bag / f).is_file())
    start = int(meta["starting_time"]["nanoseconds_since_epoch"])
    duration = int(meta["duration"]["nanoseconds"])
    seconds, fraction = _split_ms(duration)
    topics, services = [], []
    for entry in meta.get("topics_with_message_count") or []:
        topic = entry["topic_metadata"]
        if _is_service_event(topic["name"], topic["type"]):
            services.append(
                f"Service: {topic['name'][: -len('/_service_event')]} | "
                f"Type: {topic['type'][: -len('_Event')]} | "
                f"Event Count: {entry['message_count']} | "
                f"Serialization Format: {topic['serialization_format']}"
            )
        else:
            topics.append(
                f"Topic: {topic['name']} | Type: {topic['type']} | "
                f"Count: {entry['message_count']} | "
                f"Serialization Format: {topic['serialization_format']}"
            )
    lines = [
        "",
        "Files:             " + ("\n" + pad).join(files),
        f"Bag size:          {format_file_size(size)}",
        f"Storage id:        {meta.get('storage_identifier', '')}",
        f"ROS Distro:        {meta.get('ros_distro') or 'unknown'}",
        f"Duration:          {seconds}.{fraction}s",
        f"Start:             {_format_time_point(start)}",
        f"End:               {_format_time_point(start + duration)}",
        f"Messages:          {meta.get('message_count', 0)}",
        "Topic information: " + ("\n" + pad).join(topics),
        f"Service:           {len(services)}",
        "Service information: " + ("\n" + " " * 21).join(services),
    ]
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    bag = Path(args.bag_path)
    if args.topic_name:
        for entry in read_metadata(bag).get("topics_with_message_count") or []:
            print(entry["topic_metadata"]["name"])
        return 0
    print(format_info(bag))
    return 0


# --- parser --------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """`ros2 bag` and its verbs."""
    bag = subparsers.add_parser("bag", help="Various rosbag related sub-commands")
    verbs = bag.add_subparsers(title="Commands", dest="verb", metavar="")
    verbs.required = True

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
    p.set_defaults(handler=_record)

    p = verbs.add_parser("info", help="Print information about a bag to the screen")
    p.add_argument("bag_path", help="Bag to open")
    p.add_argument(
        "-s", "--storage", default="", help="Storage implementation of bag (read from metadata)"
    )
    p.add_argument("-t", "--topic-name", action="store_true", help="Only display topic names.")
    p.set_defaults(handler=_info)
