"""spsp_ros.cdr against rclpy's own serialization (no DDS): every field both ways, alignment after
strings of every length, big-endian input, and a CdrError naming the field for malformed bytes.

Over 400 lines: one file per module under test, and the codec's cases are many small ones."""

from __future__ import annotations

import array
import importlib
import re
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory, get_resources
from msg_samples import sample_message, spsp_message_types
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser import definition as idl
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import Empty, String
from type_description_interfaces.msg import FieldType

from spsp_msgs.msg import RobotState, RobotStateArray, SemanticVector
from spsp_ros.cdr import CdrError, Codec, UnsupportedTypeError

EXTRA_TYPES = [
    "std_msgs/msg/Header",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/Twist",
    "rcl_interfaces/msg/Log",
    "visualization_msgs/msg/MarkerArray",  # strings, arrays, uint8[], nested sequences
]
LE, BE = b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"


def message_type(name: str) -> type:
    package, _, cls = name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), cls)


def installed_message_types() -> list[type]:
    """Every message type of every interface package installed (the venv's and spsp_msgs)."""
    found = []
    for package in sorted(get_resources("rosidl_interfaces")):
        share = Path(get_package_share_directory(package)) / "msg"
        if share.is_dir():
            module = importlib.import_module(f"{package}.msg")
            found += [getattr(module, p.stem) for p in sorted(share.glob("*.msg"))]
    return found


TYPES = {f"spsp_msgs/msg/{name}": cls for name, cls in spsp_message_types().items()}
TYPES.update({name: message_type(name) for name in EXTRA_TYPES})


def plain(value: Any) -> Any:
    """A message, a decoded dict or a field as plain Python, so that the two compare."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, dict):
        return {name: plain(v) for name, v in value.items()}
    if isinstance(value, list | tuple | array.array | np.ndarray):
        return [plain(v) for v in value]
    if isinstance(value, bytes) and len(value) == 1:
        return value[0]  # a byte field: bytes of length 1 in rclpy and in the codec
    return value.item() if hasattr(value, "item") else value


def within_bounds(msg: Any) -> Any:
    """`msg` with its bounded sequences and strings cut to their bounds (msg_samples fills every
    sequence with 3 elements; rclpy cannot serialize more than a bound)."""
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES, strict=True):
        value = getattr(msg, name)
        if isinstance(slot, idl.BoundedSequence):
            value = value[: slot.maximum_size]
        if isinstance(slot, idl.AbstractNestedType):
            if isinstance(slot.value_type, idl.BoundedString):
                value = [v[: slot.value_type.maximum_size] for v in value]
            if isinstance(slot.value_type, idl.NamespacedType):
                value = [within_bounds(v) for v in value]
        elif isinstance(slot, idl.BoundedString):
            value = value[: slot.maximum_size]
        elif isinstance(slot, idl.NamespacedType):
            value = within_bounds(value)
        setattr(msg, name, value)
    return msg


DTYPES = {
    "boolean": np.bool_,
    "octet": np.uint8,
    "float": np.float32,
    "double": np.float64,
    **{f"{u}int{bits}": np.dtype(f"{u}int{bits}") for u in ("", "u") for bits in (8, 16, 32, 64)},
}


def check_value_types(values: dict, cls: type) -> None:
    """Decoded values have the documented Python types: writable arrays of the field's dtype."""
    assert list(values) == list(cls.get_fields_and_field_types())
    for (name, value), slot in zip(values.items(), cls.SLOT_TYPES, strict=True):
        check_slot(value, slot, f"{cls.__name__}.{name}")


def check_slot(value: Any, slot: Any, where: str) -> None:
    if isinstance(slot, idl.NamespacedType):
        assert isinstance(value, dict), where
        check_value_types(
            value, getattr(importlib.import_module(".".join(slot.namespaces)), slot.name)
        )
    elif isinstance(slot, idl.AbstractString):
        assert isinstance(value, str), where
    elif isinstance(slot, idl.BasicType):
        expected = {"boolean": bool, "octet": bytes, "float": float, "double": float}
        assert type(value) is expected.get(slot.typename, int), where
    elif isinstance(slot.value_type, idl.BasicType):
        expected = DTYPES[slot.value_type.typename]
        assert isinstance(value, np.ndarray) and value.dtype == expected, where
        assert value.flags.writeable, where
    else:
        assert isinstance(value, list), where
        for item in value:
            check_slot(item, slot.value_type, f"{where}[]")


