"""`ros2 bag record` and `ros2 bag info`: rosbag2 bags with MCAP storage, as rosbag2 writes them.

record subscribes with `raw=True` and writes each message's CDR bytes as received. The bag is
what rosbag2 (Jazzy) writes: a folder `<name>/` with `<name>_0.mcap` and `metadata.yaml`
(version 9, `ros_distro` from $ROS_DISTRO); in the MCAP file, profile `ros2`, one `ros2msg`
schema per type (the message definition with its dependencies, rosbag2's text), one `cdr`
channel per topic whose metadata holds `offered_qos_profiles` (the publishers' QoS) and
`topic_type_hash` (RIHS01), a message's log time = its receive time and publish time = its
sender's timestamp (from the message info), and at the end the `rosbag2` metadata record. The
MCAP file is written with the `mcap` library (rosbags' writer stamps both times alike and
leaves the type hash out); type definitions and hashes come from a rosbags typestore filled
from the installed `.msg` files (`share/<package>/msg/*.msg`) of the recorded types' packages
and of every package those refer to.

Each topic is subscribed once it has a publisher: with reliable only if every publisher offers
it, transient local only if every publisher offers it (rosbag2's rule), keep-last RECORD_DEPTH
(rosbag2 asks for 10; a Python recorder is slower, so it buffers more). SIGINT and SIGTERM stop
it: the messages already received are taken, then the bag is closed (MCAP summary, metadata).
A write that fails (a full disk) stops the recording with the error; the bag is closed with
every message written before it. Messages DDS reports lost (a recorder stalled for longer than
a keep-last publisher's history lasts) are warned about as they happen and counted at the end,
as rosbag2's lost-message events are: a bag never misses messages silently.

info prints rosbag2's summary (Jazzy's format: nanosecond times, the folder's size) from
metadata.yaml, or from the MCAP file itself when given one.
"""

from __future__ import annotations

import argparse
import os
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
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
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


def _duration(duration: Any) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def qos_fields(profile: QoSProfile) -> dict[str, Any]:
    """A QoS profile as rosbag2 (metadata version 9) stores it, its fields in rosbag2's order."""
    return {
        "history": profile.history.short_key,
        "depth": int(profile.depth),
        "reliability": profile.reliability.short_key,
        "durability": profile.durability.short_key,
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": profile.liveliness.short_key,
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


class _NoAliases(yaml.SafeDumper):
    """A shared value is written out again, not as a `&id001` anchor (rosbag2 writes none)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def _dump(data: Any) -> str:
    return yaml.dump(data, Dumper=_NoAliases, sort_keys=False, default_flow_style=False,
                     width=sys.maxsize)  # fmt: skip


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


# --- the bag file --------------------------------------------------------------------------


class BagWriter:
    """One rosbag2 bag folder being written: `<name>_0.mcap` and, at close, `metadata.yaml`."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True)  # FileExistsError when it exists: checked before, kept here
        self.folder = folder
        self.file_name = f"{folder.name}_0.mcap"
        self._stream = (folder / self.file_name).open("wb")
        # rosbag2's defaults: no compression, chunked, indexed, with statistics
        self._mcap = McapWriter(self._stream, compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library="ros2lite")
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, dict[str, Any]] = {}  # topic -> its metadata.yaml entry
        self._channels: dict[str, int] = {}
        self.first_ns: int | None = None
        self.last_ns = 0

    def add_topic(self, topic: str, type_name: str, store: Any, offers: list[QoSProfile]) -> None:
        """A channel for `topic` (and the schema of its type, once per type)."""
        definition, _ = store.generate_msgdef(type_name, ros_version=2)
        type_hash = store.hash_rihs01(type_name)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._mcap.register_schema(
                type_name, "ros2msg", definition.encode()
            )
        profiles = [qos_fields(o) for o in offers]
        self._channels[topic] = self._mcap.register_channel(
            topic,
            "cdr",
            self._schemas[type_name],
            {"offered_qos_profiles": _dump(profiles), "topic_type_hash": type_hash},
        )
        self.topics[topic] = {
            "topic_metadata": {
                "name": topic,
                "type": type_name,
                "serialization_format": "cdr",
                "offered_qos_profiles": profiles,
                "type_description_hash": type_hash,
            },
            "message_count": 0,
        }

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int) -> None:
        self._mcap.add_message(self._channels[topic], log_ns, bytes(data), publish_ns)
        self.topics[topic]["message_count"] += 1
        self.first_ns = log_ns if self.first_ns is None else min(self.first_ns, log_ns)
        self.last_ns = max(self.last_ns, log_ns)

    def metadata(self) -> dict[str, Any]:
        """rosbag2's BagMetadata (version 9), its keys in rosbag2's order."""
        count = sum(t["message_count"] for t in self.topics.values())
        start = self.first_ns if self.first_ns is not None else 0
        duration = {"nanoseconds": self.last_ns - start if count else 0}
        return {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": duration,
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": t["topic_metadata"], "message_count": t["message_count"]}
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": duration,
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": os.environ.get("ROS_DISTRO", ""),
        }

    def close(self) -> None:
        """Finishes the MCAP file (metadata record, summary) and writes metadata.yaml."""
        meta = self.metadata()
        try:
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump(meta)})
            self._mcap.finish()
        finally:
            self._stream.close()
            text = _dump({"rosbag2_bagfile_information": meta})
            (self.folder / "metadata.yaml").write_text(text)


