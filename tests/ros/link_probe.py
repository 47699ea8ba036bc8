"""UDP probes: what the switch does to packets (loss, one-way delay), measured from the hosts.

Run inside two of `netlab.namespaces.Hosts`' namespaces (test_lossy_links.py):

    python tests/ros/link_probe.py recv PORT SECONDS          # prints the sequences and delays
    python tests/ros/link_probe.py send HOST PORT COUNT INTERVAL_MS

Both run ahead of ordinary processes, as the switch does (`netlab.switch.run_first`): on a
loaded machine the timing must not wait behind other processes for a core.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import struct
import sys
import time
from typing import IO

from netlab.switch import run_first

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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    recv = sub.add_parser("recv")
    recv.add_argument("port", type=int)
    recv.add_argument("seconds", type=float)
    send = sub.add_parser("send")
    send.add_argument("host")
    send.add_argument("port", type=int)
    send.add_argument("count", type=int)
    send.add_argument("interval_ms", type=float)
    args = parser.parse_args(argv)
    if args.command == "recv":
        probe_recv(args.port, args.seconds, sys.stdout)
    else:
        probe_send(args.host, args.port, args.count, args.interval_ms)


if __name__ == "__main__":
    main()
