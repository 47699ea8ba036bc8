"""The training runs behind RESULTS.md, as one resumable plan.

    python training/campaign.py list              # every run, its budget and where it stands
    python training/campaign.py run --lanes 2     # train what is left, two runs at a time
    python training/campaign.py run --only ablate # only the runs whose name contains "ablate"
    python training/campaign.py ship              # weights/ and results/ from the finished runs

Each run is `python -m spsp_policy.ppo` in training/runs/<name>, on one process with one thread
(two lanes use a 2-core machine well; see docs/training.md), two shards, stopped at its budget
of updates. A run left going alone (nothing else ready) takes both lanes: it continues on 2
ranks, one per shard, so the last run of a plan does not leave a core idle. A run that starts
from another one's policy (the curriculum by model reload) waits until that one has its budget
and then reads the snapshot taken there, which no later update overwrites. Stopping this script
(Ctrl-C, SIGTERM, the end of a session) stops the runs after their update in flight, with a
checkpoint; `run` again continues them exactly. `ship` copies each finished run's snapshot at
its budget into weights/ and evaluates it into results/ (500 episodes, as every shipped
policy).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAME = "="  # ship_as: under the run's own name
RUNS = Path("training/runs")  # relative to ROOT, as the runs' records name it
SHARDS = 2  # a run's environments in this many shards: it may go on 1 rank or SHARDS ranks
COMMON = (
    "--total-env-steps",
    "20000000",
    "--seed",
    "1",
    "--shards",
    str(SHARDS),
    "--threads",
    "1",
    "--checkpoint-every",
    "5",
    "--progress",
    "false",
)
TRAINER = ("-m", "spsp_policy.ppo")  # after sys.executable; a test puts a fake trainer here
POLL_S = 5.0  # how often `run` looks at its runs


@dataclass(frozen=True)
class Run:
    name: str
    flags: tuple[str, ...]  # the task and method; COMMON adds the rest
    updates: int  # the budget, 4096 env steps each; a multiple of 10
    after: str | None = None  # start from this run's policy at its budget
    init: str | None = None  # or from this policy file
    ship_as: str = ""  # the weights/ name its policy at the budget ships under; "" if none

    @property
    def dir(self) -> Path:
        return RUNS / self.name

    def snapshot(self, update: int) -> Path:
        return self.dir / "snapshots" / f"policy-u{update:05d}.safetensors"

    def done_updates(self) -> int:
        record = ROOT / self.dir / "policy.json"
        if not record.is_file():
            return 0
        return int(json.loads(record.read_text())["training"]["updates"])

    def command(self, plan: dict[str, Run], ranks: int = 1) -> list[str]:
        ppo = [sys.executable, *TRAINER, "--ranks", str(ranks)]
        left = self.updates - self.done_updates()
        if (ROOT / self.dir / "checkpoint.pt").is_file():
            return [*ppo, "--resume", str(self.dir), "--stop-after-updates", str(left)]
        init = self.init or (
            plan[self.after].snapshot(plan[self.after].updates) if self.after else None
        )
        return [
            *ppo,
            *COMMON,
            *self.flags,
            "--run-dir",
            str(self.dir),
            "--snapshot-every",
            str(self.updates // 2),
            "--stop-after-updates",
            str(left),
            *(("--init-from", str(init)) if init else ()),
        ]


def food(method: str, n: int) -> tuple[str, ...]:
    """spsp-novae is the paper's network trained without the beta-VAE term (beta_4 = 0)."""
    if method == "spsp-novae":
        return ("--method", "spsp", "--task", "food", "--n-agents", str(n), "--ds-coef", "0")
    return ("--method", method, "--task", "food", "--n-agents", str(n))


def wolves(method: str, n: int, m: int) -> tuple[str, ...]:
    return (
        "--method",
        method,
        "--task",
        "wolves",
        "--n-agents",
        str(n),
        "--n-sheep",
        str(m),
        "--n-obstacles",
        "2",
    )


