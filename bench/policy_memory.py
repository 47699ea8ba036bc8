"""What a policy node's resident memory is made of: one process, one step at a time.

A robot's own computer holds one policy process. This starts one in a child process the way
`policy_node` does and prints its resident set (VmRSS) and, of it, the private part (what
another process does not share: Private_Clean + Private_Dirty of /proc/PID/smaps_rollup) after
each step: the interpreter, numpy, rclpy, torch, the project's modules (spsp_* and the message
packages), rclpy.init, the policy node itself (its DDS participant, the policy file, the
warm-up tick and the encoder's trace), then after the node ran a few seconds.

    python bench/policy_memory.py [--weights weights/spsp-food-24.safetensors]
    python bench/policy_memory.py --markdown docs/benchmarks.md   # also rewrite its section

The floor is what the steps before the node cost: a process that runs the training code's
observations and network imports torch.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import report

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time

def memory():
    fields = {}
    for line in open(f"/proc/{os.getpid()}/smaps_rollup"):
        parts = line.split()
        if len(parts) >= 2 and parts[0].endswith(":") and parts[1].isdigit():
            fields[parts[0][:-1]] = int(parts[1]) / 1024
    private = fields.get("Private_Clean", 0.0) + fields.get("Private_Dirty", 0.0)
    return fields.get("Rss", 0.0), private

def step(name):
    print(json.dumps([name, *memory()]), flush=True)

step("the interpreter")
import numpy
step("numpy")
import rclpy
step("rclpy")
import torch
torch.set_num_threads(1)
step("torch")
from spsp_policy.nodes import policy_node
step("the project's modules and message packages")
rclpy.init(args=["--ros-args", "-p", "robot_id:=0", "-p", "weights:=" + sys.argv[1]])
step("rclpy.init")
node = policy_node.PolicyNode()
step("the policy node: DDS participant, policy file, warm-up tick, encoder trace")
from rclpy.executors import SingleThreadedExecutor
executor = SingleThreadedExecutor()
executor.add_node(node)
end = time.monotonic() + 3.0
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.1)
step("after 3 s of spinning (no swarm)")
node.destroy_node()
rclpy.shutdown()
"""


def measure(weights: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(
            os.environ,
            ROS_DOMAIN_ID="111",
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_LOG_DIR=tmp,
        )
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(weights)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("[")]
    print(f"one policy_node process, {weights.name}\n")
    print("| step | RSS (MiB) | added (MiB) | private (MiB) | added private (MiB) |")
    print("|---|---|---|---|---|")
    last_rss = last_private = 0.0
    for name, rss, private in rows:
        print(
            f"| {name} | {rss:.0f} | {rss - last_rss:+.0f} | {private:.0f} | "
            f"{private - last_private:+.0f} |"
        )
        last_rss, last_private = rss, private
    floor = next(r for r in rows if r[0] == "torch")
    print(
        f"\nThe floor (interpreter, numpy, rclpy, torch): {floor[1]:.0f} MiB resident, "
        f"{floor[2]:.0f} MiB of it private; the node adds {rows[-1][1] - floor[1]:.0f} MiB."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--weights", type=Path, default=ROOT / "weights" / "spsp-food-24.safetensors"
    )
    report.add_markdown_option(parser)
    args = parser.parse_args()
    bench = report.Run("policy_memory", threads="the policy process at 1 torch thread")
    with bench.capture():
        measure(args.weights)
    bench.write(args.markdown)


if __name__ == "__main__":
    main()
