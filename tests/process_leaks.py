"""Finds the processes a test left running, by an entry of the environment it gave them.

Its own module, not conftest.py: pytest imports both tests/conftest.py and tests/ros/conftest.py
under the name `conftest`, so a test importing from `conftest` gets whichever came last.
"""

from __future__ import annotations

import os
from pathlib import Path


def processes_with(entry: str) -> dict[int, str]:
    """The live processes whose environment holds `entry` ("NAME=value"), with their command
    lines; zombies and processes that vanish while read are left out."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            if (proc / "stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                continue
            if entry.encode() in (proc / "environ").read_bytes().split(b"\0"):
                argv = (proc / "cmdline").read_bytes().split(b"\0")
                found[int(proc.name)] = b" ".join(argv).decode(errors="replace").strip()
        except (OSError, IndexError):
            continue
    return found
