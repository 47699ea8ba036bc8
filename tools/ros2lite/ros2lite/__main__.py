"""Entry point: `python -m ros2lite <command> ...`, what `$VENV/bin/ros2` runs.

Hands over to a real ros2cli first when there is one (see `handover`); otherwise parses the
command line and runs the verb. Errors print one line to stderr and exit 1 (ros2cli prints the
message its verb returns); Ctrl-C and SIGTERM end a verb cleanly, with exit code 0.
"""

from __future__ import annotations

import argparse
import os
import sys

from . import __version__, handover


def build_parser() -> argparse.ArgumentParser:
    """`ros2` with the commands ros2lite implements."""
    from . import bag, run, topic

    parser = argparse.ArgumentParser(
        prog="ros2",
        description="ros2 is an extensible command-line tool for ROS 2 (ros2lite "
        f"{__version__}: run, topic list/echo/hz, bag record/info).",
    )
    commands = parser.add_subparsers(title="Commands", dest="command", metavar="")
    commands.required = True
    run.add_parser(commands)
    topic.add_parser(commands)
    bag.add_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else argv
    handover.exec_real_ros2(argv)
    args = build_parser().parse_args(argv)

    from rclpy.executors import ExternalShutdownException

    try:
        return int(args.handler(args))
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except BrokenPipeError:  # `ros2 topic echo /x | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (RuntimeError, ValueError) as e:
        print(e, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
