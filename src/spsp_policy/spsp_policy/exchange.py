"""One robot's semantic vector exchange, without ROS: what a policy node does between topics.

Per tick a robot encodes its observation, publishes the result as round 0, and for each
interaction round (one for SPSP, three for TRANSFER) waits for the same tick's and round's
vectors of its neighbours within D_I, combines them with its own (`RobotBrain.interact`) and
publishes the result as the next round, until the last round gives its action. A round never
waits longer than `timeout_s` after it started: a silent neighbour is left out of it, or, with
`previous`, contributes its latest vector of that round from an earlier tick (at most
STALE_TICKS back). On slow links in real time that is the better trade: the paper's rounds
need a network hop each, and waiting for them made every command several ticks late.

`Exchange` holds that state: the inbox of neighbours' vectors by (tick, round, sender), the tick
in progress and its round's deadline. Its inputs are plain values (a tick's `SwarmState`, a
neighbour's vector as floats, the time from the `clock` it was given) and each returns the
`Event`s that follow, in order, for the caller to publish or log:

- `Vector`: this robot's vector of a round, to publish (round 0 with its semantic factors);
- `Command`: the action of a tick, its last round done;
- `LeftOut`: neighbours whose vector did not come within the deadline, left out of a round;
- `Refused`: a neighbour's vector that cannot be used (wrong length, NaN), not stored.

`LeftOut` and `Refused` carry `warn`, True at most once per `warn_every_s` each (a throttled
warning). The policy node (`spsp_policy.nodes.policy_node`) converts messages to and from these
and drives `check_deadline` from a timer; tests drive it with a fake clock.

A `deferred` exchange computes nothing itself: a round whose vectors are in becomes `request`
(a `Round`), and the caller computes it, with those of other robots, in one forward pass
(`spsp_policy.deployment.BatchedBrains`), then hands back the result with `resolve`. That is how
one process runs many robots (`spsp_policy.nodes.policy_container`); the robots' vectors and
commands are the same as when each computes its own.

`use` gives the exchange another robot brain (a new policy file) between two ticks.

A policy with command memory reads the robot's own last commands: the exchange has its brain
remember each tick's action as the `Command` is made (the caller publishes it), and `prepare`
(at a tick's start, before the observation) finishes a tick still in progress, so its command
is remembered before the next observation, and forgets the commands of an earlier episode.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from spsp_policy.deployment import Perception, RobotBrain, vector_problem
from spsp_sim.state import SwarmState

STALE_TICKS = 2  # a neighbour's vector more than this many ticks behind is dropped unread
WARN_EVERY_S = 2.0  # at most one warning of each kind this often


@dataclass
class Vector:
    """This robot's vector of `tick` and `round`, to publish (`values`: h_o at round 0, the
    interaction step's output after)."""

    tick: int
    round: int
    values: Tensor
    position: tuple[float, float]  # this robot's position in the observation (arena units)
    factors: dict[str, Tensor] = field(default_factory=dict)  # round 0: the encoder's others


@dataclass
class Command:
    """The action of `tick` (an index of `spsp_sim.constants.ACTION_DIRECTIONS`)."""

    tick: int
    action: int


@dataclass
class LeftOut:
    """Neighbours silent past the deadline of `round` of `tick`, left out of that round."""

    tick: int
    round: int
    missing: list[int]
    warn: bool


@dataclass
class Refused:
    """A neighbour's vector that cannot be used, and why; it was not stored."""

    tick: int
    sender: int
    problem: str
    warn: bool


Event = Vector | Command | LeftOut | Refused


@dataclass
class Round:
    """A round ready to compute (a deferred exchange's `request`): this robot's vector and its
    neighbours' that came, in id order."""

    tick: int
    round: int
    own: Tensor
    neighbours: list[Tensor]
    last: bool  # the tick's last round: its result gives the action


@dataclass
class PendingTick:
    """The tick in progress: the round being gathered and when it started."""

    tick: int
    round: int
    vector: Tensor  # this robot's vector entering the round
    perception: Perception
    started: float


class Throttle:
    """True on the first call and then at most once per `period_s` of `clock`."""

    def __init__(self, period_s: float, clock: Callable[[], float]) -> None:
        self.period_s, self.clock = period_s, clock
        self.last: float | None = None

    def __call__(self) -> bool:
        now = self.clock()
        if self.last is not None and now - self.last < self.period_s:
            return False
        self.last = now
        return True


