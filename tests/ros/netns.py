"""Hosts of their own for swarm tests and benchmarks: network namespaces joined by a userspace
switch that can drop and delay frames (our stand-in for `tc netem`).

Why userspace: the kernels this project runs on (CI included) have no sch_netem
(CONFIG_NET_SCH_NETEM unset, no modules), so `tc qdisc add ... netem` fails with "Specified
qdisc kind is unknown". The switch here does what netem on the links would do, in one place.

Topology (`Hosts`): a namespace per robot and one for the base station (the sim or bridge
node), each with an `eth0` on one subnet; the other end of every veth pair sits in a "switch"
namespace, which has no addresses and no Linux bridge. In it, `python netns.py switch PORT...`
opens an AF_PACKET socket on each port and forwards frames in user space: it learns source
MACs, sends a unicast frame to the port its destination was seen on and floods the rest
(broadcast, multicast: DDS discovery, unknown destinations) to every other port. Each copy it
sends is dropped with probability `loss`, else delayed by a normal(delay, jitter) time
(clipped at 0; copies may overtake each other, as with netem's jitter). Every frame between two
hosts crosses the switch once: robot <-> base and robot <-> robot alike see one impaired hop.
With loss 0 and delay 0 it forwards each frame at once, unchanged: the clean baseline runs on
the same path as the lossy one.

Nothing outside the namespaces it makes is touched: the veths are created inside them, and
`Hosts.close()` (always reached through `with`) stops the switch and deletes them all.

    python tests/ros/netns.py switch [--loss P] [--delay-ms D] [--jitter-ms J] [--seed S] PORT...
    python tests/ros/netns.py probe-recv PORT SECONDS   # UDP probe: one-way delay and loss
    python tests/ros/netns.py probe-send HOST PORT COUNT INTERVAL_MS
    python tests/ros/netns.py record PATH ROBOTS     # when states and commands arrive (ROS)

The module imports only the standard library at the top: the switch and the probes start in a
fraction of a second. `sim_swarm` and `bridge_swarm` run a whole swarm over the switch (the
tests' and bench/swarm_links.py's one way to do it) and import ROS when called.
"""

from __future__ import annotations

import argparse
import array
import contextlib
import ctypes
import heapq
import itertools
import json
import math
import os
import random
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

SUBNET = "10.231.0"  # private to each set of namespaces: they are not routed anywhere
ETH_P_ALL = 0x0003
SOL_PACKET, PACKET_STATISTICS, PACKET_AUXDATA = 263, 6, 8
TP_STATUS_CSUMNOTREADY = 8  # tpacket_auxdata.tp_status: the sender left the checksum to its NIC
AUXDATA = struct.Struct("=IIIHHHH")  # struct tpacket_auxdata
PREFIX = "spspn"  # every namespace this module makes starts with it (then the owner's pid)


