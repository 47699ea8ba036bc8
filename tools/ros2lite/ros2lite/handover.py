"""Find a real ros2cli to hand over to, so that ros2lite never shadows a full ROS 2 install.

Checked in order: another `ros2` executable on PATH that is not a ros2lite launcher (the
launcher that started us is named by ROS2LITE_LAUNCHER; any launcher carries LAUNCHER_MARKER),
then an importable `ros2cli` package, run through its `ros2cli.cli:main` entry point.
ROS2LITE_NO_HANDOVER=1 turns the check off; ROS2LITE_HANDED_OVER, set before the exec, keeps a
misconfigured real command that calls back into ros2lite from looping.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

LAUNCHER_MARKER = b"ros2lite-launcher"
_ROS2CLI_MAIN = "import sys; from ros2cli.cli import main; sys.argv[0] = 'ros2'; sys.exit(main())"


def _is_ros2lite_launcher(path: Path) -> bool:
    """True for scripts written by tools/bootstrap.sh (any venv's), which must not win."""
    try:
        with path.open("rb") as handle:
            return LAUNCHER_MARKER in handle.read(1024)
    except OSError:
        return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:
        return False


def real_ros2(environ: dict[str, str] | None = None) -> list[str] | None:
    """The command line prefix of a real ros2cli, or None when ros2lite should do the work."""
    env = os.environ if environ is None else environ
    if env.get("ROS2LITE_NO_HANDOVER") == "1" or env.get("ROS2LITE_HANDED_OVER") == "1":
        return None
    launcher = Path(env["ROS2LITE_LAUNCHER"]) if env.get("ROS2LITE_LAUNCHER") else None
    for directory in env.get("PATH", "").split(os.pathsep):
        candidate = Path(directory or ".") / "ros2"
        if not candidate.is_file() or not os.access(candidate, os.X_OK):
            continue
        if launcher is not None and _same_file(candidate, launcher):
            continue
        if _is_ros2lite_launcher(candidate):
            continue
        return [str(candidate)]
    if importlib.util.find_spec("ros2cli") is not None:
        return [sys.executable, "-c", _ROS2CLI_MAIN]
    return None


def exec_real_ros2(argv: list[str]) -> None:
    """Replaces this process with the real ros2cli when there is one; returns otherwise."""
    command = real_ros2()
    if command is None:
        return
    os.environ["ROS2LITE_HANDED_OVER"] = "1"
    ours = str(Path(__file__).resolve().parents[1])  # the launcher put it on PYTHONPATH
    kept = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != ours]
    if kept:
        os.environ["PYTHONPATH"] = os.pathsep.join(kept)
    else:
        os.environ.pop("PYTHONPATH", None)
    os.execv(command[0], [*command, *argv])
