"""Network namespaces for a swarm: a base station's, one per robot, and the switch's.

Each host namespace has an `eth0` on one subnet; the other end of every veth pair is a port in
the switch's namespace (`netlab.switch`), where the switch program runs. Nothing outside the
namespaces made here is touched: the veths are created inside them, and `Hosts.close()`
(always reached through `with`) stops the switch and deletes them all. Every namespace's name
starts with PREFIX and its owner's pid, so a killed run's leftovers are found and removed.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from .programs import readline
from .switch import CLEAN, Link

SUBNET = "10.231.0"  # private to each set of namespaces: they are not routed anywhere
PREFIX = "spspn"  # every namespace this module makes starts with it (then the owner's pid)
SWITCH = Path(__file__).with_name("switch.py")  # run by its path: standard library only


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
        disable_ipv6 = "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6"
        subprocess.run(
            ["ip", "netns", "exec", self.switch_ns, "sh", "-c", disable_ipv6],
            check=True,
            capture_output=True,
        )
        ports = []
        for k, ns in enumerate(self.hosts):
            self._add(ns)
            port = f"p{k}"  # made in the switch's namespace: nothing touches the host's interfaces
            veth = f"link add {port} type veth peer name eth0 netns {ns} address {mac(k)}"
            ip(*veth.split(), ns=self.switch_ns)
            ip("link", "set", port, "up", ns=self.switch_ns)
            ip("addr", "add", f"{self.address(ns)}/24", "dev", "eth0", ns=ns)
            ip("link", "set", "eth0", "up", ns=ns)
            ip("route", "add", "224.0.0.0/4", "dev", "eth0", ns=ns)  # DDS discovery
            ports.append(port)
        self.switch_proc = self.popen(
            self.switch_ns,
            [sys.executable, str(SWITCH), *self.link.argv(), "--seed", str(self.seed), *ports],
            stderr=subprocess.PIPE,
        )
        line = readline(self.switch_proc.stdout, timeout=30)
        if json.loads(line or "{}") != {"ready": True}:
            raise RuntimeError(f"the switch did not start: {line!r}")

    def pin_neighbours(self) -> None:
        """Permanent ARP entries for every pair of hosts: a probe's first packets do not wait
        for (lossy) address resolution."""
        for ns in self.hosts:
            for k, other in enumerate(self.hosts):
                if other != ns:
                    entry = f"{self.address(other)} lladdr {mac(k)} dev eth0 nud permanent"
                    ip("neigh", "replace", *entry.split(), ns=ns)

    def popen(
        self, ns: str, argv: Sequence[str], env: dict[str, str] | None = None, **kwargs: object
    ) -> subprocess.Popen:
        """`argv` run inside namespace `ns`, its output (stdout and stderr) on a text pipe.
        It gets SIGTERM if this process dies first (a killed test run leaves no node behind)."""
        kwargs = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, **kwargs}
        return subprocess.Popen(
            ["ip", "netns", "exec", ns, *argv],
            env=env,
            text=True,
            preexec_fn=_terminate_with_parent,
            **kwargs,
        )  # type: ignore[call-overload]

    def rx_bytes(self, ns: str) -> int:
        out = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", "/sys/class/net/eth0/statistics/rx_bytes"],
            check=True,
            capture_output=True,
            text=True,
        )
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
