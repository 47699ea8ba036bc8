"""Start a simulated swarm: the sim node and one policy node per robot, as separate processes.

    ros2 run spsp_bringup swarm --task food --robots 6 --weights weights/spsp-food-6.safetensors \\
        --episodes 5 --record runs/bags/demo
    ros2 run spsp_bringup swarm --robots 100 --processes 2 --weights ...  # 50 robots a process
    ros2 run spsp_bringup swarm --backend bridge --robots 3 --weights ...   # fake robots
    ros2 run spsp_bringup swarm --backend bridge --real-robots --bridge-params fleet.yaml ...

Each process starts with `ros2 run`, as a launch file would: the sim node, then
`policy_node --ros-args -r __ns:=/robot_<i> -p robot_id:=<i> -p weights:=...` for every robot
(with `--processes P`: P `policy_container` processes, each hosting a group of robots; in
real time, and with the bridge, with `spsp_policy.presets.REALTIME_EXCHANGE`, in lockstep with
`LOCKSTEP_EXCHANGE`), and, with
--record, `ros2 bag record -a`. A container's node is `policy_container_<first>_<last>` (of
its robots' ids), where its `weights` can be set while the swarm runs. Episode results are
printed as they come (from /swarm/episode); the summary says, from the sim's stats, how many
robot-ticks were played without their robot. Ctrl-C or SIGTERM (or the sim node finishing its
episodes) stops every process with SIGINT, then SIGTERM, then SIGKILL; the exit code is 0 only
if every child exited cleanly and, for a run that ended on its own, no robot that dropped out
was still out of play at the end (a stop asked for exits 0 too, as a node does on Ctrl-C).

One file (over 400 lines): the launcher's options, the command lines it builds for each
backend and the summary rule read together; the processes' lifecycle is `spsp_ros.lifecycle`'s.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from spsp_policy.presets import LOCKSTEP_EXCHANGE, REALTIME_EXCHANGE
from spsp_ros import topics
from spsp_ros.endpoints import RECORDER_NODE

if TYPE_CHECKING:
    from rclpy.node import Node


@dataclass
class Child:
    name: str
    argv: list[str]
    process: subprocess.Popen | None = None


def ros2_run(package: str, executable: str, *ros_args: str) -> list[str]:
    return ["ros2", "run", package, executable, *(("--ros-args", *ros_args) if ros_args else ())]


def plan(args: argparse.Namespace) -> list[Child]:
    """The processes to start; the first is the world (sim node or bridge), whose exit ends
    the run."""
    if args.backend == "bridge":
        children = plan_bridge(args)
    else:
        sim_params = [
            "-p",
            f"task:={args.task}",
            "-p",
            f"n_agents:={args.robots}",
            "-p",
            f"n_sheep:={args.sheep}",
            "-p",
            f"n_obstacles:={args.obstacles}",
            "-p",
            f"seed:={args.seed}",
            "-p",
            f"mode:={args.mode}",
            "-p",
            f"rate_hz:={float(args.rate_hz)}",
            "-p",
            f"episodes:={args.episodes}",
        ]
        sim_params += ["-p", f"stats_path:={args.sim_stats}"]
        children = [Child("sim", ros2_run("spsp_sim", "sim_node", *sim_params))]
    # the bridge's robots are real (or fake) ones: always real time
    realtime = args.mode == "realtime" or args.backend == "bridge"
    exchange = REALTIME_EXCHANGE if realtime else LOCKSTEP_EXCHANGE
    children += plan_policies(args.robots, args.processes or args.robots, args.weights, exchange)
    if args.record:
        # the world's tick 1 waits until the recorder hears every topic: a whole run in the bag
        children[0].argv += ["-p", f"wait_for_recorder:={RECORDER_NODE}"]
        children.append(Child("recorder", ["ros2", "bag", "record", "-o", str(args.record), "-a"]))
    return children


def robot_groups(robots: int, processes: int) -> list[list[int]]:
    """Robot ids 0..robots-1 in `processes` contiguous groups, sizes differing by one at most."""
    size, extra = divmod(robots, processes)
    groups, start = [], 0
    for k in range(processes):
        end = start + size + (k < extra)
        groups.append(list(range(start, end)))
        start = end
    return groups


def plan_policies(
    robots: int, processes: int, weights: str, params: dict[str, object]
) -> list[Child]:
    """One policy_node process per robot, or (fewer processes) policy_container processes
    hosting a group of robots each; `params` for all of them (the real-time preset)."""
    extra = [a for k, v in params.items() for a in ("-p", f"{k}:={str(v).lower()}")]
    if processes == robots:
        return [
            Child(
                f"robot_{i}",
                ros2_run(
                    "spsp_policy",
                    "policy_node",
                    "-r",
                    f"__ns:={topics.robot_namespace(i)}",
                    "-p",
                    f"robot_id:={i}",
                    "-p",
                    f"weights:={weights}",
                    *extra,
                ),
            )
            for i in range(robots)
        ]
    return [
        Child(
            f"robots_{g[0]}-{g[-1]}",
            ros2_run(
                "spsp_policy",
                "policy_container",
                "-p",
                f"robot_ids:=[{', '.join(map(str, g))}]",
                "-p",
                f"weights:={weights}",
                *extra,
                "-r",
                f"policy_container:__node:={container(g)}",
            ),
        )
        for g in robot_groups(robots, processes)
    ]


def container(group: list[int]) -> str:
    """The node name of the container of `group`: its own, so that `ros2 param set
    /policy_container_0_49 weights ...` reaches one process (a node-targeted remap: the hosted
    robots' nodes keep theirs)."""
    return f"policy_container_{group[0]}_{group[-1]}"


def plan_bridge(args: argparse.Namespace) -> list[Child]:
    """The bridge, and unless --real-robots one fake robot driver per robot, placed where the
    simulator would place the robots of episode 1 (the layout file is written beside)."""
    params = [
        "-p",
        f"task:={args.task}",
        "-p",
        f"n_agents:={args.robots}",
        "-p",
        f"n_sheep:={args.sheep}",
        "-p",
        f"max_steps:={args.max_steps}",
        "-p",
        f"arena_side_m:={float(args.arena_side_m)}",
    ]
    if args.bridge_params:
        params += ["--params-file", str(args.bridge_params)]
    if args.real_robots:
        if args.entities:
            params += ["-p", f"entities_file:={args.entities}"]
        return [Child("bridge", ros2_run("spsp_bridge", "bridge_node", *params))]
    starts, entities = fake_layout(args)
    children = [
        Child(
            "bridge",
            ros2_run("spsp_bridge", "bridge_node", *params, "-p", f"entities_file:={entities}"),
        )
    ]
    for i, (x, y) in enumerate(starts):
        fake = [
            "-p",
            f"robot_id:={i}",
            "-p",
            f"x_m:={x}",
            "-p",
            f"y_m:={y}",
            "-p",
            f"yaw_rad:={0.7 * i}",  # headings differ: body-frame cmd_vel matters
            "-p",
            f"latency_s:={args.latency_ms / 1000.0}",
            "-p",
            f"position_noise_m:={args.pose_noise_m}",
            "-p",
            f"seed:={args.seed}",
        ]
        children.append(Child(f"fake_robot_{i}", ros2_run("spsp_bridge", "fake_robot", *fake)))
    return children


def fake_layout(args: argparse.Namespace) -> tuple[list[tuple[float, float]], Path]:
    """Robot starts (wolves, then prey) and a layout file (metres) for a fake-robot run, from
    the task's own sampler."""
    import tempfile

    import torch

    from spsp_bridge.frames import ArenaFrame
    from spsp_bridge.layout import write_layout
    from spsp_sim import constants as C
    from spsp_sim.tasks import make_task

    task = make_task(args.task, args.robots, args.sheep, args.obstacles)
    state = task.sample(1, torch.Generator().manual_seed(args.seed))
    frame = ArenaFrame(float(args.arena_side_m))
    starts = [frame.to_metres(*xy) for xy in state.pos[0].tolist()]
    kinds = state.landmark_kind[0].tolist()
    marks = [frame.to_metres(*xy) for xy in state.landmark_pos[0].tolist()]
    folder = Path(tempfile.mkdtemp(prefix="spsp-fake-arena-"))
    write_layout(
        folder / "arena.yaml",
        [xy for xy, k in zip(marks, kinds, strict=True) if k == C.KIND_FOOD],
        [xy for xy, k in zip(marks, kinds, strict=True) if k == C.KIND_OBSTACLE],
    )
    return starts, folder / "arena.yaml"


def weights_problem(args: argparse.Namespace) -> str | None:
    """Why the weights cannot drive this swarm, before any process starts; None if they can.

    A policy trained at another swarm size is fine (one network serves every size: the
    paper's Fig. 3); one of the other task, or an unreadable file, is not."""
    from spsp_policy.policy_io import PolicyFileError, read_policy_config

    if args.robots < 1:
        return f"--robots must be >= 1, got {args.robots}"
    if args.processes is not None and not 1 <= args.processes <= args.robots:
        return f"--processes must be between 1 and --robots ({args.robots}), got {args.processes}"
    if not Path(args.weights).is_file():
        return f"no weights file {args.weights}"
    try:
        record = read_policy_config(Path(args.weights))
    except PolicyFileError as err:
        return str(err)
    task = record.get("task", {}).get("name")
    if task != args.task:
        return f"{args.weights} was trained on the {task} task, not {args.task}"
    return None


def start(child: Child, env: dict[str, str]) -> None:
    child.process = subprocess.Popen(child.argv, env=env, start_new_session=True)


def _stop(group: list[Child], grace_s: float) -> None:
    """SIGINT the live processes of `group`; SIGTERM, then SIGKILL, those that do not exit."""
    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        live = [c for c in group if c.process is not None and c.process.poll() is None]
        if not live:
            return
        for child in live:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.process.pid, sig)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(c.process.poll() is None for c in live):
            time.sleep(0.05)


