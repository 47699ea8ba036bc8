"""The rosbag2 bag that `ros2 bag record` writes: MCAP storage, as rosbag2 (Jazzy) writes it.

A folder `<name>/` with `<name>_0.mcap` and `metadata.yaml` (version 9, `ros_distro` from
$ROS_DISTRO); in the MCAP file, profile `ros2`, one `ros2msg` schema per type (the message
definition with its dependencies, rosbag2's text), one `cdr` channel per topic whose metadata
holds `offered_qos_profiles` (the publishers' QoS) and `topic_type_hash` (RIHS01), a message's
log time = its receive time and publish time = its sender's timestamp (from the message info),
and at the end the `rosbag2` metadata record. The MCAP file is written with the `mcap` library
(rosbags' writer stamps both times alike and leaves the type hash out); type definitions and
hashes come from a rosbags typestore filled from the installed `.msg` files
(`share/<package>/msg/*.msg`) of the recorded types' packages and of every package those refer
to.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rclpy.qos import QoSProfile
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

_MSG_TYPE = re.compile(r"^[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+$")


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
    return yaml.dump(
        data, Dumper=_NoAliases, sort_keys=False, default_flow_style=False, width=sys.maxsize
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
