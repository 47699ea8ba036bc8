"""One robot's policy node: observation, semantic vector exchange, GAT step, force command.

    ros2 run spsp_policy policy_node --ros-args -r __ns:=/robot_0 -p robot_id:=0 \\
        -p weights:=weights/spsp-food-6.safetensors

Per tick (a /swarm/states message) it builds its observation from the robots within D_O with
the training code (`spsp_policy.deployment`), publishes its message on `semantic` (h_o for
SPSP), gathers the same tick's messages of the neighbours within D_I, runs the interaction
step (one round for SPSP, three for TRANSFER, each round's vector published as `round` r), and
publishes its `cmd_force`. A neighbour silent past `neighbour_timeout_s` is left out of that
round, with a throttled warning; the node never waits longer than that per round. The exchange
itself (inbox, rounds, deadlines) is `spsp_policy.exchange.Exchange`, without ROS: this node
converts the messages to and from its plain values and wires it to topics and a timer.

A policy with command memory (`NetworkConfig.command_memory`, spsp-rt's) also observes the
robot's own last commands: the node remembers each action it publishes, newest first, and
forgets them when the states' `episode` changes (`spsp_policy.deployment.CommandMemory`).

Before the first tick it reports ready (a tick-0 command) once it hears every other robot's
semantic topic, so that a lockstep run starts with the whole swarm connected.

The same class serves as one of many robots in a `policy_container` process (`host`): then its
node keeps its own name, parameters and publishers, and the container does the rest for all
its robots at once (states, entities, neighbours' vectors, the timer, the forward passes).

`weights` is live (`LiveWeights`): `ros2 param set /robot_3/policy weights new.safetensors`
loads and checks the file at once, refuses it with the reason if it cannot replace the running
policy, and otherwise swaps it in at the next tick's start. The other parameters are read-only
(the node reads them once): setting one is refused rather than accepted and ignored. A hosted
robot's `weights` is refused too: its container's network is every hosted robot's, so it is set
on the container.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from spsp_msgs.msg import ForceCommand, RobotStateArray, SemanticVector, StaticEntities
from spsp_policy.deployment import BatchedBrains, RobotBrain, warm_up
from spsp_policy.exchange import Command, Event, Exchange, LeftOut, Refused, Vector
from spsp_policy.networks import SwarmPolicy
from spsp_policy.nodes.cpu_account import CpuAccount
from spsp_policy.policy_io import PolicyFileError, load_policy
from spsp_ros import qos, topics
from spsp_ros.convert import Landmark, landmarks_from_message, reports_from_message
from spsp_ros.endpoints import participants
from spsp_ros.lifecycle import ros_node, spin_until
from spsp_sim import constants as C
from spsp_sim.reports import assemble_state

ROLES = {"sheep": C.ROLE_SHEEP, "wolf": C.ROLE_WOLF}
ROLE_NAMES = {C.ROLE_SHEEP: "sheep", C.ROLE_WOLF: "wolf"}
JOIN_EVERY_S = 1.0  # a robot out of play repeats its ready report this often
ID_CHECK_S = 10.0  # states seen this long, and nothing takes this robot's commands: a bad id
SETTLE_S = 1.0  # discovery time before the first ready report, to see a duplicate id first
NEWCOMER_S = 10.0  # a duplicate seen this soon after this node's first ready: this one is new
# SemanticVector field <- the encoder's output of that name (round 0 only)
FACTOR_FIELDS = {"z_disentangled": "z_disentangled", "z_disentangled_logvar": "z_logvar",
                 "z_mixture": "z_mixture"}  # fmt: skip


POLICY_PARAMETERS = ("weights", "role", "observation_radius", "interaction_radius",
                     "neighbour_timeout_s", "previous_vectors")  # fmt: skip


def fixed(description: str) -> ParameterDescriptor:
    """A read-only parameter: the node reads it once, so a new value would be a silent lie."""
    return ParameterDescriptor(
        description=f"{description} (read-only: restart the node to change it)", read_only=True
    )


WEIGHTS = ParameterDescriptor(
    description="the policy .safetensors file; set at run time, it replaces the running policy "
    "from the next tick if it is a readable policy file of the same task"
)


@dataclass
class PolicyParameters:
    """The policy parameters every robot's node has (a container's too)."""

    weights: str
    role: str
    observation_radius: float  # D_O
    interaction_radius: float  # D_I
    neighbour_timeout_s: float  # the longest a round waits for a neighbour's vector
    previous_vectors: bool  # at that deadline: the neighbour's previous vector, not none


def declare_policy_parameters(node: Node) -> PolicyParameters:
    """Declare POLICY_PARAMETERS on `node` and read them."""
    node.declare_parameter("weights", "", WEIGHTS)
    node.declare_parameter("role", "", fixed("sheep or wolf; empty: the policy file's task's"))
    node.declare_parameter("observation_radius", C.OBSERVATION_RADIUS, fixed("D_O"))
    node.declare_parameter("interaction_radius", C.INTERACTION_RADIUS, fixed("D_I"))
    node.declare_parameter("neighbour_timeout_s", 0.25, fixed("a round's wait for vectors"))
    node.declare_parameter("previous_vectors", False, fixed("at that deadline: older vectors"))
    params = PolicyParameters(*(node.get_parameter(n).value for n in POLICY_PARAMETERS))
    if not params.weights:
        raise PolicyFileError("parameter 'weights' is empty: give a .safetensors policy")
    return params


def heard_both_ways(node: Node, subs: list[Subscription], pub: Publisher) -> bool:
    """Whether every neighbour process that is up (a publisher on one of `subs`) is heard
    (matched) and listens to `pub`: compared as DDS participants, so that another listener
    (a recorder, an echo) cannot stand in for a neighbour's subscription."""
    needed: set[bytes] = set()
    for sub in subs:
        writers = node.get_publishers_info_by_topic(sub.topic_name)
        if not writers:
            continue
        if sub.get_publisher_count() == 0:
            return False
        needed |= participants(writers)
    listening = participants(node.get_subscriptions_info_by_topic(pub.topic_name))
    return needed <= listening and pub.get_subscription_count() >= len(needed)


