"""The hardware bridge: real (or fake) holonomic robots in place of the sim node.

    ros2 run spsp_bridge bridge_node --ros-args -p n_agents:=3 \\
        -p entities_file:=arena.yaml -p arena_side_m:=3.0 -p pose_pattern:=/vrpn_mocap/{name}/pose

In the wolves task the prey robots (`n_sheep`, ids after the wolves) are steered by the bridge
with the simulator's escape strategy; a caught one stops and stays in the states, not alive.

Policy nodes run unchanged: the bridge publishes the same /swarm/states, /swarm/entities and
/swarm/episode the sim node does (arena units, so policies see what they were trained on), and
takes their /robot_<id>/cmd_force. Per control tick (`rate_hz`, 10 Hz = the training dt) it
integrates each robot's latest force through the training dynamics into a velocity, applies the
safety rules (`RobotChannel`) and publishes a geometry_msgs/Twist on the robot's cmd_vel, in the
body frame by default. Poses come from geometry_msgs/PoseStamped topics (`pose_pattern`), as
vrpn_mocap or motion_capture_tracking publish them; velocities are estimated from them.

The emergency stop (/swarm/estop, std_msgs/Bool) latches: `true` stops every robot until a
`false` clears it. A robot whose commands or poses stop for longer than their timeouts gets zero
velocity (the watchdog). Real robots cannot be teleported, so a run is one episode: it ends on
success (or after `max_steps`, if set), every robot is stopped, and the node exits. The states
it scored last go out once more with `terminal = true` (as the sim's do before a reset), so a
bag of the run holds its outcome.

One file (over 400 lines): the per-tick path from poses to commands (frames, velocity
estimate, safety rules, episode bookkeeping) reads top to bottom; each rule's arithmetic is a
ROS-free module of spsp_bridge.
"""

from __future__ import annotations

import math
import time

import torch
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from std_msgs.msg import Bool

from spsp_bridge.frames import ArenaFrame, yaw_from_quaternion
from spsp_bridge.layout import LayoutEntity, LayoutError, load_layout
from spsp_bridge.robot_channel import CAUGHT, ESTOP, FINISHED, NOT_STARTED, OK, RobotChannel
from spsp_bridge.safety import SafetyLimits
from spsp_bridge.velocity_estimate import VelocityEstimator
from spsp_msgs.msg import EpisodeStatus, ForceCommand, RobotStateArray, StaticEntities
from spsp_ros import qos, topics
from spsp_ros.convert import Landmark, RobotReport, landmarks_message, robot_states_message
from spsp_ros.endpoints import RecorderGate
from spsp_ros.lifecycle import ros_node, spin_until
from spsp_sim import constants as C
from spsp_sim.delay_meter import DelayMeter
from spsp_sim.reports import assemble_state
from spsp_sim.tasks import make_task, mean_learner_reward

