"""Real-time soak: N robots (one policy process each) and the sim node at `rate_hz` for minutes.

Prints what a long real-time run loses: ticks missed (the sim's steps behind the wall clock at
`rate_hz`), stale commands (robot-ticks stepped without a command answering that tick: the
robot kept its previous one), robots dropped, and each process's resident memory growth from
the end of a warm-up to the end of the run. Targets: 0 robots dropped, RSS growth < 5%.

    python bench/swarm_soak.py                               # 24 robots, 10 Hz, 10 minutes
    python bench/swarm_soak.py --robots 6 --minutes 1        # a quick look
    python bench/swarm_soak.py --markdown docs/benchmarks.md # also rewrite its section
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
from swarm_latency import executable, policy_argv, rss_mib

from spsp_bringup.swarm import robot_groups
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import save_policy
from spsp_policy.presets import REALTIME_EXCHANGE

RSS_GROWTH_TARGET = 0.05


def soak(args: argparse.Namespace, workdir: Path) -> dict:
    torch.manual_seed(0)
    weights = save_policy(
        workdir / "policy.safetensors",
        build_network(NetworkConfig(method=args.method)),
        {"task": {"name": "food"}},
    )
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(args.domain),
        ROS_LOG_DIR=str(workdir / "log"),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
    )
    stats = workdir / "stats.json"
    procs: dict[str, subprocess.Popen] = {}
    processes = args.processes or args.robots
    for group in robot_groups(args.robots, processes):  # as the launcher runs real time
        argv = policy_argv(group, processes, args.robots, weights, REALTIME_EXCHANGE)
        procs[f"robot_{group[0]}"] = subprocess.Popen(
            argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
    log = (workdir / "sim.log").open("w")
    procs["sim"] = subprocess.Popen(
        [
            executable("spsp_sim", "sim_node"),
            "--ros-args",
            "-p",
            f"n_agents:={args.robots}",
            "-p",
            "mode:=realtime",
            "-p",
            f"rate_hz:={args.rate_hz}",
            "-p",
            "episodes:=0",
            "-p",
            f"stats_path:={stats}",
            "-p",
            "startup_timeout_s:=300.0",
            "-p",
            "markers:=false",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    baseline: dict[str, float] = {}
    last: dict[str, float] = {}
    try:
        give_up = time.monotonic() + 600.0
        while "robots ready after" not in (workdir / "sim.log").read_text():  # start-up done
            if procs["sim"].poll() is not None or time.monotonic() > give_up:
                raise SystemExit("swarm_soak: the sim did not start ticking")
            time.sleep(0.5)
        started = time.monotonic()
        end = started + 60.0 * args.minutes
        while time.monotonic() < end:
            time.sleep(5.0)
            last = {name: rss_mib(p.pid) for name, p in procs.items() if p.poll() is None}
            if not baseline and time.monotonic() - started >= args.warmup_s:
                baseline = dict(last)
        alive = sorted(name for name, p in procs.items() if p.poll() is None)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()
    data = json.loads(stats.read_text())
    growth = {n: last[n] / baseline[n] - 1.0 for n in baseline if n in last}
    expected = data["wall_s"] * args.rate_hz
    return {
        "ticks": data["steps"],  # world steps: a tick number also counts each episode's outcome
        "wall_s": data["wall_s"],
        "ticks_missed": max(0, round(expected) - data["steps"]),
        "stale": data["stale_commands"],
        "robot_ticks": data["steps"] * args.robots,
        "dropped": len(data["drops"]),
        "exited_early": len(procs) - len(alive),
        "growth": growth,
        "rss": last,
    }


def measure(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        r = soak(args, Path(tmp))
    policies = [v for k, v in r["growth"].items() if k.startswith("robot_")]
    worst = max(r["growth"].values()) if r["growth"] else float("nan")
    each = f"in {args.processes} policy processes" if args.processes else "one process each"
    print(
        f"{args.method}, {args.robots} robots ({each}, the launcher's real-time exchange), "
        f"real time at {args.rate_hz:g} Hz, "
        f"{args.minutes:g} min after start-up; RSS growth from {args.warmup_s:.0f} s in to "
        f"the end\n"
    )
    print("| figure | measured | target |")
    print("|---|---|---|")
    rate = r["ticks"] / r["wall_s"]
    print(f"| ticks (rate) | {r['ticks']:,} ({rate:.2f}/s) | {args.rate_hz:g}/s |")
    print(f"| ticks missed | {r['ticks_missed']:,} | 0 |")
    share = r["stale"] / max(1, r["robot_ticks"])
    print(
        f"| stale commands (robot-ticks) | {r['stale']:,} of {r['robot_ticks']:,} "
        f"({100 * share:.1f}%) | - |"
    )
    met = "met" if r["dropped"] == 0 and r["exited_early"] == 0 else "missed"
    print(
        f"| robots dropped | {r['dropped']} ({r['exited_early']} processes exited early) | "
        f"0 ({met}) |"
    )
    met = "met" if worst < RSS_GROWTH_TARGET else "missed"
    print(f"| RSS growth, worst process | {100 * worst:+.1f}% | < 5% ({met}) |")
    if policies:
        print(
            f"| RSS growth, policy nodes median | {100 * statistics.median(policies):+.1f}% | "
            "< 5% |"
        )
    sim_rss = r["rss"].get("sim", float("nan"))
    node_rss = [v for k, v in r["rss"].items() if k.startswith("robot_")]
    print(
        f"| RSS at the end | sim {sim_rss:.0f} MiB, policy processes mean "
        f"{statistics.mean(node_rss):.0f} MiB, all {sum(node_rss):,.0f} MiB | - |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=24)
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--processes", type=int, help="policy processes (default: 1 per robot)")
    parser.add_argument("--warmup-s", type=float, default=60.0, help="RSS baseline this far in")
    parser.add_argument("--method", choices=["spsp", "transfer"], default="spsp")
    parser.add_argument("--domain", type=int, default=111, help="private ROS_DOMAIN_ID")
    report.add_markdown_option(parser)
    args = parser.parse_args()
    bench = report.Run("swarm_soak", threads=f"{torch.get_num_threads()} torch thread(s)")
    with bench.capture():
        measure(args)
    bench.write(args.markdown)


if __name__ == "__main__":
    main()