def message_end(codec: Codec, data: bytes) -> int:
    """The length of the message in `data`: rmw_fastrtps may add bytes after it."""
    return len(codec.encode(codec.decode(data)))


# --- both ways, every field ---------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(TYPES))
def test_decodes_every_field_rclpy_serializes(name: str) -> None:
    cls = TYPES[name]
    msg = within_bounds(sample_message(cls))
    values = Codec(cls).decode(serialize_message(msg))
    assert plain(values) == plain(msg)
    check_value_types(values, cls)


@pytest.mark.parametrize("name", sorted(TYPES))
def test_rclpy_deserializes_every_field_it_encodes(name: str) -> None:
    cls = TYPES[name]
    msg = within_bounds(sample_message(cls))
    codec = Codec(cls)
    data = codec.encode(codec.decode(serialize_message(msg)))
    assert data[:4] == LE
    assert plain(deserialize_message(data, cls)) == plain(msg)


def test_every_installed_message_type_round_trips() -> None:
    """Beyond the named types: arrays (CameraInfo), float64 sequences after strings (JointState),
    bounded sequences (ParameterDescriptor), empty messages (std_msgs/Empty), ..."""
    types = installed_message_types()
    assert len(types) > 100
    for cls in types:
        msg = within_bounds(sample_message(cls))
        codec = Codec(cls)
        values = codec.decode(serialize_message(msg))
        assert plain(values) == plain(msg), cls
        assert plain(deserialize_message(codec.encode(values), cls)) == plain(msg), cls
        assert plain(deserialize_message(codec.encode({}), cls)) == plain(cls()), cls


@pytest.mark.parametrize(
    "name",
    [
        "sensor_msgs/msg/JointState",
        "spsp_msgs/msg/SemanticVector",
        "spsp_msgs/msg/RobotStateArray",
    ],
)
def test_alignment_after_strings_of_every_length(name: str) -> None:
    """A string leaves the offset at any phase mod 8: what follows it (uint64, float64 elements,
    an empty sequence, which is not aligned) must be found from every one of them."""
    cls = message_type(name)
    codec = Codec(cls)
    for length in range(10):
        for elements in range(3):
            msg = sample_message(cls)
            msg.header.frame_id = "x" * length
            for field, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
                if isinstance(slot, idl.UnboundedSequence):
                    setattr(msg, field, getattr(msg, field)[:elements])
                    if isinstance(slot.value_type, idl.NamespacedType):
                        for item in getattr(msg, field):
                            item.header.frame_id = "y" * (length + elements)
            values = codec.decode(serialize_message(msg))
            assert plain(values) == plain(msg), (length, elements)
            assert plain(deserialize_message(codec.encode(values), cls)) == plain(msg)


def test_empty_message() -> None:
    codec = Codec(Empty)
    assert codec.decode(serialize_message(Empty())) == {}
    assert codec.encode({}) == LE + b"\x00"  # rosidl's structure_needs_at_least_one_member
    assert deserialize_message(codec.encode({}), Empty) == Empty()


# --- values --------------------------------------------------------------------------------------


def semantic_vector(**fields: Any) -> SemanticVector:
    msg = sample_message(SemanticVector)
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def test_missing_fields_take_the_defaults() -> None:
    codec = Codec(RobotStateArray)
    assert deserialize_message(codec.encode({}), RobotStateArray) == RobotStateArray()
    data = codec.encode({"header": {"frame_id": "arena"}, "states": [{"id": 3}, {}], "tick": 9})
    expected = RobotStateArray(tick=9, states=[RobotState(id=3), RobotState()])
    expected.header.frame_id = "arena"
    assert deserialize_message(data, RobotStateArray) == expected
    assert plain(codec.default()) == plain(RobotStateArray())


