"""Issue 33's bridge target: fake robots through the bridge, one episode per seed, against
lockstep.

For each robot count and seed, the launcher runs the food task in the sim in lockstep (the
reference: no delay at all) and through the bridge to fake robots with pose latency and noise,
the bridge driving each robot the moment its command of the latest tick arrives
(`act_on_arrival: true`, the default); with `--next-tick` also sending every command at its
next control tick (`act_on_arrival: false`, the bridge before). The fake robots start from the
sim's first layout of the same seed. It prints the ticks to success (or `-` if the run hit
`--max-steps`), the mean command delay the bridge measured (spsp_sim.delay_meter, training's
--delay-ticks terms; the fake robots' pose latency comes on top), and per robot count the
target: every episode solved, their mean length at most twice lockstep's.

    python bench/bridge_delay.py [--robots 6 12] [--seeds 1 ... 10] [--latency-ms 50]
        [--method spsp-rt | --weights FILE] [--processes P] [--next-tick]
        [--markdown docs/bridge.md]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import report

ROS2 = Path(os.environ.get("VIRTUAL_ENV", report.ROOT / ".venv")) / "bin" / "ros2"
LENGTH = re.compile(r"episode 1: S=(\d) reward=\S+ length=(\d+)")
DELAY = re.compile(r"command delay over \d+ robot-steps: .*?\(mean ([\d.]+) ticks")
TARGET = 2.0  # solved within this many times lockstep's ticks


def run(argv: list[str], env: dict[str, str]) -> tuple[int | None, float | None]:
    """Ticks to success (None: not solved) and the bridge's mean delay (None: the sim)."""
    done = subprocess.run(
        [str(ROS2), "run", "spsp_bringup", "swarm", *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    out = done.stdout + done.stderr
    found = LENGTH.search(out)
    if done.returncode != 0 or found is None:
        raise SystemExit(f"swarm {' '.join(argv)} failed ({done.returncode}):\n{out[-3000:]}")
    delay = DELAY.search(out)
    return (int(found[2]) if found[1] == "1" else None), (float(delay[1]) if delay else None)


def weights_for(args: argparse.Namespace, robots: int) -> str:
    """--weights, else the shipped <method>-food-<n> for this many robots."""
    if args.weights:
        return args.weights
    path = report.ROOT / "weights" / f"{args.method}-food-{robots}.safetensors"
    if not path.is_file():
        raise SystemExit(f"no {path.name} in weights/: pass --weights FILE")
    return str(path)


def mean(values: list[int]) -> float:
    return sum(values) / len(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[6, 12])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    parser.add_argument("--latency-ms", type=float, nargs="+", default=[50.0])
    parser.add_argument("--pose-noise-m", type=float, default=0.005)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--method", default="spsp-rt", help="whose shipped food policies")
    parser.add_argument("--weights", help="this policy file at every robot count instead")
    parser.add_argument(
        "--processes",
        type=int,
        help="the robots' policies in this many policy_container processes (default: one "
        "process per robot; a 2-core machine does not run 12 of those at 10 Hz)",
    )
    parser.add_argument(
        "--next-tick",
        action="store_true",
        help="also run the bridge with act_on_arrival false (commands at the next control tick)",
    )
    report.add_markdown_option(parser)
    args = parser.parse_args()
    bench = report.Run("bridge_delay", threads="not set (the launcher's nodes' own)")
    folder = Path(tempfile.mkdtemp(prefix="bridge_delay_"))
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": os.environ.get("BENCH_ROS_DOMAIN_ID", "178"),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(folder / "log"),
    }
    env.pop("ROS_LOCALHOST_ONLY", None)
    modes = (True, False) if args.next_tick else (True,)
    params = {}
    for on in modes:
        params[on] = folder / f"act_on_arrival_{on}.yaml"
        value = str(on).lower()
        params[on].write_text(f"bridge:\n  ros__parameters:\n    act_on_arrival: {value}\n")
    summary = []
    with bench.capture():
        print(
            f"Fake robots, pose noise {args.pose_noise_m * 1000:g} mm, one episode per seed, at "
            f"most {args.max_steps} ticks; ticks to success (- : not solved) and the bridge's "
            "mean command delay.\n"
        )
        for robots in args.robots:
            weights = weights_for(args, robots)
            common = ["--robots", str(robots), "--weights", weights]
            where = "one process per robot"
            if args.processes:
                common += ["--processes", str(min(args.processes, robots))]
                where = f"in {min(args.processes, robots)} policy_container processes"
            print(f"{robots} robots, {Path(weights).name}, {where}:\n")
            head = "| seed | pose latency | lockstep | bridge, act on arrival |"
            print(head + (" bridge, at the next control tick |" if args.next_tick else ""))
            print("|---|---|---|---|" + ("---|" if args.next_tick else ""))
            lengths: dict[tuple[float, bool], list[int | None]] = {}
            references: list[int | None] = []
            for seed in args.seeds:
                lockstep, _ = run([*common, "--seed", str(seed), "--episodes", "1"], env)
                references.append(lockstep)
                for latency in args.latency_ms:
                    cells = []
                    for on in modes:
                        ticks, delay = run(
                            [
                                *common,
                                "--backend",
                                "bridge",
                                "--seed",
                                str(seed),
                                "--pose-noise-m",
                                str(args.pose_noise_m),
                                "--latency-ms",
                                str(latency),
                                "--max-steps",
                                str(args.max_steps),
                                "--bridge-params",
                                str(params[on]),
                            ],
                            env,
                        )
                        lengths.setdefault((latency, on), []).append(ticks)
                        shown = "-" if ticks is None else str(ticks)
                        cells.append(f"{shown} ({delay:.2f} ticks late)")
                    reference = "-" if lockstep is None else str(lockstep)
                    print(f"| {seed} | {latency:g} ms | {reference} | " + " | ".join(cells) + " |")
            print()
            for (latency, on), found in lengths.items():
                solved = [t for t in found if t is not None]
                solved_lockstep = [t for t in references if t is not None]
                ratio = (
                    mean(solved) / mean(solved_lockstep) if solved and solved_lockstep else None
                )
                met = len(solved) == len(found) and ratio is not None and ratio <= TARGET
                summary.append(
                    f"| {robots} | {latency:g} ms | {'on arrival' if on else 'next tick'} | "
                    f"{len(solved)} of {len(found)} | "
                    f"{'-' if not solved else f'{mean(solved):.1f}'} | "
                    f"{len(solved_lockstep)} of {len(references)}, "
                    f"{'-' if not solved_lockstep else f'{mean(solved_lockstep):.1f}'} | "
                    f"{'-' if ratio is None else f'{ratio:.2f}'} | {'met' if met else 'missed'} |"
                )
        print(
            f"Target (issue 33): every episode solved through the bridge, mean length at most "
            f"{TARGET:g}x lockstep's.\n"
        )
        print(
            "| robots | pose latency | bridge | solved | mean ticks | lockstep: solved, mean "
            "ticks | ratio | target |"
        )
        print("|---|---|---|---|---|---|---|---|")
        print("\n".join(summary))
    bench.write(args.markdown)


if __name__ == "__main__":
    sys.exit(main())