# Ablations of issue 12: each variant changes one thing of the paper's SPSP; all train food
# n = 3 from scratch, then n = 6 from that policy, with the same budgets (TRANSFER alongside).
ABLATIONS = ("spsp", "spsp-k32", "spsp-skip", "spsp-novae", "spsp-nomix", "spsp-k16", "transfer")
ABLATION_UPDATES = {3: 360, 6: 240}
SECOND_SEED = ("spsp", "spsp-skip")  # the one variant ahead beyond the intervals, and its base


def plan() -> dict[str, Run]:
    runs: list[Run] = []
    for variant in ABLATIONS:
        ship = variant == VARIANT  # its ablation runs are its shipped n = 3 and n = 6
        n3 = Run(
            f"ablate-{variant}-food-3",
            food(variant, 3),
            ABLATION_UPDATES[3],
            ship_as=f"{variant}-food-3" if ship else "",
        )
        runs += [
            n3,
            Run(
                f"ablate-{variant}-food-6",
                food(variant, 6),
                ABLATION_UPDATES[6],
                after=n3.name,
                ship_as=f"{variant}-food-6" if ship else "",
            ),
        ]
    for variant in SECOND_SEED:  # the same runs with seed 2: is spsp-skip's lead real?
        n3 = Run(
            f"ablate-{variant}-food-3-seed2",
            (*food(variant, 3), "--seed", "2"),
            ABLATION_UPDATES[3],
        )
        runs += [
            n3,
            Run(
                f"ablate-{variant}-food-6-seed2",
                (*food(variant, 6), "--seed", "2"),
                ABLATION_UPDATES[6],
                after=n3.name,
            ),
        ]
    # the curriculum by model reload, equal budgets per stage for both methods
    for method in ("spsp", "transfer"):
        runs.append(
            Run(
                f"{method}-food-18",
                food(method, 18),
                500,
                init=f"weights/{method}-food-12.safetensors",
                ship_as=SAME,
            )
        )
        runs.append(
            Run(
                f"{method}-wolves-9-3",
                wolves(method, 9, 3),
                370,
                init=f"weights/{method}-wolves-6-2.safetensors",
                ship_as=SAME,
            )
        )
    for method in ("spsp", "transfer"):
        runs.append(
            Run(
                f"{method}-food-24", food(method, 24), 500, after=f"{method}-food-18", ship_as=SAME
            )
        )
        runs.append(
            Run(
                f"{method}-wolves-12-4",
                wolves(method, 12, 4),
                370,
                after=f"{method}-wolves-9-3",
                ship_as=SAME,
            )
        )
    for method in ("spsp", "transfer"):
        runs.append(
            Run(
                f"{method}-wolves-15-5",
                wolves(method, 15, 5),
                370,
                after=f"{method}-wolves-12-4",
                ship_as=SAME,
            )
        )
    runs += variant_curriculum(VARIANT)
    runs += latency_ablations()
    return {r.name: replace(r, ship_as=r.name) if r.ship_as == SAME else r for r in runs}


# Issue 33, lever 2: does training under real-time conditions (a command delay of 0 to 2 ticks
# per episode, a tenth of the neighbours' vectors lost, 5 mm pose noise on the 2 m arena) keep
# the policy within 2 points of no delay, and does it need the zero-force action to settle on
# its food? Both fine-tune the shipped spsp-skip n = 6 policy (the noop run grows its action
# head by one, `ppo.train.load_weights_into`); evaluated with delay 0 and delay 1. Measured
# (1000 episodes, docs/training.md): a one-tick delay 64 -> 88-93%, two ticks stay near 0%,
# and no delay loses up to 5 points; the noop action changes nothing beyond the intervals.
LATENCY = ("--delay-ticks", "0", "2", "--drop-vectors", "0.1", "--pose-noise", "0.005")
LATENCY_UPDATES = 120
# So the runs after them train for delays up to one tick, what a 10 Hz robot has: the first
# is lever 3's control, the same fine-tuning as the lever 2 run but for the range, and twice
# as long (snapshots every 60 updates): does more training alone close the gap? Lever 3: the
# same with the robot's last two commands in its observation (command memory; the commands
# still in flight are what makes a delayed step non-Markov).
LATENCY_1 = ("--delay-ticks", "0", "1", "--drop-vectors", "0.1", "--pose-noise", "0.005")


