"""Read and write serialized ROS 2 messages as dicts, without building rclpy message objects.

rclpy turns a serialized message into Python message objects field by field: 0.4 ms for a
RobotStateArray of 24 robots, every tick in every policy process. A node that subscribes with
`raw=True` gets the bytes instead, and `Publisher.publish(bytes)` sends bytes as they are;
`Codec(msg_type)` reads and writes those bytes. It generates, once per message class, straight-line
Python for that class (as `collections.namedtuple` once did with exec): runs of consecutive
fixed-size fields, nested messages included, are one `struct.Struct` each, numeric sequences one
`numpy.frombuffer` copy each.

Values: a message is a dict by field name (nested messages nested dicts, sequences of messages
lists of dicts); numeric sequences and arrays are writable numpy arrays of the field's dtype (bool
and byte sequences too: bool and uint8; consecutive float32 sequences are views of one copy),
strings str, a byte field bytes of length 1 (as in rclpy). `encode` takes the same, or lists or
arrays of any dtype for sequences; a missing field takes the message's default (unknown keys are
not looked at). NaN and infinite floats pass through both ways.

Wire format (XCDR1, what rmw_fastrtps_cpp reads and writes): the 4-byte encapsulation header
(00 01 00 00 little-endian; 00 00 big-endian is read too), then each primitive aligned to its
size (8 at most) from the start of the payload after that header; a string is a uint32 length
that counts its NUL, the UTF-8 bytes and the NUL; a sequence is a uint32 count and its elements;
a nested message adds no alignment of its own; the elements of an empty sequence are not aligned
(Fast CDR's rule: the next field follows the count); a message without fields is one zero byte.
Bytes after the message are ignored (rmw_fastrtps_cpp's serialize_message leaves some).

Malformed bytes raise `CdrError` (a ValueError) naming the message type, the field and the byte
offset; nothing is allocated from a length the buffer cannot hold. Types the codec cannot handle
(wide strings, char, long double) are refused when the codec is built, naming the field.

    python -m spsp_ros.cdr spsp_msgs/msg/SemanticVector   # print the code generated for a type

Over 400 lines: the type model, the layout of aligned runs and the two code writers (decode,
encode) share every detail of the wire format and read best side by side.
"""

from __future__ import annotations

import importlib
import linecache
import struct
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cache
from typing import Any

import numpy as np
from rclpy.serialization import serialize_message
from rosidl_parser import definition as idl

__all__ = ["CdrError", "Codec", "UnsupportedTypeError"]


class CdrError(ValueError):
    """Bytes that are not a valid serialized message of the type, or values that cannot be one."""


class UnsupportedTypeError(TypeError):
    """A message type with a field the codec cannot read or write."""


class _Invalid(ValueError):
    """Raised by generated code on a check that fails; the failure handler adds where."""


# --- the type model ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Prim:
    name: str  # as a .msg file names it
    code: str  # struct format character
    dtype: str  # numpy dtype, without byte order

    @property
    def size(self) -> int:
        return struct.calcsize(self.code)


_PRIMS = {
    "boolean": _Prim("bool", "?", "?"),
    "octet": _Prim("byte", "c", "u1"),
    "int8": _Prim("int8", "b", "i1"),
    "uint8": _Prim("uint8", "B", "u1"),
    "int16": _Prim("int16", "h", "i2"),
    "uint16": _Prim("uint16", "H", "u2"),
    "int32": _Prim("int32", "i", "i4"),
    "uint32": _Prim("uint32", "I", "u4"),
    "int64": _Prim("int64", "q", "i8"),
    "uint64": _Prim("uint64", "Q", "u8"),
    "float": _Prim("float32", "f", "f4"),
    "double": _Prim("float64", "d", "f8"),
}
for _idl_name, _name in [
    ("short", "int16"),
    ("unsigned short", "uint16"),
    ("long", "int32"),
    ("unsigned long", "uint32"),
    ("long long", "int64"),
    ("unsigned long long", "uint64"),
]:
    _PRIMS[_idl_name] = _PRIMS[_name]
_U8, _U32 = _PRIMS["uint8"], _PRIMS["uint32"]
_REFUSED = {
    "char": "char (rclpy's Python and C sides disagree on its type)",
    "wchar": "wchar (wide characters)",
    "long double": "long double (no fixed wire size)",
}


@dataclass(frozen=True)
class _Text:
    bound: int | None


@dataclass(frozen=True)
class _Message:
    cls: type
    fields: tuple[tuple[str, Any], ...]  # (name, _Prim | _Text | _Message | _Seq)


@dataclass(frozen=True)
class _Seq:
    item: _Prim | _Text | _Message
    bound: int | None = None  # a bounded sequence's maximum length
    size: int | None = None  # a fixed array's length (no count on the wire)


