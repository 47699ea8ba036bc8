"""`ros2 bag info`: rosbag2's summary of a bag (Jazzy's format: nanosecond times, the folder's
size), from its metadata.yaml, or from the MCAP file itself when given one (`bag_metadata`)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from .bag_metadata import add_reader_arguments, read_metadata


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
        print(
            "Warning! You have set both the '-t' and '-v' parameters. The '-t' parameter "
            "will be ignored."
        )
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


def add_parser(verbs: Any) -> None:
    """`ros2 bag info`, with ros2bag's options."""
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