def test_encode_takes_lists_tuples_and_arrays_of_any_dtype() -> None:
    codec = Codec(SemanticVector)
    h_o = np.arange(12, dtype=np.float64) / 4
    for given in (list(h_o), tuple(h_o), h_o, h_o.astype(np.float32), np.repeat(h_o, 2)[::2]):
        got = deserialize_message(codec.encode({"h_o": given}), SemanticVector)
        assert list(got.h_o) == list(h_o)
    data = Codec(CompressedImage).encode({"format": "png", "data": b"\x89PNG"})
    assert bytes(deserialize_message(data, CompressedImage).data) == b"\x89PNG"


def test_nan_and_infinity_pass_through() -> None:
    special = [float("nan"), float("inf"), -float("inf"), 1.5]
    msg = semantic_vector(h_o=special, z_mixture=special)
    msg.sender_position.x = float("nan")
    msg.sender_position.y = float("-inf")
    codec = Codec(SemanticVector)
    values = codec.decode(serialize_message(msg))
    assert np.isnan(values["h_o"][0]) and list(values["h_o"][1:]) == special[1:]
    assert np.isnan(values["sender_position"]["x"]) and values["sender_position"]["y"] == -np.inf
    back = deserialize_message(codec.encode(values), SemanticVector)
    assert np.isnan(back.h_o[0]) and list(back.h_o[1:]) == special[1:]
    assert np.isnan(back.sender_position.x) and back.sender_position.y == -np.inf


def test_decoded_arrays_are_writable_and_independent() -> None:
    codec = Codec(SemanticVector)
    data = serialize_message(semantic_vector(h_o=[1.0, 2.0], z_disentangled=[3.0]))
    values = codec.decode(data)
    values["h_o"][:] = 7.0
    assert list(values["z_disentangled"]) == [3.0]
    assert list(codec.decode(data)["h_o"]) == [1.0, 2.0]


def test_accepts_any_buffer_refuses_other_objects() -> None:
    codec = Codec(SemanticVector)
    data = serialize_message(semantic_vector())
    expected = plain(codec.decode(data))
    assert plain(codec.decode(bytearray(data))) == expected
    assert plain(codec.decode(memoryview(data))) == expected

    class Frame(bytes):
        pass

    assert plain(codec.decode(Frame(data))) == expected
    with pytest.raises(TypeError, match="expected bytes, got str"):
        codec.decode("not bytes")


def test_codecs_are_built_once_per_class_and_show_their_code() -> None:
    assert Codec(RobotStateArray).decode is Codec(RobotStateArray).decode
    source = Codec(RobotStateArray).source()
    assert "def decode(buf):" in source and "def encode(m):" in source
    assert "for i5 in range(n5):" in source  # the states loop, straight-line code inside