class Exchange:
    """A robot's vector exchange: the inbox, the tick in progress, its rounds and deadlines."""

    def __init__(
        self,
        brain: RobotBrain,
        timeout_s: float,
        clock: Callable[[], float] = time.monotonic,
        warn_every_s: float = WARN_EVERY_S,
        deferred: bool = False,
        previous: bool = False,
    ) -> None:
        self.brain, self.timeout, self.clock = brain, float(timeout_s), clock
        self.deferred, self.previous = deferred, previous
        self.latest: dict[tuple[int, int], tuple[int, Tensor]] = {}  # (round, sender) -> newest
        self.stored: dict[tuple[int, int], int] = {}  # (tick, round) -> vectors in the inbox
        self.request: Round | None = None  # deferred: the round waiting for `resolve`
        self.size = brain.net.config.hidden
        self.inbox: dict[tuple[int, int, int], Tensor] = {}  # (tick, round, sender)
        self.pending: PendingTick | None = None
        self.last_tick = -1  # the latest tick started (0: none yet; tick 0 is the ready check)
        self._warn_silent = Throttle(warn_every_s, clock)
        self._warn_refused = Throttle(warn_every_s, clock)

    # --- inputs --------------------------------------------------------------------------
    def wants(self, tick: int) -> bool:
        """Whether `start` would take the states of `tick`: a new tick, not tick 0."""
        return tick != 0 and tick > self.last_tick

    def start(
        self, tick: int, state: SwarmState, slot_ids: list[int], episode: int | None = None
    ) -> list[Event]:
        """A new tick's states (of `episode`, the states' episode; None: the last tick's):
        this robot's round-0 vector, and what follows from the vectors that came early.
        Nothing for a tick `wants` refuses, nor when this robot is not among the live robots
        of `state`.

        A tick still in progress is finished first, without the vectors still missing: newer
        states are its deadline. Abandoning it instead starved a real-time robot whose rounds
        took longer than a tick (no command ever went out, and the sim dropped it); in
        lockstep newer states come only after the sim stopped waiting, so the late command is
        merely ignored."""
        if not self.wants(tick):
            return []
        events = self.prepare(episode)
        return [*events, *self.start_perceived(tick, self.brain.perceive(state, slot_ids))]

    def prepare(self, episode: int | None) -> list[Event]:
        """Before a new tick's observation (of `episode`; None: the last tick's): the tick in
        progress finished (`finish`), so that the command it publishes is among the remembered
        ones, and the command memory of an earlier episode forgotten."""
        events = self.finish()
        self.brain.memory.begin(episode)
        return events

    def start_perceived(
        self, tick: int, perception: Perception | None, encoded: dict[str, Tensor] | None = None
    ) -> list[Event]:
        """`start` with this robot's perception of the tick (None: not among the live robots)
        and, if computed already (with other robots' in one pass), its encoder output."""
        if not self.wants(tick):
            return []
        events = self.finish()
        self.last_tick = tick
        if perception is None:
            return events  # not (or no longer) among the live robots
        encoded = encoded if encoded is not None else self.brain.encode(perception)
        message = encoded["message"]
        self.pending = PendingTick(tick, 0, message, perception, self.clock())
        factors = {k: v for k, v in encoded.items() if k != "message"}
        return [*events, self._vector(tick, 0, message, factors), *self._advance()]

    def finish(self) -> list[Event]:
        """Complete the tick in progress now, deferred or not, without the vectors still
        missing: newer states (or a new policy, `use`) are its deadline."""
        events: list[Event] = []
        while self.pending is not None:
            if self.request is not None:
                events += self._resolve_now()
            else:
                events += self._advance(deadline_passed=True, now=True)
        return events

    def use(self, brain: RobotBrain) -> None:
        """Compute with `brain` (a new policy: `ros2 param set ... weights`) from the next tick
        on. Only between ticks (`finish` first), so that no tick mixes two networks' rounds.
        The neighbours' vectors already stored stay (they are the neighbours' whichever network
        made them), unless the new network exchanges vectors of another size: they would not
        stack with its own, so they are dropped."""
        if self.pending is not None:
            raise RuntimeError("use() while a tick is in progress: finish() it first")
        brain.memory.take_over(self.brain.memory)  # the robot's commands, whichever network
        self.brain, self.size = brain, brain.net.config.hidden
        self.inbox = {k: v for k, v in self.inbox.items() if v.shape[-1] == self.size}
        self.stored = {}
        for tick, round_, _ in self.inbox:
            self.stored[(tick, round_)] = self.stored.get((tick, round_), 0) + 1
        self.latest = {k: (t, v) for k, (t, v) in self.latest.items() if v.shape[-1] == self.size}

    def receive(
        self, tick: int, round_: int, sender: int, values: Sequence[float] | np.ndarray
    ) -> list[Event]:
        """A neighbour's vector of (`tick`, `round_`), as floats or a float32 array (the CDR
        codec's, taken over as it is); the rounds it completes."""
        if tick + STALE_TICKS < self.last_tick:
            return []  # too old to matter
        problem = vector_problem(values, self.size)
        if problem is not None:  # leave the neighbour out rather than crash the robot
            return [Refused(tick, sender, problem, self._warn_refused())]
        if isinstance(values, np.ndarray) and values.dtype == np.float32:
            vector = torch.from_numpy(values)
        else:
            vector = torch.tensor(values, dtype=torch.float32)
        self._store(tick, round_, sender, vector)
        if self.pending is not None and tick == self.pending.tick:
            return self.poll()  # counts first: most vectors of a round complete nothing
        return []

    def take(self, tick: int, round_: int, sender: int, vector: Tensor) -> None:
        """A vector of a robot of this process (well-formed: this process computed it), only
        stored; `poll` then completes the rounds it and others completed (one pass for many,
        where `receive` makes one per vector)."""
        if tick + STALE_TICKS >= self.last_tick:
            self._store(tick, round_, sender, vector)

    def poll(self) -> list[Event]:
        """The rounds that the vectors stored by `take` complete."""
        p = self.pending
        if p is None or self.stored.get((p.tick, p.round), 0) < len(p.perception.neighbours):
            return []  # too few vectors in for this round: no need to look (a container polls
            # every robot for every vector from another process)
        return self._advance()

    def _store(self, tick: int, round_: int, sender: int, vector: Tensor) -> None:
        if (tick, round_, sender) not in self.inbox:
            self.stored[(tick, round_)] = self.stored.get((tick, round_), 0) + 1
        self.inbox[(tick, round_, sender)] = vector
        if self.previous and tick >= self.latest.get((round_, sender), (-1, None))[0]:
            self.latest[(round_, sender)] = (tick, vector)

    def check_deadline(self) -> list[Event]:
        """Called often (a timer): past the round's deadline, complete it without the silent."""
        if (
            self.pending is not None
            and self.request is None
            and self.clock() - self.pending.started > self.timeout
        ):
            return self._advance(deadline_passed=True)
        return []

    def resolve(self, h: Tensor, action: int | None = None) -> list[Event]:
        """A deferred exchange's `request`, computed: the round's output `h` (and, for the
        last round, the action from it); what follows."""
        if self.request is None:
            raise RuntimeError("resolve() without a request")
        self.request = None
        return [*self._finish_round(h, action), *self._advance()]

    def _resolve_now(self) -> list[Event]:
        r = self.request
        return self.resolve(self.brain.interact(r.round, r.own, r.neighbours))

    # --- the rounds ----------------------------------------------------------------------
    def waiting_for(self) -> list[int]:
        """The neighbours whose vector the current round still lacks."""
        if self.pending is None:
            return []
        p = self.pending
        return [j for j in p.perception.neighbours if (p.tick, p.round, j) not in self.inbox]

    def _advance(self, deadline_passed: bool = False, now: bool = False) -> list[Event]:
        """Complete the rounds whose vectors are in (or whose deadline passed); a deferred
        exchange stops at the first with its `request`, unless `now`."""
        events: list[Event] = []
        while self.pending is not None and self.request is None:
            p = self.pending
            tick, round_ = p.tick, p.round
            arrived = [j for j in p.perception.neighbours if (tick, round_, j) in self.inbox]
            vectors = [self.inbox[(tick, round_, j)] for j in arrived]
            if len(arrived) < len(p.perception.neighbours):
                if not deadline_passed:
                    return events
                vectors, missing = self._at_deadline(tick, round_, p.perception.neighbours)
                if missing:
                    events.append(LeftOut(tick, round_, missing, self._warn_silent()))
            deadline_passed = False
            if self.deferred and not now:
                last = round_ + 1 >= self.brain.rounds
                self.request = Round(tick, round_, p.vector, vectors, last)
                return events
            events += self._finish_round(self.brain.interact(round_, p.vector, vectors))
        return events

    def _at_deadline(
        self, tick: int, round_: int, neighbours: list[int]
    ) -> tuple[list[Tensor], list[int]]:
        """A round's vectors at its deadline, in id order: this tick's, or (`previous`) the
        latest earlier one; and the neighbours left out for want of either."""
        vectors, missing = [], []
        for j in neighbours:
            vector = self.inbox.get((tick, round_, j))
            if vector is None and self.previous:
                then, old = self.latest.get((round_, j), (-1, None))
                vector = old if then >= tick - STALE_TICKS else None
            if vector is None:
                missing.append(j)
            else:
                vectors.append(vector)
        return vectors, missing

    def _finish_round(self, h: Tensor, action: int | None = None) -> list[Event]:
        """The round in progress gave `h`: the next round's vector, or the tick's command."""
        p = self.pending
        if p.round + 1 < self.brain.rounds:
            p.round, p.vector, p.started = p.round + 1, h, self.clock()
            return [self._vector(p.tick, p.round, h)]
        if action is None:
            action, _ = self.brain.act(h)
        self.brain.memory.remember(action)  # published by the caller, as the tick's command
        self.pending = None
        self.inbox = {k: v for k, v in self.inbox.items() if k[0] > p.tick}
        self.stored = {k: v for k, v in self.stored.items() if k[0] > p.tick}
        return [Command(p.tick, action)]

    def _vector(
        self, tick: int, round_: int, values: Tensor, factors: dict[str, Tensor] | None = None
    ) -> Vector:
        perception = self.pending.perception
        x, y = perception.observation.self_state[0, perception.slot, :2].tolist()
        return Vector(tick, round_, values, (x, y), factors or {})