def learner_role(record: dict, role: str) -> int:
    """The role the weights drive: the parameter's, or the one of the task they learned."""
    task = record.get("task", {}).get("name")
    role = role or ("wolf" if task == "wolves" else "sheep")
    if role not in ROLES:
        raise ValueError(f"role must be one of {sorted(ROLES)}, not {role!r}")
    return ROLES[role]


def task_of(record: dict) -> str | None:
    return record.get("task", {}).get("name")


@dataclass
class PolicySwap:
    """A policy file loaded and checked, to replace the running policy at the next tick."""

    path: str
    net: SwarmPolicy
    record: dict
    line: str = ""  # what the swap changes, for the log


class LiveWeights:
    """A node's live `weights` parameter (a policy node's, a container's).

    A file set at run time is loaded and checked inside the parameter call, with the start-up
    checks (readable, a valid policy file) and one more: the task of the running policy, so
    the robots' role and the swarm they fit stay the same. A file that fails is refused with
    the reason as the call's result, and the running policy goes on untouched. One that
    passes waits (`take`) for the node's next tick start: a tick's rounds never mix two
    networks. The call blocks the node while the file loads (10-20 ms for the shipped files)."""

    def __init__(self, node: Node, path: str, net: SwarmPolicy, record: dict, role: str,
                 in_progress: Callable[[], int | None]) -> None:  # fmt: skip
        """`in_progress()`: the tick whose rounds the node is in, if any (for the log)."""
        self.node, self.role, self.in_progress = node, role, in_progress
        self.path, self.net, self.task = path, net, task_of(record)
        self.learner_role = learner_role(record, role)
        self.checked: PolicySwap | None = None  # passed the checks, not yet set by rclpy
        self.pending: PolicySwap | None = None  # set: swapped in at the next tick start
        node.add_on_set_parameters_callback(self.check)
        node.add_post_set_parameters_callback(self.accept)

    def running(self) -> str:
        return f"{self.net.config.method} from {self.path}"

    def load(self, path: str) -> PolicySwap:
        """`path`'s policy if it can replace the running one; PolicyFileError says why not."""
        if not path:
            raise PolicyFileError("weights is empty: give a .safetensors policy")
        net, record = load_policy(path)
        task = task_of(record)
        if task != self.task or learner_role(record, self.role) != self.learner_role:
            raise PolicyFileError(
                f"{path} was trained on the {task} task; this node runs a {self.task} policy "
                f"for {ROLE_NAMES[self.learner_role]} robots"
            )
        return PolicySwap(path, net, record)

    def check(self, params: list[Parameter]) -> SetParametersResult:
        """rclpy's validation: the file of a new `weights` is loaded and checked here."""
        for param in params:
            if param.name != "weights":
                continue
            self.checked = None
            try:
                self.checked = self.load(str(param.value))
            except Exception as err:  # a robot refuses a file it cannot run, whatever the cause
                reason = str(err) if isinstance(err, PolicyFileError) else (
                    f"{param.value}: cannot be loaded ({type(err).__name__}: {err})")  # fmt: skip
                self.node.get_logger().warning(
                    f"weights {param.value} refused: {reason}; {self.running()} runs on"
                )
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def accept(self, params: list[Parameter]) -> None:
        """rclpy set the parameter: the checked policy waits for the next tick start (a newer
        one set before then replaces it)."""
        swap = self.checked
        if swap is None or not any(p.name == "weights" and p.value == swap.path for p in params):
            return
        self.pending, self.checked = swap, None
        tick = self.in_progress()
        self.node.get_logger().info(
            f"weights {swap.path} accepted ({swap.net.config.method}): it runs from the next "
            f"tick, in place of {self.running()}"
            + (f" (which finishes tick {tick} first)" if tick is not None else "")
        )

    def take(self) -> PolicySwap | None:
        """The accepted policy to swap in now (at a tick start), or None; from now on it is the
        running one."""
        swap, self.pending = self.pending, None
        if swap is None:
            return None
        old, new = self.net, swap.net
        swap.line = f"now running {new.config.method} from {swap.path} (was {self.running()})"
        if (old.config.hidden, old.interaction_rounds) != (new.config.hidden,
                                                            new.interaction_rounds):  # fmt: skip
            swap.line += (
                f"; it exchanges {new.config.hidden} values in {new.interaction_rounds} rounds, "
                f"the old one {old.config.hidden} in {old.interaction_rounds}: robots still on "
                "the old policy and this one cannot use each other's vectors until every "
                "robot is set"
            )
        self.path, self.net = swap.path, new
        return swap


