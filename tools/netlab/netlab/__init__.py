"""netlab: hosts of their own for swarm tests and benchmarks, joined by links that can drop and
delay frames (our stand-in for `tc netem`).

Why userspace: the kernels this project runs on (CI included) have no sch_netem
(CONFIG_NET_SCH_NETEM unset, no modules), so `tc qdisc add ... netem` fails with "Specified
qdisc kind is unknown". The switch here does what netem on the links would do, in one place.

- `switch`: the userspace switch and the impairment of its hops (`Link`); a program of its own,
  standard library only, run inside the switch's namespace;
- `namespaces`: the network namespaces (`Hosts`): a base station's, one per robot and the
  switch's, and programs started inside them;
- `swarm`: a whole swarm over the switch (`sim_swarm`, `bridge_swarm`), the tests' and
  bench/swarm_links.py's one way to run it; `recorder`: the program that times the swarm's
  progress at the base station; `runs`: what a run did, read from its logs and recording;
- `programs`: a colcon package's programs started directly, read and stopped.

tests/ and bench/ import it as `netlab` (pyproject.toml's pytest `pythonpath`, and env.sh's
PYTHONPATH). Only `swarm`, `recorder` and `programs.executable` import ROS, and only when called.
"""
