"""What every robot's policy node has, alone in its process (`policy_node`) or hosted with others
(`policy_container`): its parameters, its publishers, its ready report, and the exchange's
answers published and logged.

The ideas live in the ROS-free core: the vector exchange (`spsp_policy.exchange`), the way into
the swarm (`spsp_policy.readiness`) and the live policy file (`spsp_policy.live_weights`).
`RobotNode` converts between them and messages; its subclasses say where the robot's brain
comes from and how its neighbours are heard (`PolicyNode`: its own network and subscriptions;
`policy_container.HostedRobot`: its container's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import torch
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from spsp_msgs.msg import ForceCommand, RobotStateArray, SemanticVector, StaticEntities
from spsp_policy.deployment import RobotBrain
from spsp_policy.exchange import Command, Event, Exchange, LeftOut, Refused, Vector
from spsp_policy.live_weights import ROLE_NAMES, LiveWeights
from spsp_policy.nodes.cpu_account import CpuAccount
from spsp_policy.policy_io import PolicyFileError
from spsp_policy.readiness import Duplicate, Readiness, Ready
from spsp_ros import qos, topics
from spsp_ros.cdr import CdrError
from spsp_ros.convert import States, command_bytes, vector_bytes
from spsp_ros.endpoints import participants
from spsp_ros.lifecycle import ros_node, spin_until
from spsp_sim import constants as C

T = TypeVar("T")
# SemanticVector field <- the encoder's output of that name (round 0 only)
FACTOR_FIELDS = {
    "z_disentangled": "z_disentangled",
    "z_disentangled_logvar": "z_logvar",
    "z_mixture": "z_mixture",
}
POLICY_PARAMETERS = (
    "weights",
    "role",
    "observation_radius",
    "interaction_radius",
    "neighbour_timeout_s",
    "previous_vectors",
    "on_time_readers",
)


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
    on_time_readers: bool  # a best-effort twin of each per-tick reader (spsp_ros.qos.on_time)


def declare_policy_parameters(node: Node) -> PolicyParameters:
    """Declare POLICY_PARAMETERS on `node` and read them."""
    node.declare_parameter("weights", "", WEIGHTS)
    node.declare_parameter("role", "", fixed("sheep or wolf; empty: the policy file's task's"))
    node.declare_parameter("observation_radius", C.OBSERVATION_RADIUS, fixed("D_O"))
    node.declare_parameter("interaction_radius", C.INTERACTION_RADIUS, fixed("D_I"))
    node.declare_parameter("neighbour_timeout_s", 0.25, fixed("a round's wait for vectors"))
    node.declare_parameter("previous_vectors", False, fixed("at that deadline: older vectors"))
    node.declare_parameter(
        "on_time_readers", False, fixed("real time: a best-effort twin of each per-tick reader")
    )
    params = PolicyParameters(*(node.get_parameter(n).value for n in POLICY_PARAMETERS))
    if not params.weights:
        raise PolicyFileError("parameter 'weights' is empty: give a .safetensors policy")
    return params


def watch_weights(node: Node, weights: LiveWeights) -> None:
    """Make `node`'s `weights` parameter live: a new file is checked inside the set call
    (refused, with the reason, if it cannot replace the running policy) and, once set, waits
    in `weights` for the next tick start."""

    def check(params: list[Parameter]) -> SetParametersResult:
        for param in params:
            if param.name != "weights":
                continue
            refusal = weights.check(param.value)
            if refusal is not None:
                node.get_logger().warning(refusal.warning)
                return SetParametersResult(successful=False, reason=refusal.reason)
        return SetParametersResult(successful=True)

    def accept(params: list[Parameter]) -> None:
        line = weights.accept([p.value for p in params if p.name == "weights"])
        if line is not None:
            node.get_logger().info(line)

    node.add_on_set_parameters_callback(check)
    node.add_post_set_parameters_callback(accept)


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


def subscribe_world(
    node: Node,
    on_states: Callable[[bytes], None],
    on_entities: Callable[[StaticEntities], None],
    twin: bool,
) -> qos.Newest | None:
    """`node`'s subscriptions to the swarm's states (as bytes, read by the CDR codec:
    spsp_ros.convert) and entities, each with a best-effort twin reader when `twin`
    (`on_time_readers`, spsp_ros.qos.subscribe); the filter the twins' callbacks share, or
    None without twins."""
    qos.subscribe(node, RobotStateArray, topics.STATES, on_states, qos.STATES, twin=twin, raw=True)
    qos.subscribe(node, StaticEntities, topics.ENTITIES, on_entities, qos.ENTITIES, twin=twin)
    return qos.Newest() if twin else None


def read_or_warn(node: Node, read: Callable[[bytes], T], data: bytes, what: str) -> T | None:
    """`read(data)` of a raw subscription's bytes; None, with a throttled warning, for bytes
    that are not what the topic's type says (a raw publisher's garbage): dropped, said."""
    try:
        return read(data)
    except CdrError as err:
        node.get_logger().warning(f"malformed {what} ignored: {err}", throttle_duration_sec=2.0)
        return None


def stamp_of(node: Node) -> tuple[int, int]:
    return node.get_clock().now().seconds_nanoseconds()


def warn_non_finite(node: Node, tick: int, reports: list) -> None:
    bad = [r.robot_id for r in reports if not r.finite]
    if bad:
        node.get_logger().warning(
            f"tick {tick}: non-finite state of robots {bad}, left out", throttle_duration_sec=2.0
        )


class RobotNode(Node):
    """One robot's node, `policy` in its namespace: it publishes the robot's vectors and
    commands and its ready report. A subclass gives it its brain (`load_brain`), says whether
    its neighbours are heard (`hears_neighbours`) and whether the swarm's entities are known
    (`entities_seen`), and calls `on_timer` (deadlines and the ready check)."""

    entities_seen: bool

    def __init__(
        self, namespace: str | None, overrides: list[Parameter], deferred: bool, cpu: CpuAccount
    ) -> None:
        """`overrides`: parameters given by the process; `deferred`: its rounds are computed
        by the caller (`Exchange`); `cpu`: the account its ticks are marked in."""
        super().__init__("policy", namespace=namespace, parameter_overrides=overrides)
        self.declare_parameter("robot_id", 0, fixed("the robot this node drives"))
        self.robot_id = int(self.get_parameter("robot_id").value)
        if self.robot_id < 0:
            raise ValueError(f"robot_id must be >= 0, got {self.robot_id}")
        self.params = declare_policy_parameters(self)
        self.timeout = float(self.params.neighbour_timeout_s)
        self.brain = self.load_brain(self.params)
        # the inbox, rounds and deadlines (ROS-free); this node converts and wires it
        previous = bool(self.params.previous_vectors)
        self.exchange = Exchange(self.brain, self.timeout, deferred=deferred, previous=previous)
        self.semantic_pub = self.create_publisher(SemanticVector, topics.SEMANTIC, qos.SEMANTIC)
        self.command_pub = self.create_publisher(ForceCommand, topics.COMMAND, qos.COMMAND)
        topic = self.command_pub.topic_name
        self.readiness = Readiness(self.robot_id, self.brain.learner_role, topic)
        # CPU by part, written at exit (benchmarks)
        self.declare_parameter("stats_path", "", fixed("where to write CPU use at exit"))
        self.stats_path = str(self.get_parameter("stats_path").value)
        self.cpu = cpu

    def load_brain(self, params: PolicyParameters) -> RobotBrain:
        """The robot's brain for `params` (its policy file's network, or a shared one)."""
        raise NotImplementedError

    def hears_neighbours(self) -> bool:
        """Every live learner whose node is up is connected both ways with this one; a robot
        whose node is not up yet joins later and is not waited for."""
        raise NotImplementedError

    def share(self, vector: Vector) -> None:
        """A vector this robot published, for the neighbours that do not take it over DDS."""

    def log_start(self, where: str) -> None:
        """The start-up line: the policy, the role, the deadline rule, then `where`."""
        late = "goes without"
        if self.params.previous_vectors:
            late = "takes the neighbour's previous one"
        self.get_logger().info(
            f"robot {self.robot_id}: {self.brain.net.config.method} policy from "
            f"{self.params.weights}, role {ROLE_NAMES[self.brain.learner_role]}; a round "
            f"waits {self.timeout:g} s for a vector, then {late}{where}"
        )

    @property
    def fatal(self) -> str | None:
        """A misconfiguration found while running (the process exits 2 with it), or None."""
        return self.readiness.fatal

    def use(self, brain: RobotBrain) -> None:
        """Run `brain` (a new policy's) from the next round this robot computes."""
        self.brain = brain
        self.exchange.use(brain)

    def tick_in_progress(self) -> int | None:
        pending = self.exchange.pending
        return pending.tick if pending is not None else None

    # --- inputs --------------------------------------------------------------------------
    def observe(self, states: States, live: list[int]) -> bool:
        """Take in a states message (`live`: its live learners): who is in play,
        misconfigurations; whether this robot acts on it (in the swarm, a new tick, not an
        outcome)."""
        if states.tick > 0:
            self.cpu.mark()
        if not self.readiness.observe(states.reports, live):
            return False
        return not states.terminal and self.exchange.wants(states.tick)  # an outcome: none

    def on_timer(self) -> None:
        if self.readiness.states_seen and self.entities_seen:
            self.report_ready()
        self.dispatch(self.exchange.check_deadline())

    # --- the graph, as the ready check asks it -------------------------------------------
    def command_listeners(self) -> int:
        return self.command_pub.get_subscription_count()

    def command_publishers(self) -> int:
        return self.count_publishers(self.command_pub.topic_name)

    # --- outputs -------------------------------------------------------------------------
    def report_ready(self) -> None:
        """The ready report (a tick-0 command) when `Readiness` says so."""
        answer = self.readiness.check(self)
        if isinstance(answer, Duplicate):
            self.get_logger().warning(answer.warning, throttle_duration_sec=10.0)
        elif isinstance(answer, Ready):
            none = ForceCommand.ACTION_NONE
            self.command_pub.publish(command_bytes(stamp_of(self), self.robot_id, 0, none, (0, 0)))

    def dispatch(self, events: list[Event]) -> None:
        """Publish (or log) what the exchange answered, in its order."""
        for event in events:
            if isinstance(event, Vector):
                self.publish_vector(event)
                self.share(event)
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
        """The vector as a SemanticVector's bytes (`spsp_ros.convert`: no message object)."""
        factors = {
            field: vector.factors[key].numpy()
            for field, key in FACTOR_FIELDS.items()
            if key in vector.factors
        }
        data = vector_bytes(
            stamp_of(self),
            self.robot_id,
            self.brain.learner_role,
            vector.tick,
            vector.round,
            vector.position,
            vector.values.numpy(),
            factors,
        )
        self.semantic_pub.publish(data)

    def publish_command(self, tick: int, action: int) -> None:
        force = (0.0, 0.0)
        if action >= 0:
            dx, dy = C.ACTION_DIRECTIONS[action]
            accel = self.accel()
            force = (dx * accel * C.MASS, dy * accel * C.MASS)
        self.command_pub.publish(command_bytes(stamp_of(self), self.robot_id, tick, action, force))

    def accel(self) -> float:
        return C.WOLF.accel if self.brain.learner_role == C.ROLE_WOLF else C.FOOD_SHEEP.accel


def run_policy_process(
    program: str, make_node: Callable[[], Node], args: list[str] | None
) -> None:
    """A policy process's life (policy_node's, policy_container's): spin until stopped or a
    misconfiguration (exit 2 with its reason), then write the CPU record if asked."""
    torch.set_num_threads(1)  # many nodes share few cores: one thread each
    errors = (PolicyFileError, ValueError)
    with ros_node(program, make_node, errors, args) as (node, executor):
        spin_until(executor, lambda: node.fatal is not None)
        node.write_stats()
        if node.fatal is not None:
            raise ValueError(node.fatal)
