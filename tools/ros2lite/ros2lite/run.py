"""`ros2 run [--prefix CMD] <package> <executable> [args...]`, as ros2run runs it.

The executable is the one file named `<executable>` with execute permission under
`<prefix>/lib/<package>/` (hidden folders skipped), where `<prefix>` comes from the ament index;
colcon puts ament_python console scripts there. As ros2run does, it runs as a child process and
`ros2 run` waits for it: a failure or a death by signal is reported on stdout (`[ros2run]:
Process exited with failure 1`, `[ros2run]: Terminated`) and the child's return code is
`ros2 run`'s (-N, for signal N, exits as 256 - N, as Python's `sys.exit(-N)` does).

Signals reach the child exactly once, whoever sends them: the child runs in its own process
group, `ros2 run` passes on the signals it gets (SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1,
SIGUSR2, SIGCONT), and on a terminal the child's group takes the foreground, so Ctrl-C and
keyboard input go to it directly. If `ros2 run` itself is killed, the child is too
(PR_SET_PDEATHSIG). ros2run instead shares its group with the child, so a signal sent to its
process alone (`kill -INT <pid>`) never reaches the node, and a SIGTERM or SIGKILL leaves the
node running without a parent.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def executable_paths(package: str) -> list[Path]:
    """Every executable file under `<prefix>/lib/<package>`, in ros2run's order."""
    base = Path(get_package_prefix(package)) / "lib" / package
    found = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            path = Path(dirpath) / name
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def resolve(package: str, executable: str) -> Path:
    """The path `ros2 run package executable` runs; RuntimeError with ros2run's messages."""
    try:
        paths = [p for p in executable_paths(package) if p.name == executable]
    except PackageNotFoundError:
        raise RuntimeError(f"Package '{package}' not found") from None
    if not paths:
        raise RuntimeError("No executable found")
    if len(paths) > 1:
        raise RuntimeError("Multiple executables found:" + "".join(f"\n- {p}" for p in paths))
    return paths[0]


MSG_PREFIX = "[ros2run]:"
FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1,
             signal.SIGUSR2, signal.SIGCONT)  # fmt: skip
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when `ros2 run` dies (it cannot pass SIGKILL on)."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def _terminal() -> int | None:
    """The terminal on stdin if this process group has its foreground, else None."""
    with contextlib.suppress(OSError):
        fd = sys.stdin.fileno()
        if os.isatty(fd) and os.tcgetpgrp(fd) == os.getpgrp():
            return fd
    return None


def _set_foreground(fd: int, group: int) -> None:
    """Hand the terminal's foreground to `group` (allowed from the background: SIGTTOU off)."""
    previous = signal.signal(signal.SIGTTOU, signal.SIG_IGN)
    try:
        with contextlib.suppress(OSError):
            os.tcsetpgrp(fd, group)
    finally:
        signal.signal(signal.SIGTTOU, previous)


def run_child(command: list[str]) -> int:
    """Runs `command` to its end as ros2run does; returns its return code."""
    terminal = _terminal()
    process: subprocess.Popen | None = None
    early: list[int] = []  # signals that came before the child existed

    def forward(signum: int, _frame: object) -> None:
        if process is None:
            early.append(signum)
            return
        with contextlib.suppress(ProcessLookupError):
            process.send_signal(signum)

    previous = {sig: signal.signal(sig, forward) for sig in FORWARDED}
    try:
        try:
            process = subprocess.Popen(command, process_group=0, preexec_fn=_die_with_parent)
        except OSError as e:  # a --prefix command that is not there, say
            raise RuntimeError(f"{command[0]}: {e.strerror}") from None
        for signum in early:
            process.send_signal(signum)
        if terminal is not None:
            _set_foreground(terminal, process.pid)
        process.wait()
    finally:
        if terminal is not None:
            _set_foreground(terminal, os.getpgrp())
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    code = process.returncode
    if code != 0:
        if -code in signal.valid_signals():
            print(MSG_PREFIX, signal.strsignal(-code), flush=True)
        else:
            print(MSG_PREFIX, f"Process exited with failure {code}", flush=True)
    return code


def _run(args: argparse.Namespace) -> int:
    path = resolve(args.package_name, args.executable_name)
    prefix = shlex.split(args.prefix) if args.prefix is not None else []
    return run_child([*prefix, str(path), *args.argv])


def add_parser(subparsers: Any) -> None:
    """`ros2 run`."""
    p = subparsers.add_parser("run", help="Run a package specific executable")
    p.add_argument(
        "--prefix",
        metavar="PREFIX",
        help="Prefix command, which should go before the executable. Command must be wrapped in "
        "quotes if it contains spaces (e.g. --prefix 'gdb -ex run --args').",
    )
    p.add_argument("package_name", help="Name of the ROS package")
    p.add_argument("executable_name", help="Name of the executable")
    p.add_argument(
        "argv", nargs=argparse.REMAINDER, help="Pass arbitrary arguments to the executable"
    )
    p.set_defaults(handler=_run)
