"""The policy node's vector exchange without ROS (`spsp_policy.exchange.Exchange`), driven by a
fake clock: rounds complete when every neighbour within D_I answered, or at their deadline
without the silent ones; old, future and wrong-round vectors wait for their own round; malformed
vectors are refused."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
import torch

from spsp_policy.deployment import BatchedBrains, RobotBrain, swarm_rollout_actions, vector_problem
from spsp_policy.exchange import STALE_TICKS, Command, Exchange, LeftOut, Refused, Vector
from spsp_policy.networks import NetworkConfig, build_network
from spsp_sim import constants as C
from spsp_sim.reports import assemble_state

HIDDEN = 16
TIMEOUT = 0.25
D_I = 0.5  # robots 0-2 within it of each other, robot 3 far from them
POSITIONS = {0: (0.0, 0.0), 1: (0.2, 0.0), 2: (0.0, 0.2), 3: (0.9, 0.9)}


@dataclass
class Report:
    robot_id: int
    x: float
    y: float
    role: int = C.ROLE_SHEEP
    alive: bool = True
    vx: float = 0.0
    vy: float = 0.0
    radius: float = C.FOOD_SHEEP.radius

    @property
    def finite(self) -> bool:  # as spsp_ros.convert.RobotReport's
        return all(map(math.isfinite, (self.x, self.y, self.vx, self.vy, self.radius)))


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Landmark:
    kind: int
    x: float
    y: float
    radius: float


def network(method: str):
    torch.manual_seed(3)
    return build_network(NetworkConfig(method=method, hidden=HIDDEN))


def world(robots=(0, 1, 2, 3)):
    reports = [Report(i, *POSITIONS[i]) for i in robots]
    landmarks = [Landmark(C.KIND_FOOD, 0.5, -0.5, C.FOOD_RADIUS)]
    return assemble_state(reports, landmarks, C.ROLE_SHEEP)


def brains(net) -> dict[int, RobotBrain]:
    return {i: RobotBrain(net, i, C.ROLE_SHEEP, D_I, D_I) for i in POSITIONS}


def exchange(method: str = "spsp", robot: int = 0) -> tuple[Exchange, FakeClock]:
    clock = FakeClock()
    return Exchange(brains(network(method))[robot], TIMEOUT, clock), clock


def only(events, kind):
    return [e for e in events if isinstance(e, kind)]


def vectors_of(robot: int, method: str, tick: int = 1) -> dict[int, list[float]]:
    """Robot's round vectors of `tick` when every neighbour answers (from a full-mesh run)."""
    swarm = run_swarm(method, tick)
    return {v.round: v.values.tolist() for v in swarm[robot] if isinstance(v, Vector)}


def run_swarm(method: str, tick: int = 1) -> dict[int, list]:
    """Every robot's Exchange, each vector delivered to every other robot at once."""
    net = network(method)
    clock = FakeClock()
    swarm = {i: Exchange(b, TIMEOUT, clock) for i, b in brains(net).items()}
    state, slot_ids = world()
    events = {i: [] for i in swarm}
    queue = []
    for i, ex in swarm.items():
        out = ex.start(tick, state, slot_ids)
        events[i] += out
        queue += [(i, v) for v in only(out, Vector)]
    while queue:
        sender, vector = queue.pop(0)
        for i, ex in swarm.items():
            if i != sender:
                out = ex.receive(vector.tick, vector.round, sender, vector.values.tolist())
                events[i] += out
                queue += [(i, v) for v in only(out, Vector)]
    return events


def run_batched_swarm(method: str, tick: int = 1, silent: tuple[int, ...] = ()) -> dict[int, list]:
    """`run_swarm` with deferred exchanges, one process's way: one perceive and encode pass for
    all, then each round's requests computed together; `silent` robots never send."""
    net = network(method)
    clock = FakeClock()
    batch = BatchedBrains(net, list(POSITIONS), C.ROLE_SHEEP, D_I, D_I)
    swarm = {i: Exchange(b, TIMEOUT, clock, deferred=True) for i, b in batch.brains.items()}
    state, slot_ids = world()
    perceptions = batch.perceive(state, slot_ids)
    encoded = batch.encode({i: p for i, p in perceptions.items() if p is not None})
    events = {i: [] for i in swarm}
    queue = []

    def take(i: int, out: list) -> None:
        events[i] += out
        queue.extend((i, v) for v in only(out, Vector) if i not in silent)

    for i, ex in swarm.items():
        take(i, ex.start_perceived(tick, perceptions[i], encoded.get(i)))
    while True:
        while queue:
            sender, vector = queue.pop(0)
            for i, ex in swarm.items():
                if i != sender:
                    take(i, ex.receive(vector.tick, vector.round, sender, vector.values.tolist()))
        waiting = [i for i, ex in swarm.items() if ex.request is not None]
        if not waiting:
            if any(ex.pending is not None for ex in swarm.values()):
                clock.now += 2 * TIMEOUT  # the silent robots' deadline
                for i, ex in swarm.items():
                    take(i, ex.check_deadline())
                continue
            return events
        snapshot = {i: swarm[i].request for i in waiting}
        for round_ in sorted({r.round for r in snapshot.values()}):
            ids = [i for i, r in snapshot.items() if r.round == round_]
            requests = [snapshot[i] for i in ids]
            results = batch.interact(
                round_, [(r.own, r.neighbours) for r in requests], [r.last for r in requests]
            )
            for i, (h, action) in zip(ids, results, strict=True):
                take(i, swarm[i].resolve(h, action))


