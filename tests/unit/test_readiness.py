"""A robot's way into the swarm without ROS (`spsp_policy.readiness.Readiness`), driven by a fake
clock and a fake graph: it reports ready once the sim takes its commands, the states settled and
its neighbours hear it, repeats the report while out of play, and finds the misconfigurations
that end its process (an id nobody has, an id taken, weights of another role)."""

from __future__ import annotations

from dataclasses import dataclass, field

from spsp_policy.readiness import (
    ID_CHECK_S,
    JOIN_EVERY_S,
    NEWCOMER_S,
    SETTLE_S,
    Duplicate,
    Readiness,
    Ready,
    live_learners,
    role_problem,
)
from spsp_sim import constants as C

TOPIC = "/robot_1/cmd_force"
SHEEP, WOLF = C.ROLE_SHEEP, C.ROLE_WOLF


@dataclass
class Report:
    robot_id: int
    role: int = C.ROLE_SHEEP
    alive: bool = True


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@dataclass
class FakeGraph:
    """The ROS graph as the ready check asks it; `asked` records each query."""

    listeners: int = 1  # the sim takes this robot's commands
    publishers: int = 1  # this node alone publishes them
    heard: bool = True  # its neighbours are connected both ways
    asked: list[str] = field(default_factory=list)

    def command_listeners(self) -> int:
        self.asked.append("listeners")
        return self.listeners

    def command_publishers(self) -> int:
        self.asked.append("publishers")
        return self.publishers

    def hears_neighbours(self) -> bool:
        self.asked.append("neighbours")
        return self.heard


SWARM = [Report(0), Report(1), Report(2)]


def readiness(robot: int = 1, role: int = SHEEP) -> tuple[Readiness, FakeClock]:
    clock = FakeClock()
    return Readiness(robot, role, f"/robot_{robot}/cmd_force", clock), clock


def joined(live: tuple[int, ...] = (0, 1, 2)) -> tuple[Readiness, FakeClock, FakeGraph]:
    """Robot 1, that saw the states (`live`: their live learners), settled and reported ready."""
    ready, clock = readiness()
    graph = FakeGraph()
    ready.observe(SWARM, list(live))
    clock.now += SETTLE_S
    assert ready.check(graph) == Ready()
    return ready, clock, graph


# --- the ready report ------------------------------------------------------------------------


def test_the_first_report_waits_for_the_sim_the_settling_time_and_the_neighbours() -> None:
    ready, clock = readiness()
    graph = FakeGraph(listeners=0)
    assert not ready.observe(SWARM, [0, 1, 2])  # not in the swarm yet: watch, do not act
    assert ready.check(graph) is None  # nothing takes its commands yet
    graph.listeners = 1
    clock.now += SETTLE_S / 2
    assert ready.check(graph) is None  # discovery time: a duplicate would show first
    clock.now += SETTLE_S / 2
    graph.heard = False
    assert ready.check(graph) is None and graph.asked[-1] == "neighbours"  # not heard yet
    graph.heard = True
    assert ready.check(graph) == Ready()
    assert ready.ready_sent and ready.observe(SWARM, [0, 1, 2])
    assert ready.fatal is None


def test_in_play_it_reports_once_and_asks_the_graph_once_a_second() -> None:
    ready, clock, graph = joined()
    graph.asked.clear()
    for _ in range(5):
        clock.now += JOIN_EVERY_S / 5 - 1e-6
        assert ready.check(graph) is None
    assert graph.asked == []  # in the swarm: the graph checks once a second are enough
    clock.now += JOIN_EVERY_S
    assert ready.check(graph) is None  # in play: no second report
    assert graph.asked == ["listeners", "publishers"]


