"""Entry point: `python -m ros2lite <command> ...`, what `$VENV/bin/ros2` runs.

Hands over to a real ros2cli first when there is one (see `handover`); otherwise parses the
command line and runs the verb. Exit codes are ros2cli's: errors print one line to stderr and
exit 1 (ros2cli prints the message its verb returns), Ctrl-C exits 2 (`signal.SIGINT`) and a
shutdown by SIGTERM 15, unless the verb handles them itself (`bag record` stops and exits 0).
A command builds only its own parser and imports only its own module: `ros2 run`'s process
stays up beside the node it runs, so it imports nothing else (no rclpy, no rosbags), and a
listing the daemon answers should not pay for the bag verbs' imports.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from . import __version__, handover
from .command import add_commands

COMMANDS = ("daemon", "run", "topic", "bag", "node", "param", "interface")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """`ros2` with the commands ros2lite implements (or just the command `only`)."""
    parser = argparse.ArgumentParser(
        prog="ros2",
        description="ros2 is an extensible command-line tool for ROS 2 (ros2lite "
        f"{__version__}:\ndaemon, run, topic, node, param, interface, bag).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = add_commands(parser, "command")
    # only the command asked for is imported: `bag` alone (mcap, numpy) costs 0.4 s, more than
    # a `node list` answered by the daemon
    for name in COMMANDS if only not in COMMANDS else (only,):
        importlib.import_module(f".{name}", __package__).add_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else argv
    handover.exec_real_ros2(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    if args.command is None:  # bare `ros2`: ros2cli prints its help and exits 0
        parser.print_help()
        return 0
    if args.command == "run":
        try:
            return int(args.handler(args))
        except RuntimeError as e:
            print(e, file=sys.stderr)
            return 1

    from rclpy.executors import ExternalShutdownException

    # rclpy's handler both shuts the context down and passes SIGINT on to Python's, so a spin
    # ends with KeyboardInterrupt or ExternalShutdownException, whichever comes first: which
    # signal it was decides the exit code
    interrupted = False

    def on_sigint(_signum: int, _frame: object) -> None:
        nonlocal interrupted
        interrupted = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        return int(signal.SIGINT)
    except ExternalShutdownException:
        return int(signal.SIGINT if interrupted else signal.SIGTERM)
    except BrokenPipeError:  # `ros2 topic echo /x | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (RuntimeError, ValueError) as e:
        print(e, file=sys.stderr)
        return 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C while the verb's modules are still importing
        sys.exit(int(signal.SIGINT))
