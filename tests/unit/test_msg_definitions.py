"""The .msg sources match the frozen contract and document every field. Needs no ROS."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from msg_contract import CONSTANTS, FIELDS, MSG_TYPE_SPELLING

MSG_DIR = Path(__file__).resolve().parents[2] / "src" / "spsp_msgs" / "msg"
LINE = re.compile(r"^(?P<type>[\w/\[\]<=]+)\s+(?P<name>\w+)(?:\s*=\s*(?P<value>[-\w.]+))?")


def parse_msg(path: Path) -> tuple[dict[str, str], dict[str, int], list[str]]:
    """Fields (name -> .msg type), constants, and the fields that lack a trailing comment."""
    fields, constants, undocumented = {}, {}, []
    for raw in path.read_text().splitlines():
        code, _, comment = raw.partition("#")
        match = LINE.match(code.strip())
        if not match:
            continue
        if match["value"] is not None:
            constants[match["name"]] = int(match["value"])
        else:
            fields[match["name"]] = match["type"]
            if not comment.strip():
                undocumented.append(match["name"])
    return fields, constants, undocumented


def msg_spelling(generated: str) -> str:
    seq = re.fullmatch(r"sequence<(.+)>", generated)
    if seq:
        return msg_spelling(seq[1]) + "[]"
    if generated.startswith("spsp_msgs/"):
        return generated.removeprefix("spsp_msgs/")
    return MSG_TYPE_SPELLING.get(generated, generated)


def test_every_msg_file_is_in_the_contract() -> None:
    assert sorted(p.stem for p in MSG_DIR.glob("*.msg")) == sorted(FIELDS)


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_msg_fields_match_contract(name: str) -> None:
    fields, constants, _ = parse_msg(MSG_DIR / f"{name}.msg")
    assert fields == {k: msg_spelling(v) for k, v in FIELDS[name].items()}
    assert constants == CONSTANTS.get(name, {})


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_every_field_is_documented(name: str) -> None:
    _, _, undocumented = parse_msg(MSG_DIR / f"{name}.msg")
    assert not undocumented, f"{name}.msg: add a comment with units/frame for {undocumented}"


def test_parser_sees_a_renamed_field(tmp_path: Path) -> None:
    """The contract check would notice a rename (guards the regex against matching nothing)."""
    text = (MSG_DIR / "ForceCommand.msg").read_text().replace("int16 action", "int16 act")
    (tmp_path / "ForceCommand.msg").write_text(text)
    fields, _, _ = parse_msg(tmp_path / "ForceCommand.msg")
    assert "act" in fields and fields != {
        k: msg_spelling(v) for k, v in FIELDS["ForceCommand"].items()
    }