def stop_all(children: list[Child], grace_s: float = 10.0) -> None:
    """Stop every child; the recorder only once the others are gone, so it keeps their final
    messages."""
    _stop([c for c in children if c.name != "recorder"], grace_s)
    _stop([c for c in children if c.name == "recorder"], grace_s)


def exit_code(children: list[Child]) -> int:
    """0 when every child exited with 0, or on the SIGINT that stopped it."""
    bad = [
        (c.name, c.process.returncode)
        for c in children
        if c.process is not None and c.process.returncode not in (0, -signal.SIGINT)
    ]
    for name, code in bad:
        print(f"swarm: {name} exited with {code}", file=sys.stderr)
    return 1 if bad else 0


def _play(children: list[Child], env: dict[str, str], node: Node, stop: threading.Event) -> None:
    """Starts the children in order, then spins until the world exits, a robot fails, or
    `stop` is set (by SIGINT or SIGTERM)."""
    import rclpy

    recorder = [c for c in children if c.name == "recorder"]
    for child in recorder:  # record from the first tick
        start(child, env)
    if stop.wait(1.0 if recorder else 0.0):
        return
    sim = children[0]
    start(sim, env)
    # robots only after the launcher hears the sim: a lockstep sim waits for the robots,
    # so no episode status is published before this subscription is connected
    deadline = time.monotonic() + 30.0
    while node.count_publishers(topics.EPISODE) == 0 and time.monotonic() < deadline:
        if sim.process.poll() is not None or stop.is_set():
            break
        rclpy.spin_once(node, timeout_sec=0.05)
    for child in children:
        if child.process is None and not stop.is_set():
            start(child, env)
    failed = None
    while sim.process.poll() is None and failed is None and not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.1)
        failed = next((c for c in children[1:] if c.process.poll() not in (None, 0)), None)
    if failed is not None:  # a robot that cannot run fails the swarm: stop, and say so
        print(f"swarm: {failed.name} failed; stopping the swarm", file=sys.stderr)
    end = time.monotonic() + 1.0  # the world's last statuses
    while time.monotonic() < end and not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)


