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
semantic topic, so that a lockstep run starts with the whole swarm connected
(`spsp_policy.readiness`).

What it shares with a robot hosted in a `policy_container` process (its parameters,
publishers, ready report) is `robot_node.RobotNode`; this node adds its own network, its
subscriptions and its timer.

`weights` is live (`spsp_policy.live_weights`): `ros2 param set /robot_3/policy weights
new.safetensors` loads and checks the file at once, refuses it with the reason if it cannot
replace the running policy, and otherwise swaps it in at the next tick's start. The other
parameters are read-only (the node reads them once): setting one is refused rather than
accepted and ignored.
"""

from __future__ import annotations

from spsp_msgs.msg import SemanticVector, StaticEntities
from spsp_policy.deployment import RobotBrain, warm_up
from spsp_policy.live_weights import LiveWeights, PolicySwap, learner_role
from spsp_policy.networks import SwarmPolicy
from spsp_policy.nodes.cpu_account import CpuAccount
from spsp_policy.nodes.robot_node import (
    PolicyParameters,
    RobotNode,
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
from spsp_ros.convert import (
    Landmark,
    States,
    landmarks_from_message,
    read_states,
    read_vector,
)
from spsp_sim.reports import assemble_state


class PolicyNode(RobotNode):
    """Robot `robot_id` (parameter) in its own process: its own network and live `weights`,
    subscriptions to the swarm's states and entities and to each neighbour's vectors, and a
    timer for the rounds' deadlines and the ready check."""

    def __init__(self) -> None:
        super().__init__(namespace=None, overrides=[], deferred=False, cpu=CpuAccount())
        if self.stats_path:
            self.account(self.cpu)
        twin = bool(self.params.on_time_readers)
        self.fresh = subscribe_world(self, self.on_states, self.on_entities, twin)
        self.neighbour_subs: dict[int, object] = {}
        self.landmarks: list[Landmark] = []
        self.entities_seen = False
        self.entities_episode = 0
        self.held_states: States | None = None  # states of an episode whose entities
        # have not arrived yet (two topics: no ordering between them)
        # deadlines and the ready check only: vectors drive the rounds
        self.create_timer(min(0.02, self.timeout / 5), self.on_timer)
        self.log_start(f"; warm-up tick {self.warm_up_s:.2f} s")

    def load_brain(self, params: PolicyParameters) -> RobotBrain:
        """The policy file's network for this robot; its `weights` made live; the first
        tick's cost paid now."""
        net, record = load_policy(params.weights)
        brain = RobotBrain(
            net,
            self.robot_id,
            learner_role(record, params.role),
            float(params.observation_radius),
            float(params.interaction_radius),
        )
        role = params.role
        self.layout: tuple[object, list[int]] | None = None  # the last states (SwarmState, ids)
        self.weights = LiveWeights(
            params.weights, net, record, role, self.tick_in_progress, self.prepare
        )
        watch_weights(self, self.weights)
        self.warm_up_s = warm_up(
            net,
            record.get("task", {}),
            brain.learner_role,
            brain.observation_radius,
            brain.interaction_radius,
        )
        return brain

    def prepare(self, net: SwarmPolicy) -> None:
        """Ready a new policy file's network for the last states seen (`LiveWeights`)."""
        if self.layout is not None:
            self.brain_for(net).prepare(*self.layout)

    def brain_for(self, net: SwarmPolicy) -> RobotBrain:
        """A brain for `net` with the running one's robot, role and radii (a new policy's)."""
        old = self.brain
        return RobotBrain(
            net, self.robot_id, old.learner_role, old.observation_radius, old.interaction_radius
        )

    def account(self, cpu: CpuAccount) -> None:
        """Count the CPU time of this node's callbacks and of the parts inside them."""
        for kind, name in (
            ("states", "on_states"),
            ("vectors", "on_semantic"),
            ("timer", "on_timer"),
            ("entities", "on_entities"),
            ("publish", "publish_vector"),
            ("publish", "publish_command"),
        ):
            setattr(self, name, cpu.wrap(kind, getattr(self, name)))
        self.account_brain(cpu)

    def account_brain(self, cpu: CpuAccount) -> None:
        """Count the parts of the brain's work (again for each new policy's brain)."""
        for kind, name in (
            ("observation", "perceive"),
            ("forward", "encode"),
            ("forward", "interact"),
            ("forward", "act"),
        ):
            setattr(self.brain, name, cpu.wrap(kind, getattr(self.brain, name)))

    def write_stats(self) -> None:
        if self.stats_path:
            self.cpu.write(self.stats_path, ticks=self.exchange.last_tick, robots=1)

    # --- inputs --------------------------------------------------------------------------
    def on_entities(self, msg: StaticEntities) -> None:
        if self.fresh is not None and msg.episode < self.entities_episode:
            return  # the twin readers' older copy
        self.landmarks = landmarks_from_message(msg)
        self.entities_episode = msg.episode
        self.entities_seen = True
        held, self.held_states = self.held_states, None
        if held is not None:
            self.take_states(held)

    def on_semantic(self, data: bytes) -> None:
        v = read_or_warn(self, read_vector, data, "semantic vector")
        if v is not None:
            self.dispatch(self.exchange.receive(v.tick, v.round, v.sender_id, v.h_o))

    def ensure_subscriptions(self, robot_ids: list[int]) -> None:
        for rid in robot_ids:
            if rid != self.robot_id and rid not in self.neighbour_subs:
                self.neighbour_subs[rid] = qos.subscribe(
                    self,
                    SemanticVector,
                    topics.robot_topic(rid, topics.SEMANTIC),
                    self.on_semantic,
                    qos.SEMANTIC,
                    twin=self.fresh is not None,
                    raw=True,
                )

    def on_states(self, data: bytes) -> None:
        states = read_or_warn(self, read_states, data, "states")
        if states is None:
            return
        if self.fresh is None or self.fresh.take((states.tick, states.terminal)):
            self.take_states(states)

    def take_states(self, states: States) -> None:
        reports = states.reports
        warn_non_finite(self, states.tick, reports)
        learners = [r.robot_id for r in reports if r.role == self.brain.learner_role]
        self.ensure_subscriptions(learners)
        acts = self.observe(states, live_learners(reports, learners))
        joining = not acts and not self.readiness.ready_sent  # not in the swarm yet
        if not acts and not joining:
            return
        if states.episode != self.entities_episode:
            self.held_states = states  # taken again once the entities come
            return
        state, slot_ids = assemble_state(reports, self.landmarks, self.brain.learner_role)
        self.layout = (state, slot_ids)
        if joining:  # what its first tick's encoder needs (the trace), made before it is ready
            self.brain.prepare(state, slot_ids)
            return
        swap = self.weights.take()
        if swap is not None:
            self.swap_policy(states.tick, swap)
        self.dispatch(self.exchange.start(states.tick, state, slot_ids, states.episode))

    def swap_policy(self, tick: int, swap: PolicySwap) -> None:
        """Run the new policy from `tick` on. A tick still in progress (real time: newer
        states came first) ends first, with the old network, as it would have anyway."""
        self.dispatch(self.exchange.finish())
        self.use(self.brain_for(swap.net))
        if self.stats_path:
            self.account_brain(self.cpu)
        self.get_logger().info(f"tick {tick}: {swap.line}")

    def hears_neighbours(self) -> bool:
        live = self.readiness.live_learners
        subs = [self.neighbour_subs[j] for j in live if j in self.neighbour_subs]
        return heard_both_ways(self, subs, self.semantic_pub)


def main(args: list[str] | None = None) -> None:
    run_policy_process("policy_node", PolicyNode, args)


if __name__ == "__main__":
    main()
