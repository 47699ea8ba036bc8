"""A colcon package's programs, started directly, and the pipes and stops of child processes."""

from __future__ import annotations

import select
import signal
import subprocess
from pathlib import Path
from typing import IO


def executable(package: str, name: str) -> str:
    """A colcon package's program, started directly (no `ros2 run` process in between)."""
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def ros_params(params: dict[str, object]) -> list[str]:
    """`-p name:=value` for each of `params`, as a node's `--ros-args` take them."""
    return [arg for name, value in params.items() for arg in ("-p", f"{name}:={value}")]


def readline(stream: IO[str] | None, timeout: float) -> str:
    """One line of a child's pipe, or "" if none comes within `timeout` seconds."""
    if stream is None or not select.select([stream], [], [], timeout)[0]:
        return ""
    return stream.readline()


def stop_all(procs: dict[str, subprocess.Popen], timeout: float = 20) -> dict[str, str]:
    """SIGINT every process still running, then SIGKILL what has not exited; their output."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    out = {}
    for name, proc in procs.items():
        try:
            out[name] = proc.communicate(timeout=timeout)[0] or ""
        except subprocess.TimeoutExpired:
            proc.kill()
            out[name] = proc.communicate()[0] or ""
        except ValueError:  # its output was already read to the end
            out[name] = ""
    return out
