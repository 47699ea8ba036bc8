"""Swarm over lossy links: S% on clean links and on links with 10% loss and 50 ± 10 ms delay.

Each robot's policy node runs on its own "host" (a network namespace) and the sim node on the
base station's, joined by the userspace switch of tools/netlab (the kernel has no netem):
every frame between two hosts crosses one hop that drops 10% of copies and delays each by a
normal(50, 10) ms time; the clean cells take the same path with the impairment off. Per cell
(lockstep, real time as the launcher runs it or real time with lockstep's waiting exchange;
clean or lossy; Fast DDS's default writer heartbeat of 3 s or a faster one) the sim runs
`--episodes` episodes of the food task with one seed, so both links start from the same
states. It prints S% (episodes solved) with its 95% Wilson interval, the mean
episode length in ticks, the ticks per second sustained, how often the sim dropped a silent
robot, the longest stall (no new tick, or a robot without a command), and the target: lossy
S% within 5 points of clean.

    sudo -E env PATH=$PATH python bench/swarm_links.py [--episodes 20]
        [--modes lockstep realtime-wait realtime-reliable realtime] [--heartbeat-ms default 100]
        [--weights weights/spsp-rt-food-3.safetensors]
    python bench/swarm_links.py --markdown docs/benchmarks.md   # also rewrite its section

Needs root (it makes network namespaces) and iproute2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import report
import torch
from netlab.namespaces import can_make_namespaces
from netlab.swarm import sim_swarm
from netlab.switch import CLEAN, LOSSY, Link

from spsp_policy.presets import LOSSY_LINKS, REALTIME_EXCHANGE

TARGET_POINTS = 5.0
# row name: the sim's mode, the policy nodes' exchange settings, the sim's. "realtime" is the
# launcher's real time with LOSSY_LINKS (twin best-effort readers, spsp_ros.qos.on_time);
# "realtime-reliable" without the twins (a lost sample holds back the next ones until it is
# resent); "realtime-wait" is real time with lockstep's exchange (every round waits 0.25 s)
PRESET = {k: str(v).lower() for k, v in (REALTIME_EXCHANGE | LOSSY_LINKS).items()}
NO_TWINS = {"on_time_readers": "false"}
MODES = {
    "lockstep": ("lockstep", {}, {}),
    "realtime-wait": ("realtime", {}, {}),
    "realtime-reliable": ("realtime", PRESET | NO_TWINS, NO_TWINS),
    "realtime": ("realtime", PRESET, {}),
}


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate, in percent."""
    if n == 0:
        return 0.0, 100.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * max(0.0, centre - half), 100 * min(1.0, centre + half)


def cell(
    args: argparse.Namespace, mode: str, link: Link, heartbeat: float | None, workdir: Path
) -> dict:
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(args.domain),
        ROS_LOG_DIR=str(workdir / "log"),
        PYTHONUNBUFFERED="1",
    )
    run = sim_swarm(
        link,
        env,
        args.weights,
        workdir,
        robots=args.robots,
        mode=MODES[mode][0],
        episodes=args.episodes,
        seed=args.seed,
        timeout=args.timeout_s,
        heartbeat_ms=heartbeat,
        policy_params=MODES[mode][1],
        sim_params=MODES[mode][2],
    )
    eps = run.episodes
    solved = sum(e.success for e in eps)
    p = run.progress
    return {
        "episodes": len(eps),
        "s_pct": 100 * solved / len(eps) if eps else float("nan"),
        "ci": wilson(solved, len(eps)),
        "length": sum(e.length for e in eps) / len(eps) if eps else float("nan"),
        # steps, not states messages: an episode's outcome is one more, sent at once
        "ticks_per_s": sum(e.length for e in eps) / p.wall_s if p.wall_s > 0 else float("nan"),
        "dropped": run.dropped(),
        "startup_drops": len(run.startup_drops()),
        "stall_s": run.stall_s(),
        "timed_out": run.timed_out,
        "copies_dropped": run.counters.get("dropped", 0) / max(1, run.counters.get("copies", 1)),
        "late_ms": run.counters.get("late_ms_sum", 0.0) / max(1, run.counters.get("delayed", 1)),
    }


