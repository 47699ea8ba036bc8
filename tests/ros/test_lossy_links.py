"""Lossy, delayed links (issue 13): the swarm over links that drop 10% of frames and delay each
by 50 ± 10 ms, between every pair of hosts.

The kernel here has no netem, so the links are netlab's userspace switch, which the first
test checks on its own: it must really drop and delay (a probe measures loss and one-way
delay), and be faithful with the impairment off (the clean baselines run through it too).

The swarm tests check that runs complete and do not stall. A stall is the swarm going
STALL_S without progress: no new tick, or a robot without a command; STALL_S is the sim's
`command_timeout_s`, the longest it waits for a command (lockstep) or obeys an old one
(realtime). They run with Fast DDS writers heartbeating every 100 ms (swarm.SHIPPED_PROFILE):
with the default 3 s, a lost sample waits seconds for its repair, and the lockstep swarm
stalls (bench/swarm_links.py shows it). No robot may be dropped, not even at the start, where a
robot's first command takes about 250 ms over these links (the sim counts a robot's silent
ticks only from `command_timeout_s` after it came into play). How much S% the links cost is
bench/swarm_links.py's.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from xml.etree import ElementTree

import pytest
from netlab import namespaces, swarm
from netlab.namespaces import Hosts
from netlab.programs import readline
from netlab.runs import SwarmRun
from netlab.switch import CLEAN, LOSSY, Link

from spsp_policy.presets import LOSSY_LINKS, REALTIME_EXCHANGE

WEIGHTS = Path(__file__).parents[2] / "weights" / "transfer-food-3.safetensors"
STALL_S = 2.0  # the sim's command_timeout_s (default)
HEARTBEAT_MS = 100.0
WHY_NOT = namespaces.can_make_namespaces()
pytestmark = pytest.mark.skipif(WHY_NOT is not None, reason=WHY_NOT or "")
PROBE = str(Path(__file__).with_name("link_probe.py"))
PROBES, PROBE_INTERVAL_MS = 1500, 10.0  # 100 a second: DDS-like, within the switch's pace


@pytest.fixture(autouse=True)
def no_namespace_left() -> Iterator[None]:
    yield
    assert namespaces.own_namespaces() == []  # however the test ended


def probe(link: Link) -> tuple[list[int], list[float]]:
    """UDP probes from a robot to the base through the switch: (sequences, one-way delays)."""
    with Hosts(1, link, seed=7) as hosts:
        hosts.pin_neighbours()  # else the first probes wait (or die) in lossy ARP: not the link
        receiver = hosts.popen(hosts.base, [sys.executable, PROBE, "recv", "47000", "30"])
        assert json.loads(readline(receiver.stdout, 20)) == {"ready": True}
        sender = hosts.popen(
            hosts.robots[0],
            [
                sys.executable,
                PROBE,
                "send",
                hosts.address(hosts.base),
                "47000",
                str(PROBES),
                str(PROBE_INTERVAL_MS),
            ],
        )
        sender.communicate(timeout=60)
        out, _ = receiver.communicate(timeout=60)
    result = json.loads(out.strip().splitlines()[-1])
    return result["sequences"], result["delays_ms"]


def test_lossy_switch_drops_and_delays() -> None:
    sequences, delays = probe(LOSSY)
    loss = 1 - len(set(sequences)) / PROBES
    assert 0.07 <= loss <= 0.13, loss  # 10%: 1500 probes give about +-2.3 points (3 sd)
    # 50 +- 10 ms; a loaded machine's scheduling adds to both (measured up to 17 ms sd)
    assert 45.0 <= statistics.mean(delays) <= 65.0, statistics.mean(delays)
    assert 6.0 <= statistics.stdev(delays) <= 25.0, statistics.stdev(delays)


def test_clean_switch_is_a_faithful_wire() -> None:
    sequences, delays = probe(CLEAN)
    assert sorted(sequences) == list(range(PROBES)), "lost or duplicated probes"
    assert statistics.median(delays) < 2.0, statistics.median(delays)


def check_run(run: SwarmRun, episodes: int) -> None:
    """Every episode completed over links that really dropped and delayed, without a stall and
    without the sim giving up on a robot."""
    assert not run.timed_out, run.summary()
    assert [e.number for e in run.episodes] == list(range(1, episodes + 1)), run.summary()
    assert run.counters["dropped"] > 0 and run.counters["delayed"] > 0, run.counters
    assert run.dropped() == 0, run.summary()
    assert run.stall_s() < STALL_S, run.summary()


def test_lockstep_swarm_over_lossy_links(ros_env: dict[str, str], tmp_path: Path) -> None:
    episodes = 2  # and the reset between them, over the links
    run = swarm.sim_swarm(
        LOSSY,
        ros_env,
        WEIGHTS,
        tmp_path,
        mode="lockstep",
        episodes=episodes,
        seed=3,
        timeout=75,
        heartbeat_ms=HEARTBEAT_MS,
    )
    check_run(run, episodes)


@pytest.mark.parametrize("exchange", ["launcher", "wait"])
def test_realtime_swarm_over_lossy_links(
    ros_env: dict[str, str], tmp_path: Path, exchange: str
) -> None:
    """As the launcher runs it with LOSSY_LINKS (REALTIME_EXCHANGE and the twin readers) and
    with lockstep's waiting exchange."""
    episodes = 2
    params = {k: str(v).lower() for k, v in (REALTIME_EXCHANGE | LOSSY_LINKS).items()}
    run = swarm.sim_swarm(
        LOSSY,
        ros_env,
        WEIGHTS,
        tmp_path,
        mode="realtime",
        episodes=episodes,
        seed=3,
        timeout=60,
        heartbeat_ms=HEARTBEAT_MS,
        policy_params=params if exchange == "launcher" else None,
    )
    check_run(run, episodes)  # no drop either: not even a robot's first command counts late


