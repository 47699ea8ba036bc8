"""`ros2 run [--prefix CMD] <package> <executable> [args...]`, as ros2run runs it.

The executable is the one file named `<executable>` with execute permission under
`<prefix>/lib/<package>/` (hidden folders skipped), where `<prefix>` comes from the ament index;
colcon puts ament_python console scripts there. As ros2run does, it runs as a child process and
`ros2 run` waits for it: a failure or a death by signal is reported on stdout (`[ros2run]:
Process exited with failure 1`, `[ros2run]: Terminated`) and the child's return code is
`ros2 run`'s (-N, for signal N, exits as 256 - N, as Python's `sys.exit(-N)` does).

Signals reach the child exactly once, whoever sends them. Run from a terminal (stdin a tty
whose foreground is this process group), the child shares the group, as with ros2run: Ctrl-C,
SIGQUIT and a hang-up reach it (and every other process of the group, say all the nodes a
script started) from the terminal, so `ros2 run` only waits; a SIGTERM is passed on. Anywhere
else (a launcher, a test, a service manager) the child gets a process group of its own and
`ros2 run` passes on every signal it gets (SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2,
SIGCONT): `kill -INT <pid>` and a killpg of its group each reach the node once. ros2run shares
its group always and passes nothing on, so there `kill -INT <pid>` never reaches the node.
If `ros2 run` itself is killed, the child is too (PR_SET_PDEATHSIG; ros2run leaves it running
without a parent).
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
from collections.abc import Callable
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
FORWARDED = (
    signal.SIGINT,
    signal.SIGTERM,
    signal.SIGHUP,
    signal.SIGQUIT,
    signal.SIGUSR1,
    signal.SIGUSR2,
    signal.SIGCONT,
)
_PR_SET_PDEATHSIG = 1


def _child_setup(dispositions: dict[int, Any]) -> Callable[[], None]:
    """What the child does before exec: take back the signal dispositions `ros2 run` had (an
    ignored SIGINT would stay ignored across exec), and die with `ros2 run` (PR_SET_PDEATHSIG:
    SIGKILL cannot be passed on)."""

    def setup() -> None:
        for sig, disposition in dispositions.items():
            if disposition in (signal.SIG_IGN, signal.SIG_DFL):
                signal.signal(sig, disposition)
            else:  # a Python handler cannot survive exec: the default, as for any new program
                signal.signal(sig, signal.SIG_DFL)
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)

    return setup


def _on_terminal() -> bool:
    """Whether stdin is a terminal whose foreground is this process group."""
    with contextlib.suppress(OSError):
        fd = sys.stdin.fileno()
        return os.isatty(fd) and os.tcgetpgrp(fd) == os.getpgrp()
    return False


def run_child(command: list[str]) -> int:
    """Runs `command` to its end as ros2run does; returns its return code."""
    shared = _on_terminal()  # the terminal signals the whole group, the child included
    process: subprocess.Popen | None = None
    early: list[int] = []  # signals that came before the child existed

    def forward(signum: int, _frame: object) -> None:
        if process is None:
            early.append(signum)
            return
        with contextlib.suppress(ProcessLookupError):
            process.send_signal(signum)

    if shared:
        handlers = {
            signal.SIGTERM: forward,
            signal.SIGINT: signal.SIG_IGN,
            signal.SIGQUIT: signal.SIG_IGN,
            signal.SIGHUP: signal.SIG_IGN,
        }
    else:
        handlers = dict.fromkeys(FORWARDED, forward)
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
    try:
        try:
            process = subprocess.Popen(
                command, process_group=None if shared else 0, preexec_fn=_child_setup(previous)
            )
        except OSError as e:  # a --prefix command that is not there, say
            raise RuntimeError(f"{command[0]}: {e.strerror}") from None
        for signum in early:
            process.send_signal(signum)
        process.wait()
    finally:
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