def type_name(cls: type) -> str:
    """`pkg/msg/Name` of a generated message class."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def _message_class(namespaced: idl.NamespacedType) -> type:
    return getattr(importlib.import_module(".".join(namespaced.namespaces)), namespaced.name)


def _kind(slot: Any, where: str) -> Any:
    if isinstance(slot, idl.BasicType):
        if slot.typename in _REFUSED:
            raise UnsupportedTypeError(f"{where}: {_REFUSED[slot.typename]} is not supported")
        return _PRIMS[slot.typename]
    if isinstance(slot, idl.AbstractWString):
        raise UnsupportedTypeError(f"{where}: wstring (wide strings) is not supported")
    if isinstance(slot, idl.AbstractString):
        return _Text(slot.maximum_size if isinstance(slot, idl.BoundedString) else None)
    if isinstance(slot, idl.NamespacedType):
        return _message(_message_class(slot), where)
    if isinstance(slot, idl.AbstractNestedType):
        item = _kind(slot.value_type, f"{where}[]")
        if isinstance(slot, idl.Array):
            return _Seq(item, size=slot.size)
        if isinstance(slot, idl.BoundedSequence):
            return _Seq(item, bound=slot.maximum_size)
        return _Seq(item)
    raise UnsupportedTypeError(f"{where}: {type(slot).__name__} is not supported")


def _message(cls: type, where: str | None = None) -> _Message:
    where = where or type_name(cls)
    names = cls.get_fields_and_field_types()
    fields = tuple(
        (name, _kind(slot, f"{where}.{name}"))
        for name, slot in zip(names, cls.SLOT_TYPES, strict=True)
    )
    return _Message(cls, fields)


def _min_size(kind: Any) -> int:
    """The fewest bytes a value of `kind` takes (padding left out): a count's sanity bound."""
    if isinstance(kind, _Prim):
        return kind.size
    if isinstance(kind, _Text):
        return 4
    if isinstance(kind, _Message):
        return sum(_min_size(k) for _, k in kind.fields) or 1
    return 4 if kind.size is None else kind.size * _min_size(kind.item)


# --- the layout: what is read where, and what the alignment is known to be ---------------------
#
# `phases` is the set of values the payload offset can have modulo 8 at a point of the message: {0}
# at its start, all eight after a string. Where it is one value, every padding is known when the
# code is generated; where not, a run picks its Struct by the offset at run time (`_T[o & 7]`).

_ALL = frozenset(range(8))


def _align(q: int, size: int) -> int:
    return q + (-q % size)


@dataclass(frozen=True)
class _Item:
    path: tuple[str, ...]  # field names from the scope's message
    prim: _Prim
    role: str  # "value"; "length" of the string or "count" of the sequence that follows; "dummy"


@dataclass(frozen=True)
class _Run:
    """Consecutive fixed-size values: one Struct per possible start phase."""

    items: tuple[_Item, ...]
    phases: frozenset[int]

    def layout(self, q: int) -> tuple[str, int]:
        """The struct format (byte order left out) from payload phase q, and its size."""
        fmt, start = "", q
        for item in self.items:
            pad = -q % item.prim.size
            fmt += "x" * pad + item.prim.code
            q += pad + item.prim.size
        return fmt, q - start

    @property
    def static(self) -> bool:
        return len({self.layout(q)[0] for q in self.phases}) == 1

    @property
    def ends(self) -> frozenset[int]:
        return frozenset((q + self.layout(q)[1]) % 8 for q in self.phases)


@dataclass(frozen=True)
class _Chars:
    """A string's bytes and NUL, after its length."""

    path: tuple[str, ...]
    bound: int | None


@dataclass(frozen=True)
class _Block:
    """The elements of a sequence or array of primitives: one numpy array."""

    path: tuple[str, ...]
    prim: _Prim
    bound: int | None
    size: int | None
    phases: frozenset[int]

    @property
    def pads(self) -> frozenset[int]:
        return frozenset(-q % self.prim.size for q in self.phases)

    @property
    def ends(self) -> frozenset[int]:
        s = self.prim.size
        if self.size is not None:
            return frozenset((_align(q, s) + self.size * s) % 8 for q in self.phases)
        after = {(_align(q, s) + k * s) % 8 for q in self.phases for k in range(1, 9)}
        return self.phases | after  # an empty sequence is not aligned


@dataclass(frozen=True)
class _Loop:
    """The elements of a sequence or array of strings or messages."""

    path: tuple[str, ...]
    seq: _Seq
    body: tuple[Any, ...]  # the layout of one element
    ends: frozenset[int]


