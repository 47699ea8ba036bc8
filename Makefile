# Developers' tasks. Every target sets the workspace up first (tools/bootstrap.sh: venv, pinned
# dependencies, colcon build); that step takes a fraction of a second when nothing changed.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
ENV := source env.sh &&
PYTEST_ARGS ?=

.PHONY: setup test check lint format demo bench clean

setup:
	@tools/bootstrap.sh

## test: ruff, then the whole pytest suite (unit and real-process ROS 2 tests), TEST_WORKERS
## tests at a time (pytest-xdist; most of them wait on DDS discovery and process start-up, and
## each takes its own ROS_DOMAIN_ID); a file marked xdist_group stays on one worker; the tests
## are handed out longest first (their times: tests/durations.json, `PYTEST_ARGS=--record-durations`)
TEST_WORKERS ?= 3
test: setup
	@$(ENV) ruff check . && ruff format --check . && \
	  python -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder $(PYTEST_ARGS)

## check: the edit loop's check (<= 3 min): ruff, the unit tier without its slow tests, and one
## short swarm of real processes (the lockstep parity of a container against the in-process
## rollout)
CHECK_SWARM := "tests/ros/test_swarm.py::test_lockstep_swarm_matches_in_process_rollout[spsp-P=1]"
check: setup
	@$(ENV) ruff check . && ruff format --check . && \
	  python -m pytest -q tests/unit -m "not slow" $(CHECK_SWARM) $(PYTEST_ARGS)

lint: setup
	@$(ENV) ruff check . && ruff format --check .

format: setup
	@$(ENV) ruff format . && ruff check --fix .

## demo: the project's main job: a simulated swarm (food, 6 robots, SPSP), recorded and plotted
DEMO_ARGS ?=
demo: setup
	@$(ENV) python -m spsp_bringup.demo $(DEMO_ARGS)

## bench: every benchmark, figures printed as markdown tables (installs the bench extras); each
## rewrites its own section of docs/benchmarks.md (table, command, date, machine);
## one of them: make bench BENCH=sim_throughput (or ppo_throughput, swarm_latency, cdr_codec,
## policy_memory, ros2_verbs: its table is in tools/ros2lite/README.md, bridge_delay: in
## docs/bridge.md)
BENCH ?= sim_throughput ppo_throughput swarm_latency cdr_codec policy_memory ros2_verbs \
	bridge_delay
BENCH_PAGE ?= docs/benchmarks.md
bench:
	@tools/bootstrap.sh bench
	@$(ENV) for b in $(BENCH); do echo "== bench/$$b.py"; page=$(BENCH_PAGE); \
	  [ $$b = ros2_verbs ] && page=tools/ros2lite/README.md; \
	  [ $$b = bridge_delay ] && page=docs/bridge.md; \
	  python bench/$$b.py --markdown $$page || exit 1; done

clean:
	rm -rf build install log
