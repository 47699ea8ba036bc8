"""rosbag2's console lines: `[LEVEL] [time] [logger]: text` on stderr, as rclcpp and rclpy log."""

from __future__ import annotations

import sys
import time


def log(level: str, text: str, logger: str) -> None:
    """One line to stderr, flushed at once (a recorder or player may be stopped any moment)."""
    print(f"[{level}] [{time.time():.9f}] [{logger}]: {text}", file=sys.stderr, flush=True)
