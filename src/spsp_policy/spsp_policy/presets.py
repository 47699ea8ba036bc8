"""Policy node settings for how a swarm runs, in one place (no imports: the launcher reads it).

REALTIME_EXCHANGE: in real time the sim steps on regardless, so every network hop a tick waits
for comes out of the robot's reaction time. A round waits briefly, then takes a late
neighbour's latest earlier vector of that round (`previous_vectors`) instead of leaving it out.

LOSSY_LINKS: added to it where the policy nodes talk over links that lose samples (each on its
robot's own computer; the netlab swarms): the states, entities and vectors come through
best-effort twins of their readers too (`on_time_readers`, `spsp_ros.qos.on_time`), so one
lost sample no longer holds back the next ones. On one host (the launcher) nothing is lost and
a twin only doubles each vector's handling: 12 robots one process each on 2 cores took 45 ms
from states to command (p50; p99 76) with it, 40 (65) without (docs/ros.md).

LOCKSTEP_EXCHANGE: in lockstep a late vector costs only time, and one left out breaks the run's
parity with the training rollout, so a round waits up to 1 s, half the sim's command timeout
(2 s), long enough for a container's robots on a busy 2-core machine. The measurements behind
both are in docs/benchmarks.md (swarm_links, swarm_latency).
"""

REALTIME_EXCHANGE: dict[str, object] = {"previous_vectors": True, "neighbour_timeout_s": 0.01}
LOSSY_LINKS: dict[str, object] = {"on_time_readers": True}
LOCKSTEP_EXCHANGE: dict[str, object] = {"neighbour_timeout_s": 1.0}