def run(args: argparse.Namespace) -> int:
    # SIGINT (Ctrl-C) and SIGTERM (a launcher, systemd) only set a flag that the loops check,
    # from the start, as the swarm's nodes do (spsp_ros.lifecycle): rclpy's own handlers would
    # end a spin with KeyboardInterrupt or ExternalShutdownException, whichever came first
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    if args.record and Path(args.record).exists():
        print(f"swarm: {args.record} exists; choose a new bag folder", file=sys.stderr)
        return 2
    problem = weights_problem(args)
    if problem:
        print(f"swarm: error: {problem}", file=sys.stderr)
        return 2
    import tempfile

    stats_dir = tempfile.TemporaryDirectory(prefix="spsp-swarm-")
    args.sim_stats = Path(stats_dir.name) / "sim-stats.json"
    children = plan(args)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from spsp_msgs.msg import EpisodeStatus
    from spsp_ros import qos

    episodes = EpisodePrinter()
    try:
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("swarm_launcher")  # before the children: no status is missed
        node.create_subscription(EpisodeStatus, topics.EPISODE, episodes.on_status, qos.EPISODE)
        _play(children, env, node, stop)
        node.destroy_node()
        rclpy.try_shutdown()
    finally:
        if stop.is_set():
            print("\nswarm: stopping", file=sys.stderr)
        stop_all(children)
    interrupted = stop.is_set()
    stats = read_stats(args.sim_stats)
    stats_dir.cleanup()
    episodes.summary(stats)
    # asked to stop, a swarm whose every child stopped cleanly exits 0, as a node does on
    # SIGINT: ros2run then prints no failure line, ros2 launch "process has finished cleanly"
    code = exit_code(children)
    problem = None if interrupted else out_of_play_problem(stats)
    if problem:
        print(f"swarm: error: {problem}", file=sys.stderr)
        code = code or 1
    return code