def latency_ablations() -> list[Run]:
    base = (*food(VARIANT, 6), *LATENCY)
    init = f"weights/{VARIANT}-food-6.safetensors"
    return [
        Run(f"latency-{VARIANT}-food-6", base, LATENCY_UPDATES, init=init),
        Run(
            f"latency-noop-{VARIANT}-food-6",
            (*base, "--noop-action", "true"),
            LATENCY_UPDATES,
            init=init,
        ),
        Run(
            f"latency1-{VARIANT}-food-6",
            (*food(VARIANT, 6), *LATENCY_1),
            2 * LATENCY_UPDATES,
            init=init,
        ),
        Run(
            f"latency1-memory-{VARIANT}-food-6",
            (*food(VARIANT, 6), *LATENCY_1, "--command-memory", "2"),
            2 * LATENCY_UPDATES,
            init=init,
        ),
        *rt_curriculum(),
        *rt_n24_checks(),
    ]


# The deployment method's food curriculum (issue 33): spsp-rt (spsp-skip on K = 8 nearest, with
# a command memory of 2) under delays up to a tick, from lever 3's n = 6 run on to 12 -> 18 ->
# 24 -> 48; with K = 8 a sample costs about the same at every n, so the budgets need not shrink
# as n grows.
RT = "spsp-rt"
# The n = 24 stage was stopped at u90 (below) and the stages after it did not start: what ships
# comes from rt_k_checks and rt_sizes, which went on from the n = 18 stage's lineage.
RT_UPDATES = {12: 300, 18: 300, 24: 90}
# a stage that goes on from its predecessor's better snapshot, not its last (sampled, n = 18,
# 300 episodes of an unseen seed, without / with a one-tick delay): spsp-rt-food-18 u150
# 38.7 +- 5.5 / 26.7 +- 5.0, u300 23.0 +- 4.7 / 15.0 +- 4.0 (its start, spsp-rt-food-12's
# u300, 30.7 +- 5.2 at n = 18)
RT_START = {24: 150}


def rt_curriculum() -> list[Run]:
    # Two n = 12 starts, 300 updates each (500 episodes, without / with a one-tick delay):
    # from lever 3's n = 6 run, 81.0% / 78.6%; from the shipped spsp-skip-food-12 (100% / 0.4%
    # as spsp-skip; loaded as spsp-rt 96.7% / 0.7%), 79.6% / 51.2%. The n = 6 start ships and
    # the curriculum goes on from it.
    runs = [
        Run(
            f"{RT}-food-12-from12",
            (*food(RT, 12), *LATENCY_1),
            RT_UPDATES[12],
            init=f"weights/{VARIANT}-food-12.safetensors",
        ),
        Run(
            f"{RT}-food-12",
            (*food(RT, 12), *LATENCY_1),
            RT_UPDATES[12],
            after=f"latency1-memory-{VARIANT}-food-6",
        ),
    ]
    before = runs[-1].name
    for n, updates in list(RT_UPDATES.items())[1:]:
        start = str(runs[-1].snapshot(RT_START[n])) if n in RT_START else None
        runs.append(Run(f"{RT}-food-{n}", (*food(RT, n), *LATENCY_1), updates, before, start))
        before = runs[-1].name
    return runs


OWN18_U100 = f"training/runs/own-{RT}-food-18/snapshots/policy-u00100.safetensors"