def measure(args: argparse.Namespace) -> None:
    links = [("clean", CLEAN), ("lossy", LOSSY)]
    print(
        f"{args.weights.stem}, {args.robots} robots, {args.episodes} episodes per cell (sim "
        f"seed {args.seed}: the same starts on both links); lossy: {LOSSY.describe()} "
        f"per hop, every pair of hosts one hop apart; {os.cpu_count()} cores\n"
    )
    print(
        "| mode | DDS heartbeat | link | episodes | S% (95% CI) | mean length | ticks/s | "
        "robots dropped | longest stall (s) | lossy S% within 5 points of clean |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    notes = []
    for mode in args.modes:
        for heartbeat in args.heartbeat_ms:
            clean = None
            for name, link in links:
                with tempfile.TemporaryDirectory(prefix="swarm_links-") as tmp:
                    r = cell(args, mode, link, heartbeat, Path(tmp))
                target = ""
                if name == "clean":
                    clean = r
                elif clean is not None:
                    diff = r["s_pct"] - clean["s_pct"]
                    met = abs(diff) <= TARGET_POINTS
                    target = f"{'met' if met else 'missed'} ({diff:+.0f} points)"
                    notes.append(
                        f"{mode}, heartbeat {hb_name(heartbeat)}: the switch dropped "
                        f"{r['copies_dropped']:.1%} of frame copies and sent delayed "
                        f"ones {r['late_ms']:.1f} ms late on average"
                    )
                lo, hi = r["ci"]
                episodes = f"{r['episodes']}" + (" (timed out)" if r["timed_out"] else "")
                print(
                    f"| {mode} | {hb_name(heartbeat)} | {name} | {episodes} | "
                    f"{r['s_pct']:.0f} ({lo:.0f}-{hi:.0f}) | {r['length']:.1f} | "
                    f"{r['ticks_per_s']:.1f} | {dropped(r)} | {r['stall_s']:.1f} | "
                    f"{target} |",
                    flush=True,
                )
    print()
    for note in notes:
        print(f"- {note}")
    print(
        "- longest stall: the longest time without a new tick or with a robot sending no "
        "command; the sim obeys no command older than 2 s (command_timeout_s) and drops a "
        "robot after 3 ticks without one"
    )


def dropped(r: dict) -> str:
    at_start = f" ({r['startup_drops']} in the first second)" if r["startup_drops"] else ""
    return f"{r['dropped']}{at_start}"


def hb_name(heartbeat: float | None) -> str:
    return "Fast DDS default (3 s)" if heartbeat is None else f"{heartbeat:g} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="per cell (>= 20 for S%%)")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=list(MODES),
        default=list(MODES),
        help="realtime: with the launcher's REALTIME_EXCHANGE; realtime-wait: "
        "every round waits for every vector, as in lockstep",
    )
    parser.add_argument(
        "--heartbeat-ms",
        nargs="+",
        default=["default", "100"],
        help="Fast DDS writer heartbeat period: 'default' (3 s) or milliseconds",
    )
    parser.add_argument(
        "--weights", type=Path, default=report.ROOT / "weights" / "spsp-rt-food-3.safetensors"
    )
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=1200.0,
        help="longest a cell may run; its finished episodes still count",
    )
    parser.add_argument(
        "--domain", type=int, default=112, help="private ROS_DOMAIN_ID (tests use 60-100)"
    )
    report.add_markdown_option(parser)
    args = parser.parse_args()
    why = can_make_namespaces()
    if why:
        sys.exit(f"swarm_links: {why}; run it as root (sudo -E env PATH=$PATH python ...)")
    try:
        args.heartbeat_ms = [None if h == "default" else float(h) for h in args.heartbeat_ms]
    except ValueError:
        parser.error("--heartbeat-ms takes 'default' or milliseconds")
    args.weights = args.weights.resolve()
    threads = f"policy nodes at 1 torch thread each; this process at {torch.get_num_threads()}"
    bench = report.Run("swarm_links", threads=threads)
    with bench.capture():
        measure(args)
    bench.write(args.markdown)


if __name__ == "__main__":
    main()