@pytest.mark.parametrize("method", ["spsp", "transfer"])
def test_deferred_exchanges_with_batched_brains_give_the_same_vectors_and_actions(
    method: str,
) -> None:
    """Many robots in one process (the policy container): the same messages and commands."""
    alone, batched = run_swarm(method), run_batched_swarm(method)
    for i in POSITIONS:
        assert only(batched[i], Command) == only(alone[i], Command)
        mine, theirs = only(batched[i], Vector), only(alone[i], Vector)
        assert [(v.tick, v.round, v.position) for v in mine] == [
            (v.tick, v.round, v.position) for v in theirs
        ]
        for a, b in zip(mine, theirs, strict=True):
            torch.testing.assert_close(a.values, b.values)
            assert a.factors.keys() == b.factors.keys()
            for k in a.factors:
                torch.testing.assert_close(a.factors[k], b.factors[k])


def test_a_deferred_exchange_leaves_a_silent_neighbour_out_at_the_deadline() -> None:
    events = run_batched_swarm("transfer", silent=(2,))
    for i in (0, 1):  # robot 2 is their neighbour, robot 3 nobody's
        assert [e.round for e in only(events[i], LeftOut)] == [0, 1, 2]
        assert [e.missing for e in only(events[i], LeftOut)] == [[2], [2], [2]]
    assert all(len(only(e, Command)) == 1 for e in events.values())


def test_new_states_finish_a_deferred_tick_whose_round_waits_to_be_computed() -> None:
    net = network("transfer")
    batch = BatchedBrains(net, [3], C.ROLE_SHEEP, D_I, D_I)
    ex = Exchange(batch.brains[3], TIMEOUT, FakeClock(), deferred=True)
    state, slot_ids = world()
    out = ex.start(1, state, slot_ids)  # robot 3 has no neighbours: round 0 is ready at once
    assert [type(e) for e in out] == [Vector] and ex.request is not None
    out = ex.start(2, state, slot_ids)  # tick 1 finished here, computed at once
    assert [(type(e), e.tick) for e in out][-4:] == [
        (Vector, 1),
        (Vector, 1),
        (Command, 1),
        (Vector, 2),
    ]
    alone = Exchange(RobotBrain(net, 3, C.ROLE_SHEEP, D_I, D_I), TIMEOUT, FakeClock())
    assert only(out, Command) == only(alone.start(1, state, slot_ids), Command)


# --- complete rounds -------------------------------------------------------------------------


@pytest.mark.parametrize("method, rounds", [("spsp", 1), ("transfer", 3)])
def test_a_swarm_of_exchanges_acts_as_the_in_process_rollout(method: str, rounds: int) -> None:
    events = run_swarm(method)
    state, slot_ids = world()
    expected = swarm_rollout_actions(brains(network(method)), state, slot_ids)
    assert {i: only(e, Command) for i, e in events.items()} == {
        i: [Command(1, a)] for i, a in expected.items()
    }
    for e in events.values():  # one vector per round, the round's input; nobody left out
        assert [v.round for v in only(e, Vector)] == list(range(rounds))
        assert not only(e, LeftOut) and not only(e, Refused)


