"""A whole swarm over the switch: the base station's node (the sim or the hardware bridge) in
the base namespace, each robot's programs in its own, and the recorder; what it did
(`netlab.runs.SwarmRun`). The tests' and bench/swarm_links.py's one way to run it.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from .namespaces import Hosts
from .programs import executable, readline, ros_params, stop_all
from .runs import SwarmRun, episodes, progress
from .switch import Link

RECORDER = Path(__file__).with_name("recorder.py")


# Fast DDS's reliable writers announce what they sent (HEARTBEAT) every 3 s by default, and a
# reader asks for a lost sample only when told of it: on a lossy link a lost states message or
# command waits up to 3 s for its repair, and later samples wait behind it (in-order delivery).
# The project ships a profile (spsp_ros's config/) that has every writer announce every 100 ms;
# `heartbeat_ms` other than that writes a copy with its own period.
SHIPPED_PROFILE = (
    Path(__file__).resolve().parents[3] / "src" / "spsp_ros" / "config" / "fastdds_lossy_links.xml"
)
SHIPPED_HEARTBEAT_MS = 100.0


def dds_env(
    env: dict[str, str], workdir: Path, heartbeat_ms: float | None = None
) -> dict[str, str]:
    """A test's ROS environment for nodes on separate hosts: discovery over the subnet, and no
    shared memory, so every message between namespaces crosses the switch. With
    `heartbeat_ms`, Fast DDS's writers heartbeat that often (the shipped profile, or a copy in
    `workdir`)."""
    out = {**env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    out.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if heartbeat_ms is not None:
        if not 0 < heartbeat_ms < 1000:
            raise ValueError(f"heartbeat_ms must be in (0, 1000), got {heartbeat_ms}")
        profile = SHIPPED_PROFILE
        if heartbeat_ms != SHIPPED_HEARTBEAT_MS:
            profile = workdir / "fastdds_heartbeat.xml"
            period = f"<nanosec>{round(heartbeat_ms * 1e6)}</nanosec>"
            profile.write_text(
                re.sub(r"<nanosec>\d+</nanosec>", period, SHIPPED_PROFILE.read_text())
            )
        out["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    return out


def _swarm(
    hosts: Hosts,
    env: dict[str, str],
    workdir: Path,
    base: list[str],
    robot: list[list[str]],
    timeout: float,
) -> SwarmRun:
    """Start the recorder and `base` in the base namespace, each robot's programs `robot[i]`
    (argvs) in its own; wait up to `timeout` s for the base node; stop everything. Each
    program's output goes to a file (a full pipe would block a chatty node)."""
    logs: dict[str, Path] = {}
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, ns: str, argv: list[str]) -> subprocess.Popen:
        logs[name] = workdir / f"{name}.log"
        with open(logs[name], "w") as log:
            procs[name] = hosts.popen(ns, argv, env, stdout=log)
        return procs[name]

    recording = workdir / "recording.jsonl"
    timed_out = False
    try:
        recorder = hosts.popen(
            hosts.base,
            [sys.executable, str(RECORDER), str(recording), str(len(hosts.robots))],
            env,
        )
        procs["recorder"] = recorder
        if json.loads(readline(recorder.stdout, timeout=60) or "{}") != {"ready": True}:
            raise RuntimeError("the recorder did not start")
        for i, ns in enumerate(hosts.robots):
            for k, argv in enumerate(robot[i]):
                start(f"robot{i}_{k}", ns, argv)
        node = start("base", hosts.base, base)
        try:
            node.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
        rx = [hosts.rx_bytes(ns) for ns in hosts.robots]
    finally:
        outputs = stop_all(procs)
        counters = hosts.close()
    outputs.update({name: path.read_text() for name, path in logs.items()})
    return SwarmRun(
        outputs["base"],
        outputs,
        episodes(outputs["base"]),
        counters,
        timed_out,
        progress(recording, len(hosts.robots)),
        rx,
    )


def policy_argv(i: int, weights: Path, params: dict[str, object] | None = None) -> list[str]:
    """Robot `i`'s policy node, with the parameters `params` after its own."""
    own = ros_params({"robot_id": i, "weights": weights})
    node = [executable("spsp_policy", "policy_node"), "--ros-args", "-r", f"__ns:=/robot_{i}"]
    return [*node, *own, *ros_params(params or {})]


def sim_swarm(
    link: Link,
    env: dict[str, str],
    weights: Path,
    workdir: Path,
    *,
    robots: int = 3,
    mode: str = "lockstep",
    episodes: int = 1,
    seed: int = 0,
    timeout: float = 120.0,
    heartbeat_ms: float | None = None,
    link_seed: int = 0,
    policy_params: dict[str, object] | None = None,
    sim_params: dict[str, object] | None = None,
) -> SwarmRun:
    """sim_node in the base namespace, a policy node in each robot's, over `link`; the sim
    runs `episodes` and exits (it waits for the robots up to `timeout`, as the run does).
    `sim_params`: more of the sim node's parameters."""
    params = {
        "n_agents": robots,
        "mode": mode,
        "episodes": episodes,
        "seed": seed,
        "markers": "false",
        "startup_timeout_s": float(timeout),
        **(sim_params or {}),
    }
    base = [executable("spsp_sim", "sim_node"), "--ros-args", *ros_params(params)]
    env = dds_env(env, workdir, heartbeat_ms)
    with Hosts(robots, link, link_seed) as hosts:
        return _swarm(
            hosts,
            env,
            workdir,
            base,
            [[policy_argv(i, weights, policy_params)] for i in range(robots)],
            timeout,
        )


def bridge_swarm(
    link: Link,
    env: dict[str, str],
    weights: Path,
    workdir: Path,
    *,
    robots: int = 3,
    layout_seed: int = 4,
    max_steps: int = 0,
    timeout: float = 120.0,
    heartbeat_ms: float | None = None,
    link_seed: int = 0,
) -> SwarmRun:
    """The hardware bridge in the base namespace; a fake robot and a policy node in each
    robot's: one realtime run from a layout of the task's (drawn with `layout_seed`), until
    success (or `max_steps` ticks, when > 0)."""
    import torch

    from spsp_bridge.frames import ArenaFrame
    from spsp_bridge.layout import write_layout
    from spsp_sim.tasks import FoodCollection

    state = FoodCollection(robots).sample(1, torch.Generator().manual_seed(layout_seed))
    frame = ArenaFrame(2.0)
    food = [frame.to_metres(*xy) for xy in state.landmark_pos[0].tolist()]
    write_layout(workdir / "arena.yaml", food, [])
    params = {
        "n_agents": robots,
        "entities_file": workdir / "arena.yaml",
        "max_steps": max_steps,
        "startup_timeout_s": float(timeout),
    }
    base = [executable("spsp_bridge", "bridge_node"), "--ros-args", *ros_params(params)]
    per_robot = []
    for i in range(robots):
        x, y = frame.to_metres(*state.pos[0, i].tolist())
        pose = {"robot_id": i, "x_m": x, "y_m": y, "yaw_rad": 0.9 * i}
        fake = [executable("spsp_bridge", "fake_robot"), "--ros-args", *ros_params(pose)]
        per_robot.append([fake, policy_argv(i, weights)])
    env = dds_env(env, workdir, heartbeat_ms)
    with Hosts(robots, link, link_seed) as hosts:
        return _swarm(hosts, env, workdir, base, per_robot, timeout)