def rt_n24_checks() -> list[Run]:
    """Why does the n = 24 stage lose success from its start (training success 10% -> 0-4%
    over its first 25 updates; spsp-rt-food-18 also lost from u150 to u300)? One variable each,
    the same start and seed as the stage:
    - the step size: a third of the learning rate. Its training success fell more slowly
      (11.8% -> 6.5% over 50 updates, against 4.8% -> 0.6%; reward -6.1 -> -6.5 against
      -6.6 -> -7.5): not the cause, so it was stopped (at 52 updates);
    - the L_ds term of eq. (5): every spsp-rt stage before n = 18 trained without it (RESULTS.md,
      "Trained without L_ds"), and both that stage and this one decline with it. Sampled, on
      n = 24, 200 episodes, without / with a one-tick delay: the stage's start 1.5 / 2.0, its
      u85 0.0 / 0.5, the lr1e-4 run's u52 3.5 / 2.5, so the stage was paused at u85 for these."""
    stages = {r.name: r for r in rt_curriculum()}
    stage, before = stages[f"{RT}-food-24"], stages[f"{RT}-food-18"]
    no_ds, own = ("--ds-coef", "0"), ("--ds-coef", "0", "--food-reward", "own")
    return [
        Run(
            f"lr1e-4-{RT}-food-24",
            (*stage.flags, "--learning-rate", "1e-4"),
            50,
            init=stage.init,
        ),
        # stopped at u53: training success 5-10% (5-update means) over its 53 updates, flat;
        # sampled, n = 24, 300 episodes, without / with a one-tick delay: u50 4.0 / 1.3
        Run(
            f"nods-{RT}-food-24",
            (*stage.flags, *no_ds),
            50,
            init=stage.init,
        ),
        # the same question on the n = 18 stage, whose snapshots have figures; stopped at u99
        # (training success 29% at u31-40, 5% at u81-90; sampled, n = 18: u99 1.0 / 0.3)
        Run(f"nods-{RT}-food-18", (*before.flags, *no_ds), 90, after=before.after),
        # lever 3: the n = 24 stage without L_ds, half its environments at n = 18 (where its
        # start solves 39%, sampled): does the n = 24 success rise where nods-...-24's stayed
        # at 6-8% over 45 updates?
        # stopped at u41: n = 24 training success 2-8% (5-update means), no better than
        # without the mix; sampled, n = 24, 300 episodes: u41 1.3 / 0.3
        Run(
            f"mix-{RT}-food-24",
            (*stage.flags, *no_ds, "--mix-sizes", "18", "24"),
            40,
            init=stage.init,
        ),
        # without L_ds the n = 18 stage fell too (training success 29% at u31-40, 5% at
        # u81-90), so the loss term is not the cause. The shared reward is a suspect: every
        # sheep gets minus the swarm's mean matched distance, so the one sheep whose distance
        # decides success hears of it through 1/24 of a signal shared with 23 others. Each
        # sheep's own matched distance instead (the same mean):
        Run(
            f"own-{RT}-food-24",
            (*stage.flags, *own),
            100,
            init=stage.init,
        ),
        # its training success rose to 22% (u26-40) and fell back to 12-16% as its episode
        # reward fell (-6.1 -> -8.0), while own-...-18's u100 (below) solves 35.0% of n = 24
        # as it is (sampled, 300 episodes): the n = 24 stage again, from that start. At u76:
        # 25.3 / 15.0 (its start 35.0 / 8.0)
        # stopped at u117: training success 24-30% (10-update means) throughout, and its u100
        # and u117 give 31.0 / 9.7 and 20.7 / 10.7 (sampled, n = 24, 300 episodes, without /
        # with a one-tick delay): the n = 24 stage does not rise from this start either
        Run(
            f"own18-{RT}-food-24",
            (*stage.flags, *own),
            110,
            init=OWN18_U100,
        ),
        # the same stage with a critic warm-up: its first 10 updates fit the critic's head to
        # the n = 24 values before the policy moves (own18-...-24's first 10 updates trained
        # at 27% where its start solves 35.0%, sampled). Stopped at u52: its training success
        # held 39% during the warm-up (the start policy's) and fell to 34-35% once the policy
        # moved; u50 gives 23.0 / 9.3 (own18-'s u55: 26.0 / 15.0): the warm-up did not help
        Run(
            f"warm10-own18-{RT}-food-24",
            (*stage.flags, *own, "--critic-warmup-updates", "10"),
            50,
            init=OWN18_U100,
        ),
        # and at n = 18 from the n = 12 u300, where nods-...-18 went from 30.7 / 5.7% (sampled,
        # n = 18, 300 episodes, without / with a one-tick delay) to 1.0 / 0.3 at its u99
        # stopped after u150: its training success held 60-66% from u25 on, and u150 gave
        # 68.0 / 49.3 (u100 69.3 / 48.7): the stage stopped rising
        Run(
            f"own-{RT}-food-18",
            (*before.flags, *own),
            150,
            after=before.after,
        ),
        # the second seed of the same run: one seed is a candidate, two decide. At u55 its
        # training success had risen as seed 1's did (57-66%), but it evaluates at 22.7 / 8.7
        # (seed 1's u50: 46.3 / 19.7; their start 30.7 / 5.7), taken in a dip (below); its
        # u100 gives 56.0 / 42.7 (seed 1's: 69.3 / 48.7): the own reward is decided at n = 18
        Run(
            f"own-seed2-{RT}-food-18",
            (*before.flags, *own, "--seed", "2"),
            100,
            after=before.after,
        ),
        # the failures within the 50-step limit are mostly slow episodes (own18-...-24's u100
        # solves 28.5% of n = 24 within 50 steps, 78.0% within 200): a success bonus, 2 for
        # every sheep at the step its episode succeeds, at n = 24 from own18-'s start and at
        # n = 18 from own-'s (seed 1). The n = 18 one's u50: 62.3 / 38.3 (own-'s u50: 46.3 /
        # 19.7), 27.7 on n = 24 as it is (13.7); MEL 28.1 against 29.1: more solved, not faster;
        # its u100 72.7 / 49.0, no more than own-'s 69.3 / 48.7. The n = 24 one fell to 10.3 /
        # 4.3 by u50 (its start 35.0 / 8.0), stopped at u63: the bonus is no lever
        Run(
            f"bonus-own18-{RT}-food-24",
            (*stage.flags, *own, "--success-bonus", "2"),
            60,
            init=OWN18_U100,
        ),
        Run(
            f"bonus-own-{RT}-food-18",
            (*before.flags, *own, "--success-bonus", "2"),
            100,
            after=before.after,
        ),
        # seed 2's training success fell from 64% (u41-50) to 27-32% (u51-61) in a few updates
        # and climbed back to 44-51% by u90: the step size, a third of it, same seed and start.
        # Its u50 gives 64.7 / 45.0 and its u100 70.0 / 53.7 (the same seed at 3e-4: 49.3 / 34.0
        # and 56.0 / 42.7; seed 1 at 3e-4, u100: 69.3 / 48.7), its training success held
        # 68-73% (10-update means) without a dip: the best n = 18 policy so far
        Run(
            f"lr1e-4-own-seed2-{RT}-food-18",
            (*before.flags, *own, "--seed", "2", "--learning-rate", "1e-4"),
            100,
            after=before.after,
        ),
        # the same rate on seed 1 (against own-'s u100, 69.3 / 48.7): two seeds decide. Its u50
        # 70.0 / 52.7, u100 73.0 / 53.3; training success 68-75% (10-update means) from u10 on:
        # a third of the rate is better on both seeds, and the n = 18 stage is flat at K = 8
        Run(
            f"lr1e-4-own-{RT}-food-18",
            (*before.flags, *own, "--learning-rate", "1e-4"),
            100,
            after=before.after,
        ),
        # next: the n = 24 stage from it, at the same rate. Stopped at u98: training success
        # 30-40% throughout (its start solves 37.0% of n = 24, sampled); u50 27.7 / 17.7
        Run(
            f"lr1e-4-own18s2-{RT}-food-24",
            (*stage.flags, *own, "--learning-rate", "1e-4"),
            90,
            init=LR_OWN18S2_U100,
        ),
        *rt_k_checks(),
        *rt_sizes(),
    ]


