"""A rosbag2 bag's metadata, read as rosbag2 reads it, for `ros2 bag info` and `ros2 bag play`.

A bag is a folder with metadata.yaml (rosbag2's BagMetadata) or one MCAP file, whose own
records say the same: per channel the topic, its schema's type name, the `offered_qos_profiles`
and `topic_type_hash` metadata, and in the summary the message counts and times. `metadata_yaml`
and `channel_topic` read those two sources; info takes the whole BagMetadata from them
(`read_metadata`), play what playback needs (`open_bag`: the files, the topics with their
recorded offers as QoS profiles, the starting time).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Schema
from rclpy.qos import QoSProfile

from .bag_log import log
from .play_qos import parse_offers

MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_mcap(path: Path) -> bool:
    with path.open("rb") as handle:
        return handle.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def folder_size(folder: Path) -> int:
    """Bytes of every file under `folder` (rcutils_calculate_directory_size, as rosbag2)."""
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def metadata_yaml(folder: Path) -> Any:
    """The `rosbag2_bagfile_information` of the folder's metadata.yaml, as parsed. Raises what
    parsing raises (yaml.YAMLError; KeyError or TypeError when there is no such entry): each
    verb words that as its rosbag2 counterpart does."""
    return yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def channel_topic(schema: Schema | None, channel: Channel) -> dict[str, Any]:
    """One MCAP channel as metadata.yaml's `topic_metadata` (rosbag2's MCAP plugin)."""
    offered = channel.metadata.get("offered_qos_profiles", "")
    return {
        "name": channel.topic,
        "type": schema.name if schema is not None else "",
        "serialization_format": channel.message_encoding,
        "offered_qos_profiles": yaml.safe_load(offered) if offered else [],
        "type_description_hash": channel.metadata.get("topic_type_hash", ""),
    }


# --- info: the whole BagMetadata -------------------------------------------------------------


def read_metadata(path: Path) -> dict[str, Any]:
    """The bag's BagMetadata as a mapping, with `bag_size` added, as rosbag2's Info reads it:
    the folder's metadata.yaml (size: the folder's), or a single MCAP file's own records."""
    if not path.exists():
        raise RuntimeError(f"Bag path {path} does not exist.")
    if (path / "metadata.yaml").is_file():
        try:
            meta = metadata_yaml(path)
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
    topics = [
        {
            "topic_metadata": channel_topic(summary.schemas.get(channel.schema_id), channel),
            "message_count": stats.channel_message_counts.get(channel_id, 0),
        }
        for channel_id, channel in sorted(summary.channels.items())
    ]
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


# --- play: what playback needs ---------------------------------------------------------------


@dataclass
class BagTopic:
    name: str
    type: str
    offers: list[QoSProfile] = field(default_factory=list)

    @classmethod
    def of(cls, topic_metadata: dict[str, Any]) -> BagTopic:
        """A `topic_metadata` entry, its recorded offers as QoS profiles."""
        return cls(
            topic_metadata["name"],
            topic_metadata["type"],
            parse_offers(topic_metadata.get("offered_qos_profiles")),
        )


@dataclass
class Bag:
    """What playback needs: the files in order, the topics and the starting time."""

    files: list[Path]
    topics: dict[str, BagTopic]
    starting_time: int | None  # nanoseconds; None: the first message's log time


def _open_folder(folder: Path) -> Bag:
    try:
        info = metadata_yaml(folder)
    except (KeyError, TypeError):
        info = None
    if not isinstance(info, dict):
        raise RuntimeError(f"{folder / 'metadata.yaml'} is not a rosbag2 metadata file")
    storage = info.get("storage_identifier", "")
    if storage != "mcap":
        raise RuntimeError(f"Storage '{storage}' is not available: ros2lite plays mcap bags")
    if info.get("compression_format"):
        raise RuntimeError(
            f"Compressed bags ({info['compression_format']}) are not supported by ros2lite"
        )
    base = folder if int(info.get("version", 9)) >= 4 else folder.parent
    files = [base / name for name in info.get("relative_file_paths") or []]
    for path in files:
        if not path.is_file():
            raise RuntimeError(f"Bag file '{path}' listed in metadata.yaml does not exist")
    topics = {}
    for entry in info.get("topics_with_message_count") or []:
        topic = BagTopic.of(entry["topic_metadata"])
        topics[topic.name] = topic
    if not topics:
        log("WARN", "No topics were listed in metadata.", "rosbag2_cpp")
    start = (info.get("starting_time") or {}).get("nanoseconds_since_epoch")
    return Bag(files, topics, None if start is None else int(start))


def _open_file(path: Path) -> Bag:
    """Topics from the MCAP summary; a file without one (not closed) is read through once."""
    with path.open("rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        if summary is not None:
            topics = {
                c.topic: BagTopic.of(channel_topic(summary.schemas.get(c.schema_id), c))
                for c in summary.channels.values()
            }
            stats = summary.statistics
            start = stats.message_start_time if stats and stats.message_count else None
            return Bag([path], topics, start)
        topics, first = {}, None
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topics.setdefault(channel.topic, BagTopic.of(channel_topic(schema, channel)))
                first = message.log_time if first is None else min(first, message.log_time)
        except McapError:  # cut short: play what is there
            pass
        return Bag([path], topics, first)


def open_bag(bag_path: str) -> Bag:
    """A bag folder (metadata.yaml) or a single .mcap file, as rosbag2's reader opens them."""
    path = Path(bag_path)
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return _open_folder(path)
    if path.is_file() and is_mcap(path):
        return _open_file(path)
    why = "a folder without metadata.yaml" if path.is_dir() else "not an MCAP file"
    raise RuntimeError(
        f"[ERROR] [ros2bag]: No storage could be initialized from the inputs: '{path}' is {why}"
    )


# --- the bag argument ------------------------------------------------------------------------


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