# --- the links ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Link:
    """What every hop through the switch does to a frame copy."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def argv(self) -> list[str]:
        return ["--loss", str(self.loss), "--delay-ms", str(self.delay_ms),
                "--jitter-ms", str(self.jitter_ms)]  # fmt: skip

    def describe(self) -> str:
        if not (self.loss or self.delay_ms or self.jitter_ms):
            return "clean"
        return f"{self.loss:.0%} loss, {self.delay_ms:g} ± {self.jitter_ms:g} ms"


CLEAN = Link()
LOSSY = Link(loss=0.1, delay_ms=50.0, jitter_ms=10.0)  # issue 13's links


def _stats(sock: socket.socket) -> tuple[int, int]:
    """(frames the kernel queued, frames it dropped for a full buffer) since the last call."""
    packets, drops = struct.unpack("II", sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))
    return packets, drops


def complete_checksum(frame: bytes) -> bytes:
    """`frame` with its TCP or UDP checksum filled in, as the sender's NIC would have done.

    A veth hands its peer frames with the checksum offloaded (CHECKSUM_PARTIAL: the field holds
    only the pseudo-header's sum), and a frame re-sent through a packet socket goes out as it is,
    so the receiver would drop it as corrupt. Completing it is RFC 1071's sum over the segment
    (the field included), complemented: byte-order independent, so the native one is used."""
    ethertype = frame[12:14]
    if ethertype == b"\x08\x00":  # IPv4
        start, proto = 14 + 4 * (frame[14] & 0x0F), frame[23]
        end = 14 + int.from_bytes(frame[16:18], "big")  # total length: no link-layer padding
    elif ethertype == b"\x86\xdd":  # IPv6 without extension headers
        start, proto = 54, frame[20]
        end = 54 + int.from_bytes(frame[18:20], "big")
    else:
        return frame
    offset = {6: 16, 17: 6}.get(proto)  # TCP, UDP
    if offset is None or not start + offset + 2 <= end <= len(frame):
        return frame
    segment = frame[start:end]
    words = array.array("H", segment if len(segment) % 2 == 0 else segment + b"\0")
    total = sum(words)
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    checksum = ~total & 0xFFFF or (0xFFFF if proto == 17 else 0)  # UDP: 0 means "none"
    at = start + offset
    return frame[:at] + array.array("H", [checksum]).tobytes() + frame[at + 2 :]


def run_first() -> None:
    """Run this process ahead of ordinary ones (round-robin real-time priority 1, else nice
    -10). netem works in the kernel, ahead of every user process: on a loaded machine the
    switch (and the probes that time it) must not wait behind them for a core either. It
    sleeps in select() between frames and uses a few percent of one core for a swarm."""
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(1))
    except (OSError, AttributeError):
        with contextlib.suppress(OSError):
            os.nice(-10)


def switch(ports: Sequence[str], link: Link, seed: int, out: IO[str]) -> dict[str, float]:
    """Forward frames between `ports` until SIGTERM or SIGINT; returns the counters.

    Prints {"ready": true} once every port's socket is bound (frames before that are lost)."""
    run_first()
    rng = random.Random(seed)
    delay, jitter = link.delay_ms / 1e3, link.jitter_ms / 1e3
    socks = []
    for name in ports:
        sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.setsockopt(SOL_PACKET, PACKET_AUXDATA, 1)  # tells which checksums are not done
        sock.bind((name, ETH_P_ALL))
        sock.setblocking(False)
        _stats(sock)  # reset the kernel's counters: count from here
        socks.append(sock)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    stopping = False

    def stop(signum: int, frame: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.set_wakeup_fd(wake_w)  # a signal during select() wakes it at once
    where: dict[bytes, int] = {}  # source MAC -> port it was seen on
    pending: list[tuple[float, int, int, bytes]] = []  # (due, sequence, port, frame)
    sequence = 0
    c = {"received": 0, "copies": 0, "forwarded": 0, "dropped": 0, "delayed": 0,
         "send_errors": 0, "checksums_completed": 0, "delay_ms_sum": 0.0,
         "late_ms_sum": 0.0, "late_ms_max": 0.0}  # fmt: skip
    print(json.dumps({"ready": True}), file=out, flush=True)

    def send(port: int, frame: bytes) -> None:
        try:
            socks[port].send(frame)
            c["forwarded"] += 1
        except OSError:  # ENOBUFS on a full queue, a port gone at teardown: a lost frame
            c["send_errors"] += 1

    fds = [s.fileno() for s in socks]
    aux_space = socket.CMSG_SPACE(AUXDATA.size)
    while not stopping:
        timeout = max(0.0, pending[0][0] - time.monotonic()) if pending else None
        readable, _, _ = select.select([*fds, wake_r], [], [], timeout)
        now = time.monotonic()
        for port, sock in enumerate(socks):
            if fds[port] not in readable:
                continue
            while True:
                try:
                    frame, ancillary, _, address = sock.recvmsg(65536, aux_space)
                except BlockingIOError:
                    break
                if address[2] == socket.PACKET_OUTGOING:  # our own send, seen on its way out
                    continue
                c["received"] += 1
                for level, kind, data in ancillary:
                    partial = AUXDATA.unpack_from(data)[0] & TP_STATUS_CSUMNOTREADY
                    if level == SOL_PACKET and kind == PACKET_AUXDATA and partial:
                        frame = complete_checksum(frame)
                        c["checksums_completed"] += 1
                where[frame[6:12]] = port
                target = where.get(frame[:6])
                if frame[0] & 1 or target is None:  # group address or not yet seen: flood
                    targets = [p for p in range(len(socks)) if p != port]
                else:
                    targets = [] if target == port else [target]
                for target in targets:
                    c["copies"] += 1
                    if rng.random() < link.loss:
                        c["dropped"] += 1
                        continue
                    wait = max(0.0, rng.gauss(delay, jitter)) if jitter else delay
                    if wait <= 0.0:
                        send(target, frame)
                        continue
                    c["delayed"] += 1
                    c["delay_ms_sum"] += 1e3 * wait
                    sequence += 1
                    heapq.heappush(pending, (now + wait, sequence, target, frame))
        if wake_r in readable:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 512)
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            due, _, target, frame = heapq.heappop(pending)
            late = 1e3 * (now - due)
            c["late_ms_sum"] += late
            c["late_ms_max"] = max(c["late_ms_max"], late)
            send(target, frame)
    c["socket_drops"] = sum(_stats(s)[1] for s in socks)  # the kernel's: our buffer was full
    c["unsent_at_exit"] = len(pending)
    c["cpu_s"] = time.process_time()
    return c


# --- UDP probe: what the switch does to packets, measured from the hosts ----------------------
PROBE = struct.Struct("!Qq")  # sequence number, send time (CLOCK_MONOTONIC ns: one clock for all
# namespaces of a machine, so receive time - send time is the one-way delay)


def probe_recv(port: int, seconds: float, out: IO[str], quiet: float = 5.0) -> None:
    """Receive probes until `quiet` seconds pass without one (after the first), or `seconds`
    in all; print {"sequences": [...], "delays_ms": [...]}."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("0.0.0.0", port))
    run_first()
    print(json.dumps({"ready": True}), file=out, flush=True)
    sequences, delays = [], []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        if not select.select([sock], [], [], min(left, quiet) if delays else left)[0]:
            break
        data = sock.recv(2048)
        received = time.monotonic_ns()
        seq, sent = PROBE.unpack_from(data)
        sequences.append(seq)
        delays.append((received - sent) / 1e6)
    print(json.dumps({"sequences": sequences, "delays_ms": delays}), file=out, flush=True)


def probe_send(host: str, port: int, count: int, interval_ms: float) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    run_first()
    padding = bytes(200 - PROBE.size)  # a DDS-like small datagram
    start = time.monotonic()
    for seq in range(count):
        time.sleep(max(0.0, start + seq * interval_ms / 1e3 - time.monotonic()))
        sock.sendto(PROBE.pack(seq, time.monotonic_ns()) + padding, (host, port))


# --- namespaces ----------------------------------------------------------------------------------
def can_make_namespaces() -> str | None:
    """Why this machine cannot run the namespace tests, or None."""
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    if os.geteuid() != 0:
        return "making network namespaces needs root (CAP_NET_ADMIN)"
    return None


def ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip()}")


def namespaces() -> list[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def own_namespaces() -> list[str]:
    """The namespaces this process made and has not deleted (none, between runs)."""
    return [ns for ns in namespaces() if ns.startswith(f"{PREFIX}{os.getpid()}x")]


def remove_stale() -> None:
    """Delete namespaces a killed run of this module left (their owner's pid is gone)."""
    for ns in namespaces():
        owner = ns[len(PREFIX) :].split("x", 1)[0]
        if ns.startswith(PREFIX) and owner.isdigit() and not Path(f"/proc/{owner}").exists():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def mac(host: int) -> str:
    return f"02:53:50:00:00:{host:02x}"  # fixed, so neighbour entries can be pinned


_count = 0


class Hosts:
    """A base-station namespace and one per robot, each with eth0 on one userspace switch.

    Use as a context manager: leaving it (however) stops the switch and deletes every namespace
    it made. `counters` holds the switch's counters after that."""

    def __init__(self, robots: int, link: Link = CLEAN, seed: int = 0) -> None:
        global _count
        _count += 1
        tag = f"{PREFIX}{os.getpid()}x{_count}"
        self.switch_ns, self.base = f"{tag}sw", f"{tag}base"
        self.robots = [f"{tag}r{i}" for i in range(robots)]
        self.hosts = [self.base, *self.robots]  # host k: address SUBNET.(k + 1), MAC mac(k)
        self.link, self.seed = link, seed
        self.made: list[str] = []
        self.switch_proc: subprocess.Popen | None = None
        self.counters: dict[str, float] = {}

    def address(self, ns: str) -> str:
        return f"{SUBNET}.{self.hosts.index(ns) + 1}"

    def __enter__(self) -> Hosts:
        try:
            self._make()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _add(self, ns: str) -> None:
        ip("netns", "add", ns)
        self.made.append(ns)
        ip("link", "set", "lo", "up", ns=ns)

    def _make(self) -> None:
        remove_stale()
        self._add(self.switch_ns)
        # the switch's own kernel stays quiet on its ports (no IPv6 router solicitations)
        subprocess.run(["ip", "netns", "exec", self.switch_ns, "sh", "-c",
                        "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6"],
                       check=True, capture_output=True)  # fmt: skip
        ports = []
        for k, ns in enumerate(self.hosts):
            self._add(ns)
            port = f"p{k}"  # made in the switch's namespace: nothing touches the host's interfaces
            ip("link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", ns,
               "address", mac(k), ns=self.switch_ns)  # fmt: skip
            ip("link", "set", port, "up", ns=self.switch_ns)
            ip("addr", "add", f"{self.address(ns)}/24", "dev", "eth0", ns=ns)
            ip("link", "set", "eth0", "up", ns=ns)
            ip("route", "add", "224.0.0.0/4", "dev", "eth0", ns=ns)  # DDS discovery
            ports.append(port)
        self.switch_proc = self.popen(
            self.switch_ns, [sys.executable, __file__, "switch", *self.link.argv(),
                             "--seed", str(self.seed), *ports], stderr=subprocess.PIPE,
        )  # fmt: skip
        line = readline(self.switch_proc.stdout, timeout=30)
        if json.loads(line or "{}") != {"ready": True}:
            raise RuntimeError(f"the switch did not start: {line!r}")

    def pin_neighbours(self) -> None:
        """Permanent ARP entries for every pair of hosts: a probe's first packets do not wait
        for (lossy) address resolution."""
        for ns in self.hosts:
            for k, other in enumerate(self.hosts):
                if other != ns:
                    ip("neigh", "replace", self.address(other), "lladdr", mac(k), "dev", "eth0",
                       "nud", "permanent", ns=ns)  # fmt: skip

    def popen(self, ns: str, argv: Sequence[str], env: dict[str, str] | None = None,
              **kwargs: object) -> subprocess.Popen:  # fmt: skip
        """`argv` run inside namespace `ns`, its output (stdout and stderr) on a text pipe.
        It gets SIGTERM if this process dies first (a killed test run leaves no node behind)."""
        kwargs = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, **kwargs}
        return subprocess.Popen(["ip", "netns", "exec", ns, *argv], env=env, text=True,
                                preexec_fn=_terminate_with_parent,
                                **kwargs)  # type: ignore[call-overload]  # fmt: skip

    def rx_bytes(self, ns: str) -> int:
        out = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", "/sys/class/net/eth0/statistics/rx_bytes"],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        return int(out.stdout)

    def close(self) -> dict[str, float]:
        """Stop the switch (its counters: self.counters), delete every namespace made."""
        proc, self.switch_proc = self.switch_proc, None
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            try:
                out, err = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            lines = [line for line in out.splitlines() if line.startswith("{")]
            with contextlib.suppress(ValueError, IndexError):
                self.counters = json.loads(lines[-1])
            if not self.counters or proc.returncode != 0:
                self.counters.setdefault("error", f"exit {proc.returncode}: {err.strip()}")
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.made.clear()
        return self.counters


def _terminate_with_parent() -> None:
    """In the child before exec (`ip netns exec` execs in turn, and the setting survives):
    SIGTERM when the parent dies."""
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def readline(stream: IO[str] | None, timeout: float) -> str:
    """One line of a child's pipe, or "" if none comes within `timeout` seconds."""
    if stream is None or not select.select([stream], [], [], timeout)[0]:
        return ""
    return stream.readline()


# --- processes in the namespaces ---------------------------------------------------------------
# Fast DDS's reliable writers announce what they sent (HEARTBEAT) every 3 s by default, and a
# reader asks for a lost sample only when told of it: on a lossy link a lost states message or
# command waits up to 3 s for its repair, and later samples wait behind it (in-order delivery).
# The project ships a profile (spsp_ros's config/) that has every writer announce every 100 ms;
# `heartbeat_ms` other than that writes a copy with its own period.
SHIPPED_PROFILE = (Path(__file__).resolve().parents[2] / "src" / "spsp_ros" / "config"
                   / "fastdds_lossy_links.xml")  # fmt: skip
SHIPPED_HEARTBEAT_MS = 100.0


def dds_env(
    env: dict[str, str], workdir: Path, heartbeat_ms: float | None = None
) -> dict[str, str]:
    """A test's ROS environment for nodes on separate hosts: discovery over the subnet, and no
    shared memory, so every message between namespaces crosses the switch. With
    `heartbeat_ms`, Fast DDS's writers heartbeat that often (the shipped profile, or a copy in
    `workdir`)."""
    out = {**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    out.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if heartbeat_ms is not None:
        if not 0 < heartbeat_ms < 1000:
            raise ValueError(f"heartbeat_ms must be in (0, 1000), got {heartbeat_ms}")
        profile = SHIPPED_PROFILE
        if heartbeat_ms != SHIPPED_HEARTBEAT_MS:
            profile = workdir / "fastdds_heartbeat.xml"
            period = f"<nanosec>{round(heartbeat_ms * 1e6)}</nanosec>"
            profile.write_text(re.sub(r"<nanosec>\d+</nanosec>", period,
                                      SHIPPED_PROFILE.read_text()))  # fmt: skip
        out["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    return out


def executable(package: str, name: str) -> str:
    """A colcon package's program, started directly (no `ros2 run` process in between)."""
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def stop_all(procs: dict[str, subprocess.Popen], timeout: float = 20) -> dict[str, str]:
    """SIGINT every process still running, then SIGKILL what has not exited; their output."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    out = {}
    for name, proc in procs.items():
        try:
            out[name] = proc.communicate(timeout=timeout)[0] or ""
        except subprocess.TimeoutExpired:
            proc.kill()
            out[name] = proc.communicate()[0] or ""
        except ValueError:  # its output was already read to the end
            out[name] = ""
    return out


# --- a swarm over the switch ---------------------------------------------------------------------
def record(path: Path, robots: int) -> None:
    """Write a JSON line per /swarm/states message and per command, with its arrival time
    (CLOCK_MONOTONIC, and the wall clock of the nodes' log lines), until SIGINT: the swarm's
    progress as the base station saw it."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from spin import spin

    from spsp_msgs.msg import ForceCommand, RobotStateArray
    from spsp_ros import qos, topics

    rclpy.init()
    node = rclpy.create_node("link_recorder")
    with open(path, "w", buffering=1) as f:

        def write(record: dict) -> None:
            f.write(json.dumps({"t": time.monotonic(), "wall": time.time(), **record}) + "\n")

        def on_states(msg: RobotStateArray) -> None:
            write({"states": msg.tick, "episode": msg.episode})

        def on_command(msg: ForceCommand) -> None:
            write({"robot": msg.id, "tick": msg.tick})

        node.create_subscription(RobotStateArray, topics.STATES, on_states, qos.STATES)
        for i in range(robots):
            topic = topics.robot_topic(i, topics.COMMAND)
            node.create_subscription(ForceCommand, topic, on_command, qos.COMMAND)
        print(json.dumps({"ready": True}), flush=True)
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            spin(node)
    rclpy.try_shutdown()


@dataclass(frozen=True)
class Episode:
    number: int
    success: bool
    length: int


EPISODE = re.compile(r"episode (\d+): success=(True|False) reward=\S+ length=(\d+)")
DROPPED = re.compile(r"\[(\d+\.\d+)\] \[sim\]: robot (\d+) silent for \d+ ticks: treated as gone")


def episodes(log: str) -> list[Episode]:
    """The episodes a sim or bridge log reports (`episode k: success=... length=...`)."""
    return [Episode(int(n), s == "True", int(k)) for n, s, k in EPISODE.findall(log)]


@dataclass
class Progress:
    """The swarm's progress as the base station's recorder saw it."""

    ticks: int  # distinct states ticks (from 1)
    wall_s: float  # first to last of them
    states_gap_s: float  # longest wait between two successive ticks
    silent_s: dict[int, float]  # per robot: longest it sent no command while ticks went on
    started_wall: float  # when the first tick arrived (wall clock, as in the nodes' logs)


def progress(path: Path, robots: int) -> Progress:
    """Read a recording. A robot's silences run from the first tick to its first command, from
    command to command, and from its last command to the last tick: a robot that never
    commanded was silent the whole run."""
    states: dict[tuple[int, int], float] = {}  # first arrival of each (episode, tick)
    commands: dict[int, list[float]] = {i: [] for i in range(robots)}
    started_wall = math.inf
    for line in path.read_text().splitlines() if path.exists() else []:
        r = json.loads(line)
        if "states" in r and r["states"] > 0:
            states.setdefault((r["episode"], r["states"]), r["t"])
            started_wall = min(started_wall, r["wall"])
        elif r.get("tick", 0) > 0 and r["robot"] in commands:
            commands[r["robot"]].append(r["t"])
    times = sorted(states.values())
    if not times:
        return Progress(0, 0.0, 0.0, {i: 0.0 for i in range(robots)}, started_wall)

    def longest(marks: list[float]) -> float:
        return max((b - a for a, b in itertools.pairwise(marks)), default=0.0)

    first, last = times[0], times[-1]
    silent = {
        i: longest([first, *sorted(t for t in c if first <= t <= last), last])
        for i, c in commands.items()
    }
    return Progress(len(times), last - first, longest(times), silent, started_wall)


@dataclass
class SwarmRun:
    """What one swarm run over the switch did."""

    log: str  # the base station node's output
    outputs: dict[str, str]  # every process's output, by name
    episodes: list[Episode]
    counters: dict[str, float]  # the switch's
    timed_out: bool  # the base node had not finished within the run's timeout
    progress: Progress
    rx_bytes: list[int] = field(default_factory=list)  # per robot host, after the run

    def stall_s(self) -> float:
        """The longest the swarm went without progress: no new tick, or a robot silent."""
        return max([self.progress.states_gap_s, *self.progress.silent_s.values()])

    def drops(self) -> list[tuple[float, int]]:
        """(wall clock, robot) of each time the sim gave up on a robot (it may have rejoined)."""
        return [(float(t), int(i)) for t, i in DROPPED.findall(self.log)]

    def dropped(self) -> int:
        return len(self.drops())

    def startup_drops(self, window_s: float = 1.0) -> list[int]:
        """Robots dropped within `window_s` of the first tick: before their first commands
        could reach the sim (states, the exchange and a command take about 250 ms over
        LOSSY's links, a repair 100 ms more; the sim drops a robot after 3 ticks, 300 ms)."""
        start = self.progress.started_wall
        return [i for t, i in self.drops() if t - start < window_s]

    def summary(self) -> str:
        """For assertion messages: the switch, the progress, the base log's end."""
        return (f"timed_out={self.timed_out} stall={self.stall_s():.2f} s {self.progress}\n"
                f"switch={self.counters}\n{self.log[-3000:]}")  # fmt: skip


def _swarm(
    hosts: Hosts, env: dict[str, str], workdir: Path, base: list[str],
    robot: list[list[str]], timeout: float,
) -> SwarmRun:  # fmt: skip
    """Start the recorder and `base` in the base namespace, each robot's programs `robot[i]`
    (argvs) in its own; wait up to `timeout` s for the base node; stop everything. Each
    program's output goes to a file (a full pipe would block a chatty node)."""
    logs: dict[str, Path] = {}
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, ns: str, argv: list[str]) -> subprocess.Popen:
        logs[name] = workdir / f"{name}.log"
        with open(logs[name], "w") as log:
            procs[name] = hosts.popen(ns, argv, env, stdout=log)
        return procs[name]

    recording = workdir / "recording.jsonl"
    timed_out = False
    try:
        recorder = hosts.popen(hosts.base, [sys.executable, __file__, "record", str(recording),
                                            str(len(hosts.robots))], env)  # fmt: skip
        procs["recorder"] = recorder
        if json.loads(readline(recorder.stdout, timeout=60) or "{}") != {"ready": True}:
            raise RuntimeError("the recorder did not start")
        for i, ns in enumerate(hosts.robots):
            for k, argv in enumerate(robot[i]):
                start(f"robot{i}_{k}", ns, argv)
        node = start("base", hosts.base, base)
        try:
            node.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
        rx = [hosts.rx_bytes(ns) for ns in hosts.robots]
    finally:
        outputs = stop_all(procs)
        counters = hosts.close()
    outputs.update({name: path.read_text() for name, path in logs.items()})
    return SwarmRun(outputs["base"], outputs, episodes(outputs["base"]), counters, timed_out,
                    progress(recording, len(hosts.robots)), rx)  # fmt: skip


def policy_argv(i: int, weights: Path, params: dict[str, object] | None = None) -> list[str]:
    extra = [a for k, v in (params or {}).items() for a in ("-p", f"{k}:={v}")]
    return [executable("spsp_policy", "policy_node"), "--ros-args", "-r", f"__ns:=/robot_{i}",
            "-p", f"robot_id:={i}", "-p", f"weights:={weights}", *extra]  # fmt: skip


def sim_swarm(
    link: Link, env: dict[str, str], weights: Path, workdir: Path, *, robots: int = 3,
    mode: str = "lockstep", episodes: int = 1, seed: int = 0, timeout: float = 120.0,
    heartbeat_ms: float | None = None, link_seed: int = 0,
    policy_params: dict[str, object] | None = None,
) -> SwarmRun:  # fmt: skip
    """sim_node in the base namespace, a policy node in each robot's, over `link`; the sim
    runs `episodes` and exits (it waits for the robots up to `timeout`, as the run does)."""
    params = {"n_agents": robots, "mode": mode, "episodes": episodes, "seed": seed,
              "markers": "false", "startup_timeout_s": float(timeout)}  # fmt: skip
    base = [executable("spsp_sim", "sim_node"), "--ros-args",
            *[a for k, v in params.items() for a in ("-p", f"{k}:={v}")]]  # fmt: skip
    env = dds_env(env, workdir, heartbeat_ms)
    with Hosts(robots, link, link_seed) as hosts:
        return _swarm(hosts, env, workdir, base,
                      [[policy_argv(i, weights, policy_params)] for i in range(robots)],
                      timeout)  # fmt: skip


def bridge_swarm(
    link: Link, env: dict[str, str], weights: Path, workdir: Path, *, robots: int = 3,
    layout_seed: int = 4, max_steps: int = 0, timeout: float = 120.0,
    heartbeat_ms: float | None = None, link_seed: int = 0,
) -> SwarmRun:  # fmt: skip
    """The hardware bridge in the base namespace; a fake robot and a policy node in each
    robot's: one realtime run from a layout of the task's (drawn with `layout_seed`), until
    success (or `max_steps` ticks, when > 0)."""
    import torch

    from spsp_bridge.frames import ArenaFrame
    from spsp_bridge.layout import write_layout
    from spsp_sim.tasks import FoodCollection

    state = FoodCollection(robots).sample(1, torch.Generator().manual_seed(layout_seed))
    frame = ArenaFrame(2.0)
    food = [frame.to_metres(*xy) for xy in state.landmark_pos[0].tolist()]
    write_layout(workdir / "arena.yaml", food, [])
    base = [executable("spsp_bridge", "bridge_node"), "--ros-args", "-p", f"n_agents:={robots}",
            "-p", f"entities_file:={workdir / 'arena.yaml'}", "-p", f"max_steps:={max_steps}",
            "-p", f"startup_timeout_s:={float(timeout)}"]  # fmt: skip
    per_robot = []
    for i in range(robots):
        x, y = frame.to_metres(*state.pos[0, i].tolist())
        fake = [executable("spsp_bridge", "fake_robot"), "--ros-args", "-p", f"robot_id:={i}",
                "-p", f"x_m:={x}", "-p", f"y_m:={y}", "-p", f"yaw_rad:={0.9 * i}"]  # fmt: skip
        per_robot.append([fake, policy_argv(i, weights)])
    env = dds_env(env, workdir, heartbeat_ms)
    with Hosts(robots, link, link_seed) as hosts:
        return _swarm(hosts, env, workdir, base, per_robot, timeout)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sw = sub.add_parser("switch", help="forward frames between ports, with loss and delay")
    sw.add_argument("ports", nargs="+")
    sw.add_argument("--loss", type=float, default=0.0, help="drop probability of each copy")
    sw.add_argument("--delay-ms", type=float, default=0.0, help="mean one-way delay")
    sw.add_argument("--jitter-ms", type=float, default=0.0, help="its standard deviation")
    sw.add_argument("--seed", type=int, default=0)
    recv = sub.add_parser("probe-recv")
    recv.add_argument("port", type=int)
    recv.add_argument("seconds", type=float)
    send = sub.add_parser("probe-send")
    send.add_argument("host")
    send.add_argument("port", type=int)
    send.add_argument("count", type=int)
    send.add_argument("interval_ms", type=float)
    rec = sub.add_parser("record")
    rec.add_argument("path", type=Path)
    rec.add_argument("robots", type=int)
    args = parser.parse_args(argv)
    if args.command == "record":
        record(args.path, args.robots)
    elif args.command == "switch":
        if not 0.0 <= args.loss <= 1.0 or args.delay_ms < 0 or args.jitter_ms < 0:
            parser.error("loss must be in [0, 1], delay and jitter >= 0")
        link = Link(args.loss, args.delay_ms, args.jitter_ms)
        counters = switch(args.ports, link, args.seed, sys.stdout)
        print(json.dumps(counters), flush=True)
    elif args.command == "probe-recv":
        probe_recv(args.port, args.seconds, sys.stdout)
    else:
        probe_send(args.host, args.port, args.count, args.interval_ms)


if __name__ == "__main__":
    main()