LR_OWN18S2_U100 = (
    f"training/runs/lr1e-4-own-seed2-{RT}-food-18/snapshots/policy-u00100.safetensors"
)


def rt_k_checks() -> list[Run]:
    """Is K = 8 what caps spsp-rt at n = 18 and 24? Its best n = 18 policy (lr1e-4-own-seed2's
    u100), evaluated as it is with another K (sampled, 300 episodes, no delay): on n = 18 K = 8
    70.0, K = 12 87.0, K = 16 81.7 (with a one-tick delay 53.7, 55.0, 41.3); on n = 24 K = 8
    37.0, K = 12 61.7. More neighbours help even untrained for them, so the stages again at
    K = 12 (a sample costs more: K slots per group), from that policy, at its rate and reward.
    Sampled, 300 episodes, without / with a one-tick delay: the n = 18 run's u50 88.3 / 71.7
    (training success 82% -> 89%, 10-update means, still rising then), and 56.7 of n = 24 as
    it is; its u100 94.0 / 78.0 and 67.3 / 23.7 on n = 24. The n = 24 run's u50 55.0 / 25.0,
    u100 54.0 / 35.7 (its start at K = 12: 61.7 / 7.0; training success flat at 56-66%):
    finished. Then K = 16 at n = 18, the same start and seed: does a wider neighbourhood in
    training add more (the K = 12 policy evaluated with K = 16 or all: 86.3, 84.3, against
    88.3)? Its u50: 92.7 / 82.7, and 77.0 of n = 24 as it is (K = 12's
    u50: 88.3 / 71.7 and 56.7); its u100 93.3 / 85.0 and 76.3, finished. Then the n = 24 stage
    at K = 16 from it, beside the K = 12 one (u50: 61.3 / 41.3; its start 67.3 / 23.7)."""
    stages = {r.name: r for r in rt_curriculum()}
    own = ("--ds-coef", "0", "--food-reward", "own", "--learning-rate", "1e-4")

    def at_k(name: str, n: int, k: int, updates: int, init: str, *seed: str) -> Run:
        """The n stage's flags with the own reward at 1e-4 and K = k."""
        flags = (*stages[f"{RT}-food-{n}"].flags, *own, *seed, "--neighbours-k", str(k))
        return Run(f"{name}-{RT}-food-{n}", flags, updates, init=init)

    # stopped at u160: training success 89-92% from u80 on, and u150 gives 88.3 / 73.0
    # (u100: 94.0 / 78.0): the stage stopped rising; the n = 24 stage goes on from u100
    k12 = at_k("k12-own-seed2", 18, 12, 160, LR_OWN18S2_U100, "--seed", "2")
    # spsp-rt's n = 18 policy (RESULTS.md, "Real-time delay"), and the start of rt_sizes
    k16 = replace(
        at_k("k16-own-seed2", 18, 16, 100, LR_OWN18S2_U100, "--seed", "2"), ship_as=f"{RT}-food-18"
    )
    return [
        k12,
        at_k("k12-own18k12", 24, 12, 100, str(k12.snapshot(100))),
        at_k("k12-own18s2", 24, 12, 100, LR_OWN18S2_U100),
        k16,
        # u50 79.3 / 42.7, u100 72.3 / 50.3 (the intervals of the no-delay column overlap):
        # its u100 ships, for robots, where every command is late
        replace(
            at_k("k16-own18k16", 24, 16, 100, str(k16.snapshot(100))), ship_as=f"{RT}-food-24"
        ),
        # K = 16 against K = 12 on a second seed: two seeds decide. u100 (500 episodes, n = 18):
        # 92.0 / 79.4 without / with a one-tick delay, seed 2's (what ships) 92.2 / 82.6
        at_k("k16-own-seed3", 18, 16, 100, LR_OWN18S2_U100, "--seed", "3"),
        # every n = 24 stage held its no-delay column while n = 18 stages lifted both: n = 18
        # and 24 mixed within each rollout (half the environments each), from K = 16's u100.
        # Finished (500 episodes): u60 76.4 / 42.2 on n = 24, 43.6 on n = 30; its start 76.8 /
        # 27.6; what ships (the n = 24 stage's u100) 74.8 / 49.2, 47.8: no better
        at_k("k16-mix18-24", 24, 16, 60, str(k16.snapshot(100)), "--mix-sizes", "18", "24"),
    ]