def test_the_round_completes_when_every_neighbour_arrived() -> None:
    ex, clock = exchange()
    state, slot_ids = world()
    out = ex.start(1, state, slot_ids)
    assert [(type(e), e.tick, e.round) for e in out] == [(Vector, 1, 0)]
    assert out[0].position == pytest.approx(POSITIONS[0])
    assert set(out[0].factors) >= {"z_disentangled", "z_logvar"}  # SPSP's semantic factors
    assert ex.waiting_for() == [1, 2]
    neighbour = vectors_of(1, "spsp")[0], vectors_of(2, "spsp")[0]
    assert ex.receive(1, 0, 1, neighbour[0]) == []
    assert ex.waiting_for() == [2]
    clock.now += 0.01
    done = ex.receive(1, 0, 2, neighbour[1])
    assert [type(e) for e in done] == [Command] and done[0].tick == 1
    assert ex.pending is None and ex.check_deadline() == []
    # the action of the robot's own vector and its neighbours', in id order
    brain = ex.brain
    own = brain.encode(brain.perceive(state, slot_ids))["message"]
    h = brain.interact(0, own, [torch.tensor(v) for v in neighbour])
    assert done[0].action == brain.act(h)[0]


def test_transfer_runs_three_rounds_each_with_its_own_deadline() -> None:
    ex, clock = exchange("transfer")
    assert ex.brain.rounds == 3
    state, slot_ids = world()
    (own,) = ex.start(1, state, slot_ids)
    assert own.round == 0
    one = vectors_of(1, "transfer")
    for round_ in range(3):
        # each round combines this robot's vector with robot 1's, robot 2 left out
        h = ex.brain.interact(round_, own.values, [torch.tensor(one[round_])])
        assert ex.receive(1, round_, 1, one[round_]) == []  # robot 2 stays silent
        clock.now += TIMEOUT  # not past the deadline yet
        assert ex.check_deadline() == []
        clock.now += 0.01
        out = ex.check_deadline()
        assert [(type(e), e.round) for e in out[:1]] == [(LeftOut, round_)]
        assert out[0].missing == [2]
        if round_ < 2:  # the next round's vector, its deadline counted from now
            assert [(type(e), e.round) for e in out[1:]] == [(Vector, round_ + 1)]
            assert ex.pending.round == round_ + 1 and ex.pending.started == clock.now
            own = out[1]
            assert torch.allclose(own.values, h) and not own.factors
        else:
            assert out[1:] == [Command(1, ex.brain.act(h)[0])]
    assert ex.pending is None


# --- silent neighbours -----------------------------------------------------------------------


def test_a_silent_neighbour_is_left_out_at_the_deadline() -> None:
    ex, clock = exchange()
    state, slot_ids = world()
    own = ex.start(1, state, slot_ids)[0].values
    one = vectors_of(1, "spsp")[0]
    assert ex.receive(1, 0, 1, one) == []
    clock.now += TIMEOUT - 0.01
    assert ex.check_deadline() == [] and ex.pending is not None  # still waiting for robot 2
    clock.now += 0.02
    out = ex.check_deadline()
    assert [type(e) for e in out] == [LeftOut, Command]
    assert (out[0].tick, out[0].round, out[0].missing, out[0].warn) == (1, 0, [2], True)
    h = ex.brain.interact(0, own, [torch.tensor(one)])  # without robot 2
    assert out[1].action == ex.brain.act(h)[0]
    assert ex.pending is None and ex.check_deadline() == []


def test_the_silent_neighbour_warning_is_throttled() -> None:
    ex, clock = exchange()
    state, slot_ids = world()
    warned = []
    for tick in range(1, 12):  # a tick every 0.3 s, neighbours silent: warn every 2 s at most
        ex.start(tick, state, slot_ids)
        clock.now += TIMEOUT + 0.05
        (left_out,) = only(ex.check_deadline(), LeftOut)
        assert left_out.missing == [1, 2]
        warned.append(left_out.warn)
    assert warned == [True] + [False] * 6 + [True] + [False] * 3


def test_a_neighbour_out_of_interaction_range_is_not_waited_for() -> None:
    ex, _ = exchange()
    state, slot_ids = world()  # robot 3 is a learner, beyond D_I of robot 0
    ex.start(1, state, slot_ids)
    assert 3 in slot_ids and ex.pending.perception.neighbours == [1, 2]
    assert ex.receive(1, 0, 1, vectors_of(1, "spsp")[0]) == []
    assert [type(e) for e in ex.receive(1, 0, 2, vectors_of(2, "spsp")[0])] == [Command]
    far, _ = exchange(robot=3)  # no neighbour at all: the tick completes at once
    assert [type(e) for e in far.start(1, state, slot_ids)] == [Vector, Command]


# --- vectors of other ticks and rounds -------------------------------------------------------