def out_of_play_problem(stats: dict | None) -> str | None:
    """Why a run that ended on its own did not run its whole swarm, from the sim's stats: robots
    that dropped out and were still out at the end. None if every robot played to the end."""
    if not stats or not stats.get("out_of_play"):
        return None
    return (
        f"robots {stats['out_of_play']} dropped out and did not come back "
        f"({stats.get('absent_robot_ticks', 0)} robot-ticks played without their robot)"
    )


def read_stats(path: Path) -> dict | None:
    """The sim's stats (written at its exit), or None: the bridge backend, or a sim that died."""
    import json

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


class EpisodePrinter:
    """Prints each finished episode's result and a summary."""

    def __init__(self) -> None:
        self.results: list[tuple] = []

    def on_status(self, msg) -> None:
        if not msg.done or any(r[0] == msg.episode for r in self.results):
            return  # not an end, or replayed (the topic is transient local)
        self.results.append((msg.episode, msg.success, msg.episode_reward, msg.step, msg.captures))
        line = (
            f"episode {msg.episode}: S={int(msg.success)} reward={msg.episode_reward:.3f} "
            f"length={msg.step}"
        )
        if msg.task == "wolves":
            line += f" captures={msg.captures}"
        print(line, flush=True)

    def summary(self, stats: dict | None = None) -> None:
        absent = ""
        if stats is not None:
            absent = f", {stats.get('absent_robot_ticks', 0)} robot-ticks without their robot"
        if not self.results:
            print(f"swarm: no episode finished{absent}", flush=True)
        else:
            wins = sum(r[1] for r in self.results)
            mean = sum(r[2] for r in self.results) / len(self.results)
            print(
                f"swarm: {len(self.results)} episodes, S% "
                f"{100.0 * wins / len(self.results):.1f}, mean reward {mean:.3f}{absent}",
                flush=True,
            )
        if stats is not None and "command_delay" in stats:  # the sim's real-time mode
            print(f"swarm: {stats['command_delay']['text']}", flush=True)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=["food", "wolves"], default="food")
    p.add_argument("--robots", type=int, default=6, help="learning robots (sheep or wolves)")
    p.add_argument("--sheep", type=int, default=1, help="wolves task: prey sheep")
    p.add_argument("--obstacles", type=int, default=2, help="wolves task: obstacles")
    p.add_argument("--weights", required=True, help="policy .safetensors file")
    p.add_argument("--episodes", type=int, default=5, help="0: run until Ctrl-C")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--rate-hz", type=float, default=10.0, help="realtime mode step rate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", type=Path, help="record every topic to this new bag folder")
    p.add_argument(
        "--processes",
        type=int,
        metavar="P",
        help="robots split over P policy_container processes (default: one policy_node "
        "process per robot, as on real robots)",
    )
    bridge = p.add_argument_group("robots (--backend bridge: the hardware bridge, not the sim)")
    bridge.add_argument("--backend", choices=["sim", "bridge"], default="sim")
    bridge.add_argument(
        "--real-robots",
        action="store_true",
        help="drive a real fleet: start no fake robot drivers",
    )
    bridge.add_argument("--bridge-params", type=Path, help="ROS parameter YAML for the bridge")
    bridge.add_argument("--entities", type=Path, help="arena layout YAML (with --real-robots)")
    bridge.add_argument("--arena-side-m", type=float, default=2.0, help="real arena side, m")
    bridge.add_argument("--max-steps", type=int, default=0, help="end the run (0: at success)")
    bridge.add_argument("--latency-ms", type=float, default=0.0, help="fake robots' pose delay")
    bridge.add_argument("--pose-noise-m", type=float, default=0.0, help="fake robots' noise")
    return p


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.backend == "bridge" and args.episodes != 1:
        args.episodes = 1  # real robots cannot be teleported to a new layout
    sys.exit(run(args))


if __name__ == "__main__":
    main()