K16_U100 = f"training/runs/k16-own-seed2-{RT}-food-18/snapshots/policy-u00100.safetensors"


def rt_sizes() -> list[Run]:
    """The smaller sizes spsp-rt ships for, each fine-tuned from its best policy, K = 16 n = 18
    u100, with that run's flags but n. As it is (sampled, 300 episodes, without / with a
    one-tick delay) it solves n = 3 89.3 / 88.7 and n = 6 86.3 / 88.7: short stages at each
    size, cheap at n <= 12 (K = 16 >= n: every neighbour)."""
    flags = ("--ds-coef", "0", "--food-reward", "own", "--learning-rate", "1e-4", "--seed", "2")
    return [
        Run(
            f"k16-from18-{RT}-food-{n}",
            (*food(RT, n), *LATENCY_1, *flags, "--neighbours-k", "16"),
            updates,
            init=K16_U100,
            ship_as=f"{RT}-food-{n}",
        )
        for n, updates in ((3, 200), (6, 100), (12, 60))
    ]


# The ablations' better variant ships under its own name (RESULTS.md, Ablations), so it gets
# the curriculum too, with the stage budgets above: food from its ablation runs (n = 3 and 6,
# which are its shipped n = 3 and 6 policies) on to 12 -> 18 -> 24; wolves from scratch with
# the wolves (3, 1) curriculum of the shipped policies (weak collision penalty and slow prey
# for the first 1.5M env steps), then (6, 2) -> ... -> (15, 5).
VARIANT = "spsp-skip"
WOLVES_FROM_SCRATCH = (
    "--collision-penalty-start",
    "0",
    "--prey-accel-start",
    "0",
    "--curriculum-env-steps",
    "1500000",
)