class PolicyNode(Node):
    def __init__(self, host: PolicyHost | None = None, robot_id: int | None = None) -> None:
        """Alone (`host` None): robot `robot_id` parameter's own process. Hosted: robot
        `robot_id` of a container, whose network, batch and topics it uses."""
        overrides = [] if host is None else [Parameter("robot_id", value=robot_id),
                                             *host.parameters]  # fmt: skip
        super().__init__("policy", namespace=topics.robot_namespace(robot_id)
                         if host is not None else None, parameter_overrides=overrides)  # fmt: skip
        self.host = host
        self.declare_parameter("robot_id", 0, fixed("the robot this node drives"))
        self.robot_id = int(self.get_parameter("robot_id").value)
        if self.robot_id < 0:
            raise ValueError(f"robot_id must be >= 0, got {self.robot_id}")
        params = declare_policy_parameters(self)
        self.timeout = float(params.neighbour_timeout_s)
        self.weights: LiveWeights | None = None  # hosted: the container's is the live one
        if host is None:
            net, record = load_policy(params.weights)
            self.brain = RobotBrain(
                net,
                self.robot_id,
                learner_role(record, params.role),
                float(params.observation_radius),
                float(params.interaction_radius),
            )
            self.weights = LiveWeights(self, params.weights, net, record, params.role,
                                       self.tick_in_progress)  # fmt: skip
            self.warm_up_s = warm_up(
                net,
                record.get("task", {}),
                self.brain.learner_role,
                self.brain.observation_radius,
                self.brain.interaction_radius,
            )
        else:
            net, self.brain = host.net, host.batch.brains[self.robot_id]
            self.add_on_set_parameters_callback(self.refuse_hosted_weights)
        # the inbox, rounds and deadlines (ROS-free); this node converts and wires it
        self.exchange = Exchange(self.brain, self.timeout, time.monotonic,
                                 deferred=host is not None,
                                 previous=bool(params.previous_vectors))  # fmt: skip

        self.semantic_pub = self.create_publisher(SemanticVector, topics.SEMANTIC, qos.SEMANTIC)
        self.command_pub = self.create_publisher(ForceCommand, topics.COMMAND, qos.COMMAND)
        # CPU by part, written at exit (benchmarks)
        self.declare_parameter("stats_path", "", fixed("where to write CPU use at exit"))
        self.stats_path = str(self.get_parameter("stats_path").value)
        self.cpu = CpuAccount()
        if self.stats_path and host is None:
            self.account(self.cpu)
        if host is None:
            self.create_subscription(RobotStateArray, topics.STATES, self.on_states, qos.STATES)
            self.create_subscription(StaticEntities, topics.ENTITIES, self.on_entities,
                                     qos.ENTITIES)  # fmt: skip
        self.neighbour_subs: dict[int, object] = {}
        self.landmarks: list[Landmark] = []
        self.entities_seen = False
        self.entities_episode = 0
        self.held_states: RobotStateArray | None = None  # states of an episode whose entities
        # have not arrived yet (two topics: no ordering between them)
        self.ready_sent = False
        self.ready_at = self.checked_at = self.first_ready_at = 0.0
        self.states_seen = False
        self.in_play = False  # this robot is among the latest states' robots
        self.live_learners: list[int] = []
        self.states_seen_at = 0.0
        self.fatal: str | None = None  # a misconfiguration found while running: exit 2
        if host is None:  # deadlines and the ready check only: vectors drive the rounds
            self.create_timer(min(0.02, self.timeout / 5), self.on_timer)
        role_name = ROLE_NAMES[self.brain.learner_role]
        late = "takes the neighbour's previous one" if params.previous_vectors else "goes without"
        warmed = f"; warm-up tick {self.warm_up_s:.2f} s" if host is None else ""
        self.get_logger().info(
            f"robot {self.robot_id}: {net.config.method} policy from {params.weights}, "
            f"role {role_name}; a round waits {self.timeout:g} s for a vector, then {late}"
            + (" (in a container)" if host is not None else warmed)
        )

    def account(self, cpu: CpuAccount) -> None:
        """Count the CPU time of this node's callbacks and of the parts inside them."""
        for kind, name in (("states", "on_states"), ("vectors", "on_semantic"),
                           ("timer", "on_timer"), ("entities", "on_entities"),
                           ("publish", "publish_vector"),
                           ("publish", "publish_command")):  # fmt: skip
            setattr(self, name, cpu.wrap(kind, getattr(self, name)))
        self.account_brain(cpu)

    def account_brain(self, cpu: CpuAccount) -> None:
        """Count the parts of the brain's work (again for each new policy's brain)."""
        for kind, name in (("observation", "perceive"), ("forward", "encode"),
                           ("forward", "interact"), ("forward", "act")):  # fmt: skip
            setattr(self.brain, name, cpu.wrap(kind, getattr(self.brain, name)))

    def write_stats(self) -> None:
        if self.stats_path:
            self.cpu.write(self.stats_path, ticks=self.exchange.last_tick, robots=1)

    # --- inputs --------------------------------------------------------------------------
    def on_entities(self, msg: StaticEntities) -> None:
        self.landmarks = landmarks_from_message(msg)
        self.entities_episode = msg.episode
        self.entities_seen = True
        held, self.held_states = self.held_states, None
        if held is not None:
            self.on_states(held)

    def on_semantic(self, msg: SemanticVector) -> None:
        self.dispatch(self.exchange.receive(msg.tick, msg.round, msg.sender_id, msg.h_o))

    def ensure_subscriptions(self, robot_ids: list[int]) -> None:
        for rid in robot_ids:
            if rid != self.robot_id and rid not in self.neighbour_subs:
                self.neighbour_subs[rid] = self.create_subscription(
                    SemanticVector,
                    topics.robot_topic(rid, topics.SEMANTIC),
                    self.on_semantic,
                    qos.SEMANTIC,
                )

    def on_states(self, msg: RobotStateArray) -> None:
        reports = reports_from_message(msg)
        warn_non_finite(self, msg.tick, reports)
        learners = [r.robot_id for r in reports if r.role == self.brain.learner_role]
        self.ensure_subscriptions(learners)
        if not self.observe(msg, reports, learners):
            return
        if msg.episode != self.entities_episode:
            self.held_states = msg
            return
        state, slot_ids = assemble_state(reports, self.landmarks, self.brain.learner_role)
        swap = self.weights.take() if self.weights is not None else None
        if swap is not None:
            self.swap_policy(msg.tick, swap)
        self.dispatch(self.exchange.start(msg.tick, state, slot_ids, msg.episode))

    def swap_policy(self, tick: int, swap: PolicySwap) -> None:
        """Run the new policy from `tick` on. A tick still in progress (real time: newer
        states came first) ends first, with the old network, as it would have anyway."""
        self.dispatch(self.exchange.finish())
        old = self.brain
        self.brain = RobotBrain(swap.net, self.robot_id, old.learner_role,
                                old.observation_radius, old.interaction_radius)  # fmt: skip
        if self.stats_path:
            self.account_brain(self.cpu)
        self.exchange.use(self.brain)
        self.get_logger().info(f"tick {tick}: {swap.line}")

    def tick_in_progress(self) -> int | None:
        pending = self.exchange.pending
        return pending.tick if pending is not None else None

    def refuse_hosted_weights(self, params: list[Parameter]) -> SetParametersResult:
        """A hosted robot shares its container's network: its `weights` is set there (the
        container then sets every hosted robot's, to say what they run)."""
        if self.host.swapping or all(p.name != "weights" for p in params):
            return SetParametersResult(successful=True)
        name = self.host.get_fully_qualified_name()
        reason = (
            f"robot {self.robot_id} shares one network with robots {sorted(self.host.robots)} "
            f"in {name}: set weights there (ros2 param set {name} weights FILE)"
        )
        self.get_logger().warning(f"weights refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def observe(self, msg: RobotStateArray, reports: list, learners: list[int],
                live: list[int] | None = None) -> bool:  # fmt: skip
        """Take in a states message: who is in play (`live`: the live learners, if known),
        misconfigurations; whether this robot acts on it (in the swarm, a new tick, not an
        outcome)."""
        if msg.tick > 0:
            (self.host.cpu if self.host is not None else self.cpu).mark()
        if not self.states_seen:
            self.states_seen, self.states_seen_at = True, time.monotonic()
        self.live_learners = live if live is not None else live_learners(reports, learners)
        self.in_play = self.robot_id in self.live_learners
        self.fatal = self.fatal or self.role_problem(reports)
        if self.fatal or not self.ready_sent:  # not in the swarm yet: watch, do not act
            return False
        return not msg.terminal and self.exchange.wants(msg.tick)  # an outcome asks nothing

    def role_problem(self, reports: list) -> str | None:
        """Why this robot's weights do not fit the swarm's robots, or None: its own robot has
        another role, or (while it is out of play) no robot has the weights' role."""
        mine = next((r for r in reports if r.robot_id == self.robot_id), None)
        want = ROLE_NAMES[self.brain.learner_role]
        if mine is not None and mine.role != self.brain.learner_role:
            return (f"robot {self.robot_id} is a {ROLE_NAMES[mine.role]} in this swarm, but the "
                    f"weights were trained for {want} robots")  # fmt: skip
        if mine is None and reports and not any(r.role == self.brain.learner_role
                                                for r in reports):  # fmt: skip
            roles = sorted({ROLE_NAMES[r.role] for r in reports})
            return (f"the weights were trained for {want} robots, and this swarm has none "
                    f"(its robots: {', '.join(roles)})")  # fmt: skip
        return None

    # --- outputs -------------------------------------------------------------------------
    def dispatch(self, events: list[Event]) -> None:
        """Publish (or log) what the exchange answered, in its order."""
        for event in events:
            if isinstance(event, Vector):
                self.publish_vector(event)
                if self.host is not None:  # its robots have it now; others over DDS
                    self.host.deliver(self, event)
            elif isinstance(event, Command):
                self.publish_command(event.tick, event.action)
            elif isinstance(event, LeftOut):
                if event.warn:
                    self.get_logger().warning(
                        f"tick {event.tick} round {event.round}: no vector from neighbours "
                        f"{event.missing} within {self.timeout:.2f} s, left out"
                    )
            elif isinstance(event, Refused) and event.warn:
                self.get_logger().warning(
                    f"vector from robot {event.sender} (tick {event.tick}) {event.problem}: "
                    "ignored"
                )

    def publish_vector(self, vector: Vector) -> None:
        msg = SemanticVector()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = topics.ARENA_FRAME
        msg.sender_id, msg.role, msg.tick, msg.round = (
            self.robot_id,
            self.brain.learner_role,
            vector.tick,
            vector.round,
        )
        msg.sender_position.x, msg.sender_position.y = vector.position
        msg.h_o = vector.values.tolist()
        for field, key in FACTOR_FIELDS.items():
            if key in vector.factors:
                setattr(msg, field, vector.factors[key].tolist())
        self.semantic_pub.publish(msg)

    def publish_command(self, tick: int, action: int) -> None:
        msg = ForceCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = topics.ARENA_FRAME
        msg.id, msg.tick = self.robot_id, tick
        if action >= 0:
            dx, dy = C.ACTION_DIRECTIONS[action]
            accel = self.accel()
            msg.force.x, msg.force.y = dx * accel * C.MASS, dy * accel * C.MASS
        msg.action = action
        self.command_pub.publish(msg)

    def accel(self) -> float:
        return C.WOLF.accel if self.brain.learner_role == C.ROLE_WOLF else C.FOOD_SHEEP.accel

    def on_timer(self) -> None:
        entities_seen = self.host.entities_seen if self.host is not None else self.entities_seen
        if self.states_seen and entities_seen:
            self.report_ready()
        self.dispatch(self.exchange.check_deadline())

    def hears_neighbours(self) -> bool:
        """Every live learner whose node is up is connected both ways with this one; a robot
        whose node is not up yet joins later and is not waited for."""
        if self.host is not None:
            return self.host.hears_neighbours(self)
        subs = [self.neighbour_subs[j] for j in self.live_learners if j in self.neighbour_subs]
        return heard_both_ways(self, subs, self.semantic_pub)

    def report_ready(self) -> None:
        """The ready report (a tick-0 command) once connected; repeated while this robot is
        out of play (it started late, or was dropped), so the sim lets it join."""
        now = time.monotonic()
        if self.ready_sent and self.in_play and now - self.checked_at < JOIN_EVERY_S:
            return  # in the swarm: the graph checks below once a second are enough
        self.checked_at = now
        if self.command_pub.get_subscription_count() == 0:
            if now - self.states_seen_at > ID_CHECK_S and not self.in_play:
                self.fatal = (
                    f"robot_id {self.robot_id} is not in this swarm: nothing takes "
                    f"{self.command_pub.topic_name}, /swarm/states lists robots "
                    f"{sorted(self.live_learners)}"
                )
            return
        duplicate = self.count_publishers(self.command_pub.topic_name) > 1
        if not self.ready_sent:
            if duplicate:
                self.fatal = (
                    f"robot_id {self.robot_id} is taken: another node already publishes "
                    f"{self.command_pub.topic_name}"
                )
                return
            if now - self.states_seen_at < SETTLE_S:
                return
            if not self.hears_neighbours():
                return  # the first vectors would be lost
        elif duplicate and now - self.first_ready_at < NEWCOMER_S:
            # the graph showed the other node only after this one's ready (discovery under
            # load can take seconds): the newcomer is this one, so it steps down
            self.fatal = (
                f"robot_id {self.robot_id} is taken: another node already publishes "
                f"{self.command_pub.topic_name} (seen {now - self.first_ready_at:.1f} s after "
                "this node's ready report)"
            )
            return
        elif duplicate:  # the other came after this one: it steps down (above)
            self.get_logger().warning(
                f"another node also publishes {self.command_pub.topic_name}: a duplicate "
                "robot_id?",
                throttle_duration_sec=10.0,
            )
            return
        elif self.in_play or now - self.ready_at < JOIN_EVERY_S:
            return
        ready = ForceCommand(id=self.robot_id, tick=0, action=ForceCommand.ACTION_NONE)
        ready.header.stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(ready)
        if not self.ready_sent:
            self.first_ready_at = now
        self.ready_sent, self.ready_at = True, now