def test_prints_the_generated_code() -> None:
    run = subprocess.run(
        [sys.executable, "-m", "spsp_ros.cdr", "spsp_msgs/msg/SemanticVector"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert run.stdout.startswith("def decode(buf):")


# --- big-endian ----------------------------------------------------------------------------------


def joint_state_bytes(order: str) -> bytes:
    """A JointState written out by hand: a 4-byte pad before float64 elements after a count
    (velocity), none where the count ends 8-aligned (position), an empty sequence last."""
    head = LE if order == "<" else BE
    p = struct.pack
    payload = p(order + "iII", -3, 9, 3) + b"ab\x00" + b"\x00"  # 0-16: stamp, frame_id "ab", pad
    payload += p(order + "II", 1, 2) + b"j\x00" + b"\x00\x00"  # 16-28: name ["j"], pad
    payload += p(order + "Id", 1, 1.5)  # 28-40: position [1.5], its element at 32
    payload += p(order + "I", 2) + b"\x00" * 4 + p(order + "2d", -0.5, 2.25)  # 40-64: velocity
    payload += p(order + "I", 0)  # 64-68: effort []
    return head + payload


def semantic_vector_bytes(order: str) -> bytes:
    head = LE if order == "<" else BE
    p = struct.pack
    payload = p(order + "iII", -5, 7, 4) + b"abc\x00"  # 0-16: stamp, frame_id "abc"
    payload += p(order + "IB", 42, 1) + b"\x00" * 3 + p(order + "Q", 2**40 + 3)  # 16-32
    payload += p(order + "3d", 1.5, -2.5, 0.0)  # 32-56: sender_position
    payload += p(order + "I2f", 2, 0.25, -8.0) + p(order + "If", 1, -1.0)  # h_o, z_disentangled
    payload += p(order + "I", 0) + p(order + "I3f", 3, 1, 2, 3) + p(order + "B", 2)
    return head + payload


def test_big_endian_hand_built_buffers_decode() -> None:
    for cls, build in ((JointState, joint_state_bytes), (SemanticVector, semantic_vector_bytes)):
        codec = Codec(cls)
        reference = plain(deserialize_message(build("<"), cls))  # the layout is rclpy's
        values = codec.decode(build(">"))
        assert plain(values) == reference
        check_value_types(values, cls)
        assert plain(codec.decode(build("<"))) == reference
    values = Codec(SemanticVector).decode(semantic_vector_bytes(">"))
    assert values["tick"] == 2**40 + 3 and values["header"]["frame_id"] == "abc"
    assert list(values["z_mixture"]) == [1, 2, 3] and values["z_mixture"].dtype == np.float32


# --- malformed bytes -----------------------------------------------------------------------------

ERROR = re.compile(r"cannot decode (\S+): (.+) at byte (\d+): (.+)")


def field_paths(cls: type, prefix: str = "") -> set[str]:
    """Every field of `cls` as an error names it, an element of a sequence as `name[]`."""
    paths = set()
    for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
        path = prefix + name
        paths.add(path)
        if isinstance(slot, idl.AbstractNestedType):
            slot, path = slot.value_type, path + "[]"
            paths.add(path)
        if isinstance(slot, idl.NamespacedType):
            nested = getattr(importlib.import_module(".".join(slot.namespaces)), slot.name)
            paths |= field_paths(nested, path + ".")
    return paths


def robot_state_array(robots: int = 3) -> RobotStateArray:
    msg = RobotStateArray(tick=4, episode=2)
    msg.header.frame_id = "arena"
    for i in range(robots):
        state = RobotState(id=i, tick=4, radius=0.25 + i)
        state.header.frame_id = f"robot-{i}"
        state.position.x, state.velocity.y = 0.5 * i, -0.25 * i
        msg.states.append(state)
    return msg


@pytest.mark.parametrize(
    "name",
    [
        "spsp_msgs/msg/RobotStateArray",
        "spsp_msgs/msg/SemanticVector",
        "visualization_msgs/msg/MarkerArray",
    ],
)
def test_every_truncation_is_a_cdr_error_naming_a_field(name: str) -> None:
    cls = message_type(name)
    msg = (
        robot_state_array()
        if cls.__name__ == "RobotStateArray"
        else within_bounds(sample_message(cls))
    )
    codec = Codec(cls)
    data = serialize_message(msg)
    end = message_end(codec, data)
    fields = field_paths(cls) | {"the encapsulation header"}
    for cut in range(end):
        with pytest.raises(CdrError) as raised:
            codec.decode(data[:cut])
        match = ERROR.fullmatch(str(raised.value))
        assert match, str(raised.value)
        assert match[1] == name
        where = (
            re.sub(r"\[\d+\]", "[]", match[2]).removesuffix(" (length)").removesuffix(" (count)")
        )
        assert where in fields, str(raised.value)
        assert int(match[3]) <= cut + 7  # where the field starts, after its padding
        assert "truncated" in match[4] or "encapsulation header" in match[4], str(raised.value)
    assert plain(codec.decode(data[:end])) == plain(msg)


def test_truncation_names_the_field_and_offset() -> None:
    codec = Codec(RobotStateArray)
    data = serialize_message(robot_state_array())
    end = message_end(codec, data)
    with pytest.raises(
        CdrError, match=r"the encapsulation header at byte 0: the message is 3 bytes"
    ):
        codec.decode(data[:3])
    with pytest.raises(
        CdrError, match=r"header\.stamp\.sec at byte 4: truncated: a int32 needs 4"
    ):
        codec.decode(data[:6])
    with pytest.raises(
        CdrError, match=r": terminal at byte \d+: truncated: a bool needs 1 bytes, 0"
    ):
        codec.decode(data[: end - 1])
    radius = data.index(struct.pack("<f", 2.25))  # states[2].radius
    with pytest.raises(CdrError, match=rf"states\[2\]\.radius at byte {radius}: truncated"):
        codec.decode(data[: radius + 2])
    with pytest.raises(
        CdrError, match=r"states at byte 40: truncated, or a bad count: 3 elements"
    ):
        codec.decode(data[:200])  # fewer bytes left than 3 robots take at the least
    slack = robot_state_array()
    slack.states[0].header.frame_id = "x" * 200  # more than the least: the loop starts
    data = serialize_message(slack)
    frame = data.index(b"robot-1\x00")
    with pytest.raises(
        CdrError, match=rf"states\[1\]\.header\.frame_id at byte {frame}: truncated"
    ):
        codec.decode(data[: frame + 3])

    vector = semantic_vector(h_o=[0.5] * 8, z_disentangled=[1.5] * 3)
    codec = Codec(SemanticVector)
    data = serialize_message(vector)
    h_o = data.index(np.full(8, 0.5, np.float32).tobytes())
    with pytest.raises(
        CdrError, match=rf": h_o at byte {h_o}: truncated: 8 float32 take 32 bytes, 12"
    ):
        codec.decode(data[: h_o + 12])
    z_d = data.index(np.full(3, 1.5, np.float32).tobytes())
    with pytest.raises(CdrError, match=rf"z_disentangled at byte {z_d}: truncated: 3 float32"):
        codec.decode(data[: z_d + 11])


def test_a_count_beyond_the_buffer_is_refused_without_allocating_it() -> None:
    vector = serialize_message(semantic_vector(h_o=[0.5] * 8))
    h_o = vector.index(np.full(8, 0.5, np.float32).tobytes())
    states = serialize_message(robot_state_array())
    assert struct.unpack_from("<I", states, 36) == (3,)  # after header (24 + 4) and tick (8)
    cases = [
        (SemanticVector, vector, h_o - 4, rf"h_o at byte {h_o}: truncated: 4294967295 float32"),
        (
            RobotStateArray,
            states,
            36,
            r"states at byte 40: truncated, or a bad count: 4294967295 elements take at least",
        ),
    ]
    tracemalloc.start()
    try:
        for cls, data, offset, message in cases:
            bad = data[:offset] + b"\xff\xff\xff\xff" + data[offset + 4 :]
            with pytest.raises(CdrError, match=message):
                Codec(cls).decode(bad)
        assert tracemalloc.get_traced_memory()[1] < 1 << 20
    finally:
        tracemalloc.stop()


def string_message(chars: bytes, length: int | None = None) -> bytes:
    return LE + struct.pack("<I", len(chars) if length is None else length) + chars


def test_bad_strings_are_refused() -> None:
    codec = Codec(String)
    assert codec.decode(string_message(b"abc\x00")) == {"data": "abc"}
    assert codec.decode(string_message(b"")) == {"data": ""}  # length 0, as Fast CDR reads it
    assert codec.decode(string_message("é\x00".encode())) == {"data": "é"}
    with pytest.raises(CdrError, match=r"String: data at byte 8: no NUL ends the string"):
        codec.decode(string_message(b"abcd"))
    with pytest.raises(
        CdrError, match=r"data at byte 8: the string is not UTF-8 \(invalid start byte at byte 9\)"
    ):
        codec.decode(string_message(b"a\xff\x00"))
    with pytest.raises(
        CdrError, match=r"data at byte 8: truncated: a string of 9 bytes \(NUL included\), 4 left"
    ):
        codec.decode(string_message(b"abc\x00", length=9))
    with pytest.raises(CdrError, match=r"data at byte 8: truncated: a string of 4294967295 bytes"):
        codec.decode(string_message(b"abc\x00", length=2**32 - 1))
    frame = serialize_message(robot_state_array())
    at = frame.index(b"robot-1\x00")
    bad = frame[: at + 7] + b"!" + frame[at + 8 :]
    with pytest.raises(CdrError, match=rf"states\[1\]\.header\.frame_id at byte {at}: no NUL"):
        Codec(RobotStateArray).decode(bad)


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (b"\x00\x07\x00\x00", r"encapsulation 00 07 \(CDR2_LE \(XCDR2\)\) is not supported"),
        (b"\x00\x03\x00\x00", r"encapsulation 00 03 \(PL_CDR_LE\) is not supported"),
        (b"\x01\x01\x00\x00", r"encapsulation 01 01 \(unknown\) is not supported"),
        (b"", r"the message is 0 bytes, shorter than its 4-byte encapsulation header"),
        (b"\x00", r"the message is 1 bytes, shorter than its 4-byte encapsulation header"),
        (b"\x00\x01", r"the message is 2 bytes, shorter than its 4-byte encapsulation header"),
        (b"\x00\x00\x00", r"the message is 3 bytes, shorter than its 4-byte encapsulation header"),
    ],
)
def test_bad_encapsulation_headers_are_refused(header: bytes, message: str) -> None:
    data = header + string_message(b"abc\x00")[4:] if len(header) == 4 else header
    with pytest.raises(CdrError, match=r"cannot decode std_msgs/msg/String: .*" + message):
        Codec(String).decode(data)


