"""The userspace switch: forwards frames between its ports, dropping and delaying each copy.

Topology (`netlab.namespaces.Hosts`): every host's `eth0` is one end of a veth pair whose other
end, a port, sits in a "switch" namespace that has no addresses and no Linux bridge. In it,
this program opens an AF_PACKET socket on each port and forwards frames in user space: it learns
source MACs, sends a unicast frame to the port its destination was seen on and floods the rest
(broadcast, multicast: DDS discovery, unknown destinations) to every other port. Each copy it
sends is dropped with probability `loss`, else delayed by a normal(delay, jitter) time (clipped
at 0; copies may overtake each other, as with netem's jitter). Every frame between two hosts
crosses the switch once: robot <-> base and robot <-> robot alike see one impaired hop. With
loss 0 and delay 0 it forwards each frame at once, unchanged: the clean baseline runs on the
same path as the lossy one.

    python tools/netlab/netlab/switch.py [--loss P] [--delay-ms D] [--jitter-ms J] [--seed S] \
        PORT...

It prints {"ready": true} once every port is bound and its counters as JSON when stopped
(SIGTERM or SIGINT). Standard library only, and run by its path: it starts in a fraction of a
second.
"""

from __future__ import annotations

import argparse
import array
import contextlib
import heapq
import json
import os
import random
import select
import signal
import socket
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO

ETH_P_ALL = 0x0003
SOL_PACKET, PACKET_STATISTICS, PACKET_AUXDATA = 263, 6, 8
TP_STATUS_CSUMNOTREADY = 8  # tpacket_auxdata.tp_status: the sender left the checksum to its NIC
AUXDATA = struct.Struct("=IIIHHHH")  # struct tpacket_auxdata


@dataclass(frozen=True)
class Link:
    """What every hop through the switch does to a frame copy."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def argv(self) -> list[str]:
        """The switch program's options for this link."""
        flags = {"--loss": self.loss, "--delay-ms": self.delay_ms, "--jitter-ms": self.jitter_ms}
        return [arg for flag, value in flags.items() for arg in (flag, str(value))]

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
    c = {
        "received": 0,
        "copies": 0,
        "forwarded": 0,
        "dropped": 0,
        "delayed": 0,
        "send_errors": 0,
        "checksums_completed": 0,
        "delay_ms_sum": 0.0,
        "late_ms_sum": 0.0,
        "late_ms_max": 0.0,
    }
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ports", nargs="+")
    parser.add_argument("--loss", type=float, default=0.0, help="drop probability of each copy")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="mean one-way delay")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="its standard deviation")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not 0.0 <= args.loss <= 1.0 or args.delay_ms < 0 or args.jitter_ms < 0:
        parser.error("loss must be in [0, 1], delay and jitter >= 0")
    link = Link(args.loss, args.delay_ms, args.jitter_ms)
    counters = switch(args.ports, link, args.seed, sys.stdout)
    print(json.dumps(counters), flush=True)


if __name__ == "__main__":
    main()
