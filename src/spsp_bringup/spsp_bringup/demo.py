"""The main job: a simulated swarm over ROS 2, recorded to an MCAP bag, plotted from the bag.

    make demo                                   # food collection, 6 robots, spsp-rt, 5 episodes
    python -m spsp_bringup.demo --method transfer --robots 3 --episodes 2 --realtime

Runs `ros2 run spsp_bringup swarm` (the sim node and one policy node per robot, lockstep by
default) with `ros2 bag record -a`, prints every episode's S/reward/length as it ends, then
reads the trajectories back from the bag (with rosbags, not from memory) and writes a PNG.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from spsp_policy.networks import METHODS
from spsp_policy.reports.paper import parse_policy_name
from spsp_ros import topics
from spsp_sim import constants as C

SHIPPED = Path("weights")
INTERIM = Path("training/runs")


# The policy a user puts on robots (RESULTS.md, "Real-time delay"): spsp-rt holds its success
# when a command acts a tick late, as on real robots, where the paper's networks fail. It is
# trained for food only; wolves run the paper's SPSP.
RECOMMENDED = {"food": "spsp-rt", "wolves": "spsp"}


def pick_weights(method: str, task: str, robots: int) -> Path:
    """The shipped policy for this size, else the nearest smaller one (policies transfer to
    more robots), else the newest interim policy of a training run, said loudly."""
    found = (
        (parse_policy_name(p.stem), p) for p in SHIPPED.glob(f"{method}-{task}-*.safetensors")
    )
    sizes = sorted((name[2], p) for name, p in found if name and name[:2] == (method, task))
    fitting = [p for n, p in sizes if n <= robots]
    if fitting:
        return fitting[-1]
    interim = sorted(INTERIM.glob(f"{method}-{task}-*/policy.safetensors"), key=os.path.getmtime)
    if interim:
        print(
            f"demo: NOTE no shipped {method} weights for {task} in {SHIPPED}/ yet; using the "
            f"interim policy of a training run in progress: {interim[-1]}",
            file=sys.stderr,
        )
        return interim[-1]
    raise SystemExit(f"demo: no {method} policy for {task}: train one or pass --weights")


def read_trajectories(bag: Path) -> tuple[dict, dict]:
    """Per episode: robot id -> [(x, y)], and the static entities, from the bag alone."""
    from rosbags.highlevel import AnyReader

    paths: dict[int, dict[int, list[tuple[float, float, int]]]] = {}
    entities: dict[int, list[tuple[int, float, float, float]]] = {}
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic in (topics.STATES, topics.ENTITIES)]
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == topics.ENTITIES:
                entities[msg.episode] = [
                    (e.kind, e.position.x, e.position.y, e.radius) for e in msg.entities
                ]
                continue
            episode = paths.setdefault(msg.episode, {})
            for r in msg.states:
                episode.setdefault(r.id, []).append((r.position.x, r.position.y, r.role))
    return paths, entities


def is_wolves_episode(entities: dict, episode: int) -> bool:
    """True in the wolves task (obstacles present): sheep there are the scripted prey."""
    return any(kind == C.KIND_OBSTACLE for kind, *_ in entities.get(episode, []))


def plot(paths: dict, entities: dict, out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = sorted(paths)
    if not episodes:
        raise SystemExit("demo: the bag holds no robot states")
    fig, axes = plt.subplots(1, len(episodes), figsize=(3.4 * len(episodes), 3.6), squeeze=False)
    for ax, ep in zip(axes[0], episodes, strict=True):
        for kind, x, y, radius in entities.get(ep, []):
            colour = "tab:red" if kind == C.KIND_FOOD else "black"
            ax.add_patch(plt.Circle((x, y), radius, color=colour, alpha=0.6))
        for robot, points in sorted(paths[ep].items()):
            xs, ys, roles = zip(*points, strict=True)
            style = "--" if roles[0] == C.ROLE_SHEEP and is_wolves_episode(entities, ep) else "-"
            ax.plot(xs, ys, style, lw=1.2, label=f"robot {robot}")
            ax.plot(xs[-1], ys[-1], "o", ms=4, color=ax.lines[-1].get_color())
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_aspect("equal")
        ax.set_title(f"episode {ep}", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=["food", "wolves"], default="food")
    p.add_argument("--robots", type=int, default=6)
    p.add_argument("--sheep", type=int, default=1, help="wolves task: prey sheep")
    p.add_argument(
        "--method",
        choices=sorted(METHODS),
        help=f"default: the recommended one per task, {RECOMMENDED}",
    )
    p.add_argument("--weights", type=Path, help="policy file (default: the shipped one)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--realtime", action="store_true", help="fixed-rate stepping, not lockstep")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = p.parse_args(argv)
    args.method = args.method or RECOMMENDED[args.task]
    weights = args.weights or pick_weights(args.method, args.task, args.robots)
    run_dir = args.out / time.strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=True)
    bag = run_dir / "bag"
    command = [
        "ros2",
        "run",
        "spsp_bringup",
        "swarm",
        "--task",
        args.task,
        "--robots",
        str(args.robots),
        "--sheep",
        str(args.sheep),
        "--weights",
        str(weights),
        "--episodes",
        str(args.episodes),
        "--mode",
        "realtime" if args.realtime else "lockstep",
        "--seed",
        str(args.seed),
        "--record",
        str(bag),
    ]
    print(f"demo: {args.method} on {args.task} with {args.robots} robots, weights {weights}")
    code = subprocess.call(command)
    if code != 0:
        raise SystemExit(f"demo: the swarm exited with {code}")
    paths, entities = read_trajectories(bag)
    png = run_dir / "trajectories.png"
    plot(paths, entities, png, f"{args.method.upper()}, {args.task}, {args.robots} robots")
    print(f"demo: bag {bag} (inspect: ros2 bag info {bag}); trajectories {png}")


if __name__ == "__main__":
    main()