def test_bounds_are_checked_both_ways() -> None:
    # FieldType: uint8 type_id, uint64 capacity and string_capacity, string<=255 nested_type_name
    field_type = Codec(FieldType)
    ok = LE + struct.pack("<B7xQQI", 1, 2, 3, 256) + b"a" * 255 + b"\x00"
    assert field_type.decode(ok)["nested_type_name"] == "a" * 255
    over = LE + struct.pack("<B7xQQI", 1, 2, 3, 257) + b"a" * 256 + b"\x00"
    with pytest.raises(
        CdrError,
        match=r"nested_type_name at byte 32: a string of 256 bytes, over its bound of 255",
    ):
        field_type.decode(over)
    with pytest.raises(
        CdrError, match=r"encode .*FieldType: nested_type_name: a string of 256 bytes, over"
    ):
        field_type.encode({"nested_type_name": "a" * 256})

    # ParameterDescriptor: 3 empty strings and 2 bools, then FloatingPointRange[<=1]
    empty = struct.pack("<I", 1) + b"\x00"
    head = empty + b"\x09\x00\x00" + empty + b"\x00" * 3 + empty + b"\x01\x00\x00"
    descriptor = Codec(ParameterDescriptor)
    one = LE + head + struct.pack("<I4xddd", 1, 0.5, 1.5, 0.25) + struct.pack("<I", 0)
    assert plain(descriptor.decode(one)) == plain(deserialize_message(one, ParameterDescriptor))
    with pytest.raises(
        CdrError, match=r"floating_point_range at byte 32: 2 elements, over the bound of 1"
    ):
        descriptor.decode(LE + head + struct.pack("<I", 2))
    with pytest.raises(CdrError, match=r"floating_point_range: 2 elements, over the bound of 1"):
        descriptor.encode({"floating_point_range": [{}, {}]})
    single = {"floating_point_range": [{"from_value": 0.5, "to_value": 1.5, "step": 0.25}]}
    back = deserialize_message(descriptor.encode(single), ParameterDescriptor)
    assert back.floating_point_range == [
        FloatingPointRange(from_value=0.5, to_value=1.5, step=0.25)
    ]