class _Layout:
    """Walks a message's fields in wire order, collecting runs, strings, blocks and loops."""

    def __init__(self, phases: frozenset[int]) -> None:
        self.ops: list[Any] = []
        self.items: list[_Item] = []
        self.phases = phases

    def flush(self) -> None:
        if self.items:
            run = _Run(tuple(self.items), self.phases)
            self.ops.append(run)
            self.phases, self.items = run.ends, []

    def message(self, kind: _Message, prefix: tuple[str, ...]) -> None:
        if not kind.fields:
            name = idl.EMPTY_STRUCTURE_REQUIRED_MEMBER_NAME
            self.items.append(_Item((*prefix, name), _U8, "dummy"))
        for name, sub in kind.fields:
            path = (*prefix, name)
            if isinstance(sub, _Prim):
                self.items.append(_Item(path, sub, "value"))
            elif isinstance(sub, _Text):
                self.text(path, sub)
            elif isinstance(sub, _Message):
                self.message(sub, path)
            else:
                self.sequence(path, sub)

    def text(self, path: tuple[str, ...], kind: _Text) -> None:
        self.items.append(_Item(path, _U32, "length"))
        self.flush()
        self.ops.append(_Chars(path, kind.bound))
        self.phases = _ALL

    def sequence(self, path: tuple[str, ...], seq: _Seq) -> None:
        if seq.size is None:
            self.items.append(_Item(path, _U32, "count"))
        self.flush()
        if isinstance(seq.item, _Prim):
            block = _Block(path, seq.item, seq.bound, seq.size, self.phases)
            self.ops.append(block)
            self.phases = block.ends
            return
        start = self.phases  # the phases an element can start at: a fixed point over elements
        while True:
            element = _Layout(start)
            if isinstance(seq.item, _Text):
                element.text((), seq.item)
            else:
                element.message(seq.item, ())
            element.flush()
            if element.phases <= start:
                break
            start |= element.phases
        ends = element.phases if seq.size else self.phases | element.phases
        self.ops.append(_Loop(path, seq, tuple(element.ops), ends))
        self.phases = ends


def _block_group(ops: tuple[Any, ...], index: int) -> list[Any]:
    """The sequences of one 4-byte type from ops[index] on that only their counts separate, with
    the count runs between them."""
    first = ops[index]
    if not (isinstance(first, _Block) and first.prim.size == 4 and first.size is None):
        return []
    group = [first]
    while index + 2 < len(ops):
        count, block = ops[index + 1], ops[index + 2]
        if not (
            isinstance(count, _Run)
            and len(count.items) == 1
            and count.items[0].role == "count"
            and isinstance(block, _Block)
            and block.prim == first.prim
            and block.size is None
        ):
            break
        group += [count, block]
        index += 2
    return group


def _layout(kind: _Message) -> tuple[Any, ...]:
    layout = _Layout(frozenset({0}))
    layout.message(kind, ())
    layout.flush()
    return tuple(layout.ops)


# --- what failure handlers need to know of each step of the generated code ---------------------


@dataclass(frozen=True)
class _Step:
    kind: str  # "header", "run", "chars", "block", "loop"
    where: str  # the field, `{i3}` standing for a loop's index
    items: tuple[tuple[str, _Prim, str], ...] = ()  # a run's fields: where, type, variable
    var: str = ""  # decode: the variable of the length or count
    prim: _Prim | None = None
    holders: tuple[tuple[str, str], ...] = ()  # encode: the dicts read, outermost first
    advanced: bool = False  # decode: a block whose elements are copied after later blocks


def _where(label: str, path: tuple[str, ...], role: str = "value") -> str:
    text = ".".join(p for p in (label, ".".join(path)) if p) or "the message"
    return text + {"length": " (length)", "count": " (count)"}.get(role, "")


def _decode_failure(
    type_name: str, steps: list[_Step], f: int, o: int, buf: Any, loc: dict, exc: Exception
) -> CdrError:
    """The CdrError for an exception in generated decode code: the step says what was read."""
    step, size = steps[f], len(buf)
    if step.kind == "run" and o > size and steps[f - 1].advanced:
        step = steps[f - 1]  # the elements before this count ran past the end
    where, at = step.where.format_map(loc), o
    if size < 4 or step.kind == "header":
        where, at = "the encapsulation header", 0
        detail = f"the message is {size} bytes, shorter than its 4-byte encapsulation header"
    elif isinstance(exc, _Invalid):
        detail = str(exc)
    elif step.kind == "run":
        detail, q = f"{type(exc).__name__}: {exc}", o - 4
        for item_where, prim, *_ in step.items:
            q = _align(q, prim.size)
            if q + 4 + prim.size > size:
                where, at = item_where.format_map(loc), q + 4
                detail = (
                    f"truncated: a {prim.name} needs {prim.size} bytes, {max(size - at, 0)} left"
                )
                break
            q += prim.size
    elif step.kind == "chars" and isinstance(exc, UnicodeDecodeError):
        detail = f"the string is not UTF-8 ({exc.reason} at byte {o + exc.start})"
    elif step.kind == "chars":
        n = loc[step.var]
        detail = f"truncated: a string of {n} bytes (NUL included), {size - o} left"
    elif step.kind == "block" and step.prim is not None:
        n = int(loc.get(step.var, step.var))
        need = n * step.prim.size
        at = o - need if step.advanced else o
        detail = f"truncated: {n} {step.prim.name} take {need} bytes, {max(size - at, 0)} left"
    else:
        detail = f"{type(exc).__name__}: {exc}"
    return CdrError(f"cannot decode {type_name}: {where} at byte {at}: {detail}")