# --- record --------------------------------------------------------------------------------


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
        _log("WARN", f"Topic '{topic}': {status.total_count_change} messages lost "
                     f"({status.total_count} in all)")  # fmt: skip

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
    with graph.cli_node(
        "rosbag2_recorder", signal_handlers=False, use_sim_time=args.use_sim_time
    ) as node:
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
        _log("ERROR", f"Writing '{output}' failed: {recorder.error}; recording stopped after "
                      f"{recorder.received} messages")  # fmt: skip
        return 1
    _log("INFO", f"Recorded {recorder.received} messages to '{output}'")
    if recorder.lost:
        worst = ", ".join(
            f"{t} {n}" for t, n in sorted(recorder.lost.items(), key=lambda kv: -kv[1])[:3]
        )
        _log("WARN", f"{sum(recorder.lost.values())} messages were lost before reaching the "
                     f"recorder, on {len(recorder.lost)} topics (most: {worst}): the bag "
                     "misses them")  # fmt: skip
    return 0


# --- info ----------------------------------------------------------------------------------


def _split_ns(nanoseconds: int) -> tuple[int, str]:
    """Whole seconds and rosbag2's 9-digit zero-padded nanoseconds of a time or a duration."""
    seconds, fraction = divmod(int(nanoseconds), 1_000_000_000)
    return seconds, f"{fraction:09d}"


def _format_time_point(nanoseconds: int) -> str:
    """`Dec 15 2026 10:03:05.688228314 (1797296585.688228314)`, local time, as rosbag2."""
    seconds, fraction = _split_ns(nanoseconds)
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


