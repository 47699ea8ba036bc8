"""The command delay a running swarm has, measured where the commands act (the sim node's
real-time mode, the hardware bridge), in the terms training models it (`spsp_sim.latency`,
`--delay-ticks`): a command computed from tick k's states that acts from step k + d has delay
d ticks. A user compares it with what the policy file says it was trained with.

Two figures, from the node's own clock:
- **delay** per robot-step: the step from tick j applies robot i's command of tick c from a
  fraction f of the step on, so its delay is j - c + f (the sim's world and the bridge's
  control tick apply commands at step boundaries, f = 0; the bridge drives a robot the
  moment its command of the latest tick arrives, f = how far into the tick that was). A
  command that missed its step counts as the older one that acted in its place; a step with no
  command at all (a silent robot) is not a delay and is not counted.
- **latency** per command: from the states of its tick going out to the command arriving, in
  ms, the part of the delay the network and the policy nodes make (the rest is where in the
  period the node steps).

ROS-free, so the sim node and the bridge share it, and cheap: per robot-step a dict update,
latencies in 1 ms bins, delays in tenths of a tick.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

BIN_MS = 1.0
MAX_MS = 5000  # latencies beyond this land in the last bin


class DelayMeter:
    def __init__(self) -> None:
        self.delays: Counter[int] = Counter()  # delay in tenths of a tick -> robot-steps
        self.total = 0.0  # the delays' sum, in ticks
        self.latency_bins: Counter[int] = Counter()  # ms bin -> commands
        self.published: dict[int, float] = {}  # tick -> when its states went out (s)
        self.heard: set[tuple[int, int]] = set()  # (robot, tick) already timed

    def states_out(self, tick: int, now: float) -> None:
        """The states of `tick` went out at `now` (seconds, any monotonic clock)."""
        self.published[tick] = now
        for old in [t for t in self.published if t < tick - 16]:  # a bounded memory
            del self.published[old]
        self.heard = {key for key in self.heard if key[1] >= tick - 16}

    def command_in(self, robot: int, tick: int, now: float) -> None:
        """Robot `robot`'s command of `tick` arrived at `now`; only its first copy is timed."""
        sent = self.published.get(tick)
        if sent is None or (robot, tick) in self.heard:
            return
        self.heard.add((robot, tick))
        self.latency_bins[min(MAX_MS, int(max(0.0, now - sent) * 1000.0 / BIN_MS))] += 1

    def since_states(self, tick: int, now: float) -> float:
        """Seconds from the states of `tick` going out to `now` (0 if they never did)."""
        return now - self.published.get(tick, now)

    def acted(self, step_tick: int, command_tick: int, fraction: float = 0.0) -> None:
        """The step from `step_tick` applied a command of `command_tick`, from `fraction` of
        the step on."""
        delay = step_tick - command_tick + min(max(fraction, 0.0), 1.0)
        self.delays[round(delay * 10)] += 1
        self.total += delay

    # --- the figures -------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        return sum(self.delays.values())

    def mean_delay(self) -> float:
        return self.total / self.steps if self.steps else math.nan

    def whole_ticks(self) -> dict[int, int]:
        """Robot-steps by whole ticks of delay: 0 (under one tick), 1 (one to two), ..."""
        out: Counter[int] = Counter()
        for tenths, k in self.delays.items():
            out[tenths // 10] += k
        return dict(sorted(out.items()))

    def latency_ms(self, q: float) -> float:
        """The q-quantile (0..1) of the latencies, to the bin's upper edge; nan if none."""
        total = sum(self.latency_bins.values())
        if not total:
            return math.nan
        rank, seen = q * total, 0
        for ms in sorted(self.latency_bins):
            seen += self.latency_bins[ms]
            if seen >= rank:
                return (ms + 1) * BIN_MS
        return (max(self.latency_bins) + 1) * BIN_MS

    def summary(self) -> dict[str, Any]:
        """For a stats file: robot-steps per delay, the mean, the latency quantiles."""
        return {
            "delay_ticks": {str(d): k for d, k in self.whole_ticks().items()},
            "mean_delay_ticks": self.mean_delay(),
            "latency_ms": {
                "p50": self.latency_ms(0.5),
                "p90": self.latency_ms(0.9),
                "p99": self.latency_ms(0.99),
            },
        }

    def describe(self, period_s: float) -> str:
        """One line for a log: how late the commands acted, and how long they took to come."""
        steps = self.steps
        if not steps:
            return "command delay: no command acted"
        shares = ", ".join(
            f"{'under 1 tick' if d == 0 else f'{d}-{d + 1} ticks'} {100.0 * k / steps:.1f}%"
            for d, k in self.whole_ticks().items()
        )
        p50, p99 = self.latency_ms(0.5), self.latency_ms(0.99)
        return (
            f"command delay over {steps} robot-steps: {shares} (mean {self.mean_delay():.2f} "
            f"ticks; training's --delay-ticks); states to command p50 {p50:.0f} ms, p99 "
            f"{p99:.0f} ms of a {period_s * 1000.0:.0f} ms tick"
        )
