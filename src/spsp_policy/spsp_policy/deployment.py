"""One robot's share of a swarm policy, without ROS: what a policy node computes each tick.

A robot knows the swarm's states (from the simulator or the hardware bridge) and receives its
neighbours' messages; it never sees their observations. Each tick it

1. builds its observation with `spsp_sim.observations.build_observations`, the function
   training uses, from a `SwarmState` assembled from the robots' reported states and, for a
   policy with command memory (`NetworkConfig.command_memory` = c), from the last c commands
   it published itself this episode (`CommandMemory`), as the training env's queue holds them;
2. encodes it into its message (h_o for SPSP), which it publishes;
3. for each interaction round, combines its own vector with those of the neighbours within
   D_I that answered in time (`interact`), publishing the result when another round follows;
   with the policy's topological neighbourhoods (`NetworkConfig.neighbours_k` = K) these are
   its K - 1 nearest, so a robot needs at most K - 1 vectors per round whatever the swarm's size;
4. turns the final vector into an action.

`swarm_rollout_actions` runs the same steps for every robot in one process; the ROS parity test
compares a swarm of nodes against it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from spsp_policy.inference import traced_encoder
from spsp_policy.networks import SwarmPolicy
from spsp_sim import constants as C
from spsp_sim.observations import Observation, build_observations
from spsp_sim.state import SwarmState
from spsp_sim.tasks import make_task


def vector_problem(values: Sequence[float] | np.ndarray, size: int) -> str | None:
    """Why a neighbour's vector cannot be used (wrong length, NaN, infinite), or None."""
    if len(values) != size:
        return f"has {len(values)} values, this network exchanges {size}"
    # one float64 sum of float32 values cannot overflow: it is finite iff every value is
    # (a NaN or an infinity carries through), at a fraction of a per-value check's cost
    total = values.sum(dtype=np.float64) if isinstance(values, np.ndarray) else sum(values)
    if not math.isfinite(total):
        return "holds NaN or infinite values"
    return None


class CommandMemory:
    """A robot's own last `size` commands, newest first: what it published this episode.

    The training env's observation holds each learner's last c actions (its command queue, reset
    with the episode); a robot knows its own, so it keeps them: `remember` each command as it is
    published, `begin` every tick with the states' episode (a new one clears them). In lockstep
    without delay they are exactly the env's last actions."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.episode: int | None = None
        self.commands: list[int] = []  # newest first, at most `size`

    def begin(self, episode: int | None) -> None:
        """A tick of `episode` is about to be perceived: a new episode forgets the commands
        of the last (None: no episode information, nothing forgotten)."""
        if episode is not None and episode != self.episode:
            self.commands.clear()
            self.episode = episode

    def remember(self, action: int) -> None:
        """`action` was published: it is now the newest."""
        if self.size:
            self.commands = [action, *self.commands][: self.size]

    def take_over(self, other: CommandMemory) -> None:
        """Go on from `other`'s commands (a new policy's brain: the robot's commands are the
        same whatever network chose them)."""
        self.episode = other.episode
        self.commands = other.commands[: self.size]

    def row(self) -> list[int]:
        """The `size` commands, newest first, NO_COMMAND where none was sent yet."""
        return self.commands + [C.NO_COMMAND] * (self.size - len(self.commands))


def memory_commands(
    state: SwarmState, slot_ids: list[int], memories: dict[int, CommandMemory], size: int
) -> Tensor | None:
    """[1, n, size] the learners' remembered commands, as `build_observations` takes them:
    each robot of `memories` in its own slot, NO_COMMAND in the others' (which no robot here
    encodes: a robot reads only its own row). None for a policy without memory."""
    if size == 0:
        return None
    n = state.num_learners
    commands = torch.full((1, n, size), C.NO_COMMAND, dtype=torch.long)
    for robot_id, memory in memories.items():
        if robot_id in slot_ids[:n]:
            commands[0, slot_ids.index(robot_id)] = torch.tensor(memory.row(), dtype=torch.long)
    return commands


@dataclass
class Perception:
    """A robot's view of one tick: its observation row and who its neighbours are."""

    observation: Observation  # batch of one, the whole learner set (rows: slots)
    slot: int  # this robot's agent slot
    slot_ids: list[int]  # robot id of every slot
    neighbours: list[int]  # ids of the learners it interacts with, this robot excluded, sorted


def in_play(state: SwarmState, slot_ids: list[int], robot_id: int) -> bool:
    """Whether `robot_id` is among the live learners of `state`."""
    if robot_id not in slot_ids[: state.num_learners]:
        return False
    return bool(state.alive[0, slot_ids.index(robot_id)])