def _encode_failure(
    type_name: str, steps: list[_Step], f: int, loc: dict, exc: Exception
) -> CdrError:
    """The CdrError for an exception in generated encode code, naming the field at fault."""
    step = steps[f]
    where, detail = step.where.format_map(loc), None
    for var, holder_where in step.holders:
        if var in loc and not isinstance(loc[var], Mapping):
            got = type(loc[var]).__name__
            where, detail = holder_where.format_map(loc), f"a message must be a dict, not {got}"
            break
    if detail is None and step.kind == "run":
        for item_where, prim, var in step.items:
            try:
                struct.pack("<" + prim.code, loc[var])
            except (struct.error, OverflowError, TypeError) as bad:
                where = item_where.format_map(loc)
                detail = f"{loc[var]!r} is not a {prim.name} ({bad})"
                break
            except KeyError:
                break  # not fetched yet: the failure came before
    if detail is None:
        detail = str(exc) if isinstance(exc, _Invalid) else f"{type(exc).__name__}: {exc}"
    return CdrError(f"cannot encode {type_name}: {where}: {detail}")


def _array(value: Any, dtype: np.dtype) -> np.ndarray:
    """`value` as a 1-D contiguous array of `dtype` (the wire's byte order), out of a list, any
    array, or bytes for bytes fields. Integers out of range are refused (a numpy cast would wrap
    them), as are finite floats beyond float32."""
    if isinstance(value, (bytes, bytearray, memoryview)) and dtype.itemsize == 1:
        value = np.frombuffer(value, np.uint8)
    elif isinstance(value, list) and value and isinstance(value[0], bytes):
        value = np.frombuffer(b"".join(value), np.uint8)  # rclpy's byte[]: bytes of length 1
    got = np.asarray(value)
    if got.ndim != 1:
        raise _Invalid(f"expected a sequence, got an array of shape {got.shape}")
    if got.dtype == dtype:
        return np.ascontiguousarray(got)
    allowed = {"b": "b", "f": "biuf"}.get(dtype.kind, "biu")
    if got.size and got.dtype.kind not in allowed:
        raise _Invalid(f"expected {dtype.name} values, got {got.dtype.name}")
    if dtype.kind in "iu" and got.size:
        info = np.iinfo(dtype)
        low, high = int(got.min()), int(got.max())
        if low < info.min or high > info.max:
            raise _Invalid(
                f"{low if low < info.min else high} is out of the range of {dtype.name}"
            )
    try:
        with np.errstate(over="raise"):
            return np.ascontiguousarray(got.astype(dtype))
    except FloatingPointError:
        raise _Invalid(f"a value is beyond the range of {dtype.name}") from None


def _literal(value: Any) -> str | None:
    """Python source for a default value, where it is a plain literal."""
    if isinstance(value, bool | int | str | bytes) or (
        isinstance(value, float) and np.isfinite(value)
    ):
        return repr(value)
    return None


# --- code generation ----------------------------------------------------------------------------


class _Writer:
    """Lines of one generated function, and the constants they name."""

    arg = ""  # the function's argument

    def __init__(self, kind: _Message, order: str) -> None:
        self.kind, self.order = kind, order
        self.type_name = type_name(kind.cls)
        self.lines: list[str] = []
        self.ns: dict[str, Any] = {
            "_Invalid": _Invalid,
            "CdrError": CdrError,
            "struct_error": struct.error,
            "_fb": np.frombuffer,
            "_ndarray": np.ndarray,
            "_array": _array,
            "_Z": tuple(bytes(p) for p in range(8)),
        }
        self.steps = [_Step("header", "the encapsulation header")]
        self._count = 0
        self._consts: dict[Any, str] = {}

    def fresh(self) -> int:
        self._count += 1
        return self._count

    def number(self, names: dict[tuple[str, ...], int], path: tuple[str, ...]) -> int:
        """The number of the variables of the field at `path` in a scope (n3, v3, x3, ...)."""
        if path not in names:
            names[path] = self.fresh()
        return names[path]

    def add(self, depth: int, text: str) -> None:
        self.lines.append("    " * depth + text)

    def step(self, depth: int, step: _Step) -> int:
        """Number a step of the code: `f` tells a failure handler where it failed."""
        self.steps.append(step)
        self.add(depth, f"f = {len(self.steps) - 1}  # {step.where}")
        return len(self.steps) - 1

    def check(self, depth: int, condition: str, message: str) -> None:
        """Raise `message` (an f-string's body) where `condition` holds."""
        self.add(depth, f'if {condition}: raise _Invalid(f"{message}")')

    def bounds(self, depth: int, n: str, bound: int | None, size: int | None = None) -> None:
        """Check a count against a bounded sequence's bound or a fixed array's length."""
        if bound is not None:
            self.check(depth, f"{n} > {bound}", f"{{{n}}} elements, over the bound of {bound}")
        if size is not None:
            self.check(depth, f"{n} != {size}", f"{{{n}}} elements, the array has {size}")

    def string_bound(self, depth: int, n: str, bound: int | None) -> None:
        if bound is not None:
            message = f"a string of {{{n} - 1}} bytes, over its bound of {bound}"
            self.check(depth, f"{n} > {bound + 1}", message)

    def const(self, value: Any, prefix: str, key: Any = None) -> str:
        """A module-level name for `value` in the generated code (`key`: reuse for equal keys)."""
        if key is not None and (prefix, key) in self._consts:
            return self._consts[prefix, key]
        name = f"{prefix}{len(self.ns)}"
        self.ns[name] = value
        if key is not None:
            self._consts[prefix, key] = name
        return name

    def struct_of(self, run: _Run) -> tuple[str, str]:
        """The Struct (or table of Structs by `o & 7`) of a run, and the source for its size."""
        if run.static:
            fmt = self.order + run.layout(min(run.phases))[0]
            return self.const(struct.Struct(fmt), "_S", fmt), str(struct.calcsize(fmt))
        # buffer offset o is payload offset + 4: entry o & 7 holds payload phase (o - 4) & 7
        fmts = tuple(self.order + run.layout((i - 4) % 8)[0] for i in range(8))
        table = tuple(struct.Struct(fmt) for fmt in fmts)
        return self.const(table, "_T", fmts), ""

    def dtype(self, prim: _Prim, order: str) -> str:
        dtype = np.dtype(prim.dtype if prim.size == 1 else order + prim.dtype)
        return self.const(dtype, "_dt", dtype.str)

    def run_where(self, run: _Run, label: str) -> str:
        first, last = run.items[0], run.items[-1]
        where = _where(label, first.path, first.role)
        return where if first is last else f"{where} .. {_where(label, last.path, last.role)}"

    def source(self, name: str) -> str:
        return "\n".join([f"def {name}({self.arg}):", *self.lines, ""])


