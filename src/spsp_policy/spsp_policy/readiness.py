"""When a robot's policy joins the swarm, and whether it may, without ROS.

A robot acts only once it has reported ready: a tick-0 command on its command topic, which the
sim takes as "this robot's node is up". It reports once the sim takes its commands, the swarm's
states have been seen for SETTLE_S (discovery time, to see a duplicate id first) and it is
connected both ways with every neighbour whose node is up, so that a lockstep run starts with
the whole swarm connected. While it is out of play (it started late, or was dropped) it repeats
the report every JOIN_EVERY_S, so the sim lets it join.

On the way it finds the misconfigurations that end the process (`fatal`): an id no robot of
the swarm has (nothing takes its commands for ID_CHECK_S), an id another node already drives
(two publishers of its commands: the newcomer steps down), weights of a role its robot or the
swarm has not.

`Readiness` holds that state. The policy node (`spsp_policy.nodes`) feeds it each states
message's robots (`observe`) and asks it from a timer (`check`), giving itself as the `Graph`
it asks about topics; tests drive it with a fake clock and a fake graph.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from spsp_policy.live_weights import ROLE_NAMES

JOIN_EVERY_S = 1.0  # a robot out of play repeats its ready report this often
ID_CHECK_S = 10.0  # states seen this long, and nothing takes this robot's commands: a bad id
SETTLE_S = 1.0  # discovery time before the first ready report, to see a duplicate id first
NEWCOMER_S = 10.0  # a duplicate seen this soon after this node's first ready: this one is new


class Report(Protocol):
    """A robot of a states message (`spsp_ros.convert.RobotReport`)."""

    robot_id: int
    role: int
    alive: bool


class Graph(Protocol):
    """What the ready check asks of the ROS graph; each is a query, asked only when needed."""

    def command_listeners(self) -> int:
        """Subscriptions to this robot's command topic (the sim's)."""
        ...

    def command_publishers(self) -> int:
        """Publishers of this robot's command topic, this node's included."""
        ...

    def hears_neighbours(self) -> bool:
        """Every live learner whose node is up is connected both ways with this robot."""
        ...


@dataclass
class Ready:
    """Publish the ready report (a tick-0 command) now."""


@dataclass
class Duplicate:
    """Another node publishes this robot's commands, and came after this one: a warning."""

    warning: str


def live_learners(reports: Sequence[Report], learners: list[int]) -> list[int]:
    """The robots of `learners` that the states show alive, in the states' order."""
    known = set(learners)
    return [r.robot_id for r in reports if r.alive and r.robot_id in known]


def role_problem(robot_id: int, role: int, reports: Sequence[Report]) -> str | None:
    """Why weights for robots of `role` do not fit the swarm's robots, or None: robot
    `robot_id` has another role, or (while it is out of play) no robot has that role."""
    mine = next((r for r in reports if r.robot_id == robot_id), None)
    want = ROLE_NAMES[role]
    if mine is not None and mine.role != role:
        return (
            f"robot {robot_id} is a {ROLE_NAMES[mine.role]} in this swarm, but the "
            f"weights were trained for {want} robots"
        )
    if mine is None and reports and not any(r.role == role for r in reports):
        roles = sorted({ROLE_NAMES[r.role] for r in reports})
        return (
            f"the weights were trained for {want} robots, and this swarm has none "
            f"(its robots: {', '.join(roles)})"
        )
    return None


class Readiness:
    """One robot's way into the swarm: the states seen, its ready reports, what is fatal."""

    def __init__(
        self,
        robot_id: int,
        role: int,
        command_topic: str,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """`role`: the role its weights drive; `command_topic`: its commands' topic (named in
        the reasons)."""
        self.robot_id, self.role, self.command_topic = robot_id, role, command_topic
        self.clock = clock
        self.states_seen = False
        self.states_seen_at = 0.0
        self.live_learners: list[int] = []
        self.in_play = False  # this robot is among the latest states' robots
        self.ready_sent = False
        self.ready_at = self.checked_at = self.first_ready_at = 0.0
        self.fatal: str | None = None  # a misconfiguration found while running: exit 2

    def observe(self, reports: Sequence[Report], live: list[int]) -> bool:
        """A states message's robots (`live`: its live learners): who is in play, whether
        the weights fit; whether this robot may act (it reported ready, nothing is fatal)."""
        if not self.states_seen:
            self.states_seen, self.states_seen_at = True, self.clock()
        self.live_learners = live
        self.in_play = self.robot_id in live
        self.fatal = self.fatal or role_problem(self.robot_id, self.role, reports)
        return not self.fatal and self.ready_sent  # not in the swarm yet: watch, do not act

    def check(self, graph: Graph) -> Ready | Duplicate | None:
        """What to do now: report ready, warn of a duplicate, or nothing (a fatal problem
        found goes to `fatal`). In the swarm, the graph is asked once per JOIN_EVERY_S."""
        now = self.clock()
        if self.ready_sent and self.in_play and now - self.checked_at < JOIN_EVERY_S:
            return None
        self.checked_at = now
        if graph.command_listeners() == 0:
            if now - self.states_seen_at > ID_CHECK_S and not self.in_play:
                self.fatal = (
                    f"robot_id {self.robot_id} is not in this swarm: nothing takes "
                    f"{self.command_topic}, /swarm/states lists robots "
                    f"{sorted(self.live_learners)}"
                )
            return None
        duplicate = graph.command_publishers() > 1
        if not self.ready_sent:
            if duplicate:
                self.fatal = (
                    f"robot_id {self.robot_id} is taken: another node already publishes "
                    f"{self.command_topic}"
                )
                return None
            if now - self.states_seen_at < SETTLE_S:
                return None
            if not graph.hears_neighbours():
                return None  # the first vectors would be lost
        elif duplicate and now - self.first_ready_at < NEWCOMER_S:
            # the graph showed the other node only after this one's ready (discovery under
            # load can take seconds): the newcomer is this one, so it steps down
            self.fatal = (
                f"robot_id {self.robot_id} is taken: another node already publishes "
                f"{self.command_topic} (seen {now - self.first_ready_at:.1f} s after "
                "this node's ready report)"
            )
            return None
        elif duplicate:  # the other came after this one: it steps down (above)
            return Duplicate(
                f"another node also publishes {self.command_topic}: a duplicate robot_id?"
            )
        elif self.in_play or now - self.ready_at < JOIN_EVERY_S:
            return None
        if not self.ready_sent:
            self.first_ready_at = now
        self.ready_sent, self.ready_at = True, now
        return Ready()