def test_bridge_swarm_over_lossy_links(ros_env: dict[str, str], tmp_path: Path) -> None:
    # one run of at most 100 ticks (10 s): it completes whether or not the food is collected
    run = swarm.bridge_swarm(
        LOSSY, ros_env, WEIGHTS, tmp_path, max_steps=100, timeout=60, heartbeat_ms=HEARTBEAT_MS
    )
    check_run(run, 1)
    assert "all robots ready: run starts" in run.log, run.summary()


def test_own_namespaces_only() -> None:
    """The helpers touch nothing but what they made: a failing set-up is undone as well."""
    namespaces.remove_stale()  # what a killed run left: Hosts() would delete it during the test
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    with pytest.raises(RuntimeError, match="the switch did not start"), Hosts(2, Link(loss=2.0)):
        pass  # the switch refuses loss 2.0: Hosts must clean up what it made
    assert namespaces.own_namespaces() == []
    assert subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout == links


def test_shipped_profile_is_installed_and_sets_the_heartbeat() -> None:
    """The profile docs/ros.md tells users to export: installed, well-formed, 100 ms."""
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    installed = (
        Path(__file__).parents[2]
        / "install"
        / "spsp_ros"
        / "share"
        / "spsp_ros"
        / "config"
        / swarm.SHIPPED_PROFILE.name
    )
    assert installed.read_bytes() == swarm.SHIPPED_PROFILE.read_bytes()
    writer = ElementTree.parse(installed).getroot().find("p:data_writer", ns)
    assert writer is not None and writer.get("is_default_profile") == "true"
    period = writer.find("p:times/p:heartbeatPeriod", ns)
    assert period is not None
    seconds = (
        int(period.findtext("p:sec", namespaces=ns))
        + int(period.findtext("p:nanosec", namespaces=ns)) / 1e9
    )
    assert seconds * 1e3 == swarm.SHIPPED_HEARTBEAT_MS == HEARTBEAT_MS
