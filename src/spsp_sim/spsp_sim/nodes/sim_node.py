"""The simulator node: a pymunk world of the swarm, stepped by the robots' force commands.

    ros2 run spsp_sim sim_node --ros-args -p task:=food -p n_agents:=6 -p mode:=lockstep

Publishes every robot's state (/swarm/states, transient local: a late node gets the latest
tick), the static entities (/swarm/entities, transient local), the episode status
(/swarm/episode), visualization markers (/swarm/markers) and /clock for use_sim_time. Subscribes
to /robot_<id>/cmd_force of every learner. The sheep's escape, catches, rewards, success and
resets are the shared task logic of `spsp_sim.tasks`.

Modes:
- lockstep: tick k is published, and the world steps when every live robot's command for tick
  k has arrived or `command_timeout_s` has passed. Runs are reproducible: the same seed and
  weights give the same actions.
- realtime: steps at `rate_hz` with each robot's latest command, as hardware would. Each
  command topic has a best-effort reader beside the reliable one (`on_time_readers`,
  `spsp_ros.qos.on_time`), so a command lost on the way does not hold back the next ones, and
  each episode's entities go out again with its next two states (`ENTITIES_REPEATS`): a robot
  that lost them would otherwise wait for their resend before it could act.

Start-up, in both modes: tick 0's states are published at once, and tick 1 waits until every
robot's policy node has reported ready (a tick-0 command), at most `startup_timeout_s`; the
robots still missing then are named and left out, and each joins at the tick after its node
reports ready (late starts are normal: a policy node takes seconds to load). With
`wait_for_recorder` set to a recorder's node name (the launcher's `--record` sets
`rosbag2_recorder`), tick 1 also waits, within the same `startup_timeout_s`, until that node
subscribes to the sim's topics and to every ready robot's, and has received tick 0's latched
states: a bag then holds the run from its first tick, however long the recorder takes to
discover a hundred robots' topics.

A robot without a command for a tick applies no force (in lockstep, where that tick waited
the whole `command_timeout_s`, a warning says so: the run no longer replays the policies);
after `drop_after_missed` missed ticks in a row it is treated as gone (it leaves the world) and
the rest carry on. A gone robot whose node reports ready again (restarted, or its link back)
rejoins at the next tick, where it left.
In lockstep the world never steps with no robot in play: when the last one is gone (or none was
ready at the start-up timeout) the sim waits for them under the start-up rule (the same log
lines, at most `startup_timeout_s`) and, if none reports ready by then, stops with an error that
names them (exit 2). `stats_path` counts the robot-ticks played without their robot and lists
the robots out of play at the end; the launcher's summary reports both.

The states after an episode's last step, its outcome, are published (and so recorded) with
`terminal = true` before the reset; no command answers them.

One file (over 400 lines): the lockstep and real-time step rules, the robots' drop-out and
rejoin and the start-up gate are one state machine over the same per-robot records.
"""

from __future__ import annotations

import json
import math
import time

import torch
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import Marker, MarkerArray

from spsp_msgs.msg import EpisodeStatus, ForceCommand, RobotStateArray, StaticEntities
from spsp_ros import qos, topics
from spsp_ros.convert import entities_message, states_message
from spsp_ros.endpoints import RecorderGate, deliver_reliable
from spsp_ros.lifecycle import ros_node, spin_until
from spsp_sim import constants as C
from spsp_sim.assignment import library as assignment_library
from spsp_sim.delay_meter import DelayMeter
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.tasks import make_task

# real time: an episode's entities again with this many of its first states (a lost copy costs
# a tick, not a resend)
ENTITIES_REPEATS = 2


