"""`ros2 run [--prefix CMD] <package> <executable> [args...]`, as ros2run resolves it.

The executable is the one file named `<executable>` with execute permission under
`<prefix>/lib/<package>/` (hidden folders skipped), where `<prefix>` comes from the ament index;
colcon puts ament_python console scripts there. ros2lite then execs it in place (ros2run starts
a child and forwards signals; exec gives the same signals and exit code with one process less).
"""

from __future__ import annotations

import argparse
import os
import shlex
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


def _run(args: argparse.Namespace) -> int:
    path = resolve(args.package_name, args.executable_name)
    command = [str(path), *args.argv]
    if args.prefix:
        command = [*shlex.split(args.prefix), *command]
        os.execvp(command[0], command)
    os.execv(command[0], command)
    return 0  # not reached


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