def perception_of(
    obs: Observation, state: SwarmState, slot_ids: list[int], robot_id: int
) -> Perception:
    """A robot's perception, from the observations of the whole learner set."""
    slot = slot_ids.index(robot_id)
    linked = obs.neighbours[0, slot][obs.adjacency[0, slot]].tolist()  # learner slots
    neighbours = sorted(slot_ids[j] for j in linked if j != slot)
    return Perception(obs, slot, slot_ids, neighbours)


class RobotBrain:
    """The policy as one robot runs it."""

    def __init__(
        self,
        net: SwarmPolicy,
        robot_id: int,
        learner_role: int,
        observation_radius: float = C.OBSERVATION_RADIUS,
        interaction_radius: float = C.INTERACTION_RADIUS,
    ) -> None:
        self.net = net.eval()
        self.robot_id, self.learner_role = robot_id, learner_role
        self.observation_radius, self.interaction_radius = observation_radius, interaction_radius
        self.memory = CommandMemory(net.config.command_memory)
        self.encoder = traced_encoder(self.net)  # batch one: a trace of the plain ops

    @property
    def rounds(self) -> int:
        return self.net.interaction_rounds

    def perceive(self, state: SwarmState, slot_ids: list[int]) -> Perception | None:
        """None when this robot is not among the live learners of `state`."""
        if not in_play(state, slot_ids, self.robot_id):
            return None
        c = self.net.config
        commands = memory_commands(state, slot_ids, {self.robot_id: self.memory}, c.command_memory)
        obs = build_observations(
            state, self.observation_radius, self.interaction_radius, c.neighbours_k, commands
        )
        return perception_of(obs, state, slot_ids, self.robot_id)

    def prepare(self, state: SwarmState, slot_ids: list[int]) -> None:
        """Make what the encoder needs for observations like this state's (its trace for their
        layout, `spsp_policy.inference`), so that the first tick of a swarm, or of a new
        policy, does not pay for it; nothing else changes."""
        perception = self.perceive(state, slot_ids)
        if perception is not None:
            self.encode(perception)

    @torch.no_grad()
    def encode(self, perception: Perception) -> dict[str, Tensor]:
        """This robot's message (and, for SPSP, its semantic factors) from its own observation."""
        own = perception.observation.map(lambda x: x[:, perception.slot : perception.slot + 1])
        return {k: v[0, 0] for k, v in self.encoder(own).items()}

    @torch.no_grad()
    def interact(self, round_: int, own: Tensor, neighbours: list[Tensor]) -> Tensor:
        """One round from this robot's vector and its neighbours' (in id order)."""
        keys = torch.stack([own, *neighbours])  # self first, then neighbours by id
        mask = torch.ones(keys.shape[0], dtype=torch.bool)
        return self.net.interact(own[None], keys[None], mask[None], round_)[0]

    @torch.no_grad()
    def act(self, h: Tensor) -> tuple[int, Tensor]:
        """Greedy action (argmax) and the logits."""
        logits, _ = self.net.heads(h)
        return int(logits.argmax()), logits


class BatchedBrains:
    """The robots of one process (one network, one role, the same radii), computed together:
    one observation pass per tick for all of them, and one forward pass per step (encode, each
    interaction round) for those that have reached it. Each robot's results are those its own
    `RobotBrain` would give (to float rounding: a batched matrix product may sum in another
    order)."""

    def __init__(
        self,
        net: SwarmPolicy,
        robot_ids: list[int],
        learner_role: int,
        observation_radius: float = C.OBSERVATION_RADIUS,
        interaction_radius: float = C.INTERACTION_RADIUS,
    ) -> None:
        self.net = net.eval()
        self.brains = {
            i: RobotBrain(net, i, learner_role, observation_radius, interaction_radius)
            for i in robot_ids
        }
        self.observation_radius, self.interaction_radius = observation_radius, interaction_radius

    def perceive(self, state: SwarmState, slot_ids: list[int]) -> dict[int, Perception | None]:
        """Every robot's perception (None: not among the live learners), from one pass."""
        live = [i for i in self.brains if in_play(state, slot_ids, i)]
        if not live:
            return dict.fromkeys(self.brains)
        c = self.net.config
        memories = {i: self.brains[i].memory for i in live}
        commands = memory_commands(state, slot_ids, memories, c.command_memory)
        obs = build_observations(
            state, self.observation_radius, self.interaction_radius, c.neighbours_k, commands
        )
        return {
            i: perception_of(obs, state, slot_ids, i) if i in live else None for i in self.brains
        }

    @torch.no_grad()
    def encode(self, perceptions: dict[int, Perception]) -> dict[int, dict[str, Tensor]]:
        """The robots' encoder outputs (one observation, the one `perceive` built)."""
        if not perceptions:
            return {}
        obs = next(iter(perceptions.values())).observation
        slots = [p.slot for p in perceptions.values()]
        encoded = self.net.encode(obs.map(lambda x: x[:, slots]))
        return {i: {k: v[0, j] for k, v in encoded.items()} for j, i in enumerate(perceptions)}

    @torch.no_grad()
    def interact(
        self, round_: int, rows: list[tuple[Tensor, list[Tensor]]], act: list[bool]
    ) -> list[tuple[Tensor, int | None]]:
        """One round for several robots: (own vector, neighbours' vectors) each; the outputs,
        with the greedy action where `act` (the tick's last round)."""
        width = 1 + max(len(neighbours) for _, neighbours in rows)
        own = torch.stack([o for o, _ in rows])
        keys = own.new_zeros(len(rows), width, own.shape[-1])
        mask = torch.zeros(len(rows), width, dtype=torch.bool)
        for r, (o, neighbours) in enumerate(rows):
            keys[r, : 1 + len(neighbours)] = torch.stack([o, *neighbours])
            mask[r, : 1 + len(neighbours)] = True
        h = self.net.interact(own, keys, mask, round_)
        actions: list[int | None] = [None] * len(rows)
        if any(act):
            logits, _ = self.net.heads(h)
            best = logits.argmax(-1).tolist()
            actions = [int(a) if want else None for a, want in zip(best, act, strict=True)]
        return list(zip(h.unbind(0), actions, strict=True))


