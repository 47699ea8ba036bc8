"""The bridge's command delay and what it does to a run: fake robots, one episode per seed.

For each seed and fake-robot pose latency, the launcher runs the food task three ways: the sim
in lockstep (the reference: no delay at all), the bridge driving each robot the moment its
command of the latest tick arrives (`act_on_arrival: true`, the default), and the bridge
sending every command at its next control tick (`act_on_arrival: false`, the bridge before).
The fake robots start from the sim's first layout of the same seed. It prints the ticks to
success (or `-` if the run hit `--max-steps`), the mean command delay the bridge measured
(spsp_sim.delay_meter, training's --delay-ticks terms; the fake robots' pose latency comes on
top), and issue 33's target: solved within twice lockstep's ticks.

    python bench/bridge_delay.py [--robots 6] [--seeds 1 2 3] [--latency-ms 0 50]
        [--weights weights/spsp-skip-food-6.safetensors] [--markdown docs/bridge.md]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--latency-ms", type=float, nargs="+", default=[0.0, 50.0])
    parser.add_argument("--pose-noise-m", type=float, default=0.005)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument(
        "--weights", default=str(report.ROOT / "weights" / "spsp-skip-food-6.safetensors")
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
    params = {}
    for on in (True, False):
        params[on] = folder / f"act_on_arrival_{on}.yaml"
        value = str(on).lower()
        params[on].write_text(f"bridge:\n  ros__parameters:\n    act_on_arrival: {value}\n")
    common = ["--robots", str(args.robots), "--weights", args.weights]
    with bench.capture():
        print(
            f"{args.robots} fake robots, {Path(args.weights).name}, pose noise "
            f"{args.pose_noise_m * 1000:g} mm, one episode per seed, at most {args.max_steps} "
            "ticks; ticks to success (- : not solved) and the bridge's mean command delay.\n"
        )
        print(
            "| seed | pose latency | lockstep | bridge, act on arrival | bridge, at the next "
            f"control tick | target: solved within {TARGET:g}x lockstep |"
        )
        print("|---|---|---|---|---|---|")
        for seed in args.seeds:
            lockstep, _ = run([*common, "--seed", str(seed), "--episodes", "1"], env)
            for latency in args.latency_ms:
                cells, met = [], []
                for on in (True, False):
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
                    shown = "-" if ticks is None else str(ticks)
                    cells.append(f"{shown} ({delay:.2f} ticks late)")
                    ok = ticks is not None and lockstep is not None
                    met.append(ok and ticks <= TARGET * lockstep)
                verdict = f"on arrival {'met' if met[0] else 'missed'}, next tick "
                verdict += "met" if met[1] else "missed"
                reference = "-" if lockstep is None else str(lockstep)
                print(
                    f"| {seed} | {latency:g} ms | {reference} | {cells[0]} | {cells[1]} | "
                    f"{verdict} |"
                )
    bench.write(args.markdown)


if __name__ == "__main__":
    sys.exit(main())