class _DecodeWriter(_Writer):
    arg = "buf"

    def function(self) -> str:
        header = "1" if self.order == "<" else "0"
        self.add(1, "f = 0; o = 4")
        self.add(1, "try:")
        self.add(2, f"if buf.__class__ is not bytes or buf[0] or buf[1] != {header}:")
        self.add(3, "return _other(buf)  # another encapsulation, or not bytes")
        names: dict[tuple[str, ...], int] = {}
        self.ops(_layout(self.kind), 2, "", names)
        self.add(2, "return " + self.dict_of(self.kind, (), names, 2))
        self.add(1, "except CdrError:")
        self.add(2, "raise")
        self.add(1, "except (struct_error, ValueError, IndexError) as e:")
        self.add(2, "raise _failed(f, o, buf, locals(), e) from e")
        return self.source("decode")

    def dict_of(self, kind: _Message, prefix: tuple[str, ...], names: dict, depth: int) -> str:
        parts = []
        for name, sub in kind.fields:
            path = (*prefix, name)
            value = (
                self.dict_of(sub, path, names, -1)
                if isinstance(sub, _Message)
                else f"v{names[path]}"
            )
            parts.append(f"{name!r}: {value}")
        if depth < 0 or len(parts) < 3:
            return "{" + ", ".join(parts) + "}"
        indent = "\n" + "    " * (depth + 1)
        return "{" + indent + ("," + indent).join(parts) + ",\n" + "    " * depth + "}"

    def ops(self, ops: tuple[Any, ...], depth: int, label: str, names: dict) -> None:
        index = 0
        while index < len(ops):
            op, group = ops[index], _block_group(ops, index)
            index += max(1, len(group))
            if len(group) > 1:
                self.blocks(group, depth, label, names)
            elif isinstance(op, _Run):
                self.run(op, depth, label, names)
            elif isinstance(op, _Chars):
                self.chars(op, depth, label, self.number(names, op.path))
            elif isinstance(op, _Block):
                self.block(op, depth, label, self.number(names, op.path))
            else:
                self.loop(op, depth, label, self.number(names, op.path))

    def run(self, run: _Run, depth: int, label: str, names: dict) -> None:
        targets, items = [], []
        for item in run.items:
            if item.role == "dummy":
                targets.append("_")
            else:
                k = self.number(names, item.path)
                targets.append(("v" if item.role == "value" else "n") + str(k))
            items.append((_where(label, item.path, item.role), item.prim, ""))
        self.step(depth, _Step("run", self.run_where(run, label), tuple(items)))
        lhs = ", ".join(targets) + ("," if len(targets) == 1 else "")
        name, size = self.struct_of(run)
        if size:
            self.add(depth, f"{lhs} = {name}.unpack_from(buf, o); o += {size}")
        else:
            self.add(depth, f"s = {name}[o & 7]; {lhs} = s.unpack_from(buf, o); o += s.size")

    def chars(self, op: _Chars, depth: int, label: str, k: int) -> None:
        n = f"n{k}"
        self.step(depth, _Step("chars", _where(label, op.path), var=n))
        self.string_bound(depth, n, op.bound)
        self.check(depth, f"{n} and buf[o + {n} - 1]", "no NUL ends the string")
        self.add(depth, f"v{k} = buf[o:o + {n} - 1].decode(); o += {n}")

    def block(self, op: _Block, depth: int, label: str, k: int) -> None:
        n = f"n{k}" if op.size is None else str(op.size)
        size = op.prim.size
        self.step(depth, _Step("block", _where(label, op.path), var=n, prim=op.prim))
        self.bounds(depth, n, op.bound)
        when = f"if {n}: " if op.size is None else ""
        pads = op.pads
        if len(pads) > 1:
            self.add(depth, f"{when}o += (4 - o) & {size - 1}  # align the elements")
        elif pads != {0}:
            self.add(depth, f"{when}o += {min(pads)}  # align the elements")
        if op.prim.code == "?":
            value = f"_fb(buf, {self.dtype(_U8, '<')}, {n}, o) != 0"
        elif self.order == "<" or size == 1:
            value = f"_fb(buf, {self.dtype(op.prim, '<')}, {n}, o).copy()"
        else:
            native = self.dtype(op.prim, "=")
            value = f"_fb(buf, {self.dtype(op.prim, '>')}, {n}, o).astype({native})"
        self.add(depth, f"v{k} = {value}; o += {size} * {n}")

    def blocks(self, group: list[Any], depth: int, label: str, names: dict) -> None:
        """Sequences of one 4-byte type with only their counts between them: one numpy copy
        for all, a view of it for each (one copy costs about as much as four views)."""
        blocks = group[::2]
        first, prim = self.number(names, blocks[0].path), blocks[0].prim
        for index, block in enumerate(blocks):
            if index:
                self.run(group[2 * index - 1], depth, label, names)
            k = self.number(names, block.path)
            step = _Step("block", _where(label, block.path), var=f"n{k}", prim=prim, advanced=True)
            self.step(depth, step)
            self.bounds(depth, f"n{k}", block.bound)
            start = f"b{first} = o; " if not index else ""
            self.add(depth, f"{start}o += 4 * n{k}  # copied below")
        w, b = f"w{first}", f"b{first}"
        read = f"_fb(buf, {self.dtype(prim, self.order)}, (o - {b}) >> 2, {b})"
        native = ".copy()" if self.order == "<" else f".astype({self.dtype(prim, '=')})"
        self.add(depth, f"{w} = {read}{native}")
        for index, block in enumerate(blocks):
            n = f"n{names[block.path]}"
            view = f"{w}[:{n}]" if not index else f"{w}[c:c + {n}]"
            more = f"c = {n} + 1" if not index else f"c += {n} + 1"
            last = index == len(blocks) - 1
            self.add(depth, f"v{names[block.path]} = {view}" + ("" if last else f"; {more}"))

    def loop(self, op: _Loop, depth: int, label: str, k: int) -> None:
        seq, n = op.seq, f"n{k}" if op.seq.size is None else str(op.seq.size)
        where = _where(label, op.path)
        self.step(depth, _Step("loop", where, var=n))
        self.bounds(depth, n, seq.bound)
        if seq.size is None:  # refused before a loop of billions starts
            least = _min_size(seq.item)
            self.check(
                depth,
                f"{n} * {least} > len(buf) - o",
                f"truncated, or a bad count: {{{n}}} elements take at least {{{n} * {least}}} "
                "bytes, {len(buf) - o} left",
            )
        self.add(depth, f"v{k} = []; ap{k} = v{k}.append")
        self.add(depth, f"for i{k} in range({n}):")
        inner: dict[tuple[str, ...], int] = {}
        self.ops(op.body, depth + 1, f"{where}[{{i{k}}}]", inner)
        if isinstance(seq.item, _Message):
            self.add(depth + 1, f"ap{k}({self.dict_of(seq.item, (), inner, depth + 1)})")
        else:
            self.add(depth + 1, f"ap{k}(v{inner[()]})")


