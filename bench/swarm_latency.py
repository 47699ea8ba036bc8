"""Lockstep swarm latency: N robots' policy nodes and the sim node on this machine.

For N in {3, 6, 12, 24, 48, 100} robots, with one process per robot (as the launcher's default,
up to 24 robots) and with the robots in 2 and in 1 policy_container processes, it runs one
food-collection episode (50 ticks) in lockstep and prints, from the sim node's own
measurements: the tick latency (states published -> last robot's command received) p50 and
p99, the ticks per second sustained, the resident memory of all policy processes together,
per robot the CPU time of a tick and the memory (what a robot's own computer must have), and
issues 14's and 34's targets where a row has one. The policy is an untrained SPSP network of
the shipped size: the cost of a tick does not depend on what the weights learned.

    python bench/swarm_latency.py [--robots 3 6 12 24 48 100] [--processes N 2 1] [--method spsp]
        [--executor events single] [--json rows.json] [--before rows.json]
    python bench/swarm_latency.py --markdown docs/benchmarks.md   # also rewrite its section

`--before` compares with the rows of another run (`--json`), such as this script run with an
older checkout's install sourced (`source ../old/env.sh; python bench/swarm_latency.py --json
before.json`): same machine, one after the other.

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
from netlab.programs import executable

from spsp_bringup.swarm import robot_groups
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import save_policy
from spsp_ros.lifecycle import KINDS


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def policy_argv(
    group: list[int],
    processes: int,
    robots: int,
    weights: Path,
    params: dict[str, object] | None = None,
) -> list[str]:
    """The launcher's processes: policy_node for one robot each, else policy_container;
    `params` for every robot (the launcher's REALTIME_EXCHANGE in real time)."""
    extra = [a for k, v in (params or {}).items() for a in ("-p", f"{k}:={str(v).lower()}")]
    if processes == robots:
        return [
            executable("spsp_policy", "policy_node"),
            "--ros-args",
            "-r",
            f"__ns:=/robot_{group[0]}",
            "-p",
            f"robot_id:={group[0]}",
            "-p",
            f"weights:={weights}",
            *extra,
        ]
    return [
        executable("spsp_policy", "policy_container"),
        "--ros-args",
        "-p",
        f"robot_ids:={group}",
        "-p",
        f"weights:={weights}",
        *extra,
    ]


def run(
    robots: int, processes: int, weights: Path, domain: int, workdir: Path, executor: str
) -> dict:
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_LOG_DIR=str(workdir / "log"),
        SPSP_EXECUTOR=executor,
    )
    stats = workdir / f"stats-{robots}-{processes}.json"
    groups = robot_groups(robots, processes)
    cpu_files = [workdir / f"cpu-{robots}-{processes}-{k}.json" for k in range(len(groups))]
    nodes = [
        subprocess.Popen(
            policy_argv(group, processes, robots, weights, {"stats_path": cpu}),
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for group, cpu in zip(groups, cpu_files, strict=True)
    ]
    sim = subprocess.Popen(
        [
            executable("spsp_sim", "sim_node"),
            "--ros-args",
            "-p",
            f"n_agents:={robots}",
            "-p",
            "episodes:=1",
            "-p",
            f"stats_path:={stats}",
            "-p",
            "startup_timeout_s:=300.0",
            "-p",
            "markers:=false",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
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
    cpu = cpu_breakdown(cpu_files, data["ticks"])
    rss = sum(memory) if memory else float("nan")
    return {
        "cpu": cpu,
        "robots": robots,
        "processes": processes,
        "executor": executor,
        "p50_ms": 1e3 * statistics.median(latency),
        "p99_ms": 1e3 * latency[min(len(latency) - 1, int(0.99 * len(latency)))],
        "ticks_per_s": data["ticks"] / data["wall_s"],
        "rss_mib": rss,
        "cpu_ms_per_robot": cpu.get("total", float("nan")) / robots,
        "mib_per_robot": rss / robots,
    }


PARTS = ("observation", "forward", "publish")  # inside the callbacks (cpu_account.py)
CALLBACKS = ("states", "vectors", "timer", "entities")


def cpu_breakdown(files: list[Path], ticks: int) -> dict[str, float]:
    """The policy processes' CPU per tick (ms, all processes together), by part."""
    records = [json.loads(f.read_text()) for f in files if f.is_file()]
    if not records or ticks <= 0:
        return {}
    total = sum(r["process_cpu_s"] for r in records)
    main = sum(r["main_thread_cpu_s"] for r in records)
    callbacks = sum(r["seconds"].get(k, 0.0) for r in records for k in CALLBACKS)
    parts = {k: sum(r["seconds"].get(k, 0.0) for r in records) for k in PARTS}
    out = {"total": total, "DDS threads": total - main, "executor": main - callbacks, **parts}
    out["messages, bookkeeping"] = callbacks - sum(parts.values())
    return {k: 1e3 * v / ticks for k, v in out.items()}


# issues 14's and 34's targets: (robots, processes at most, or None: one per robot) -> ticks/s,
# p99 ms (None: no p99 target)
TARGETS = {
    (12, None): (25.0, None),
    (24, None): (10.0, 100.0),
    (24, 2): (20.0, 50.0),
    (100, 2): (5.0, 250.0),
}
MEMORY_TARGET_MIB = {100: 2048.0}  # all policy processes together
CPU_CUT = 4.0  # issue 34: a robot's CPU per tick at 24 robots, one process each, 4x less


def target(robots: int, processes: int) -> tuple[float, float] | None:
    if processes == robots:
        return TARGETS.get((robots, None))
    return TARGETS.get((robots, 2)) if processes <= 2 else None


def verdict(r: dict) -> str:
    """The row's targets, met or missed."""
    parts = []
    goal = target(r["robots"], r["processes"])
    if goal is not None:
        rate, p99 = goal
        ok = r["ticks_per_s"] >= rate and (p99 is None or r["p99_ms"] <= p99)
        text = f">= {rate:g} ticks/s" + (f", p99 <= {p99:g} ms" if p99 is not None else "")
        parts.append(f"{text}: {'met' if ok else 'missed'}")
    memory = MEMORY_TARGET_MIB.get(r["robots"])
    if memory is not None and r["processes"] <= 2:
        ok = r["rss_mib"] <= memory
        parts.append(f"RSS <= {memory / 1024:g} GB: {'met' if ok else 'missed'}")
    return "; ".join(parts) or "-"


def measure(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        torch.manual_seed(0)
        weights = save_policy(
            workdir / "policy.safetensors",
            build_network(NetworkConfig(method=args.method)),
            {"task": {"name": "food"}},
        )
        print(f"{args.method}, lockstep, one episode (50 ticks) per row, {os.cpu_count()} cores\n")
        print(
            "| robots | policy processes | executor | tick latency p50 (ms) | p99 (ms) | "
            "ticks/s | RSS of the policy processes (MiB) | CPU per robot-tick (ms) | "
            "MiB per robot | target |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        rows = []
        for robots in args.robots:
            for processes in sorted(
                {robots if p == "N" else min(int(p), robots) for p in args.processes}, reverse=True
            ):
                if processes == robots and robots > args.max_one_per_robot:
                    continue  # hundreds of ~280 MiB processes: more memory than the machine
                for executor in args.executor:
                    r = run(robots, processes, weights, args.domain, workdir, executor)
                    each = "1 per robot" if processes == robots else str(processes)
                    print(
                        f"| {robots} | {each} | {executor} | {r['p50_ms']:.1f} | "
                        f"{r['p99_ms']:.1f} | {r['ticks_per_s']:.1f} | {r['rss_mib']:,.0f} | "
                        f"{r['cpu_ms_per_robot']:.2f} | {r['mib_per_robot']:.0f} | "
                        f"{verdict(r)} |",
                        flush=True,
                    )
                    rows.append(r)
        print_breakdown(rows)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
        if args.before:
            before = json.loads(args.before.read_text())
            print("\nBefore (the rows of `--before`, another run on this machine):")
            print_breakdown(before)
            print_comparison(before, rows)


def key(r: dict) -> tuple[int, int, str]:
    return r["robots"], r["processes"], r.get("executor", "events")


def print_comparison(before: list[dict], after: list[dict]) -> None:
    """CPU per robot-tick and memory per robot, before and after, with issue 34's target."""
    old = {key(r): r for r in before}
    print(
        "\n| robots | policy processes | CPU per robot-tick before (ms) | after (ms) | "
        "cut | MiB per robot before | after | target |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in after:
        b = old.get(key(r))
        if b is None:
            continue
        cut = b["cpu_ms_per_robot"] / r["cpu_ms_per_robot"]
        goal = "-"
        if r["robots"] == 24 and r["processes"] == r["robots"]:
            goal = f"{CPU_CUT:g}x less: {'met' if cut >= CPU_CUT else 'missed'}"
        each = "1 per robot" if r["processes"] == r["robots"] else str(r["processes"])
        print(
            f"| {r['robots']} | {each} | {b['cpu_ms_per_robot']:.2f} | "
            f"{r['cpu_ms_per_robot']:.2f} | {cut:.1f}x | {b['mib_per_robot']:.0f} | "
            f"{r['mib_per_robot']:.0f} | {goal} |"
        )


def print_breakdown(rows: list[dict]) -> None:
    """Where the policy processes' CPU goes per tick, for every row."""
    kinds = ["DDS threads", "executor", "messages, bookkeeping", *PARTS]
    print(
        "\nThe policy processes' CPU time per tick (ms, all processes together; a tick's "
        "wall time is at least that over the cores free): Fast DDS's own threads, the "
        "executor taking and deserializing messages, the callbacks' message conversion and "
        "exchange bookkeeping, the observation, the forward passes, publishing.\n"
    )
    print("| robots | policy processes | total | " + " | ".join(kinds) + " |")
    print("|---|---|---|" + "---|" * len(kinds))
    for r in rows:
        cpu = r["cpu"]
        if not cpu:
            continue
        each = "1 per robot" if r["processes"] == r["robots"] else str(r["processes"])
        print(
            f"| {r['robots']} | {each} | {cpu['total']:.1f} | "
            + " | ".join(f"{cpu[k]:.1f}" for k in kinds)
            + " |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[3, 6, 12, 24, 48, 100])
    parser.add_argument(
        "--processes",
        nargs="+",
        default=["N", "2", "1"],
        help="policy processes per row: N (one per robot, the default of the "
        "launcher) or a number (policy_container processes)",
    )
    parser.add_argument(
        "--max-one-per-robot",
        type=int,
        default=24,
        help="largest swarm to run with one process per robot",
    )
    parser.add_argument("--method", choices=["spsp", "transfer"], default="spsp")
    parser.add_argument(
        "--domain", type=int, default=110, help="private ROS_DOMAIN_ID (tests use 60-100)"
    )
    parser.add_argument("--executor", nargs="+", choices=KINDS, default=["events"])
    parser.add_argument("--json", type=Path, help="also write the rows to this file")
    parser.add_argument(
        "--before", type=Path, help="compare with the rows of an earlier run (its --json)"
    )
    report.add_markdown_option(parser)
    args = parser.parse_args()
    threads = f"policy processes at 1 torch thread each; this process at {torch.get_num_threads()}"
    bench = report.Run("swarm_latency", threads=threads)
    with bench.capture():
        measure(args)
    bench.write(args.markdown)


if __name__ == "__main__":
    main()
