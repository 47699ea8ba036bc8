"""The generated spsp_msgs Python classes, and a real DDS round trip between two processes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from msg_contract import CONSTANTS, FIELDS
from msg_samples import message_to_dict, sample_message, spsp_message_types

PEER = Path(__file__).with_name("msg_roundtrip_peer.py")


def test_installed_types_are_the_contract() -> None:
    assert sorted(spsp_message_types()) == sorted(FIELDS)


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_generated_fields_and_constants(name: str) -> None:
    cls = spsp_message_types()[name]
    assert cls.get_fields_and_field_types() == FIELDS[name]
    for constant, value in CONSTANTS.get(name, {}).items():
        assert getattr(cls, constant) == value


def test_samples_differ_from_defaults() -> None:
    """Guards the round trip: a field left at its default would survive even if dropped."""
    for cls in spsp_message_types().values():
        sample, default = message_to_dict(sample_message(cls)), message_to_dict(cls())
        for field in FIELDS[cls.__name__]:
            assert sample[field] != default[field], f"{cls.__name__}.{field}"


def test_every_field_survives_fast_dds_between_processes(ros_env: dict[str, str]) -> None:
    pub = subprocess.Popen(
        [sys.executable, str(PEER), "pub"], env=ros_env, stdout=subprocess.PIPE, text=True
    )
    try:
        sub = subprocess.run(
            [sys.executable, str(PEER), "sub"],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert sub.returncode == 0, sub.stderr
    finally:
        pub.send_signal(signal.SIGINT)
        pub_out, _ = pub.communicate(timeout=20)
    assert pub.returncode == 0
    assert "published" in pub_out

    received = {}
    for line in sub.stdout.splitlines():
        record = json.loads(line)
        received[record["type"]] = record["data"]
    assert sorted(received) == sorted(FIELDS)
    for name, cls in spsp_message_types().items():
        assert received[name] == message_to_dict(sample_message(cls)), name


def test_state_messages_read_back_to_the_world_they_came_from() -> None:
    """The sim node and the bridge publish through spsp_ros.convert; the policy nodes read back."""
    from builtin_interfaces.msg import Time

    from spsp_ros.convert import (
        Landmark,
        entities_message,
        reports_from_message,
        state_reports,
        states_message,
    )
    from spsp_sim.batched_env import BatchedSwarmEnv
    from spsp_sim.tasks import WolvesPredation

    env = BatchedSwarmEnv(WolvesPredation(3, 2, 2), num_envs=1, seed=3)
    env.state.exists[0, 4] = False  # an empty slot is left out
    env.state.alive[0, 3] = False  # a caught sheep stays, not alive
    msg = states_message(env.state, 7, Time(sec=1), episode=2)
    assert (msg.tick, msg.episode, msg.header.frame_id) == (7, 2, "arena")
    reports = reports_from_message(msg)
    assert reports == state_reports(env.state)
    assert [r.robot_id for r in reports] == [0, 1, 2, 3]
    assert not reports[3].alive and all(r.alive for r in reports[:3])
    assert [[r.x, r.y] for r in reports] == env.state.pos[0, :4].tolist()
    state, entities = env.state, entities_message(env.state, 2, Time()).entities
    assert [e.id for e in entities] == [0, 1]
    assert [Landmark(e.kind, e.position.x, e.position.y, e.radius) for e in entities] == [
        Landmark(kind, x, y, radius)
        for kind, (x, y), radius in zip(
            state.landmark_kind[0].tolist(),
            state.landmark_pos[0].tolist(),
            state.landmark_radius[0].tolist(),
            strict=True,
        )
    ]
