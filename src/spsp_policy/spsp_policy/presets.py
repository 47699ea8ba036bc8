"""Policy node settings for how a swarm runs, in one place (no imports: the launcher reads it).

REALTIME_EXCHANGE: in real time the sim steps on regardless, so every network hop a tick waits
for comes out of the robot's reaction time. A round waits briefly, then takes a late
neighbour's latest earlier vector of that round (`previous_vectors`) instead of leaving it out,
and the states and vectors come through best-effort twins of their readers too
(`on_time_readers`, `spsp_ros.qos.on_time`): one lost sample no longer holds back the next.

LOCKSTEP_EXCHANGE: in lockstep a late vector costs only time, and one left out breaks the run's
parity with the training rollout, so a round waits up to 1 s, half the sim's command timeout
(2 s), long enough for a container's robots on a busy 2-core machine. The measurements behind
both are in docs/benchmarks.md (swarm_links, swarm_latency).
"""

REALTIME_EXCHANGE: dict[str, object] = {
    "previous_vectors": True,
    "neighbour_timeout_s": 0.01,
    "on_time_readers": True,
}
LOCKSTEP_EXCHANGE: dict[str, object] = {"neighbour_timeout_s": 1.0}
