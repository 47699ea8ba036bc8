"""Commands and verbs laid out as ros2cli's `add_subparsers_on_demand` lays them out.

Every command with verbs (`ros2 node`, `ros2 bag`, ... and any added later) is made by
`add_command`: alone, it prints its help and exits 0, as ros2cli's CommandExtension.main does,
instead of argparse's "the following arguments are required" and exit 2. Its help, like
`ros2 -h`, lists the verbs under "Commands:" with their one-line help, then ros2cli's hint
``Call `ros2 node <command> -h` for more detailed usage.``
"""

from __future__ import annotations

import argparse
from typing import Any

HINT = "Call `{prog} <command> -h` for more detailed usage."


class _Listed(argparse._SubParsersAction):
    """Sub-parsers listed in the group's description (name, two spaces, help; sorted by name),
    not as argparse's choice lines: ros2cli's layout. Each one's help is its description too,
    as ros2cli gives each verb its docstring's first line."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.group: Any = None  # the "Commands" group, set by `add_commands`
        self._helps: dict[str, str] = {}

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        summary = kwargs.pop("help", None) or ""
        kwargs.setdefault("description", summary or None)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        parser = super().add_parser(name, **kwargs)
        self._helps[name] = summary
        width = max(map(len, self._helps))
        self.group.description = "".join(
            f"{n.ljust(width)}  {self._helps[n]}\n" for n in sorted(self._helps)
        )
        return parser


def add_commands(parser: argparse.ArgumentParser, dest: str) -> Any:
    """`parser`'s sub-commands (not required: without one, the caller prints the help)."""
    commands = parser.add_subparsers(
        title="Commands",
        description="",
        dest=dest,
        metavar=HINT.format(prog=parser.prog),
        action=_Listed,
    )
    commands.required = False
    commands.group = parser._subparsers  # argparse's group made for the title, just now
    return commands


def add_command(subparsers: Any, name: str, summary: str) -> tuple[argparse.ArgumentParser, Any]:
    """The command `name` (`ros2 <name>`) and the sub-parsers action for its verbs (each verb
    sets its own `handler`; without a verb, the command's help and exit 0)."""
    command = subparsers.add_parser(name, help=summary)

    def print_help(_args: argparse.Namespace) -> int:
        command.print_help()
        return 0

    command.set_defaults(handler=print_help)
    return command, add_commands(command, "verb")
