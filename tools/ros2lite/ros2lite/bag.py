"""`ros2 bag` and its verbs, rosbag2 bags with MCAP storage: the modules, by idea.

- `bag_record`: `ros2 bag record` (subscribing, the recorder's stop and drain);
- `bag_writer`: the bag it writes (MCAP file and metadata.yaml, as rosbag2 Jazzy writes them);
- `bag_info`: `ros2 bag info` (rosbag2's summary text);
- `play`: `ros2 bag play` (the player clock, the wait for subscribers); `play_qos`: the QoS
  it offers;
- `bag_metadata`: reading a bag's metadata, for info and play alike;
- `bag_log`: rosbag2's console lines.
"""

from __future__ import annotations

from typing import Any

from . import bag_info, bag_record, play
from .command import add_command


def add_parser(subparsers: Any) -> None:
    """`ros2 bag` and its verbs."""
    _, verbs = add_command(subparsers, "bag", "Various rosbag related sub-commands")
    bag_record.add_parser(verbs)
    bag_info.add_parser(verbs)
    play.add_parser(verbs)