def variant_curriculum(variant: str) -> list[Run]:
    runs, before = [], f"ablate-{variant}-food-6"
    for n in (12, 18, 24):
        runs.append(Run(f"{variant}-food-{n}", food(variant, n), 500, after=before, ship_as=SAME))
        before = runs[-1].name
    runs.append(
        Run(
            f"{variant}-wolves-3-1",
            (*wolves(variant, 3, 1), *WOLVES_FROM_SCRATCH),
            640,
            ship_as=SAME,
        )
    )
    for n, m in ((6, 2), (9, 3), (12, 4), (15, 5)):
        runs.append(
            Run(
                f"{variant}-wolves-{n}-{m}",
                wolves(variant, n, m),
                370,
                after=runs[-1].name,
                ship_as=SAME,
            )
        )
    return runs


def ready(run: Run, runs: dict[str, Run]) -> bool:
    return run.after is None or runs[run.after].done_updates() >= runs[run.after].updates


def show(chosen: dict[str, Run], runs: dict[str, Run]) -> None:
    for run in chosen.values():
        done = run.done_updates()
        state = "done" if done >= run.updates else ("ready" if ready(run, runs) else "waits")
        source = run.after or run.init or "scratch"
        shipped = f"  -> weights/{run.ship_as}" if run.ship_as else ""
        print(
            f"{run.name:30} {done:4}/{run.updates:<4} updates  {state:5}  from {source}{shipped}"
        )


