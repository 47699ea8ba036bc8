"""Issue 33's latency levers side by side: each n = 6 fine-tuning's snapshots, and the shipped
policy they start from, evaluated with no command delay and with one tick, on the same seeded
episodes; the table goes into RESULTS.md's "latency_levers" section (the latest run only).

    python training/latency_levers.py                 # print the table
    python training/latency_levers.py --page RESULTS.md

A policy that waits a tick for its command to act needs the commands still in flight to know
where it is going (docs/networks.md, command memory): the rows show what training under the
delay gives without them, with the zero-force action, and with them.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = Path("training/runs")
# (row label, policy file relative to ROOT): the runs of campaign.latency_ablations
ROWS = [
    ("shipped spsp-skip-food-6 (no latency training)", "weights/spsp-skip-food-6.safetensors"),
    *[
        (f"{label}, u{u}", f"{RUNS}/{run}/snapshots/policy-u{u:05d}.safetensors")
        for label, run, updates in [
            ("delay 0-2, 4 actions", "latency-spsp-skip-food-6", (60, 120)),
            ("delay 0-2, noop action", "latency-noop-spsp-skip-food-6", (60, 120)),
            ("delay 0-1 (control)", "latency1-spsp-skip-food-6", (120, 240)),
            ("delay 0-1, command memory 2", "latency1-memory-spsp-skip-food-6", (120, 240)),
        ]
        for u in updates
    ],
]
DELAYS = (0.0, 1.0)
EPISODES = 1000


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def table(episodes: int) -> str:
    from spsp_policy.evaluate import EvalSpec, evaluate

    lines = [
        "| policy (food, n = 6) | S% no delay | S% 1-tick delay | gap | MEL no delay "
        "| MEL delay |",
        "|---|---|---|---|---|---|",
    ]
    for label, path in ROWS:
        if not (ROOT / path).is_file():
            lines.append(f"| {label} | not trained | | | | |")
            continue
        m = [
            evaluate(ROOT / path, EvalSpec("food", 6, episodes=episodes, delay_ticks=(d, d)))[
                "metrics"
            ]
            for d in DELAYS
        ]
        s, mel = [x["S%"] for x in m], [x["MEL"]["mean"] for x in m]
        lines.append(
            f"| {label} | {s[0]['mean']:.1f} ± {s[0]['ci95']:.1f} | {s[1]['mean']:.1f} ± "
            f"{s[1]['ci95']:.1f} | {s[0]['mean'] - s[1]['mean']:.1f} | {mel[0]:.2f} | "
            f"{mel[1]:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=EPISODES)
    parser.add_argument("--page", type=Path, help="write the table into this page's section")
    args = parser.parse_args()
    os.chdir(ROOT)
    from spsp_policy.reports import pages
    from spsp_sim.runtime import configure_simulation_process

    configure_simulation_process(1)
    body = table(args.episodes)
    command = "python training/" + " ".join(map(shlex.quote, [Path(__file__).name, *sys.argv[1:]]))
    when = datetime.date.today().isoformat()
    header = (
        f"`{command}` ({when}, {cpu_model()}, {os.cpu_count()} cores; {args.episodes} seeded "
        "episodes per cell, sampled actions; the delay acts on every command of an episode)"
    )
    print(body)
    if args.page:
        pages.write_section(args.page, "latency_levers", f"{header}\n\n{body}")


if __name__ == "__main__":
    main()