def folder_size(folder: Path) -> int:
    """Bytes of every file under `folder` (rcutils_calculate_directory_size, as rosbag2)."""
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def read_metadata(path: Path) -> dict[str, Any]:
    """The bag's BagMetadata as a mapping, with `bag_size` added, as rosbag2's Info reads it:
    the folder's metadata.yaml (size: the folder's), or a single MCAP file's own records."""
    if not path.exists():
        raise RuntimeError(f"Bag path {path} does not exist.")
    yaml_path = path / "metadata.yaml"
    if yaml_path.is_file():
        try:
            meta = yaml.safe_load(yaml_path.read_text())["rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as e:
            raise RuntimeError(f"Exception on parsing info file: {e}") from None
        return {**meta, "bag_size": folder_size(path)}
    if path.is_dir():
        raise RuntimeError(f"Could not find metadata in bag directory {path}")
    return mcap_metadata(path)


def mcap_metadata(path: Path) -> dict[str, Any]:
    """BagMetadata of one MCAP file, from its statistics and channels (rosbag2's MCAP plugin):
    ros_distro from its `rosbag2` metadata record, the file as given as the one file path."""
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            records = {m.name: m.metadata for m in reader.iter_metadata()}
    except Exception as e:  # not an MCAP file, or a damaged one: rosbag2 names no plugin
        raise RuntimeError(f"No plugin detected that could open file {path} ({e})") from None
    if summary is None or summary.statistics is None:
        raise RuntimeError(f"No plugin detected that could open file {path} (no summary)")
    stats = summary.statistics
    serialized = records.get("rosbag2", {}).get("serialized_metadata")
    distro = (yaml.safe_load(serialized) or {}).get("ros_distro", "") if serialized else ""
    topics = []
    for channel_id, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        offered = channel.metadata.get("offered_qos_profiles", "")
        topics.append({
            "topic_metadata": {
                "name": channel.topic,
                "type": schema.name if schema is not None else "",
                "serialization_format": channel.message_encoding,
                "offered_qos_profiles": yaml.safe_load(offered) if offered else [],
                "type_description_hash": channel.metadata.get("topic_type_hash", ""),
            },
            "message_count": stats.channel_message_counts.get(channel_id, 0),
        })  # fmt: skip
    return {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": stats.message_end_time - stats.message_start_time},
        "starting_time": {"nanoseconds_since_epoch": stats.message_start_time},
        "message_count": stats.message_count,
        "topics_with_message_count": topics,
        "relative_file_paths": [str(path)],
        "ros_distro": distro,
        "bag_size": path.stat().st_size,
    }


def format_info(meta: dict[str, Any], only_topics: bool = False) -> str:
    """`ros2 bag info` text of a bag's metadata (leading empty line, no final newline), as
    rosbag2's format_bag_meta_data; `only_topics` leaves the service lines out (-v prints
    its own)."""
    pad = " " * 19
    files = meta.get("relative_file_paths") or []
    start = int(meta["starting_time"]["nanoseconds_since_epoch"])
    duration = int(meta["duration"]["nanoseconds"])
    seconds, fraction = _split_ns(duration)
    topics, services, service_messages = [], [], 0
    for entry in meta.get("topics_with_message_count") or []:
        topic = entry["topic_metadata"]
        if _is_service_event(topic["name"], topic["type"]):
            service_messages += int(entry["message_count"])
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
        f"Bag size:          {format_file_size(int(meta.get('bag_size', 0)))}",
        f"Storage id:        {meta.get('storage_identifier', '')}",
        f"ROS Distro:        {meta.get('ros_distro') or 'unknown'}",
        f"Duration:          {seconds}.{fraction}s",
        f"Start:             {_format_time_point(start)}",
        f"End:               {_format_time_point(start + duration)}",
        f"Messages:          {int(meta.get('message_count', 0)) - service_messages}",
        "Topic information: " + ("\n" + pad).join(topics),
    ]
    if only_topics:
        return "\n".join(lines) + "\n"
    lines.append(f"Service:           {len(services)}")
    lines.append("Service information: " + ("\n" + " " * 21).join(services))
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    if args.topic_name and args.verbose:
        print("Warning! You have set both the '-t' and '-v' parameters. The '-t' parameter "
              "will be ignored.")  # fmt: skip
    meta = read_metadata(Path(args.bag_path))
    if args.verbose:  # no service events are ever recorded here: rosbag2's empty service list
        print(format_info(meta, only_topics=True) + "Service:           0\nService information: ")
        return 0
    if args.topic_name:
        for entry in meta.get("topics_with_message_count") or []:
            topic = entry["topic_metadata"]
            if not _is_service_event(topic["name"], topic["type"]):
                print(topic["name"])
        return 0
    print(format_info(meta))
    return 0


def existing_path(value: str) -> str:
    """ros2bag's argparse check of a bag path."""
    if os.path.exists(value):
        return value
    raise argparse.ArgumentTypeError(f"Bag path '{value}' does not exist!")


def add_reader_arguments(parser: argparse.ArgumentParser) -> None:
    """ros2bag's add_standard_reader_args: the bag and its storage (MCAP, the only one here)."""
    parser.add_argument("bag_path", type=existing_path, help="Bag to open")
    parser.add_argument(
        "-s",
        "--storage",
        default="",
        choices=["mcap"],
        help="Storage implementation of bag. By default attempts to detect automatically - use "
        "this argument to override.",
    )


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
    p.add_argument(
        "--use-sim-time",
        action="store_true",
        help="Use simulation time for message timestamps by subscribing to the /clock topic. "
        "Until first /clock message is received, no messages will be written to bag.",
    )
    p.set_defaults(handler=_record)

    p = verbs.add_parser("info", help="Print information about a bag to the screen")
    add_reader_arguments(p)
    p.add_argument("-t", "--topic-name", action="store_true", help="Only display topic names.")
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="Display request/response information for services",
    )
    p.set_defaults(handler=_info)
    from . import play

    play.add_parser(verbs)