ROLES = {"sheep": (C.ROLE_SHEEP, C.FOOD_SHEEP), "wolf": (C.ROLE_WOLF, C.WOLF)}
ENTITY_REPUBLISH_M = 0.01  # a tracked entity that moved this far is published again
STOP_ACK_S = 1.0  # the most the last zeros wait for the robots' drivers to acknowledge them


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class BridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("bridge")
        declare = self.declare_parameter
        declare("task", "food")
        declare("n_agents", 3)
        declare("n_sheep", 0)  # wolves: prey robots n_agents .., steered by the escape strategy
        declare("role", "")  # sheep or wolf; default: the task's learners
        declare("robot_names", [""])  # {name} in the patterns; default robot_<id>
        declare("pose_pattern", topics.POSE_PATTERN)
        declare("cmd_vel_pattern", topics.CMD_VEL_PATTERN)
        declare("twist_frame", "body")  # body (rotated by the measured yaw) or world
        declare("arena_side_m", 2 * C.ARENA_HALF_SIDE)
        declare("arena_origin_x_m", 0.0)
        declare("arena_origin_y_m", 0.0)
        declare("entities_file", "")
        declare("rate_hz", 1.0 / C.DT)
        defaults = SafetyLimits()
        for name in (
            "max_speed_mps",
            "max_accel_mps2",
            "max_force",
            "command_timeout_s",
            "pose_timeout_s",
            "geofence_inset_m",
        ):
            declare(name, float(getattr(defaults, name)))
        declare("velocity_window_s", 0.1)
        declare("velocity_filter_alpha", 0.5)
        declare("startup_timeout_s", 60.0)
        declare("wait_for_recorder", "")  # a recorder's node name: the run starts once it listens
        declare("max_steps", 0)  # 0: run until success
        # a command of the latest tick drives its robot as it arrives, a fraction of a tick
        # after the states, not at the next control tick, a whole tick later
        declare("act_on_arrival", True)
        # a best-effort twin of each command reader (spsp_ros.qos.on_time): over a lossy link a
        # lost command does not hold back the next ones until Fast DDS resends it
        declare("on_time_readers", True)
        p = lambda name: self.get_parameter(name).value  # noqa: E731

        self.task_name = str(p("task"))
        self.n = int(p("n_agents"))
        self.prey = (
            list(range(self.n, self.n + int(p("n_sheep")))) if self.task_name == "wolves" else []
        )
        role = str(p("role")) or ("wolf" if self.task_name == "wolves" else "sheep")
        if role not in ROLES:
            raise ValueError(f"role must be one of {sorted(ROLES)}, not {role!r}")
        self.role, body = ROLES[role]
        # every robot's role and body: the learners, then the prey
        self.bodies = {i: (self.role, body) for i in range(self.n)}
        self.bodies.update({i: (C.ROLE_SHEEP, C.PREY_SHEEP) for i in self.prey})
        if p("twist_frame") not in ("body", "world"):
            raise ValueError(f"twist_frame must be body or world, not {p('twist_frame')!r}")
        self.body_frame = p("twist_frame") == "body"
        self.frame = ArenaFrame(
            float(p("arena_side_m")), float(p("arena_origin_x_m")), float(p("arena_origin_y_m"))
        )
        limits = SafetyLimits(**{k: float(p(k)) for k in defaults.__dataclass_fields__})
        self.dt = 1.0 / float(p("rate_hz"))
        if int(p("max_steps")) < 0:
            raise ValueError(f"max_steps must be >= 0 (0: until success), got {p('max_steps')}")
        self.startup_timeout = float(p("startup_timeout_s"))
        self.act_on_arrival = bool(p("act_on_arrival"))
        self.recorder = RecorderGate(self, str(p("wait_for_recorder")))
        names = [s for s in p("robot_names") if s]
        if names and len(names) != len(self.bodies):
            raise ValueError(f"robot_names has {len(names)} names for {len(self.bodies)} robots")
        if not p("entities_file"):
            raise LayoutError("parameter 'entities_file' is empty: give the arena's layout YAML")
        self.entities: list[LayoutEntity] = load_layout(p("entities_file"), self.frame.scale)
        obstacles = sum(e.kind == C.KIND_OBSTACLE for e in self.entities)
        if self.task_name == "wolves" and not self.prey:
            raise ValueError("the wolves task needs n_sheep >= 1 prey robots")
        # the task logic scores the run (and, for wolves, steers the prey)
        self.task = make_task(
            self.task_name, self.n, len(self.prey), obstacles, max_steps=int(p("max_steps"))
        )

        self.robots: dict[int, RobotChannel] = {}
        self.cmd_vel_pubs = {}
        self.twin_readers = bool(p("on_time_readers"))
        for i, (_, robot_body) in self.bodies.items():
            name = names[i] if names else None
            estimator = VelocityEstimator(
                float(p("velocity_window_s")), float(p("velocity_filter_alpha"))
            )
            cap = robot_body.max_speed if robot_body.max_speed is not None else math.inf
            self.robots[i] = RobotChannel(i, self.frame, limits, self.dt, cap, estimator)
            self.cmd_vel_pubs[i] = self.create_publisher(
                Twist, topics.robot_pattern(str(p("cmd_vel_pattern")), i, name), qos.CMD_VEL
            )
            self.create_subscription(
                PoseStamped,
                topics.robot_pattern(str(p("pose_pattern")), i, name),
                lambda msg, i=i: self.on_pose(i, msg),
                qos.POSE,
            )
            if i in self.prey:
                continue  # the bridge steers the prey itself
            qos.subscribe(
                self,
                ForceCommand,
                topics.robot_topic(i, topics.COMMAND),
                lambda msg, i=i: self.on_command(i, msg),
                qos.COMMAND,
                twin=self.twin_readers,
            )
        for entity in self.entities:
            if entity.pose_topic is not None:
                self.create_subscription(
                    PoseStamped,
                    entity.pose_topic,
                    lambda msg, e=entity: self.on_entity_pose(e, msg),
                    qos.POSE,
                )
        self.create_subscription(Bool, topics.ESTOP, self.on_estop, qos.ESTOP)
        self.states_pub = self.create_publisher(RobotStateArray, topics.STATES, qos.STATES)
        self.entities_pub = self.create_publisher(StaticEntities, topics.ENTITIES, qos.ENTITIES)
        self.episode_pub = self.create_publisher(EpisodeStatus, topics.EPISODE, qos.EPISODE)

        # how late the commands act: on arrival, the fraction of the tick they took to come;
        # at a control tick, from the next step on
        self.delay = DelayMeter()
        self.driven: dict[int, int] = {}  # robot -> the tick whose command drove it on arrival
        self.estopped = False
        self.ready: set[int] = set()
        self.caught: set[int] = set()
        self.tick = 0
        self.episode_reward = 0.0
        self.finished = False
        self.published_entities: list[tuple[float, float]] | None = None
        self.last_status = {i: "" for i in self.robots}
        self.started = time.monotonic()
        self.timer = self.create_timer(self.dt, self.on_timer)
        self.get_logger().info(
            f"{self.task_name} with {self.n} robots and {len(self.prey)} prey, arena "
            f"{self.frame.side_m} m at "
            f"({self.frame.origin_x_m}, {self.frame.origin_y_m}), {p('twist_frame')}-frame "
            f"cmd_vel at {1 / self.dt:g} Hz"
        )

    # --- inputs --------------------------------------------------------------------------
    def on_pose(self, robot: int, msg: PoseStamped) -> None:
        q, pos = msg.pose.orientation, msg.pose.position
        now = time.monotonic()
        stamp = stamp_seconds(msg.header.stamp)
        if stamp == 0.0:  # unstamped source: use the arrival time
            stamp = self.get_clock().now().nanoseconds * 1e-9
        problem = self.robots[robot].on_pose(
            now, stamp, pos.x, pos.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)
        )
        if problem is not None:
            self.get_logger().warning(
                f"robot {robot}: pose refused: {problem}", throttle_duration_sec=2.0
            )

    def on_entity_pose(self, entity: LayoutEntity, msg: PoseStamped) -> None:
        x, y = msg.pose.position.x, msg.pose.position.y
        if math.isfinite(x) and math.isfinite(y):
            entity.position_m = (x, y)

    def on_command(self, robot: int, msg: ForceCommand) -> None:
        if msg.id != robot:
            problem = f"claims id {msg.id}"
        elif msg.header.frame_id not in ("", topics.ARENA_FRAME):
            problem = f"frame {msg.header.frame_id!r} is not {topics.ARENA_FRAME!r}"
        elif msg.tick == 0:
            self.ready.add(robot)  # the policy node's ready report
            return
        elif self.twin_readers and self.robots[robot].command_tick >= msg.tick:
            return  # the twin readers' copy, or one held back behind a lost one: not news
        else:
            now = time.monotonic()
            problem = self.robots[robot].on_command(now, msg.tick, msg.force.x, msg.force.y)
            if problem is None:
                self.delay.command_in(robot, msg.tick, now)
                if self.act_on_arrival and msg.tick == self.tick:
                    self.drive_now(robot, now)
        if problem is not None:
            self.get_logger().warning(
                f"robot {robot}: command refused: {problem}", throttle_duration_sec=2.0
            )

    def on_estop(self, msg: Bool) -> None:
        if bool(msg.data) != self.estopped:
            self.estopped = bool(msg.data)
            if self.estopped:
                self.get_logger().error("EMERGENCY STOP: every robot held at zero until cleared")
            else:
                self.get_logger().warning("emergency stop cleared")
        if self.estopped:
            self.send_velocities()

    # --- the control tick ----------------------------------------------------------------
    def hold_reason(self, robot: int) -> str | None:
        """Why `robot` gets zero whatever its commands say, or None."""
        hold = ESTOP if self.estopped else FINISHED if self.finished else None
        if hold is None and self.tick == 0:
            hold = NOT_STARTED
        return CAUGHT if hold is None and robot in self.caught else hold

    def drive_now(self, robot: int, now: float) -> None:
        """`robot`'s command of the latest tick, just in: its velocity goes out now, so the
        robot acts on it this far into the tick (training's fractional delay), and the next
        control tick keeps it rather than integrating it again."""
        if self.hold_reason(robot) is not None or robot in self.prey or robot in self.driven:
            return
        channel = self.robots[robot]
        vx, vy = channel.control(now)
        if channel.status == OK:
            self.driven[robot] = self.tick
            fraction = self.delay.since_states(self.tick, now) / self.dt
            self.delay.acted(self.tick, self.tick, fraction)
        self.publish_twist(robot, vx, vy)

    def send_velocities(self, control_tick: bool = False) -> None:
        """Every robot's velocity now; `control_tick`: the answers to the tick before (their
        delay counts, and a command that drove its robot on arrival is kept, not integrated
        again)."""
        now = time.monotonic()
        for i, robot in self.robots.items():
            driven = control_tick and self.driven.get(i) == self.tick
            vx, vy = robot.control(now, self.hold_reason(i), integrate=not driven)
            if control_tick and robot.status == OK and i not in self.prey and not driven:
                self.delay.acted(self.tick + 1, robot.command_tick)  # from the next step on
            self.publish_twist(i, vx, vy)
        if control_tick:
            self.driven.clear()

    def publish_twist(self, i: int, vx: float, vy: float) -> None:
        robot = self.robots[i]
        status = robot.status
        if status != self.last_status[i]:  # rclpy wants one severity per call site
            if status == OK:
                self.get_logger().info(f"robot {i}: commanded")
            else:
                self.get_logger().warning(f"robot {i}: {status}, zero velocity")
            self.last_status[i] = status
        twist = Twist()
        twist.linear.x, twist.linear.y = robot.twist(vx, vy, self.body_frame)
        self.cmd_vel_pubs[i].publish(twist)

    def publish_entities(self) -> bool:
        """Publish the layout when every entity is known and it changed; False while waiting."""
        if any(e.position_m is None for e in self.entities):
            return False
        positions = [e.position_m for e in self.entities]
        if self.published_entities is not None and all(
            math.dist(a, b) < ENTITY_REPUBLISH_M
            for a, b in zip(positions, self.published_entities, strict=True)
        ):
            return True
        landmarks = zip((e.index for e in self.entities), self.landmarks(), strict=True)
        self.entities_pub.publish(landmarks_message(landmarks, 1, self.get_clock().now().to_msg()))
        self.published_entities = positions
        return True

    def reports(self, now: float) -> list[RobotReport]:
        """The robots with a fresh pose, in arena units; caught prey stay, not alive."""
        out = []
        for i, robot in self.robots.items():
            state = robot.arena_state(now)
            if state is not None:
                role, body = self.bodies[i]
                out.append(RobotReport(i, role, i not in self.caught, *state, body.radius))
        return out

    def on_timer(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        if not self.publish_entities():
            self.get_logger().info("waiting for tracked entities", throttle_duration_sec=5.0)
            self.send_velocities()
            return
        reports = self.reports(now)
        if self.tick == 0:
            waited = now - self.started
            missing = sorted(set(range(self.n)) - self.ready)
            may_wait = waited < self.startup_timeout
            if (missing and may_wait) or self.recorder.pending(self.ready, now, may_wait):
                self.publish_states(reports)  # tick 0: policy nodes connect and report ready
                self.send_velocities()
                return
            if missing:
                self.get_logger().warning(f"starting without robots {missing}: not ready")
            self.get_logger().info("all robots ready: run starts")
        else:
            self.send_velocities(control_tick=True)  # the commands answering the previous tick
            self.score(reports)
            if self.finished:
                return
        self.tick += 1
        reports = self.reports(time.monotonic())
        self.publish_states(reports)
        self.steer_prey(reports)

    def steer_prey(self, reports: list[RobotReport]) -> None:
        """The prey's escape forces for this tick, from the states the wolves see (the shared
        task logic); applied at the next control tick, as the wolves' commands are."""
        if not self.prey or not reports:
            return
        state, slot_ids = self.assembled(reports)
        forces = self.task.scripted_forces(state)[0].tolist()
        for slot, robot_id in enumerate(slot_ids):
            if robot_id in self.prey and robot_id not in self.caught:
                self.robots[robot_id].on_command(time.monotonic(), self.tick, *forces[slot])

    def assembled(self, reports: list[RobotReport]):
        """The SwarmState of the measured robots, with the prey's acceleration for its escape."""
        state, slot_ids = assemble_state(reports, self.landmarks(), self.role)
        for slot, robot_id in enumerate(slot_ids):
            state.accel[0, slot] = self.bodies[robot_id][1].accel
        return state, slot_ids

    def publish_states(self, reports: list[RobotReport], terminal: bool = False) -> None:
        stamp = self.get_clock().now().to_msg()
        self.states_pub.publish(robot_states_message(reports, self.tick, stamp, 1, terminal))
        self.delay.states_out(self.tick, time.monotonic())

    def landmarks(self) -> list[Landmark]:
        return [
            Landmark(e.kind, *self.frame.to_arena(*e.position_m), e.radius_m / self.frame.scale)
            for e in self.entities
        ]

    def score(self, reports: list[RobotReport]) -> None:
        """The shared task logic on the measured states: reward, success, the end of the run."""
        status = EpisodeStatus()
        status.header.stamp = self.get_clock().now().to_msg()
        status.header.frame_id, status.task, status.episode = topics.ARENA_FRAME, self.task_name, 1
        status.step = self.tick
        if reports:
            state, slot_ids = self.assembled(reports)
            outcome = self.task.outcome(state)
            self.task.apply_outcome(state, outcome)  # caught prey: not alive
            learners = state.num_learners
            status.step_reward = float(mean_learner_reward(state, outcome.reward)[0])
            status.success = bool(outcome.success[0])
            for slot, robot_id in enumerate(slot_ids):
                if robot_id in self.prey and not bool(state.alive[0, slot]):
                    if robot_id not in self.caught:
                        self.get_logger().info(
                            f"robot {robot_id} (prey) caught at tick {self.tick}"
                        )
                    self.caught.add(robot_id)
            status.agents_alive = learners
        status.captures = len(self.caught)
        self.episode_reward += status.step_reward
        status.episode_reward = self.episode_reward
        status.done = status.success or bool(self.task.time_up(torch.tensor([self.tick]))[0])
        self.episode_pub.publish(status)
        if status.done:
            self.finished = True
            self.tick += 1  # the scored states, marked terminal: the record holds the outcome
            self.publish_states(reports, terminal=True)
            self.send_velocities()  # every robot to zero
            self.get_logger().info(
                f"episode 1: success={status.success} reward={self.episode_reward:.3f} "
                f"length={self.tick}"
            )

    def stop_robots(self) -> None:
        for pub in self.cmd_vel_pubs.values():
            pub.publish(Twist())

    def wait_acknowledged(self, seconds: float) -> None:
        """Wait, `seconds` at most in all, until every robot's driver has acknowledged the last
        cmd_vel. A node destroyed just after publishing can take what it published with it
        (Fast DDS: the zero lost in 2 of 30 stops of a loaded publisher, none after this)."""
        end = time.monotonic() + seconds
        for i, pub in self.cmd_vel_pubs.items():
            left = Duration(nanoseconds=max(0, int((end - time.monotonic()) * 1e9)))
            if not pub.wait_for_all_acked(left):
                self.get_logger().warning(f"robot {i}: zero velocity not acknowledged")


def stop(node: BridgeNode, executor: Executor) -> None:
    """The bridge's last commands, after spinning however it ended (`ros_node`'s on_stop):
    zero velocity to every robot. A finished run goes on sending zeros for 0.5 s while it spins
    (every callback of a finished bridge sends zeros), so that the last status and the zeros go
    out; an interrupted one sends them once and spins no more (a control tick could drive).
    Either waits for the drivers' acknowledgements before the node goes (`STOP_ACK_S`), and
    logs how late the run's commands acted."""
    node.stop_robots()
    if node.finished:
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
            node.stop_robots()
    node.wait_acknowledged(STOP_ACK_S)
    if node.tick > 0:
        node.get_logger().info(node.delay.describe(node.dt))


def main(args: list[str] | None = None) -> None:
    # Ctrl-C / SIGTERM end the spinning; `stop` then leaves every robot at zero velocity
    errors = (LayoutError, ValueError)
    with ros_node("bridge_node", BridgeNode, errors, args, on_stop=stop) as (node, executor):
        spin_until(executor, lambda: node.finished)


if __name__ == "__main__":
    main()