def train(chosen: dict[str, Run], runs: dict[str, Run], lanes: int) -> int:
    """Keep `lanes` of the chosen runs going, in plan order, until none is left (a chosen run
    still waits for the run it starts from); 1 if one failed. A run going alone with two lanes
    or more runs on SHARDS ranks: one started alone starts so, one left alone when the other
    finished is stopped after its update in flight and resumed so."""
    running: dict[str, tuple[subprocess.Popen, int]] = {}  # name -> (process, ranks)
    failed: set[str] = set()
    widening: set[str] = set()  # stopped to be resumed on SHARDS ranks
    stopping = False

    def stop(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        for proc, _ranks in running.values():
            proc.send_signal(signal.SIGTERM)  # each checkpoints after its update in flight

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    while True:
        for name, (proc, _ranks) in list(running.items()):
            if proc.poll() is not None:
                del running[name]
                # killed by the widening stop before its handler was set: its checkpoint stands
                killed_to_widen = name in widening and proc.returncode == -signal.SIGTERM
                widening.discard(name)
                if proc.returncode != 0 and not killed_to_widen:
                    failed.add(name)
                print(f"[campaign] {name} exited {proc.returncode}", flush=True)
        if stopping and not running:
            return 1 if failed else 0
        todo = [
            r
            for r in chosen.values()
            if r.done_updates() < r.updates and r.name not in running and r.name not in failed
        ]
        if not todo and not running:
            return 1 if failed else 0
        free = lanes - sum(ranks for _proc, ranks in running.values())
        starts = [] if stopping else [r for r in todo if ready(r, runs)][: max(free, 0)]
        alone = lanes >= SHARDS and len(running) + len(starts) == 1
        if alone and running and not stopping:
            ((name, (proc, ranks)),) = running.items()
            if ranks < SHARDS and name not in widening:
                print(
                    f"[campaign] {name} goes on alone: resuming it on {SHARDS} ranks after "
                    "its update in flight",
                    flush=True,
                )
                widening.add(name)
                proc.send_signal(signal.SIGTERM)
        for run in starts:
            ranks = SHARDS if alone else 1
            log = ROOT / RUNS / f"{run.name}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            command = run.command(runs, ranks)
            print(f"[campaign] start {run.name}: {' '.join(command[1:])}", flush=True)
            with log.open("a") as out:
                running[run.name] = (
                    subprocess.Popen(
                        command, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT
                    ),
                    ranks,
                )
        time.sleep(POLL_S)


def ship(chosen: dict[str, Run]) -> None:
    """weights/<name> and results/<name>.json for each finished run that ships; one whose
    weights already are that snapshot and which has its results file is left as it is."""
    from spsp_policy.evaluate import EvalSpec, evaluate, format_metrics  # torch: only here
    from spsp_sim.runtime import configure_simulation_process

    configure_simulation_process(1)  # one thread, as `python -m spsp_policy.evaluate`
    os.chdir(ROOT)  # results name the policy as weights/<name>.safetensors
    for run in chosen.values():
        if not run.ship_as or run.done_updates() < run.updates:
            continue
        snapshot, weights = run.snapshot(run.updates), Path("weights", run.ship_as)
        results = Path("results") / f"{run.ship_as}.json"
        files = [
            (snapshot.with_suffix(s), weights.with_suffix(s)) for s in (".safetensors", ".json")
        ]
        if results.is_file() and all(
            d.is_file() and d.read_bytes() == s.read_bytes() for s, d in files
        ):
            print(f"[campaign] {run.ship_as}: shipped already")
            continue
        for source, dest in files:
            shutil.copyfile(source, dest)
        task = json.loads(weights.with_suffix(".json").read_text())["task"]
        counts = {k: task[k] for k in ("n_agents", "n_sheep", "n_obstacles") if k in task}
        spec = EvalSpec(task=task["name"], **counts)  # food records no prey or obstacles
        result = evaluate(weights.with_suffix(".safetensors"), spec)
        results.write_text(json.dumps(result, indent=2) + "\n")
        print(
            f"[campaign] {run.ship_as}: {snapshot} -> {weights}.safetensors; "
            f"{format_metrics(result)}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("verb", choices=["list", "run", "ship"])
    parser.add_argument("--lanes", type=int, default=2, help="runs at a time (one per core)")
    parser.add_argument("--only", default="", help="only the runs whose name contains this")
    args = parser.parse_args()
    runs = plan()
    chosen = {k: r for k, r in runs.items() if args.only in k}
    if args.verb == "list":
        show(chosen, runs)
        return
    if importlib.util.find_spec("spsp_policy") is None:  # else every run fails at its start
        sys.exit(
            f"campaign: {sys.executable} cannot import spsp_policy: run `make setup` and "
            "`source env.sh` first"
        )
    if args.verb == "ship":
        ship(chosen)
        return
    sys.exit(train(chosen, runs, args.lanes))


if __name__ == "__main__":
    main()
