"""`ros2 interface show | list`, from the installed interface files, as ros2interface does.

show prints `share/<package>/<msg|srv|action>/<Name>.<ext>` (found through the ament index)
line by line, each nested message type's definition right after the field that uses it, one
tab deeper; comments of nested types only with --all-comments. Lines are classified with
rosidl_adapter's parser, the one ros2interface uses. list reads the `rosidl_interfaces`
resources of the ament index, as rosidl_runtime_py does.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from typing import Any

from ament_index_python import get_resource, get_resources, has_resource
from rosidl_adapter.parser import (
    ACTION_REQUEST_RESPONSE_SEPARATOR,
    SERVICE_REQUEST_RESPONSE_SEPARATOR,
    parse_message_string,
)

from .command import add_command

# --- finding interfaces --------------------------------------------------------------------


def interface_path(interface_name: str) -> str:
    """The definition file of `pkg/msg/Name` (rosidl_runtime_py's get_interface_path)."""
    parts = interface_name.split("/")
    if len(parts) < 2:
        raise ValueError(
            f"Invalid name '{interface_name}'. Expected at least two parts separated by '/'"
        )
    if not all(parts):
        raise ValueError(f"Invalid name '{interface_name}'. Must not contain empty parts")
    if ".." in parts:
        raise ValueError(f"Invalid name '{interface_name}'. Must not contain '..'")
    prefix_path = has_resource("packages", parts[0])
    if not prefix_path:
        raise LookupError(f"Unknown package '{parts[0]}'")
    path = os.path.join(prefix_path, "share", interface_name)
    if len(parts[-1].rsplit(".", 1)) == 1:
        with_suffix = path + "." + parts[-2]
        if os.path.exists(with_suffix):
            return with_suffix
        path += ".idl"
    if not os.path.exists(path):
        raise LookupError(f"Could not find the interface '{path}'")
    return path


def interfaces_of_kind(kind: str, suffixes: tuple[str, ...]) -> dict[str, list[str]]:
    """`{package: [kind/Name, ...]}` of every package that installs interfaces of `kind`."""
    found: dict[str, list[str]] = {}
    for package in get_resources("rosidl_interfaces"):
        try:
            content, _ = get_resource("rosidl_interfaces", package)
        except LookupError:
            continue
        names = {
            name.rsplit(".", 1)[0]
            for name in content.splitlines()
            if "_" not in name
            and name.startswith(kind + "/")
            and any(name.endswith(s) for s in suffixes)
        }
        if names:
            found[package] = sorted(names)
    return found


# --- show ----------------------------------------------------------------------------------


class InterfaceTextLine:
    """One line of an interface file and what rosidl_adapter makes of it."""

    def __init__(self, pkg_name: str, msg_name: str, line_text: str) -> None:
        spec = None
        if line_text not in (
            SERVICE_REQUEST_RESPONSE_SEPARATOR,
            ACTION_REQUEST_RESPONSE_SEPARATOR,
        ):
            spec = parse_message_string(
                pkg_name=pkg_name, msg_name=msg_name, message_string=line_text
            )
            if len(spec.fields) > 1:
                raise ValueError("'line_text' must be only one line")
        self._spec = spec
        self._text = line_text

    def __str__(self) -> str:
        return self._text

    @property
    def _field(self) -> Any:
        return self._spec.fields[0] if self._spec and self._spec.fields else None

    @property
    def _constant(self) -> Any:
        return self._spec.constants[0] if self._spec and self._spec.constants else None

    def is_comment(self) -> bool:
        return bool(self._spec and self._spec.annotations["comment"])

    @property
    def trailing_comment(self) -> str | None:
        for item in (self._field, self._constant):
            if item and item.annotations["comment"]:
                return str(item.annotations["comment"][0])
        return None

    @property
    def nested_type(self) -> str | None:
        """`pkg/msg/Name` of a field of message type, None for anything else."""
        field = self._field
        if field is None or "/" not in str(field.type):
            return None
        text = str(field.type)
        if field.type.is_array:
            text = text[: text.find("[")]
        return text.replace("/", "/msg/")


def _interface_lines(interface_identifier: str) -> Iterator[InterfaceTextLine]:
    parts = interface_identifier.split("/")
    if len(parts) != 3:
        raise ValueError(
            f"Invalid name '{interface_identifier}'. Expected three parts separated by '/'"
        )
    pkg_name, _, msg_name = parts
    with open(interface_path(interface_identifier)) as handle:
        for line in handle:
            yield InterfaceTextLine(pkg_name, msg_name, line.rstrip())


def _print_line(line: InterfaceTextLine, show_comments: bool, indent_level: int) -> None:
    text = str(line)
    if not show_comments:
        if not text or line.is_comment():
            return
        comment = line.trailing_comment
        if comment is not None:
            text = text[: text.find(comment) - 1].strip()
    if text:
        print(indent_level * "\t" + text)
    else:
        print()


def show_interface(
    interface_identifier: str,
    show_comments: bool = False,
    show_nested_comments: bool = False,
    indent_level: int = 0,
) -> None:
    """Prints the definition, nested message types expanded after their fields."""
    for line in _interface_lines(interface_identifier):
        _print_line(line, show_comments, indent_level)
        if line.nested_type:
            show_interface(
                line.nested_type,
                show_comments=show_nested_comments,
                show_nested_comments=show_nested_comments,
                indent_level=indent_level + 1,
            )


class _ReadStdinPipe(argparse.Action):
    """`-` reads the type from a pipe (`ros2 topic type /x | ros2 interface show -`)."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: Any, values: Any, option: Any = None
    ) -> None:
        if values == "-":
            if sys.stdin.isatty():
                parser.error("expected stdin pipe")
            values = sys.stdin.readline().strip()
        if not values:
            parser.error("the passed value is empty")
        setattr(namespace, self.dest, values)


def _show(args: argparse.Namespace) -> int:
    try:
        show_interface(
            args.type, show_comments=not args.no_comments, show_nested_comments=args.all_comments
        )
    except (ValueError, LookupError) as e:
        raise RuntimeError(str(e)) from None
    return 0


# --- list ----------------------------------------------------------------------------------

_KINDS = {
    "Messages": ("msg", (".idl", ".msg")),
    "Services": ("srv", (".idl", ".srv")),
    "Actions": ("action", (".idl", ".action")),
}


def _print_kind(title: str) -> None:
    print(f"{title}:")
    kind, suffixes = _KINDS[title]
    found = interfaces_of_kind(kind, suffixes)
    for package in sorted(found):
        for name in found[package]:
            print(f"    {package}/{name}")


def _list(args: argparse.Namespace) -> int:
    chosen = [
        title
        for title, flag in zip(
            _KINDS, (args.only_msgs, args.only_srvs, args.only_actions), strict=True
        )
        if flag
    ]
    for title in chosen or list(_KINDS):
        _print_kind(title)
    return 0


# --- parser --------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> None:
    """`ros2 interface` and its verbs."""
    _, verbs = add_command(subparsers, "interface", "Show information about ROS interfaces")

    p = verbs.add_parser("list", help="List all interface types available")
    p.add_argument(
        "-m", "--only-msgs", action="store_true", help="Print out only the message types"
    )
    p.add_argument(
        "-s", "--only-srvs", action="store_true", help="Print out only the service types"
    )
    p.add_argument(
        "-a", "--only-actions", action="store_true", help="Print out only the action types"
    )
    p.set_defaults(handler=_list)

    p = verbs.add_parser("show", help="Output the interface definition")
    comments = p.add_mutually_exclusive_group()
    comments.add_argument(
        "--all-comments",
        default=False,
        action="store_true",
        help="Show all comments, including for nested interface definitions",
    )
    comments.add_argument(
        "--no-comments",
        default=False,
        action="store_true",
        help="Show no comments or whitespace",
    )
    p.add_argument(
        "type",
        action=_ReadStdinPipe,
        help="Show an interface definition (e.g. 'example_interfaces/msg/String'). Passing '-' "
        "reads the argument from stdin (e.g. 'ros2 topic type /chatter | ros2 interface show "
        "-').",
    )
    p.set_defaults(handler=_show)
