"""Many robots' policy nodes in one process: a large simulated swarm on one computer.

    ros2 run spsp_policy policy_container --ros-args -p robot_ids:="[0, 1, 2, 3]" \\
        -p weights:=weights/spsp-food-12.safetensors

Every robot keeps its own node, `/robot_<id>/policy`, with its own parameters, and publishes its
own `semantic` vectors and `cmd_force` as a `policy_node` process would: `ros2 topic echo
/robot_3/semantic` and a bag see the same messages. What the robots share is done once for all
of them: the process subscribes once to /swarm/states and /swarm/entities, builds the
observations once per tick, and runs each step (encode, every interaction round) of the robots
that reached it as one batched forward pass (`spsp_policy.deployment.BatchedBrains`). A robot's
vector reaches its neighbours in the same process directly (the message it publishes is the
same) and the robots of other processes over DDS; the process subscribes once to each robot it
does not host. So a round costs N x (P - 1) DDS deliveries for N robots in P processes, not
N x (N - 1).

One process per robot stays the way to run real robots (each has its own computer); for
simulation, `ros2 run spsp_bringup swarm --processes P` splits the robots over P containers.

The robots share one network, so `weights` is live on the container node (the launcher names
each `policy_container_<first>_<last>`): `ros2 param set /policy_container_0_49 weights
new.safetensors` swaps the network of all its robots at the same tick start, with the checks of
`spsp_policy.live_weights.LiveWeights`. Set on a hosted robot's node (`HostedRobot`), it is
refused with a reason that names the container; after a swap the container sets its robots'
`weights` to the new file, so `ros2 param get /robot_7/policy weights` says what robot 7 runs.
"""

from __future__ import annotations

import torch
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from spsp_msgs.msg import SemanticVector, StaticEntities
from spsp_policy.deployment import BatchedBrains, RobotBrain, vector_problem, warm_up
from spsp_policy.exchange import Vector
from spsp_policy.live_weights import LiveWeights, PolicySwap, learner_role
from spsp_policy.nodes.cpu_account import CpuAccount
from spsp_policy.nodes.robot_node import (
    POLICY_PARAMETERS,
    PolicyParameters,
    RobotNode,
    declare_policy_parameters,
    fixed,
    heard_both_ways,
    read_or_warn,
    run_policy_process,
    subscribe_world,
    warn_non_finite,
    watch_weights,
)
from spsp_policy.policy_io import load_policy
from spsp_policy.readiness import live_learners
from spsp_ros import qos, topics
from spsp_ros.convert import Landmark, States, landmarks_from_message, read_states, read_vector
from spsp_sim.reports import assemble_state


class HostedRobot(RobotNode):
    """One robot of a container, `/robot_<id>/policy`: its own parameters (the container's
    policy parameters) and publishers; its container's network, batch, subscriptions and
    timer. Its rounds are deferred: the container computes them in batches."""

    def __init__(self, host: PolicyContainer, robot_id: int) -> None:
        self.host = host  # `load_brain`, called by RobotNode's constructor, takes its brain
        overrides = [Parameter("robot_id", value=robot_id), *host.parameters]
        namespace = topics.robot_namespace(robot_id)
        super().__init__(namespace=namespace, overrides=overrides, deferred=True, cpu=host.cpu)
        self.log_start(" (in a container)")

    def load_brain(self, params: PolicyParameters) -> RobotBrain:
        """The container's brain for this robot; its `weights` is set on the container."""
        self.add_on_set_parameters_callback(self.refuse_weights)
        return self.host.batch.brains[self.robot_id]

    @property
    def entities_seen(self) -> bool:
        return self.host.entities_seen

    def share(self, vector: Vector) -> None:
        """Its hosted neighbours have it now; the others over DDS."""
        self.host.deliver(self, vector)

    def hears_neighbours(self) -> bool:
        return self.host.hears_neighbours(self)

    def refuse_weights(self, params: list[Parameter]) -> SetParametersResult:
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


