"""ROS messages as YAML (and CSV), byte for byte what `ros2 topic echo` prints.

ros2cli formats with `rosidl_runtime_py.convert.message_to_yaml`, which is not on PyPI. This
module applies the same rules, so that tools reading echo output see no difference:

- a message becomes a mapping of its fields in `get_fields_and_field_types()` order, nested
  messages recursively; PyYAML dumps it (block style unless flow_style, unlimited width,
  unicode kept), so floats come out as Python's repr (`0.10000000149011612` for a float32 0.1);
- `bytes` become a string of the same code points; numpy scalars become Python numbers;
  arrays, sequences and numpy arrays become lists;
- no_str replaces every string by `<string length: <N>>`; no_arr replaces every array field
  of a message by `<array type: T[N]>`, `<sequence type: T[M], length: L>` or
  `<sequence type: T, length: L>` (only fields of messages: the items of a list are converted
  without their field type, so lists nested in lists are kept, as in rosidl_runtime_py);
- truncate_length cuts strings and bytes longer than it to that many characters plus `...`,
  and lists longer than it to that many items plus one item `...`.

`message_to_csv` is rosidl_runtime_py's for `echo --csv`: every field's value, recursively,
joined by commas (str() of each value; a cut list ends in `...`, a cut string in `...`).
"""

from __future__ import annotations

import array
import sys
from typing import Any

import numpy
import yaml
from rosidl_parser import definition as idl

DEFAULT_TRUNCATE_LENGTH = 128


class _Fields(dict):  # type: ignore[type-arg]
    """A message's fields in definition order: dumped as a mapping without sorting the keys."""


class _Dumper(yaml.Dumper):
    """PyYAML's default dumper plus the in-order mapping, without touching global state."""


def _represent_fields(dumper: yaml.Dumper, data: _Fields) -> yaml.MappingNode:
    items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.MappingNode("tag:yaml.org,2002:map", items)


_Dumper.add_representer(_Fields, _represent_fields)


def _type_name(slot: Any) -> str:
    """The element type as rosidl_runtime_py names it in --no-arr placeholders."""
    if isinstance(slot, idl.BasicType):
        return str(slot.typename)
    if isinstance(slot, idl.AbstractString):
        return "string"
    if isinstance(slot, idl.AbstractWString):
        return "wstring"
    if isinstance(slot, idl.NamedType):
        return str(slot.name)
    if isinstance(slot, idl.NamespacedType):
        return "/".join(slot.namespaced_name())
    return "unknown"


def _array_placeholder(value: Any, slot: Any) -> str:
    element = _type_name(slot.value_type)
    if isinstance(slot, idl.Array):
        return f"<array type: {element}[{slot.size}]>"
    if isinstance(slot, idl.BoundedSequence):
        return f"<sequence type: {element}[{slot.maximum_size}], length: {len(value)}>"
    if isinstance(slot, idl.UnboundedSequence):
        return f"<sequence type: {element}, length: {len(value)}>"
    return "unknown"


def _convert(
    value: Any,
    slot: Any,
    truncate_length: int | None,
    no_arr: bool,
    no_str: bool,
) -> Any:
    """One field value as the plain Python data that the YAML dump is made of."""
    if isinstance(value, bytes):
        if truncate_length is not None and len(value) > truncate_length:
            return "".join(chr(c) for c in value[:truncate_length]) + "..."
        return "".join(chr(c) for c in value)
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        kind = tuple if isinstance(value, tuple) else list
        if no_arr and slot is not None:
            return _array_placeholder(value, slot)
        cut = truncate_length is not None and len(value) > truncate_length
        items = value[:truncate_length] if cut else value
        converted = [_convert(v, None, truncate_length, no_arr, no_str) for v in items]
        return kind([*converted, "..."] if cut else converted)
    if isinstance(value, dict):
        return {
            _convert(k, None, None, False, False): _convert(
                v, None, truncate_length, no_arr, no_str
            )
            for k, v in value.items()
        }
    if isinstance(value, (numpy.number, numpy.bool_)):
        return value.item()
    if isinstance(value, (bool, float, int)):
        return value
    return message_to_fields(value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)


def message_to_fields(
    msg: Any,
    *,
    truncate_length: int | None = None,
    no_arr: bool = False,
    no_str: bool = False,
) -> dict[str, Any]:
    """A message as an ordered mapping of plain values (rosidl's message_to_ordereddict)."""
    fields = _Fields()
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        fields[name] = _convert(getattr(msg, name, None), slot, truncate_length, no_arr, no_str)
    return fields


def message_to_yaml(
    msg: Any,
    *,
    truncate_length: int | None = None,
    no_arr: bool = False,
    no_str: bool = False,
    flow_style: bool = False,
) -> str:
    """A message as YAML text, ending with a newline (rosidl's message_to_yaml)."""
    data = message_to_fields(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.dump(
        data, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style
    )


def _csv_value(
    value: Any, slot: Any, truncate_length: int | None, no_arr: bool, no_str: bool
) -> str:
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        if no_arr and slot is not None:
            return _array_placeholder(value, slot)
        parts = []
        for i, item in enumerate(value):
            if truncate_length is not None and i >= truncate_length:
                parts.append("...")
                break
            parts.append(_csv_value(item, None, truncate_length, no_arr, no_str))
        return ",".join(parts)
    if isinstance(value, (bool, bytes, float, int, str, numpy.number)):
        if no_str and isinstance(value, str):
            value = f"<string length: <{len(value)}>>"
        elif (
            isinstance(value, (bytes, str))
            and truncate_length is not None
            and (len(value) > truncate_length)
        ):
            value = value[:truncate_length] + (b"..." if isinstance(value, bytes) else "...")
        return str(value)
    return message_to_csv(value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)


def message_to_csv(
    msg: Any, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False
) -> str:
    """A message as one line of comma-separated values (rosidl's message_to_csv)."""
    return ",".join(
        _csv_value(getattr(msg, name), slot, truncate_length, no_arr, no_str)
        for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True)
    )


def split_field_path(field: str) -> list[str]:
    """`a.b.c` as its parts; ros2cli's error for a path with none."""
    parts = [p for p in field.split(".") if p]
    if not parts:
        raise RuntimeError(f"Invalid field value '{field}'")
    return parts


def select_field(msg: Any, path: list[str]) -> Any:
    """The sub-field of `msg` that `--field a.b` names, with ros2cli's error when it is not one."""
    value = msg
    for part in path:
        try:
            value = getattr(value, part)
        except AttributeError as ex:
            raise RuntimeError(f"Invalid field '{'.'.join(path)}': {ex}") from None
    return value


def echo_text(
    msg: Any,
    *,
    field: list[str] | None = None,
    truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
    no_arr: bool = False,
    no_str: bool = False,
    flow_style: bool = False,
) -> str:
    """What `ros2 topic echo` prints for one message, the closing `---` line included.

    A field that is not a message (a number, a list, raw bytes) prints as Python's str() of it,
    as ros2cli does.
    """
    value = select_field(msg, field) if field else msg
    if not hasattr(value, "get_fields_and_field_types"):
        return f"{value}\n---\n"
    text = message_to_yaml(
        value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str, flow_style=flow_style
    )
    return text + "---\n"