def test_vectors_of_an_old_tick_do_not_complete_the_round() -> None:
    ex, _ = exchange()
    state, slot_ids = world()
    ex.start(5, state, slot_ids)
    one, two = vectors_of(1, "spsp")[0], vectors_of(2, "spsp")[0]
    assert ex.receive(4, 0, 1, one) == [] and ex.receive(4, 0, 2, two) == []
    assert ex.pending.tick == 5 and ex.waiting_for() == [1, 2]
    assert ex.receive(2, 0, 1, one) == []  # more than two ticks behind: dropped unread
    assert (2, 0, 1) not in ex.inbox and (4, 0, 1) in ex.inbox
    assert ex.receive(5, 0, 1, one) == []
    assert [type(e) for e in ex.receive(5, 0, 2, two)] == [Command]
    assert not any(key[0] <= 5 for key in ex.inbox)  # a finished tick clears the older ones


def test_vectors_of_a_future_tick_wait_for_it() -> None:
    ex, _ = exchange()
    state, slot_ids = world()
    ex.start(1, state, slot_ids)
    one, two = vectors_of(1, "spsp", tick=2)[0], vectors_of(2, "spsp", tick=2)[0]
    assert ex.receive(2, 0, 1, one) == [] and ex.receive(2, 0, 2, two) == []
    assert ex.pending.tick == 1 and ex.waiting_for() == [1, 2]
    # the next tick's states: robot 0 finishes tick 1 without its neighbours (their arrival is
    # its deadline), then the early vectors complete tick 2
    out = ex.start(2, state, slot_ids)
    kinds = [(type(e), e.tick) for e in out]
    assert kinds == [(LeftOut, 1), (Command, 1), (Vector, 2), (Command, 2)], kinds
    assert ex.start(2, state, slot_ids) == [] and ex.start(1, state, slot_ids) == []
    assert not ex.wants(0) and not ex.wants(2) and ex.wants(3)


def test_a_vector_of_the_wrong_round_does_not_complete_the_round() -> None:
    ex, _ = exchange("transfer")
    state, slot_ids = world()
    ex.start(1, state, slot_ids)
    one, two = vectors_of(1, "transfer"), vectors_of(2, "transfer")
    assert ex.receive(1, 1, 1, one[1]) == [] and ex.receive(1, 1, 2, two[1]) == []  # early
    assert ex.pending.round == 0 and ex.waiting_for() == [1, 2]
    assert ex.receive(1, 0, 1, one[0]) == []
    # round 0 complete, and round 1's vectors are already in: on to round 2 at once
    out = ex.receive(1, 0, 2, two[0])
    assert [(type(e), e.round) for e in out] == [(Vector, 1), (Vector, 2)]
    assert ex.pending.round == 2 and ex.waiting_for() == [1, 2]


# --- malformed vectors -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "values, problem",
    [
        ([0.0] * (HIDDEN - 1), "has 15 values, this network exchanges 16"),
        ([0.0] * (HIDDEN - 1) + [float("nan")], "holds NaN or infinite values"),
        ([float("inf")] * HIDDEN, "holds NaN or infinite values"),
    ],
    ids=["short", "nan", "inf"],
)
def test_a_malformed_vector_is_refused(values: list[float], problem: str) -> None:
    ex, clock = exchange()
    state, slot_ids = world()
    ex.start(1, state, slot_ids)
    assert ex.receive(1, 0, 1, vectors_of(1, "spsp")[0]) == []
    out = ex.receive(1, 0, 2, values)
    assert out == [Refused(1, 2, problem, True)]
    assert (1, 0, 2) not in ex.inbox and ex.waiting_for() == [2]
    assert ex.receive(1, 0, 2, values) == [Refused(1, 2, problem, False)]  # throttled
    clock.now += TIMEOUT + 0.01  # robot 2 counts as silent
    left_out, command = ex.check_deadline()
    assert left_out.missing == [2] and isinstance(command, Command)


def test_a_robot_not_among_the_live_keeps_quiet() -> None:
    ex, _ = exchange()
    state, slot_ids = world(robots=(1, 2, 3))
    assert ex.start(1, state, slot_ids) == [] and ex.pending is None
    assert ex.last_tick == 1 and not ex.wants(1)


def test_a_robot_slower_than_the_ticks_still_commands_every_tick() -> None:
    """Real time on a loaded machine: states come faster than the neighbours' vectors; every
    tick still ends in a command (once one used to abandon the other, none ever went out)."""
    ex, clock = exchange("transfer")
    state, slot_ids = world()
    commands = []
    for tick in range(1, 6):
        clock.now += 0.1 * TIMEOUT  # well within a round's deadline: nothing times out
        commands += [e.tick for e in only(ex.start(tick, state, slot_ids), Command)]
        commands += [e.tick for e in only(ex.check_deadline(), Command)]
    assert commands == [1, 2, 3, 4], commands
    assert ex.pending.tick == 5


