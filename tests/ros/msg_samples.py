"""Build spsp_msgs messages with a distinct value in every field, and turn messages into dicts.

Used by both ends of the round-trip test, so that the publisher and the checker agree on what was
sent without sharing any state but this code.
"""

from __future__ import annotations

import array
import importlib
from itertools import count
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from rosidl_parser import definition as idl

_INTEGER_LIMITS = {
    "octet": 255,
    "char": 127,
    "int8": 127,
    "uint8": 255,
    "int16": 2**15 - 1,
    "uint16": 2**16 - 1,
    "int32": 2**31 - 1,
    "uint32": 2**32 - 1,
    "int64": 2**63 - 1,
    "uint64": 2**64 - 1,
}


def spsp_message_types() -> dict[str, type]:
    """Every message type the installed spsp_msgs package defines, by name."""
    share = Path(get_package_share_directory("spsp_msgs")) / "msg"
    module = importlib.import_module("spsp_msgs.msg")
    return {p.stem: getattr(module, p.stem) for p in sorted(share.glob("*.msg"))}


def _message_class(namespaced: idl.NamespacedType) -> type:
    module = importlib.import_module(".".join(namespaced.namespaces))
    return getattr(module, namespaced.name)


def _sample_value(slot: Any, counter: count) -> Any:
    """A value for one slot that differs from its default and from every other field's value."""
    if isinstance(slot, idl.BasicType):
        k = next(counter)
        name = slot.typename
        if name == "boolean":
            return True  # the default is False
        if name in ("float", "double", "long double"):
            return k + 0.25  # exactly representable in float32
        if name == "octet":
            return bytes([k % 256])
        if name == "char":
            return k % 128
        return (k * 7919) % _INTEGER_LIMITS[name] + 1
    if isinstance(slot, idl.AbstractString):
        return f"value-{next(counter)}"
    if isinstance(slot, idl.NamespacedType):
        return sample_message(_message_class(slot), counter)
    if isinstance(slot, idl.AbstractNestedType):
        size = slot.size if isinstance(slot, idl.Array) else 3
        return [_sample_value(slot.value_type, counter) for _ in range(size)]
    raise TypeError(f"no sample for slot type {slot!r}")


def sample_message(cls: type, counter: count | None = None) -> Any:
    """An instance of `cls` with every field set, recursively, to a distinct non-default value."""
    counter = counter if counter is not None else count(1)
    msg = cls()
    for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
        setattr(msg, name, _sample_value(slot, counter))
    return msg


def message_to_dict(msg: Any) -> Any:
    """A plain, JSON-serializable copy of a message, recursively."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {
            name: message_to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()
        }
    if isinstance(msg, (list, tuple, array.array)) or type(msg).__name__ == "ndarray":
        return [message_to_dict(v) for v in msg]
    if isinstance(msg, bytes):
        return list(msg)
    if hasattr(msg, "item"):  # numpy scalar
        return msg.item()
    return msg
