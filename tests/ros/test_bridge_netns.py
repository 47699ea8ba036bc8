"""Each robot on its own "host": the swarm completes its task over DDS across network
namespaces joined by veth pairs this test makes (no link to the machine's interfaces).

Topology: a hub namespace (the base station: the bridge) holds a Linux bridge; robot i's
namespace (its policy node and its fake robot driver) hangs off it by a veth pair. Shared
memory is switched off (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), so every message crosses the veths,
and the test checks that bytes did flow there.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from spsp_bridge.frames import ArenaFrame
from spsp_bridge.layout import write_layout
from spsp_sim.tasks import FoodCollection

ROBOTS = 3
WEIGHTS = Path(__file__).parents[2] / "weights" / "transfer-food-3.safetensors"
SUBNET = "10.231.{}.{}"
RUN = ["ros2", "run"]


def ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def can_make_namespaces() -> str | None:
    """Why this machine cannot run the test, or None."""
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    if os.geteuid() != 0:
        return "making network namespaces needs root (CAP_NET_ADMIN)"
    return None


class Hosts:
    """A hub namespace with a Linux bridge and one namespace per robot, all torn down after."""

    def __init__(self, tag: str) -> None:
        self.tag, self.hub = tag, f"spsp{tag}hub"
        self.robots = [f"spsp{tag}r{i}" for i in range(ROBOTS)]
        self.subnet = int(tag) % 200 + 20
        ip("netns", "add", self.hub)
        ip("link", "set", "lo", "up", ns=self.hub)
        ip("link", "add", "br0", "type", "bridge", ns=self.hub)
        ip("addr", "add", f"{SUBNET.format(self.subnet, 1)}/24", "dev", "br0", ns=self.hub)
        ip("link", "set", "br0", "up", ns=self.hub)
        ip("route", "add", "224.0.0.0/4", "dev", "br0", ns=self.hub)  # DDS discovery
        for i, ns in enumerate(self.robots):
            ip("netns", "add", ns)
            ip("link", "set", "lo", "up", ns=ns)
            outer = f"sp{tag}v{i}"  # made in the hub, so nothing touches the host's interfaces
            ip("link", "add", outer, "type", "veth", "peer", "name", "eth0", "netns", ns,
               ns=self.hub)  # fmt: skip
            ip("link", "set", outer, "master", "br0", ns=self.hub)
            ip("link", "set", outer, "up", ns=self.hub)
            ip("addr", "add", f"{SUBNET.format(self.subnet, 10 + i)}/24", "dev", "eth0", ns=ns)
            ip("link", "set", "eth0", "up", ns=ns)
            ip("route", "add", "224.0.0.0/4", "dev", "eth0", ns=ns)

    def rx_bytes(self, ns: str) -> int:
        out = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", "/sys/class/net/eth0/statistics/rx_bytes"],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        return int(out.stdout)

    def remove(self) -> None:
        for ns in [*self.robots, self.hub]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def in_ns(ns: str, argv: list[str], env: dict[str, str]) -> subprocess.Popen:
    """`ros2 run PKG EXE ARGS...` inside namespace `ns` (argv: RUN, package, executable, ...)."""
    command = ["ip", "netns", "exec", ns, *argv[:4], "--ros-args", *argv[4:]]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip


def test_swarm_completes_across_network_namespaces(ros_env, tmp_path: Path) -> None:
    why = can_make_namespaces()
    if why:
        pytest.skip(why)
    env = {**ros_env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
           "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}  # fmt: skip
    state = FoodCollection(ROBOTS).sample(1, torch.Generator().manual_seed(4))
    frame = ArenaFrame(2.0)
    food = [frame.to_metres(*xy) for xy in state.landmark_pos[0].tolist()]
    write_layout(tmp_path / "arena.yaml", food, [])
    hosts = Hosts(f"{os.getpid() % 10000}")
    procs: dict[str, subprocess.Popen] = {}
    try:
        layout = ["-p", f"n_agents:={ROBOTS}", "-p", f"entities_file:={tmp_path / 'arena.yaml'}"]
        procs["bridge"] = in_ns(hosts.hub, [*RUN, "spsp_bridge", "bridge_node", *layout], env)
        for i, ns in enumerate(hosts.robots):
            x, y = frame.to_metres(*state.pos[0, i].tolist())
            fake = ["-p", f"robot_id:={i}", "-p", f"x_m:={x}", "-p", f"y_m:={y}",
                    "-p", f"yaw_rad:={0.9 * i}"]  # fmt: skip
            procs[f"fake_{i}"] = in_ns(ns, [*RUN, "spsp_bridge", "fake_robot", *fake], env)
            policy = ["-r", f"__ns:=/robot_{i}", "-p", f"robot_id:={i}",
                      "-p", f"weights:={WEIGHTS}"]  # fmt: skip
            procs[f"policy_{i}"] = in_ns(ns, [*RUN, "spsp_policy", "policy_node", *policy], env)
        try:
            out, _ = procs["bridge"].communicate(timeout=300)
        except subprocess.TimeoutExpired:
            procs["bridge"].kill()
            out, _ = procs["bridge"].communicate()
        received = [hosts.rx_bytes(ns) for ns in hosts.robots]
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(2)
        for proc in procs.values():
            try:
                proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        hosts.remove()
    assert "all robots ready: run starts" in out, out
    assert "episode 1: success=True" in out, out
    assert all(b > 100_000 for b in received), received  # the swarm's traffic crossed the veths