def swarm_rollout_actions(
    brains: dict[int, RobotBrain],
    state: SwarmState,
    slot_ids: list[int],
    episode: int | None = None,
) -> dict[int, int]:
    """Every robot's action for one tick of `episode` (None: the episode of the last tick),
    computed in one process exactly as the nodes do; each robot remembers its action."""
    for brain in brains.values():
        brain.memory.begin(episode)
    perceptions = {i: b.perceive(state, slot_ids) for i, b in brains.items()}
    live = {i: p for i, p in perceptions.items() if p is not None}
    vectors = {i: brains[i].encode(p)["message"] for i, p in live.items()}
    for round_ in range(next(iter(brains.values())).rounds if brains else 0):
        vectors = {
            i: brains[i].interact(
                round_, vectors[i], [vectors[j] for j in p.neighbours if j in vectors]
            )
            for i, p in live.items()
        }
    actions = {i: brains[i].act(vectors[i])[0] for i in live}
    for i, action in actions.items():
        brains[i].memory.remember(action)
    return actions


def warm_up(
    net: SwarmPolicy,
    task: dict,
    learner_role: int,
    observation_radius: float = C.OBSERVATION_RADIUS,
    interaction_radius: float = C.INTERACTION_RADIUS,
    batched: bool = False,
) -> float:
    """Seconds one tick of the whole swarm took (observations, encode, every interaction
    round, the heads) on a start layout of `task` (a policy record's `task`: name and sizes),
    computed as a policy node does (each robot its own `RobotBrain`) or, `batched`, as a
    policy_container does (`BatchedBrains`).

    A policy process runs it before it reports ready: what loads on first use is paid here,
    not inside the first tick, where it once took longer than the sim's command timeout: a
    node's encoder trace (`spsp_policy.inference`), a container's fused kernels (built on
    first use into an empty cache).
    """
    started = time.monotonic()
    sizes = {k: task[k] for k in ("n_sheep", "n_obstacles") if k in task}
    layout = make_task(task.get("name", "food"), task.get("n_agents", 3), **sizes)
    state = layout.sample(1, torch.Generator().manual_seed(0))
    slot_ids = list(range(state.pos.shape[1]))
    learners = [i for i in slot_ids[: state.num_learners] if int(state.role[0, i]) == learner_role]
    if learners and batched:
        batch = BatchedBrains(net, learners, learner_role, observation_radius, interaction_radius)
        live = {i: p for i, p in batch.perceive(state, slot_ids).items() if p is not None}
        vectors = {i: e["message"] for i, e in batch.encode(live).items()}
        for round_ in range(net.interaction_rounds):
            rows = [(vectors[i], [vectors[j] for j in p.neighbours]) for i, p in live.items()]
            last = round_ + 1 == net.interaction_rounds
            done = batch.interact(round_, rows, [last] * len(rows))
            vectors = {i: h for i, (h, _) in zip(live, done, strict=True)}
    elif learners:
        brains = {
            i: RobotBrain(net, i, learner_role, observation_radius, interaction_radius)
            for i in learners
        }
        swarm_rollout_actions(brains, state, slot_ids)
    return time.monotonic() - started
