"""Policy node settings for how a swarm runs, in one place (no imports: the launcher reads it).

In lockstep the sim waits for every command, so a round waits for every neighbour's vector
(up to `neighbour_timeout_s`, 0.25 s by default) and the swarm acts as the training rollout
does. In real time the sim steps on regardless, and every network hop a tick waits for comes
out of the robot's reaction time: over links with 50 ms of delay TRANSFER's three rounds made
each command answer states 2.5 ticks old, and S% fell from 100 to 0-5 (docs/benchmarks.md,
swarm_links). REALTIME_EXCHANGE has a round wait briefly, then take a late neighbour's latest
earlier vector of that round (`previous_vectors`) instead of leaving it out.
"""

REALTIME_EXCHANGE: dict[str, object] = {"previous_vectors": True, "neighbour_timeout_s": 0.01}