# --- previous vectors (real time over slow links) --------------------------------------------


def test_previous_vectors_stand_in_for_late_ones_at_the_deadline() -> None:
    net, clock = network("spsp"), FakeClock()
    ex = Exchange(brains(net)[0], TIMEOUT, clock, previous=True)
    state, slot_ids = world()
    one, two = vectors_of(1, "spsp")[0], vectors_of(2, "spsp")[0]
    ex.start(1, state, slot_ids)
    ex.receive(1, 0, 1, one)
    assert only(ex.receive(1, 0, 2, two), Command)  # tick 1: both came
    ex.start(2, state, slot_ids)
    newer = [v + 0.5 for v in one]
    assert ex.receive(2, 0, 1, newer) == []  # robot 2's tick-2 vector is late
    clock.now += TIMEOUT + 0.01
    out = ex.check_deadline()
    assert not only(out, LeftOut), out  # robot 2 is not left out: its tick-1 vector stands in
    brain = ex.brain
    own = brain.encode(brain.perceive(state, slot_ids))["message"]
    h = brain.interact(0, own, [torch.tensor(newer), torch.tensor(two)])  # in id order
    assert only(out, Command) == [Command(2, brain.act(h)[0])]
    # no older than STALE_TICKS: at tick 2 + STALE_TICKS + 1 robot 2's tick-1 vector is too old
    tick = 2 + STALE_TICKS + 1
    ex.start(tick, state, slot_ids)
    ex.receive(tick, 0, 1, one)
    clock.now += TIMEOUT + 0.01
    assert [e.missing for e in only(ex.check_deadline(), LeftOut)] == [[2]]


def test_without_previous_vectors_a_late_neighbour_is_left_out() -> None:
    ex, clock = exchange()
    state, slot_ids = world()
    one, two = vectors_of(1, "spsp")[0], vectors_of(2, "spsp")[0]
    ex.start(1, state, slot_ids)
    ex.receive(1, 0, 1, one)
    ex.receive(1, 0, 2, two)
    ex.start(2, state, slot_ids)
    ex.receive(2, 0, 1, one)
    clock.now += TIMEOUT + 0.01
    assert [e.missing for e in only(ex.check_deadline(), LeftOut)] == [[2]]


def test_an_exchange_takes_a_new_brain_only_between_ticks() -> None:
    """`Exchange.use`: refused while a tick's rounds run; between ticks the neighbours' vectors
    already in stay for the new network, unless it exchanges vectors of another size (they would
    not stack with its own): those go, and later ones are refused."""
    state, slot_ids = world()
    old, new = (RobotBrain(network(m), 0, C.ROLE_SHEEP, D_I, D_I) for m in ("transfer", "spsp"))
    torch.manual_seed(4)
    small_net = build_network(NetworkConfig(method="spsp", hidden=HIDDEN // 2))
    small = RobotBrain(small_net, 0, C.ROLE_SHEEP, D_I, D_I)
    ex = Exchange(old, timeout_s=60.0)
    assert ex.start(1, state, slot_ids) and ex.pending is not None
    with pytest.raises(RuntimeError, match="finish"):
        ex.use(new)
    assert only(ex.finish(), Command) and ex.pending is None
    assert ex.receive(2, 0, 1, [0.5] * HIDDEN) == []  # early, for the next tick
    ex.use(new)
    assert ex.brain is new and list(ex.inbox) == [(2, 0, 1)]
    ex.use(small)
    assert (ex.size, ex.inbox, ex.stored) == (HIDDEN // 2, {}, {})
    (refused,) = ex.receive(2, 0, 2, [0.5] * HIDDEN)
    assert isinstance(refused, Refused) and f"this network exchanges {HIDDEN // 2}" in (
        refused.problem
    )
    vectors = only(ex.start(2, state, slot_ids), Vector)
    assert vectors and vectors[0].values.shape == (HIDDEN // 2,)


def test_nan_states_are_left_out_of_observations() -> None:
    bad = Report(1, float("nan"), 0.2)
    state, ids = assemble_state([Report(0, 0.1, 0.2), bad], [], C.ROLE_SHEEP)
    assert ids == [0] and state.num_learners == 1 and torch.isfinite(state.pos).all()


def test_malformed_neighbour_vectors_are_recognised() -> None:
    assert vector_problem([0.0] * 4, 4) is None
    assert "has 3 values" in vector_problem([0.0] * 3, 4)
    assert "NaN" in vector_problem([0.0, float("nan"), 0.0, 0.0], 4)
    assert "NaN or infinite" in vector_problem([float("inf")] * 4, 4)
