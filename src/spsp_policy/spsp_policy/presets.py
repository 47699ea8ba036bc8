"""Policy node settings for how a swarm runs, in one place (no imports: the launcher reads it).

In lockstep the sim waits for every command, so a round waits for every neighbour's vector
(up to `neighbour_timeout_s`, 0.25 s by default) and the swarm acts as the training rollout
does. In real time the sim steps on regardless, and every network hop a tick waits for comes
out of the robot's reaction time: over links with 50 ms of delay TRANSFER's three rounds made
each command answer states 2.5 ticks old, and S% fell from 100 to 0-5 (docs/benchmarks.md,
swarm_links). REALTIME_EXCHANGE has a round wait briefly, then take a late neighbour's latest
earlier vector of that round (`previous_vectors`) instead of leaving it out.

LOCKSTEP_EXCHANGE has a round wait up to 1 s, half the sim's command timeout (2 s): in
lockstep a late vector costs only time, and one left out breaks the run's parity with the
training rollout. The 0.25 s default left out a whole container's robots when one of its ticks
took longer on a busy 2-core machine (100 robots in 2 containers: about 1 run in 10 with a
training beside, 1 in 3 while other processes started up).
"""

REALTIME_EXCHANGE: dict[str, object] = {"previous_vectors": True, "neighbour_timeout_s": 0.01}
LOCKSTEP_EXCHANGE: dict[str, object] = {"neighbour_timeout_s": 1.0}