# --- values that cannot be encoded ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"tick": -1}, r"tick: -1 is not a uint64"),
        ({"role": 256}, r"role: 256 is not a uint8"),
        ({"sender_id": 1.5}, r"sender_id: 1.5 is not a uint32"),
        ({"header": {"stamp": {"sec": "1"}}}, r"header\.stamp\.sec: '1' is not a int32"),
        ({"sender_position": {"x": "1"}}, r"sender_position\.x: '1' is not a float64"),
        ({"header": 5}, r"header: a message must be a dict, not int"),
        ({"header": {"stamp": [1, 2]}}, r"header\.stamp: a message must be a dict, not list"),
        ({"header": {"frame_id": b"arena"}}, r"header\.frame_id: AttributeError: 'bytes' object"),
        ({"h_o": [[1.0, 2.0]]}, r"h_o: expected a sequence, got an array of shape \(1, 2\)"),
        ({"h_o": ["a"]}, r"h_o: expected float32 values, got str"),
        ({"h_o": [1e39]}, r"h_o: a value is beyond the range of float32"),
        ({"z_mixture": 3}, r"z_mixture: expected a sequence, got an array of shape \(\)"),
    ],
)
def test_encode_errors_name_the_field(values: dict, message: str) -> None:
    with pytest.raises(CdrError, match=r"cannot encode spsp_msgs/msg/SemanticVector: " + message):
        Codec(SemanticVector).encode(values)