class SimNode(Node):
    def __init__(self) -> None:
        super().__init__("sim")
        self.declare_parameter("task", "food")
        self.declare_parameter("n_agents", 3)
        self.declare_parameter("n_sheep", 1)
        self.declare_parameter("n_obstacles", 2)
        self.declare_parameter("seed", 0)
        self.declare_parameter("mode", "lockstep")
        self.declare_parameter("rate_hz", 10.0)
        self.declare_parameter("command_timeout_s", 2.0)
        self.declare_parameter("startup_timeout_s", 60.0)
        self.declare_parameter("wait_for_recorder", "")  # a recorder's node name; "": no wait
        self.declare_parameter("drop_after_missed", 3)
        # real time: a best-effort twin of each command reader (spsp_ros.qos.on_time)
        self.declare_parameter("on_time_readers", True)
        self.declare_parameter("episodes", 0)
        self.declare_parameter("markers", True)
        self.declare_parameter("stats_path", "")  # JSON of tick latencies, written at exit
        p = self.get_parameter
        self.mode = p("mode").value
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be lockstep or realtime, not {self.mode!r}")
        self.task_name = p("task").value
        self.task = make_task(
            self.task_name, p("n_agents").value, p("n_sheep").value, p("n_obstacles").value
        )
        self.world = PymunkSwarmWorld(self.task, seed=p("seed").value)
        assignment_library()  # the food reward's solver loaded (or built) now, not in a tick
        self.n = self.world.state.num_learners
        self.timeout = float(p("command_timeout_s").value)
        self.drop_after = int(p("drop_after_missed").value)
        self.max_episodes = int(p("episodes").value)

        self.states_pub = self.create_publisher(RobotStateArray, topics.STATES, qos.STATES)
        self.entities_pub = self.create_publisher(StaticEntities, topics.ENTITIES, qos.ENTITIES)
        self.episode_pub = self.create_publisher(EpisodeStatus, topics.EPISODE, qos.EPISODE)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.markers_pub = (
            self.create_publisher(MarkerArray, topics.MARKERS, qos.MARKERS)
            if p("markers").value
            else None
        )
        self.commands: dict[int, ForceCommand] = {}
        self.tick_latencies: list[float] = []  # states published -> last command received
        self.stale_commands = 0  # robot-ticks stepped without a command answering that tick
        # realtime: how late the commands act (lockstep waits for them: always on time)
        self.delay = DelayMeter() if self.mode == "realtime" else None
        self.drops: list[tuple[int, int]] = []  # (tick, robot) of each robot treated as gone
        self.absent_robot_ticks = 0  # robot-ticks stepped with that robot out of play
        self.waiting_since: float | None = None  # lockstep, no robot in play: since when
        self.fatal: str | None = None  # the run cannot go on: exit 2 with this reason
        self.states_published = 0
        self.last_command_at = 0.0
        self.received_at: dict[int, float] = {}
        self.ready: set[int] = set()  # reported ready before tick 1
        self.gone: set[int] = set()  # out of play: not ready at the start, or dropped
        self.joining: set[int] = set()  # gone robots that reported ready: back at the next tick
        self.missed = [0] * self.n
        # when each robot came into play: its first command may take that long over a slow link
        self.in_play_since: dict[int, float] = {}
        self.startup_timeout = float(p("startup_timeout_s").value)
        self.recorder = RecorderGate(self, str(p("wait_for_recorder").value))
        self.all_ready_logged = False
        self.next_wait_log = time.monotonic() + 5.0
        twin = self.mode == "realtime" and bool(p("on_time_readers").value)
        for i in range(self.n):
            qos.subscribe(
                self,
                ForceCommand,
                topics.robot_topic(i, topics.COMMAND),
                lambda msg, i=i: self.on_command(i, msg),
                qos.COMMAND,
                twin=twin,
            )

        self.tick = 0
        self.sim_steps = 0  # across episodes, for /clock
        self.episode = 1
        self.finished = False
        self.started = self.first_tick_at = time.monotonic()
        self.tick_started = time.monotonic()
        self.publish_episode_start()
        self.publish_tick()
        # realtime: the step clock. lockstep: only deadlines and start-up; a tick whose last
        # command arrives advances at once, in on_command, not at the next timer wake-up
        period = 1.0 / float(p("rate_hz").value) if self.mode == "realtime" else 0.02
        self.period = period
        self.timer = self.create_timer(period, self.on_timer)
        self.get_logger().info(
            f"{self.task_name} with {self.n} robots, {self.mode} mode, episode {self.episode}"
        )

    # --- time and publishing -------------------------------------------------------------
    def sim_stamp(self):
        nanoseconds = self.sim_steps * round(C.DT * 1e9)  # integer: no drift over long runs
        stamp = Clock().clock
        stamp.sec, stamp.nanosec = divmod(nanoseconds, 1_000_000_000)
        return stamp

    def write_stats(self) -> None:
        """The run's figures: the command delay in the log (realtime), all in `stats_path`."""
        if self.delay is not None and self.tick > 0:
            self.get_logger().info(self.delay.describe(self.period))
        path = str(self.get_parameter("stats_path").value)
        if not path:
            return
        stats = {
            "tick_latency_s": self.tick_latencies,
            "ticks": self.tick,
            "wall_s": time.monotonic() - self.first_tick_at,
            "steps": self.sim_steps,
            "stale_commands": self.stale_commands,
            "drops": self.drops,
            "states_published": self.states_published,
            "absent_robot_ticks": self.absent_robot_ticks,
            "out_of_play": sorted(self.gone),
            "mode": self.mode,
        }
        if self.delay is not None:
            stats["command_delay"] = {
                **self.delay.summary(),
                "text": self.delay.describe(self.period),
            }
        with open(path, "w") as f:
            json.dump(stats, f)

    def publish_episode_start(self) -> None:
        self.entities = entities_message(self.world.state, self.episode, self.sim_stamp())
        self.entities_pub.publish(self.entities)
        # real time: said again with the episode's next ticks' states. A robot cannot act on
        # a new episode's states without its entities, and a lost copy would reach it only
        # with Fast DDS's resend (up to 3 s) while the world steps on without the robot
        self.entities_repeats = ENTITIES_REPEATS if self.mode == "realtime" else 0

    def publish_tick(self, terminal: bool = False) -> None:
        stamp = self.sim_stamp()
        self.clock_pub.publish(Clock(clock=stamp))
        self.states_pub.publish(
            states_message(self.world.state, self.tick, stamp, self.episode, terminal)
        )
        self.states_published += 1  # a bag's count checks against it
        if self.entities_repeats > 0 and not terminal:
            self.entities_repeats -= 1
            self.entities_pub.publish(self.entities)
        if self.delay is not None:
            self.delay.states_out(self.tick, time.monotonic())
        if self.markers_pub is not None:
            self.markers_pub.publish(self.markers(stamp))
        self.tick_started = time.monotonic()

    def markers(self, stamp) -> MarkerArray:
        out = MarkerArray()
        s = self.world.state
        colour = {C.ROLE_SHEEP: (0.2, 0.8, 0.2), C.ROLE_WOLF: (0.3, 0.3, 0.9)}
        for i in range(s.pos.shape[1]):
            if not s.exists[0, i]:
                continue
            rgb = colour[int(s.role[0, i])] if s.alive[0, i] else (0.5, 0.5, 0.5)
            out.markers.append(
                self._disc("robots", i, s.pos[0, i], float(s.radius[0, i]), rgb, stamp)
            )
        for k in range(s.landmark_pos.shape[1]):
            if not s.landmark_exists[0, k]:
                continue
            food = int(s.landmark_kind[0, k]) == C.KIND_FOOD
            rgb = (0.9, 0.2, 0.2) if food else (0.1, 0.1, 0.1)
            radius = float(s.landmark_radius[0, k])
            out.markers.append(self._disc("entities", k, s.landmark_pos[0, k], radius, rgb, stamp))
        return out

    def _disc(self, ns: str, ident: int, pos, radius: float, rgb, stamp) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = topics.ARENA_FRAME, stamp
        m.ns, m.id, m.type, m.action = ns, ident, Marker.CYLINDER, Marker.ADD
        m.pose.position.x, m.pose.position.y = float(pos[0]), float(pos[1])
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = 2.0 * radius
        m.scale.z = 0.02
        m.color.r, m.color.g, m.color.b = rgb
        m.color.a = 1.0
        return m

    # --- commands ------------------------------------------------------------------------
    def on_command(self, robot: int, msg: ForceCommand) -> None:
        if msg.id != robot:
            self.get_logger().warning(
                f"command on robot {robot}'s topic claims id {msg.id}: ignored",
                throttle_duration_sec=5.0,
            )
            return
        force = (msg.force.x, msg.force.y)
        if not all(map(math.isfinite, force)):
            self.get_logger().warning(
                f"robot {robot}: non-finite force {force} ignored", throttle_duration_sec=5.0
            )
            return
        if msg.tick == 0:  # a policy node's ready report
            if self.tick == 0:
                self.ready.add(robot)
            elif robot in self.gone and robot not in self.joining:
                self.joining.add(robot)
                self.get_logger().info(f"robot {robot} reported ready: joins at the next tick")
            return
        held = self.commands.get(robot)
        if self.mode == "realtime" and held is not None and msg.tick <= held.tick:
            return  # real time: the twin readers' copy, or one held back behind a lost one
        if self.mode == "realtime" or msg.tick == self.tick:
            self.commands[robot] = msg
            self.received_at[robot] = self.last_command_at = time.monotonic()
            if self.delay is not None:
                self.delay.command_in(robot, msg.tick, self.last_command_at)
        lockstep_running = (
            self.mode == "lockstep"
            and self.tick > 0
            and not self.finished
            and self.waiting_since is None
        )
        if lockstep_running and all(i in self.commands for i in self.live_robots()):
            self.advance()

    def leave(self, robot: int) -> None:
        self.gone.add(robot)
        self.world.remove_agent(robot)

    def admit_joining(self) -> None:
        """Robots that reported ready while gone come back, from the tick about to start."""
        for robot in sorted(self.joining):
            self.gone.discard(robot)
            self.missed[robot] = 0
            self.in_play_since[robot] = time.monotonic()
            self.world.restore_agent(robot)
            self.get_logger().info(f"robot {robot} rejoins at tick {self.tick + 1}")
        self.joining.clear()

    def wait_for_robots(self) -> None:
        """Lockstep with no robot in play: the start-up rule again. The robots that report
        ready come back at a new tick (the world has not stepped since the last one); none by
        `startup_timeout_s` ends the run."""
        now = time.monotonic()
        waited, gone = now - self.waiting_since, sorted(self.gone)
        if self.joining:
            self.get_logger().info(f"robots {sorted(self.joining)} back after {waited:.1f} s")
            self.waiting_since = None
            self.admit_joining()
            self.tick += 1
            self.publish_tick()
        elif waited >= self.startup_timeout:
            self.fatal = (
                f"no robot in play: robots {gone} dropped out and none reported ready "
                f"again within {waited:.1f} s (startup_timeout_s)"
            )
        elif now >= self.next_wait_log:
            self.next_wait_log = now + 5.0
            self.get_logger().info(
                f"no robot in play: waiting for robots {gone} to report ready "
                f"(0 of {self.n} ready after {waited:.0f} s)"
            )

    def live_robots(self) -> list[int]:
        s = self.world.state  # one tensor op: this runs for every command of a tick
        return (s.exists[0, : self.n] & s.alive[0, : self.n]).nonzero().flatten().tolist()

    def on_timer(self) -> None:
        if self.finished:
            return
        if self.tick == 0:  # start-up: wait for every policy node to be ready
            now = time.monotonic()
            waited, missing = now - self.started, sorted(set(range(self.n)) - self.ready)
            if missing and waited < self.startup_timeout:
                if now >= self.next_wait_log:
                    self.next_wait_log = now + 5.0
                    self.get_logger().info(
                        f"waiting for robots {missing} to report ready "
                        f"({len(self.ready)} of {self.n} ready after {waited:.0f} s)"
                    )
                return
            if not missing and not self.all_ready_logged:
                self.all_ready_logged = True
                self.get_logger().info(f"all {self.n} robots ready after {waited:.1f} s")
            if self.recorder.pending(self.ready, now, waited < self.startup_timeout):
                return
            if missing and self.mode == "lockstep" and not self.ready:
                self.fatal = (
                    f"no robot reported ready within {waited:.1f} s "
                    f"(startup_timeout_s): robots {missing}"
                )
                return
            if missing:
                self.get_logger().warning(
                    f"starting without robots {missing}: not ready after {waited:.1f} s; each "
                    "joins at the tick after its node reports ready"
                )
                for i in missing:
                    self.leave(i)
            self.tick = 1
            self.first_tick_at = time.monotonic()
            self.in_play_since = dict.fromkeys(range(self.n), self.first_tick_at)
            self.publish_tick()
            return
        if self.waiting_since is not None:
            self.wait_for_robots()
            return
        if self.mode == "lockstep":
            live = self.live_robots()
            complete = all(i in self.commands for i in live)
            if not complete and time.monotonic() - self.tick_started < self.timeout:
                return
        self.advance()

    def advance(self) -> None:
        actions = torch.full((self.n,), -1, dtype=torch.long)
        forces = torch.zeros(self.n, 2)
        now = time.monotonic()
        for i in self.live_robots():
            cmd = self.commands.get(i)
            if cmd is not None and now - self.received_at.get(i, now) > self.timeout:
                cmd = None  # realtime: a command older than the timeout is not obeyed
            if cmd is None or cmd.tick != self.tick:
                self.stale_commands += 1  # realtime: obeys the latest command, if not too old
            if cmd is None and now - self.in_play_since.get(i, now) < self.timeout:
                continue  # no command yet, but it has not been in play long: not missed
            if cmd is None:
                self.missed[i] += 1
                if self.missed[i] >= self.drop_after:
                    self.get_logger().warning(
                        f"robot {i} silent for {self.missed[i]} ticks: treated as gone "
                        "(it rejoins when its node reports ready again)"
                    )
                    self.leave(i)
                    self.drops.append((self.tick, i))
                elif self.mode == "lockstep":  # the run leaves the policies' rollout: say so
                    self.get_logger().warning(
                        f"robot {i} silent at tick {self.tick}: no command within "
                        f"command_timeout_s ({self.timeout:g} s), so it applies no force this "
                        f"tick ({self.missed[i]} of {self.drop_after} missed ticks before it is "
                        "treated as gone)"
                    )
                continue
            self.missed[i] = 0
            if self.delay is not None:
                self.delay.acted(self.tick, cmd.tick)
            if cmd.action >= 0:
                actions[i] = cmd.action
            else:
                forces[i] = torch.tensor([cmd.force.x, cmd.force.y])
        if self.mode == "lockstep":
            if self.commands and all(i in self.commands for i in self.live_robots()):
                self.tick_latencies.append(self.last_command_at - self.tick_started)
            self.commands.clear()
            if not self.live_robots():  # nobody to step for: wait, as at start-up
                self.waiting_since = self.next_wait_log = now
                self.wait_for_robots()
                return
        self.absent_robot_ticks += len(self.gone)
        self.world.step(actions, forces)
        self.sim_steps += 1
        status = EpisodeStatus()
        status.header.stamp, status.header.frame_id = self.sim_stamp(), topics.ARENA_FRAME
        status.task, status.episode = self.task_name, self.episode
        status.step = int(self.world.state.step[0])
        status.step_reward, status.episode_reward = (
            self.world.step_reward,
            self.world.episode_reward,
        )
        status.success, status.done = self.world.success, self.world.done
        status.captures = self.world.episode_captures
        status.agents_alive = len(self.live_robots())
        self.episode_pub.publish(status)
        if self.world.done:
            self.tick += 1
            self.publish_tick(terminal=True)  # the outcome, in the record before the reset
            self.get_logger().info(
                f"episode {self.episode}: success={self.world.success} "
                f"reward={self.world.episode_reward:.3f} length={status.step}"
            )
            if self.max_episodes and self.episode >= self.max_episodes:
                self.finished = True
                return
            self.episode += 1
            self.world.reset()
            for i in self.gone:  # robots out of play stay out until they report ready
                self.world.remove_agent(i)
            self.publish_episode_start()
        self.admit_joining()
        self.tick += 1
        self.publish_tick()


DELIVER_S = 2.0  # at most, at the end, for the subscribers to acknowledge the last messages


def deliver_last(node: SimNode, _executor: object) -> None:
    """The run's last states and status reach their subscribers (a recorder) before the
    process goes, however it stops (Ctrl-C included)."""
    waiting = deliver_reliable(node, DELIVER_S)
    if waiting:
        node.get_logger().warning(
            f"not acknowledged by every subscriber within {DELIVER_S:g} s: {', '.join(waiting)}"
        )


def main(args: list[str] | None = None) -> None:
    with ros_node("sim_node", SimNode, (ValueError,), args, on_stop=deliver_last) as (
        node,
        executor,
    ):
        spin_until(executor, lambda: node.finished or node.fatal is not None)
        node.write_stats()
        if node.fatal is not None:
            raise ValueError(node.fatal)
        if node.finished:  # let the last status reach its subscribers
            end = time.monotonic() + 0.5
            spin_until(executor, lambda: time.monotonic() > end)


if __name__ == "__main__":
    main()
