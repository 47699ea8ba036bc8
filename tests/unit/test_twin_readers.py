"""The twin readers' pieces (spsp_ros.qos): the best-effort profile and the newest-only filter."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from spsp_ros import qos


def test_the_twin_of_a_latched_reliable_profile_is_best_effort_and_volatile() -> None:
    for profile in (qos.STATES, qos.ENTITIES, qos.SEMANTIC, qos.COMMAND):
        twin = qos.on_time(profile)
        assert twin.reliability == ReliabilityPolicy.BEST_EFFORT
        # a best-effort reader gets no latched history from Fast DDS: asking for it would
        # only make the profile lie about what the reliable reader is there for
        assert twin.durability == DurabilityPolicy.VOLATILE
        assert twin.depth == profile.depth
        assert profile.reliability == ReliabilityPolicy.RELIABLE  # the original untouched


def test_newest_keeps_only_what_is_newer() -> None:
    fresh = qos.Newest()
    taken = [
        k
        for k in [(1, False), (1, False), (3, False), (2, False), (3, True), (4, False)]
        if fresh.take(k)
    ]
    # the duplicate and the held-back tick 2 go; a tick's outcome (terminal) after the tick
    assert taken == [(1, False), (3, False), (3, True), (4, False)]