def live_learners(reports: list, learners: list[int]) -> list[int]:
    known = set(learners)
    return [r.robot_id for r in reports if r.alive and r.robot_id in known]


def warn_non_finite(node: Node, tick: int, reports: list) -> None:
    bad = [r.robot_id for r in reports if not r.finite]
    if bad:
        node.get_logger().warning(
            f"tick {tick}: non-finite state of robots {bad}, left out", throttle_duration_sec=2.0
        )


class PolicyHost(Protocol):
    """What a hosted PolicyNode needs of its container."""

    net: SwarmPolicy
    batch: BatchedBrains
    entities_seen: bool
    parameters: list[Parameter]  # the policy parameters its robots' nodes are given
    cpu: CpuAccount
    robots: dict[int, PolicyNode]
    swapping: bool  # setting its robots' `weights` after a swap: let it through

    def deliver(self, sender: PolicyNode, vector: Vector) -> None: ...
    def hears_neighbours(self, node: PolicyNode) -> bool: ...
    def get_fully_qualified_name(self) -> str: ...


def run_policy_process(program: str, make_node: Callable[[], Node],
                       args: list[str] | None) -> None:  # fmt: skip
    """A policy process's life (policy_node's, policy_container's): spin until stopped or a
    misconfiguration (exit 2 with its reason), then write the CPU record if asked."""
    torch.set_num_threads(1)  # many nodes share few cores: one thread each
    errors = (PolicyFileError, ValueError)
    with ros_node(program, make_node, errors, args) as (node, executor):
        spin_until(executor, lambda: node.fatal is not None)
        node.write_stats()
        if node.fatal is not None:
            raise ValueError(node.fatal)


def main(args: list[str] | None = None) -> None:
    run_policy_process("policy_node", PolicyNode, args)


if __name__ == "__main__":
    main()
