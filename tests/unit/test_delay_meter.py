"""spsp_sim.delay_meter by hand: the delays of a few steps, the latency bins, the texts."""

from __future__ import annotations

import math

import pytest

from spsp_sim.delay_meter import MAX_MS, DelayMeter


def test_delays_and_latencies_of_a_hand_stepped_run() -> None:
    meter = DelayMeter()
    meter.states_out(1, now=10.0)
    meter.command_in(0, 1, now=10.0045)  # 4.5 ms: the 4-5 ms bin
    meter.command_in(0, 1, now=10.050)  # a second copy: timed once
    meter.acted(1, 1)  # robot 0 on time
    meter.states_out(2, now=10.1)
    meter.command_in(1, 1, now=10.1505)  # robot 1's tick-1 answer, 150.5 ms after tick 1
    meter.acted(2, 1)  # robot 1's tick-1 command acts in the step from tick 2: a tick late
    meter.acted(2, 0)  # a command two ticks old
    meter.command_in(0, 99, now=11.0)  # a tick whose states it never saw: not timed
    assert meter.since_states(2, now=10.125) == pytest.approx(0.025)  # the bridge's fraction
    assert meter.since_states(99, now=11.0) == 0.0
    assert meter.whole_ticks() == {0: 1, 1: 1, 2: 1} and meter.steps == 3
    assert meter.mean_delay() == pytest.approx(1.0)
    assert meter.latency_ms(0.5) == 5.0 and meter.latency_ms(1.0) == 151.0
    summary = meter.summary()
    assert summary["delay_ticks"] == {"0": 1, "1": 1, "2": 1}
    assert summary["latency_ms"]["p99"] == 151.0
    text = meter.describe(0.1)
    assert "under 1 tick 33.3%, 1-2 ticks 33.3%, 2-3 ticks 33.3%" in text, text
    assert "(mean 1.00 ticks" in text and "of a 100 ms tick" in text, text


def test_fractions_a_silent_run_and_a_huge_latency() -> None:
    bridge = DelayMeter()  # the bridge drives a robot as its command of the tick arrives
    bridge.acted(5, 5, fraction=0.25)  # a quarter into the step from tick 5
    bridge.acted(5, 5, fraction=0.35)
    bridge.acted(6, 5)  # at the control tick: from the next step on
    bridge.acted(5, 5, fraction=7.0)  # clipped to the step's end
    assert bridge.whole_ticks() == {0: 2, 1: 2}
    assert bridge.mean_delay() == pytest.approx((0.25 + 0.35 + 1 + 1) / 4)
    empty = DelayMeter()
    assert math.isnan(empty.mean_delay()) and math.isnan(empty.latency_ms(0.5))
    assert empty.describe(0.1) == "command delay: no command acted"
    slow = DelayMeter()
    slow.states_out(1, now=0.0)
    slow.command_in(0, 1, now=3600.0)  # an hour late: the last bin, not a huge table
    assert slow.latency_ms(0.5) == (MAX_MS + 1) * 1.0
    for tick in range(2, 100):  # the memory of published ticks stays bounded
        slow.states_out(tick, now=float(tick))
    assert len(slow.published) <= 17