def test_out_of_play_it_repeats_the_report_every_second_until_it_joins() -> None:
    ready, clock, graph = joined(live=(0, 2))  # started late, or dropped
    clock.now += JOIN_EVERY_S / 2
    assert ready.check(graph) is None
    clock.now += JOIN_EVERY_S / 2
    assert ready.check(graph) == Ready()
    assert ready.observe(SWARM, [0, 1, 2]) and ready.in_play
    clock.now += 5 * JOIN_EVERY_S
    assert ready.check(graph) is None


def test_live_learners_are_the_alive_robots_of_the_learners_in_states_order() -> None:
    reports = [Report(2), Report(0, alive=False), Report(1), Report(3, role=WOLF)]
    assert live_learners(reports, [0, 1, 2]) == [2, 1]


# --- misconfigurations -----------------------------------------------------------------------


def test_an_id_that_no_robot_of_the_swarm_has_is_fatal_after_the_id_check_time() -> None:
    ready, clock = readiness(robot=7)
    graph = FakeGraph(listeners=0)
    ready.observe([Report(0), Report(1)], [0, 1])
    clock.now += ID_CHECK_S
    assert ready.check(graph) is None and ready.fatal is None
    clock.now += 0.1
    assert ready.check(graph) is None
    assert ready.fatal == (
        "robot_id 7 is not in this swarm: nothing takes /robot_7/cmd_force, /swarm/states "
        "lists robots [0, 1]"
    )
    assert not ready.observe([Report(0), Report(1)], [0, 1])


def test_a_robot_in_play_that_nothing_listens_to_is_not_fatal() -> None:
    ready, clock, graph = joined()
    graph.listeners = 0
    clock.now += ID_CHECK_S + JOIN_EVERY_S
    assert ready.check(graph) is None and ready.fatal is None


def test_an_id_taken_before_the_first_report_is_fatal() -> None:
    ready, _ = readiness()
    graph = FakeGraph(publishers=2)
    ready.observe(SWARM, [0, 1, 2])
    assert ready.check(graph) is None
    assert ready.fatal == (
        "robot_id 1 is taken: another node already publishes /robot_1/cmd_force"
    )
    assert not ready.ready_sent


def test_a_duplicate_seen_soon_after_the_report_makes_this_node_step_down() -> None:
    ready, clock, graph = joined()
    graph.publishers = 2  # discovery under load showed the other node only now
    clock.now += 2.0
    assert ready.check(graph) is None
    assert ready.fatal == (
        "robot_id 1 is taken: another node already publishes /robot_1/cmd_force (seen 2.0 s "
        "after this node's ready report)"
    )


def test_a_duplicate_that_came_later_is_a_warning_it_steps_down_itself() -> None:
    ready, clock, graph = joined()
    graph.publishers = 2
    clock.now += NEWCOMER_S
    assert ready.check(graph) == Duplicate(
        "another node also publishes /robot_1/cmd_force: a duplicate robot_id?"
    )
    assert ready.fatal is None


def test_weights_of_another_role_than_its_robot_s_are_fatal() -> None:
    reports = [Report(0), Report(1, role=WOLF)]
    assert role_problem(1, SHEEP, reports) == (
        "robot 1 is a wolf in this swarm, but the weights were trained for sheep robots"
    )
    ready, _ = readiness()
    assert not ready.observe(reports, [0])
    assert ready.fatal == role_problem(1, SHEEP, reports)
    assert not ready.observe(SWARM, [0, 1, 2])  # the first problem stays
    assert ready.fatal == role_problem(1, SHEEP, reports)


def test_weights_of_a_role_the_swarm_has_not_are_fatal_while_out_of_play() -> None:
    wolves = [Report(0, role=WOLF), Report(3, role=WOLF)]
    assert role_problem(1, SHEEP, wolves) == (
        "the weights were trained for sheep robots, and this swarm has none (its robots: wolf)"
    )
    assert role_problem(1, SHEEP, [*wolves, Report(2)]) is None  # its robot joins later
    assert role_problem(1, SHEEP, []) is None  # no robots listed: nothing to say
    assert role_problem(0, WOLF, wolves) is None
