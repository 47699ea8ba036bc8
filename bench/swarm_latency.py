"""Lockstep swarm latency: N policy nodes (one process each) and the sim node on this machine.

For N in {3, 6, 12, 24} robots it runs one food-collection episode (50 ticks) in lockstep and
prints, from the sim node's own measurements: the tick latency (states published -> last
robot's command received) p50 and p99, the ticks per second sustained, and the resident
memory of each policy node. The policy is an untrained SPSP network of the shipped size: the
cost of a tick does not depend on what the weights learned.

    python bench/swarm_latency.py [--robots 3 6 12 24] [--method spsp] [--executor events single]
    python bench/swarm_latency.py --markdown docs/benchmarks.md   # also rewrite its section

With two executors (`spsp_ros.lifecycle`) each size runs with both, one after the other, so the
rows compare on the same machine state.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import report
import torch
from ament_index_python.packages import get_package_prefix

from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import save_policy
from spsp_ros.lifecycle import KINDS


def executable(package: str, name: str) -> str:
    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def run(robots: int, weights: Path, domain: int, workdir: Path, executor: str) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(workdir / "log"), SPSP_EXECUTOR=executor)  # fmt: skip
    stats = workdir / f"stats-{robots}.json"
    nodes = [
        subprocess.Popen(
            [
                executable("spsp_policy", "policy_node"),
                "--ros-args",
                "-r",
                f"__ns:=/robot_{i}",
                "-p",
                f"robot_id:={i}",
                "-p",
                f"weights:={weights}",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for i in range(robots)
    ]
    sim = subprocess.Popen(
        [executable("spsp_sim", "sim_node"), "--ros-args", "-p", f"n_agents:={robots}",
         "-p", "episodes:=1", "-p", f"stats_path:={stats}", "-p", "startup_timeout_s:=300.0",
         "-p", "markers:=false"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    memory = []
    try:
        while sim.poll() is None:
            time.sleep(0.5)
            memory = [rss_mib(p.pid) for p in nodes if p.poll() is None] or memory
    finally:
        for p in [*nodes, sim]:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in [*nodes, sim]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    data = json.loads(stats.read_text())
    latency = sorted(data["tick_latency_s"])
    return {
        "robots": robots,
        "p50_ms": 1e3 * statistics.median(latency),
        "p99_ms": 1e3 * latency[min(len(latency) - 1, int(0.99 * len(latency)))],
        "ticks_per_s": data["ticks"] / data["wall_s"],
        "rss_mib": statistics.mean(memory) if memory else float("nan"),
    }


def measure(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        torch.manual_seed(0)
        weights = save_policy(
            workdir / "policy.safetensors", build_network(NetworkConfig(method=args.method)),
            {"task": {"name": "food"}},
        )  # fmt: skip
        print(f"{args.method}, lockstep, one episode (50 ticks) per row, {os.cpu_count()} cores\n")
        print("| robots | executor | tick latency p50 (ms) | p99 (ms) | ticks/s | "
              "RSS per policy node (MiB) |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for robots in args.robots:
            for executor in args.executor:
                r = run(robots, weights, args.domain, workdir, executor)
                print(f"| {r['robots']} | {executor} | {r['p50_ms']:.1f} | {r['p99_ms']:.1f} | "
                      f"{r['ticks_per_s']:.1f} | {r['rss_mib']:.0f} |", flush=True)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 6, 12, 24])
    parser.add_argument("--method", choices=["spsp", "transfer"], default="spsp")
    parser.add_argument(
        "--domain", type=int, default=110, help="private ROS_DOMAIN_ID (tests use 60-100)"
    )
    parser.add_argument("--executor", nargs="+", choices=KINDS, default=["events"])
    report.add_markdown_option(parser)
    args = parser.parse_args()
    # the policy nodes set no thread count: each runs torch's default, this process's too
    threads = f"policy nodes at torch's default of {torch.get_num_threads()} thread(s) each"
    bench = report.Run("swarm_latency", threads=threads)
    with bench.capture():
        measure(args)
    bench.write(args.markdown)


if __name__ == "__main__":
    main()