class PolicyContainer(Node):
    """The robots of `robot_ids`, each its own `HostedRobot` node; this node holds what they
    share (subscriptions, the timer, the batch, the live `weights`) and drives them."""

    def __init__(self) -> None:
        super().__init__("policy_container")
        self.declare_parameter(
            "robot_ids", Parameter.Type.INTEGER_ARRAY, fixed("the robots it hosts")
        )
        try:
            ids = self.get_parameter("robot_ids").value
        except Exception:  # rclpy raises when an array parameter was declared but not given
            ids = None
        if not ids:
            raise ValueError("parameter 'robot_ids' is empty: give the robots, e.g. \"[0, 1]\"")
        ids = [int(i) for i in ids]
        if min(ids) < 0 or len(set(ids)) != len(ids):
            raise ValueError(f"robot_ids must be distinct and >= 0, got {ids}")
        params = declare_policy_parameters(self)
        self.net, record = load_policy(params.weights)
        d_o, d_i = float(params.observation_radius), float(params.interaction_radius)
        self.batch = BatchedBrains(self.net, ids, learner_role(record, params.role), d_o, d_i)
        # the first tick's cost paid now, before any hosted robot reports ready
        role = self.batch.brains[ids[0]].learner_role
        warm_s = warm_up(self.net, record.get("task", {}), role, d_o, d_i, batched=True)
        self.get_logger().info(f"robots {ids}: warm-up tick {warm_s:.2f} s")
        self.parameters = [Parameter(n, value=getattr(params, n)) for n in POLICY_PARAMETERS]
        self.swapping = False  # setting the hosted robots' `weights` after a swap
        timeout = float(params.neighbour_timeout_s)
        self.entities_seen, self.entities_episode = False, 0
        self.landmarks: list[Landmark] = []
        self.held_states: States | None = None
        self.outbox: list[tuple[int, Vector]] = []  # hosted robots' vectors not yet handed out
        self.cpu = CpuAccount()  # CPU by part, written at exit (benchmarks); its robots' too
        self.robots = {i: HostedRobot(self, i) for i in ids}
        self.hosted = list(self.robots.values())  # `ros_node` spins and destroys them too
        self.remote_subs: dict[int, object] = {}
        self.declare_parameter("stats_path", "", fixed("where to write CPU use at exit"))
        self.stats_path = str(self.get_parameter("stats_path").value)
        self.weights = LiveWeights(
            params.weights, self.net, record, params.role, self.tick_in_progress
        )
        watch_weights(self, self.weights)
        if self.stats_path:
            self.account()
        twin = bool(params.on_time_readers)
        self.fresh = subscribe_world(self, self.on_states, self.on_entities, twin)
        self.create_timer(min(0.02, timeout / 5), self.on_timer)
        self.get_logger().info(f"hosting robots {ids} in one process")

    def account(self) -> None:
        """Count the CPU time of the callbacks and of the parts inside them (`stats_path`)."""
        cpu = self.cpu
        for kind, name in (
            ("states", "on_states"),
            ("vectors", "on_remote_vector"),
            ("timer", "on_timer"),
            ("entities", "on_entities"),
        ):
            setattr(self, name, cpu.wrap(kind, getattr(self, name)))
        self.account_batch()
        for robot in self.robots.values():
            for name in ("publish_vector", "publish_command"):
                setattr(robot, name, cpu.wrap("publish", getattr(robot, name)))

    def account_batch(self) -> None:
        """Count the batch's parts (again for each new policy's batch)."""
        for kind, name in (
            ("observation", "perceive"),
            ("forward", "encode"),
            ("forward", "interact"),
        ):
            setattr(self.batch, name, self.cpu.wrap(kind, getattr(self.batch, name)))

    def write_stats(self) -> None:
        if self.stats_path:
            ticks = max(r.exchange.last_tick for r in self.robots.values())
            self.cpu.write(self.stats_path, ticks=ticks, robots=len(self.robots))

    @property
    def fatal(self) -> str | None:
        return next((r.fatal for r in self.robots.values() if r.fatal), None)

    # --- inputs --------------------------------------------------------------------------
    def on_entities(self, msg: StaticEntities) -> None:
        if self.fresh is not None and msg.episode < self.entities_episode:
            return  # the twin readers' older copy
        self.landmarks = landmarks_from_message(msg)
        self.entities_episode, self.entities_seen = msg.episode, True
        held, self.held_states = self.held_states, None
        if held is not None:
            self.take_states(held)

    def on_states(self, data: bytes) -> None:
        states = read_or_warn(self, read_states, data, "states")
        if states is None:
            return
        if self.fresh is None or self.fresh.take((states.tick, states.terminal)):
            self.take_states(states)

    def take_states(self, msg: States) -> None:
        reports = msg.reports
        warn_non_finite(self, msg.tick, reports)
        learners = [r.robot_id for r in reports if r.role == self.batch_role]
        for rid in learners:
            if rid not in self.robots and rid not in self.remote_subs:
                self.remote_subs[rid] = qos.subscribe(
                    self,
                    SemanticVector,
                    topics.robot_topic(rid, topics.SEMANTIC),
                    self.on_remote_vector,
                    qos.SEMANTIC,
                    twin=self.fresh is not None,
                    raw=True,
                )
        live = live_learners(reports, learners)
        acting = [r for r in self.robots.values() if r.observe(msg, live)]
        if not acting:
            return
        if msg.episode != self.entities_episode:
            self.held_states = msg
            return
        swap = self.weights.take()
        if swap is not None:
            self.swap_policy(msg.tick, swap)
        for robot in acting:  # a tick in progress finished, an old episode's commands forgotten
            robot.dispatch(robot.exchange.prepare(msg.episode))
        state, slot_ids = assemble_state(reports, self.landmarks, self.batch_role)
        perceptions = self.batch.perceive(state, slot_ids)
        perceived = {
            r.robot_id: perceptions[r.robot_id]
            for r in acting
            if perceptions[r.robot_id] is not None
        }
        encoded = self.batch.encode(perceived)
        for robot in acting:
            rid = robot.robot_id
            events = robot.exchange.start_perceived(msg.tick, perceived.get(rid), encoded.get(rid))
            robot.dispatch(events)
        self.flush()

    def tick_in_progress(self) -> int | None:
        ticks = [r.tick_in_progress() for r in self.robots.values()]
        return max((t for t in ticks if t is not None), default=None)

    def swap_policy(self, tick: int, swap: PolicySwap) -> None:
        """Every hosted robot runs the new network from `tick` on, all at once: the ticks
        still in progress end first with the old one, then a new batch replaces the old."""
        for robot in self.robots.values():
            robot.dispatch(robot.exchange.finish())
        self.flush()
        old = self.batch
        self.net = swap.net
        self.batch = BatchedBrains(
            swap.net,
            list(self.robots),
            self.batch_role,
            old.observation_radius,
            old.interaction_radius,
        )
        if self.stats_path:
            self.account_batch()
        for rid, robot in self.robots.items():
            robot.use(self.batch.brains[rid])
        self.swapping = True  # their `weights` says what they run (refused to anyone else)
        try:
            for robot in self.robots.values():
                robot.set_parameters([Parameter("weights", value=swap.path)])
        finally:
            self.swapping = False
        self.get_logger().info(f"tick {tick}: robots {sorted(self.robots)} {swap.line}")

    def on_remote_vector(self, data: bytes) -> None:
        """A vector of another process's robot: checked and converted once, for all."""
        msg = read_or_warn(self, read_vector, data, "semantic vector")
        if msg is None:
            return
        if vector_problem(msg.h_o, self.net.config.hidden) is not None:
            for robot in self.robots.values():  # each refuses it, with its warning
                events = robot.exchange.receive(msg.tick, msg.round, msg.sender_id, msg.h_o)
                robot.dispatch(events)
            return
        values = torch.from_numpy(msg.h_o)
        for robot in self.robots.values():
            robot.exchange.take(msg.tick, msg.round, msg.sender_id, values)
        for robot in self.robots.values():
            robot.dispatch(robot.exchange.poll())
        self.flush()

    def on_timer(self) -> None:
        for robot in self.robots.values():
            robot.on_timer()
        self.flush()

    @property
    def batch_role(self) -> int:
        return next(iter(self.batch.brains.values())).learner_role

    # --- what hosted robots ask of it -------------------------------------------------------
    def deliver(self, sender: HostedRobot, vector: Vector) -> None:
        """A hosted robot's vector (it went out on DDS as well), for the other hosted robots:
        queued, and handed to them all at once by `flush`. A non-finite one (NaN weights?)
        is kept from them, as other processes' robots refuse it."""
        if bool(torch.isfinite(vector.values).all()):
            self.outbox.append((sender.robot_id, vector))

    def hears_neighbours(self, node: HostedRobot) -> bool:
        """Every live learner of another process whose node is up is heard by this process,
        and each such process listens to `node` (hosted neighbours hear each other here)."""
        live = node.readiness.live_learners
        subs = [
            self.remote_subs[j] for j in live if j not in self.robots and j in self.remote_subs
        ]
        return heard_both_ways(self, subs, node.semantic_pub)

    def flush(self) -> None:
        """Hand the queued vectors to the hosted robots and compute every round that is
        ready, a batch per round number, until none is (a result publishes the next round's
        vectors, which complete other robots' rounds)."""
        while True:
            self.hand_out()
            waiting = [r for r in self.robots.values() if r.exchange.request is not None]
            if not waiting:
                return
            requests = {r.robot_id: r.exchange.request for r in waiting}
            for round_ in sorted({q.round for q in requests.values()}):
                ids = [i for i, q in requests.items() if q.round == round_]
                rows = [(requests[i].own, requests[i].neighbours) for i in ids]
                results = self.batch.interact(round_, rows, [requests[i].last for i in ids])
                for i, (h, action) in zip(ids, results, strict=True):
                    self.robots[i].dispatch(self.robots[i].exchange.resolve(h, action))

    def hand_out(self) -> None:
        """The queued vectors to every other hosted robot (the very tensors published: the
        same values a subscriber gets from the message), then one pass of each one's rounds."""
        while self.outbox:
            queued, self.outbox = self.outbox, []
            for robot in self.robots.values():
                for sender, v in queued:
                    if sender != robot.robot_id:
                        robot.exchange.take(v.tick, v.round, sender, v.values)
            for robot in self.robots.values():
                robot.dispatch(robot.exchange.poll())

    def destroy_node(self) -> None:
        for robot in self.robots.values():
            robot.destroy_node()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_policy_process("policy_container", PolicyContainer, args)


if __name__ == "__main__":
    main()
