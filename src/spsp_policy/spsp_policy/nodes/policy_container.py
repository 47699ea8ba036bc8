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
`policy_node.LiveWeights`. Set on a hosted robot's node, it is refused with a reason that names
the container; after a swap the container sets its robots' `weights` to the new file, so
`ros2 param get /robot_7/policy weights` says what robot 7 runs.
"""

from __future__ import annotations

import torch
from rclpy.node import Node
from rclpy.parameter import Parameter

from spsp_msgs.msg import RobotStateArray, SemanticVector, StaticEntities
from spsp_policy.deployment import BatchedBrains, vector_problem, warm_up
from spsp_policy.exchange import Vector
from spsp_policy.nodes.cpu_account import CpuAccount
from spsp_policy.nodes.policy_node import (
    POLICY_PARAMETERS,
    LiveWeights,
    PolicyNode,
    PolicySwap,
    declare_policy_parameters,
    fixed,
    heard_both_ways,
    learner_role,
    live_learners,
    run_policy_process,
    warn_non_finite,
)
from spsp_policy.policy_io import load_policy
from spsp_ros import qos, topics
from spsp_ros.convert import Landmark, landmarks_from_message, reports_from_message
from spsp_sim.reports import assemble_state


class PolicyContainer(Node):
    """The robots of `robot_ids`, each its own hosted `PolicyNode`; this node holds what they
    share (subscriptions, the timer, the batch) and drives them."""

    def __init__(self) -> None:
        super().__init__("policy_container")
        self.declare_parameter("robot_ids", Parameter.Type.INTEGER_ARRAY,
                               fixed("the robots it hosts"))  # fmt: skip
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
        self.batch = BatchedBrains(
            self.net, ids, learner_role(record, params.role),
            float(params.observation_radius), float(params.interaction_radius),
        )  # fmt: skip
        # the first tick's cost paid now, before any hosted robot reports ready
        warm_s = warm_up(
            self.net,
            record.get("task", {}),
            self.batch.brains[ids[0]].learner_role,
            float(params.observation_radius),
            float(params.interaction_radius),
        )
        self.get_logger().info(f"robots {ids}: warm-up tick {warm_s:.2f} s")
        self.parameters = [Parameter(n, value=getattr(params, n)) for n in POLICY_PARAMETERS]
        self.swapping = False  # setting the hosted robots' `weights` after a swap
        timeout = float(params.neighbour_timeout_s)
        self.entities_seen, self.entities_episode = False, 0
        self.landmarks: list[Landmark] = []
        self.held_states: RobotStateArray | None = None
        self.outbox: list[tuple[int, Vector]] = []  # hosted robots' vectors not yet handed out
        self.robots = {i: PolicyNode(host=self, robot_id=i) for i in ids}
        self.hosted = list(self.robots.values())  # `ros_node` spins and destroys them too
        self.remote_subs: dict[int, object] = {}
        # CPU by part, written at exit (benchmarks)
        self.declare_parameter("stats_path", "", fixed("where to write CPU use at exit"))
        self.stats_path = str(self.get_parameter("stats_path").value)
        self.weights = LiveWeights(self, params.weights, self.net, record, params.role,
                                   self.tick_in_progress)  # fmt: skip
        self.cpu = CpuAccount()
        if self.stats_path:
            self.account()
        self.create_subscription(RobotStateArray, topics.STATES, self.on_states, qos.STATES)
        self.create_subscription(StaticEntities, topics.ENTITIES, self.on_entities, qos.ENTITIES)
        self.create_timer(min(0.02, timeout / 5), self.on_timer)
        self.get_logger().info(f"hosting robots {ids} in one process")

    def account(self) -> None:
        """Count the CPU time of the callbacks and of the parts inside them (`stats_path`)."""
        cpu = self.cpu
        for kind, name in (("states", "on_states"), ("vectors", "on_remote_vector"),
                           ("timer", "on_timer"), ("entities", "on_entities")):  # fmt: skip
            setattr(self, name, cpu.wrap(kind, getattr(self, name)))
        self.account_batch()
        for robot in self.robots.values():
            for name in ("publish_vector", "publish_command"):
                setattr(robot, name, cpu.wrap("publish", getattr(robot, name)))

    def account_batch(self) -> None:
        """Count the batch's parts (again for each new policy's batch)."""
        for kind, name in (("observation", "perceive"), ("forward", "encode"),
                           ("forward", "interact")):  # fmt: skip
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
        self.landmarks = landmarks_from_message(msg)
        self.entities_episode, self.entities_seen = msg.episode, True
        held, self.held_states = self.held_states, None
        if held is not None:
            self.on_states(held)

    def on_states(self, msg: RobotStateArray) -> None:
        reports = reports_from_message(msg)
        warn_non_finite(self, msg.tick, reports)
        learners = [r.robot_id for r in reports if r.role == self.batch_role]
        for rid in learners:
            if rid not in self.robots and rid not in self.remote_subs:
                self.remote_subs[rid] = self.create_subscription(
                    SemanticVector, topics.robot_topic(rid, topics.SEMANTIC),
                    self.on_remote_vector, qos.SEMANTIC,
                )  # fmt: skip
        live = live_learners(reports, learners)
        acting = [r for r in self.robots.values() if r.observe(msg, reports, learners, live)]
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
        perceived = {r.robot_id: perceptions[r.robot_id] for r in acting
                     if perceptions[r.robot_id] is not None}  # fmt: skip
        encoded = self.batch.encode(perceived)
        for robot in acting:
            rid = robot.robot_id
            robot.dispatch(robot.exchange.start_perceived(msg.tick, perceived.get(rid),
                                                          encoded.get(rid)))  # fmt: skip
        self.flush()

    def tick_in_progress(self) -> int | None:
        return max((t for r in self.robots.values() if (t := r.tick_in_progress()) is not None),
                   default=None)  # fmt: skip

    def swap_policy(self, tick: int, swap: PolicySwap) -> None:
        """Every hosted robot runs the new network from `tick` on, all at once: the ticks
        still in progress end first with the old one, then a new batch replaces the old."""
        for robot in self.robots.values():
            robot.dispatch(robot.exchange.finish())
        self.flush()
        old = self.batch
        self.net = swap.net
        self.batch = BatchedBrains(swap.net, list(self.robots), self.batch_role,
                                   old.observation_radius, old.interaction_radius)  # fmt: skip
        if self.stats_path:
            self.account_batch()
        for rid, robot in self.robots.items():
            robot.brain = self.batch.brains[rid]
            robot.exchange.use(robot.brain)
        self.swapping = True  # their `weights` says what they run (refused to anyone else)
        try:
            for robot in self.robots.values():
                robot.set_parameters([Parameter("weights", value=swap.path)])
        finally:
            self.swapping = False
        self.get_logger().info(f"tick {tick}: robots {sorted(self.robots)} {swap.line}")

    def on_remote_vector(self, msg: SemanticVector) -> None:
        """A vector of another process's robot: checked and converted once, for all."""
        if vector_problem(msg.h_o, self.net.config.hidden) is not None:
            for robot in self.robots.values():  # each refuses it, with its warning
                robot.dispatch(robot.exchange.receive(msg.tick, msg.round, msg.sender_id,
                                                      msg.h_o))  # fmt: skip
            return
        values = torch.tensor(msg.h_o, dtype=torch.float32)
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
    def deliver(self, sender: PolicyNode, vector: Vector) -> None:
        """A hosted robot's vector (it went out on DDS as well), for the other hosted robots:
        queued, and handed to them all at once by `flush`. A non-finite one (NaN weights?)
        is kept from them, as other processes' robots refuse it."""
        if bool(torch.isfinite(vector.values).all()):
            self.outbox.append((sender.robot_id, vector))

    def hears_neighbours(self, node: PolicyNode) -> bool:
        """Every live learner of another process whose node is up is heard by this process,
        and each such process listens to `node` (hosted neighbours hear each other here)."""
        subs = [self.remote_subs[j] for j in node.live_learners
                if j not in self.robots and j in self.remote_subs]  # fmt: skip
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