def test_encode_errors_in_sequences_name_the_element() -> None:
    codec = Codec(RobotStateArray)
    with pytest.raises(CdrError, match=r"RobotStateArray: states\[1\]\.role: 300 is not a uint8"):
        codec.encode({"states": [{}, {"role": 300}]})
    with pytest.raises(CdrError, match=r"states\[2\]: a message must be a dict, not int"):
        codec.encode({"states": [{}, {}, 7]})
    with pytest.raises(
        CdrError, match=r"states\[0\]\.position: a message must be a dict, not list"
    ):
        codec.encode({"states": [{"position": [1.0, 2.0, 0.0]}]})
    with pytest.raises(CdrError, match=r"states\[0\]\.radius: 1e\+39 is not a float32"):
        codec.encode({"states": [{"radius": 1e39}]})
    with pytest.raises(CdrError, match=r"JointState: name\[1\]: AttributeError: 'int' object"):
        Codec(JointState).encode({"name": ["a", 5]})
    pose = Codec(message_type("geometry_msgs/msg/PoseWithCovariance"))
    with pytest.raises(CdrError, match=r"covariance: 35 elements, the array has 36"):
        pose.encode({"covariance": [0.0] * 35})
    with pytest.raises(CdrError, match=r"uint8 values, got float64|out of the range of uint8"):
        Codec(CompressedImage).encode({"data": [256]})


# --- types the codec refuses --------------------------------------------------------------------


def fake_message(slot: Any) -> type:
    class Fake:
        SLOT_TYPES = (idl.BasicType("uint8"), slot)

        @staticmethod
        def get_fields_and_field_types() -> dict[str, str]:
            return {"ok": "uint8", "odd": "?"}

    Fake.__module__ = "fake_msgs.msg._fake"
    return Fake


@pytest.mark.parametrize(
    ("slot", "message"),
    [
        (
            idl.UnboundedWString(),
            r"fake_msgs/msg/Fake\.odd: wstring \(wide strings\) is not supported",
        ),
        (idl.BoundedWString(5), r"fake_msgs/msg/Fake\.odd: wstring"),
        (idl.BasicType("char"), r"fake_msgs/msg/Fake\.odd: char \(rclpy's Python and C sides"),
        (idl.BasicType("wchar"), r"fake_msgs/msg/Fake\.odd: wchar"),
        (idl.BasicType("long double"), r"fake_msgs/msg/Fake\.odd: long double"),
        (idl.UnboundedSequence(idl.UnboundedWString()), r"fake_msgs/msg/Fake\.odd\[\]: wstring"),
    ],
)
def test_unsupported_types_are_refused_when_the_codec_is_built(slot: Any, message: str) -> None:
    with pytest.raises(UnsupportedTypeError, match=message):
        Codec(fake_message(slot))
