"""How long each `ros2` verb takes, with the graph daemon and without (`--no-daemon`).

Beside one policy node (its topics, services and parameters: a robot's graph), on a private
ROS_DOMAIN_ID with loopback-only discovery: each verb runs `--repeats` times one after the
other as a user types it, timed from start to exit; the table shows the median and the range.
The daemon row runs after `ros2 daemon start` and a settled graph, as a user's second command
finds it; `--no-daemon` is every command discovering the graph itself (ros2lite's only way
before issue 35). Target (issue 35): the listings (`topic list`, `node list`, `topic info`,
`param list`) under 1 s with the daemon.

    python bench/ros2_verbs.py [--repeats 5] [--markdown tools/ros2lite/README.md]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import report

ROOT = Path(__file__).resolve().parents[1]
ROS2 = Path(os.environ.get("VIRTUAL_ENV", ROOT / ".venv")) / "bin" / "ros2"
NODE = "/robot_0/policy"
LISTINGS = {"topic list", "node list", "topic info", "param list"}
TARGET_S = 1.0
VERBS: list[tuple[str, list[str]]] = [
    ("topic list", ["topic", "list"]),
    ("topic list -t -c", ["topic", "list", "-t", "-c"]),
    ("node list", ["node", "list"]),
    ("topic info", ["topic", "info", "/robot_0/semantic"]),
    ("node info", ["node", "info", NODE]),
    ("param list", ["param", "list"]),
    ("param get", ["param", "get", NODE, "robot_id"]),
    ("param set", ["param", "set", NODE, "neighbour_timeout_s", "1.0"]),
    ("param get (missing node, --timeout 0)", ["param", "get", "/nobody", "x", "--timeout", "0"]),
]


def timed(env: dict[str, str], args: list[str]) -> tuple[float, int]:
    start = time.monotonic()
    done = subprocess.run([str(ROS2), *args], env=env, capture_output=True, text=True)
    return time.monotonic() - start, done.returncode


def measure(env: dict[str, str], repeats: int, daemon: bool) -> dict[str, list[float]]:
    extra = [] if daemon else ["--no-daemon"]
    times: dict[str, list[float]] = {}
    for name, args in VERBS:
        times[name] = []
        for _ in range(repeats):
            seconds, code = timed(env, [*args, *extra])
            expected = 1 if "missing" in name else 0
            if code != expected:
                raise RuntimeError(f"ros2 {' '.join(args)} exited with {code}")
            times[name].append(seconds)
    return times


def cell(values: list[float]) -> str:
    return f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    report.add_markdown_option(parser)
    args = parser.parse_args()
    bench = report.Run("ros2_verbs", threads="not used (the verbs are Python and DDS)")
    log_dir = tempfile.mkdtemp(prefix="ros2_verbs_")
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": os.environ.get("BENCH_ROS_DOMAIN_ID", "177"),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": log_dir,
    }
    env.pop("ROS_LOCALHOST_ONLY", None)
    node = subprocess.Popen(
        [
            str(ROS2),
            "run",
            "spsp_policy",
            "policy_node",
            "--ros-args",
            "-r",
            "__ns:=/robot_0",
            "-p",
            "robot_id:=0",
            "-p",
            f"weights:={ROOT / 'weights' / 'spsp-food-3.safetensors'}",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with bench.capture():
            subprocess.run([str(ROS2), "daemon", "stop"], env=env, capture_output=True)
            direct = measure(env, args.repeats, daemon=False)
            subprocess.run(
                [str(ROS2), "daemon", "start"], env=env, check=True, capture_output=True
            )
            time.sleep(5.0)  # a settled graph: what a user's second command finds
            with_daemon = measure(env, args.repeats, daemon=True)
            print(
                f"Beside one policy node; each verb {args.repeats} times, seconds from start "
                "to exit, median (range).\n"
            )
            print("| verb | with the daemon | `--no-daemon` | target | |")
            print("|---|---|---|---|---|")
            for name, _ in VERBS:
                target, met = "-", ""
                if name in LISTINGS:
                    target = f"< {TARGET_S:g} s with the daemon"
                    met = "met" if statistics.median(with_daemon[name]) < TARGET_S else "missed"
                times = f"{cell(with_daemon[name])} | {cell(direct[name])}"
                print(f"| `{name}` | {times} | {target} | {met} |")
    finally:
        subprocess.run([str(ROS2), "daemon", "stop"], env=env, capture_output=True)
        node.terminate()
        node.wait(timeout=30)
    bench.write(args.markdown)


if __name__ == "__main__":
    sys.exit(main())
