"""Each robot on its own "host": the swarm completes its task over DDS across network
namespaces joined by veth pairs this test makes (no link to the machine's interfaces).

Topology (tools/netlab): a base-station namespace (the bridge) and one namespace per robot
(its policy node and its fake robot driver), each with an eth0 on one switch, the userspace
switch of the lossy-link tests with its impairment off. Shared memory is switched off
(FASTDDS_BUILTIN_TRANSPORTS=UDPv4), so every message between hosts crosses the veths, and the
test checks that bytes did flow there and through the switch.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from netlab.namespaces import can_make_namespaces, own_namespaces
from netlab.swarm import bridge_swarm
from netlab.switch import CLEAN

WEIGHTS = Path(__file__).parents[2] / "weights" / "transfer-food-3.safetensors"


def test_swarm_completes_across_network_namespaces(ros_env, tmp_path: Path) -> None:
    why = can_make_namespaces()
    if why:
        pytest.skip(why)
    run = bridge_swarm(CLEAN, ros_env, WEIGHTS, tmp_path, timeout=300)
    assert own_namespaces() == []
    assert "all robots ready: run starts" in run.log, run.summary()
    assert "episode 1: success=True" in run.log, run.summary()
    assert all(b > 100_000 for b in run.rx_bytes), run.rx_bytes  # traffic crossed the veths
    assert run.counters["forwarded"] > 1000 and run.counters["dropped"] == 0, run.counters