@dataclass
class _Scope:
    """Where encode code reads its values: the dict of a message, or a loop's element."""

    label: str
    root: str  # the variable holding the scope's dict (or string)
    defaults: Any  # the default values of that message
    names: dict[tuple[str, ...], int] = field(default_factory=dict)
    dicts: dict[tuple[str, ...], str] = field(default_factory=dict)
    prepared: dict[int, int] = field(default_factory=dict)  # id(op) -> its variable number

    def holders(self, path: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
        """The variables of the dicts `path` is read through, outermost first, with their where."""
        prefixes = [path[:i] for i in range(len(path))]
        return tuple(
            (self.dicts[p] if p else self.root, _where(self.label, p))
            for p in prefixes
            if not p or p in self.dicts
        )


class _EncodeWriter(_Writer):
    arg = "m"

    def function(self) -> str:
        self.add(1, "f = 0; o = 4; t = [b'\\x00\\x01\\x00\\x00']")
        self.add(1, "try:")
        scope = _Scope("", "m", _default_values(self.kind.cls))
        self.ops(_layout(self.kind), 2, scope)
        self.add(2, "return b''.join(t)")
        self.add(1, "except CdrError:")
        self.add(2, "raise")
        failures = "struct_error, ValueError, TypeError, AttributeError, OverflowError"
        self.add(1, f"except ({failures}) as e:")
        self.add(2, "raise _failed(f, locals(), e) from e")
        return self.source("encode")

    def dict_var(self, scope: _Scope, prefix: tuple[str, ...], depth: int) -> str:
        """The variable holding the dict of the nested message at `prefix` (fetched once)."""
        if not prefix:
            return scope.root
        if prefix not in scope.dicts:
            parent = self.dict_var(scope, prefix[:-1], depth)
            default = self.const(_at(scope.defaults, prefix), "_D")
            var = scope.dicts[prefix] = f"d{self.fresh()}"
            self.add(depth, f"{var} = {parent}.get({prefix[-1]!r}, {default})")
        return scope.dicts[prefix]

    def value(self, scope: _Scope, path: tuple[str, ...], depth: int) -> str:
        """Source for the value at `path`, the field's default where the dict lacks it."""
        if not path:
            return scope.root
        default = _at(scope.defaults, path)
        if isinstance(default, np.ndarray):
            default = default.copy()
            default.flags.writeable = False
        elif isinstance(default, list):
            default = tuple(default)
        literal = _literal(default) or self.const(default, "_K")
        return f"{self.dict_var(scope, path[:-1], depth)}.get({path[-1]!r}, {literal})"

    def ops(self, ops: tuple[Any, ...], depth: int, scope: _Scope) -> None:
        for index, op in enumerate(ops):
            if isinstance(op, _Run):
                if op.items[-1].role in ("length", "count"):
                    self.prepare(ops[index + 1], depth, scope)
                self.run(op, depth, scope)
            else:
                if id(op) not in scope.prepared:
                    self.prepare(op, depth, scope)  # a fixed array: no count before it
                self.finish(op, depth, scope)

    def prepare(self, op: Any, depth: int, scope: _Scope) -> None:
        """Fetch and check the value of a string or sequence: the run before it writes its size."""
        k = scope.prepared[id(op)] = self.number(scope.names, op.path)
        kind = {_Chars: "chars", _Block: "block", _Loop: "loop"}[type(op)]
        index = self.step(depth, _Step(kind, _where(scope.label, op.path)))
        x, n = f"x{k}", f"n{k}"
        self.add(depth, f"{x} = {self.value(scope, op.path, depth)}")
        self.steps[index] = replace(self.steps[index], holders=scope.holders(op.path))
        if isinstance(op, _Chars):
            self.add(depth, f"{x} = {x}.encode() + b'\\x00'; {n} = len({x})")
            self.string_bound(depth, n, op.bound)
            return
        if isinstance(op, _Block):
            dtype = self.dtype(op.prim, "<")
            self.add(
                depth,
                f"if {x}.__class__ is not _ndarray or {x}.dtype is not {dtype} or {x}.ndim != 1: "
                f"{x} = _array({x}, {dtype})",
            )
            bound, size = op.bound, op.size
        else:
            bound, size = op.seq.bound, op.seq.size
        self.add(depth, f"{n} = len({x})")
        self.bounds(depth, n, bound, size)

    def run(self, run: _Run, depth: int, scope: _Scope) -> None:
        index = self.step(depth, _Step("run", self.run_where(run, scope.label)))
        items, args = [], []
        for item in run.items:
            if item.role == "dummy":
                args.append("0")
                continue
            if item.role == "value":
                var = f"v{self.fresh()}"
                self.add(depth, f"{var} = {self.value(scope, item.path, depth)}")
            else:
                var = f"n{scope.names[item.path]}"
            items.append((_where(scope.label, item.path, item.role), item.prim, var))
            args.append(var)
        holders = tuple(dict.fromkeys(h for i in run.items for h in scope.holders(i.path)))
        self.steps[index] = replace(self.steps[index], items=tuple(items), holders=holders)
        name, size = self.struct_of(run)
        packed = ", ".join(args)
        if size:
            self.add(depth, f"t.append({name}.pack({packed})); o += {size}")
        else:
            self.add(depth, f"s = {name}[o & 7]; t.append(s.pack({packed})); o += s.size")

    def finish(self, op: Any, depth: int, scope: _Scope) -> None:
        """Write a string's or sequence's data (its size went out with the run before it)."""
        k = scope.prepared[id(op)]
        x, n = f"x{k}", f"n{k}"
        if isinstance(op, _Chars):
            self.add(depth, f"t.append({x}); o += {n}")
        elif isinstance(op, _Block):
            size = op.prim.size
            when = f"if {n}: " if op.size is None else ""
            pads = op.pads
            if len(pads) > 1:
                self.add(depth, f"{when}p = (4 - o) & {size - 1}; t.append(_Z[p]); o += p")
            elif pads != {0}:
                pad = min(pads)
                self.add(depth, f"{when}t.append({bytes(pad)!r}); o += {pad}")
            self.add(depth, f"t.append({x}.tobytes()); o += {size} * {n}")
        else:
            where = _where(scope.label, op.path)
            item = op.seq.item
            defaults = _default_values(item.cls) if isinstance(item, _Message) else ""
            inner = _Scope(f"{where}[{{i{k}}}]", f"e{k}", defaults)
            self.add(depth, f"for i{k}, e{k} in enumerate({x}):")
            self.ops(op.body, depth + 1, inner)


def _at(values: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        values = values[name]
    return values


# --- compiled codecs, once per class ----------------------------------------------------------


def _compile(writer: _Writer, name: str, **bound: Any) -> tuple[Callable, str]:
    source = writer.function()
    filename = f"<cdr {name} {writer.type_name}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    ns = dict(writer.ns, **bound)
    exec(compile(source, filename, "exec"), ns)
    return ns[name], source


@cache
def _decoder(cls: type, order: str = "<") -> tuple[Callable[[Any], dict], str]:
    """The generated decode function of `cls` for one byte order, and its source."""
    writer = _DecodeWriter(_message(cls), order)
    name = writer.type_name

    def failed(f: int, o: int, buf: Any, loc: dict, exc: Exception) -> CdrError:
        return _decode_failure(name, writer.steps, f, o, buf, loc, exc)

    def other(buf: Any) -> dict:
        if buf.__class__ is not bytes:  # bytearray, memoryview, a bytes subclass: copied once
            try:
                data = bytes(memoryview(buf))
            except TypeError:
                raise TypeError(
                    f"decode {name}: expected bytes, got {type(buf).__name__}"
                ) from None
            return _decoder(cls)[0](data)
        if len(buf) < 4:
            raise CdrError(
                f"cannot decode {name}: the message is {len(buf)} bytes, shorter than its 4-byte "
                "encapsulation header"
            )
        if buf[0] == 0 and buf[1] in (0, 1):
            return _decoder(cls, ">" if buf[1] == 0 else "<")[0](buf)
        kind = _ENCAPSULATIONS.get(buf[1], "unknown") if buf[0] == 0 else "unknown"
        raise CdrError(
            f"cannot decode {name}: encapsulation {buf[:2].hex(' ')} ({kind}) is not supported: "
            "only plain CDR, 00 01 (little-endian) or 00 00 (big-endian)"
        )

    return _compile(writer, "decode", _failed=failed, _other=other)


_ENCAPSULATIONS = {
    0x02: "PL_CDR_BE",
    0x03: "PL_CDR_LE",
    0x06: "CDR2_BE (XCDR2)",
    0x07: "CDR2_LE (XCDR2)",
    0x08: "D_CDR2_BE (XCDR2)",
    0x09: "D_CDR2_LE (XCDR2)",
    0x0A: "PL_CDR2_BE (XCDR2)",
    0x0B: "PL_CDR2_LE (XCDR2)",
}


@cache
def _default_bytes(cls: type) -> bytes:
    return bytes(serialize_message(cls()))


@cache
def _default_values(cls: type) -> dict[str, Any]:
    """The values of a default-constructed message (read only: encode's defaults)."""
    return _decoder(cls)[0](_default_bytes(cls))


@cache
def _encoder(cls: type) -> tuple[Callable[[Mapping[str, Any]], bytes], str]:
    """The generated encode function of `cls` (little-endian), and its source."""
    writer = _EncodeWriter(_message(cls), "<")
    name = writer.type_name

    def failed(f: int, loc: dict, exc: Exception) -> CdrError:
        return _encode_failure(name, writer.steps, f, loc, exc)

    return _compile(writer, "encode", _failed=failed)


class Codec:
    """Decode and encode one message type's CDR bytes (what `raw=True` subscriptions receive and
    `Publisher.publish(bytes)` sends).

    `decode(data) -> dict` and `encode(values) -> bytes` are the generated functions themselves
    (no method call in between); `source()` shows them. Built once per class: later codecs of the
    same class reuse the code.
    """

    decode: Callable[[bytes], dict[str, Any]]
    encode: Callable[[Mapping[str, Any]], bytes]

    def __init__(self, msg_type: type) -> None:
        self.msg_type = msg_type
        self.type_name = type_name(msg_type)
        self.decode = _decoder(msg_type)[0]
        self.encode = _encoder(msg_type)[0]

    def default(self) -> dict[str, Any]:
        """A fresh dict of the message's default values, to fill in and encode."""
        return self.decode(_default_bytes(self.msg_type))

    def source(self) -> str:
        """The generated decode and encode code (little-endian), for reading and debugging."""
        return _decoder(self.msg_type)[1] + "\n\n" + _encoder(self.msg_type)[1]

    def __repr__(self) -> str:
        return f"Codec({self.type_name})"


def _main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0].count("/") != 2:
        print("usage: python -m spsp_ros.cdr PKG/msg/NAME", file=sys.stderr)
        return 2
    package, _, name = argv[0].split("/")
    cls = getattr(importlib.import_module(f"{package}.msg"), name)
    print(Codec(cls).source())
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
