"""What a real swarm's timing and sensing do to a step, for the batched simulator: a command
delay, dropped neighbour vectors and noisy poses. All off by default: `LatencyConfig()` is
inactive and the env then runs exactly today's code (bit for bit).

- **Command delay** d = m + f ticks (integer m, fraction f in [0, 1)), drawn per episode from
  `delay_ticks` = (min, max) (uniform; min = max: fixed). The action chosen from tick k's
  observation acts from time k + d: step j (from tick j to j + 1) applies a_{j-m} and, when
  f > 0, a_{j-m-1} for the first f of the step. Before an episode's first command arrives a
  robot gets no command (zero force): at reset nothing has been computed yet, and the first
  action cannot act before it exists (repeating it backwards would be a command from the
  future).
- **The split step.** MPE's integrator holds every force over its step (v <- 0.75 v + F/m dt,
  p <- p + v dt, contacts from the step's start positions), so it is linear in the step's
  impulse: a step in which the previous command acts for f of it and the new one for the rest
  is exactly one MPE step with the time-weighted force f F_prev + (1 - f) F_new. Contacts,
  damping (0.75 once), the speed cap and the wall projection are those of an ordinary step;
  two sub-steps of f dt and (1 - f) dt would instead evaluate contacts twice and compound the
  damping, so that a robot whose command did not change would move differently from an
  undelayed one. Integer delays (f = 0) use the new command's force alone: whole steps
  identical to the undelayed physics.
- **Dropped neighbour vectors**: each (receiver, sender) link of the interaction adjacency is
  left out with probability p per observation (a vector that missed its deadline); a robot
  never loses its own. The networks' interaction rounds of one step share the mask.
- **Noisy poses**: Gaussian noise (std in arena units; the bridge's default arena is 2 m across
  for 2 units, so 1 unit = 1 m, and 0.005 is 5 mm) on the agents' positions and, optionally,
  velocities that the observations are built from; the physics steps the true state. One
  noisy snapshot per tick, shared by all observers, as the sim's /swarm/states is. Food and
  obstacles are surveyed, not tracked: no noise.

Random draws come from the env's own latency generator, seeded from the env's seed, so the
episodes' layouts are those of the undelayed env with the same seed.

The command queue (`CommandQueue`) is also the robots' command memory (the observations' last
c commands, `spsp_sim.observations`): one queue, deep enough for both.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.observations import Observation, build_observations
from spsp_sim.state import SwarmState
from spsp_sim.tasks import REAL_TASK, Task, TaskStage

NO_COMMAND = C.NO_COMMAND  # a queue slot no command has reached: zero force

HELP = {
    "delay_ticks": "command delay in ticks, MIN MAX: drawn per episode, uniform (fractions "
    "split the step where the command arrives; MIN = MAX: fixed; 0 0: none)",
    "drop_vectors": "probability that a neighbour's semantic vector is left out of a robot's "
    "interaction step, per link per step (its own never)",
    "pose_noise": "std of Gaussian noise on the agents' positions the observations are built "
    "from, arena units (1 unit = 1 m in the bridge's default 2 m arena); the physics is exact",
    "velocity_noise": "std of Gaussian noise on the agents' velocities the observations are "
    "built from, arena units per second",
}
"""the help text of each option, for the training flags and the evaluation's"""


@dataclass(frozen=True)
class LatencyConfig:
    """Command delay, dropped neighbour vectors, pose noise; the defaults are none of them."""

    delay_ticks: tuple[float, float] = (0.0, 0.0)
    drop_vectors: float = 0.0
    pose_noise: float = 0.0
    velocity_noise: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = (float(x) for x in self.delay_ticks)
        object.__setattr__(self, "delay_ticks", (lo, hi))
        if not (math.isfinite(hi) and 0.0 <= lo <= hi):
            raise ValueError(f"delay_ticks {self.delay_ticks}: need 0 <= min <= max")
        if not 0.0 <= self.drop_vectors < 1.0:
            raise ValueError(f"drop_vectors must lie in [0, 1), got {self.drop_vectors}")
        if not (self.pose_noise >= 0.0 and self.velocity_noise >= 0.0):
            raise ValueError("pose_noise and velocity_noise must be >= 0")

    @property
    def delayed(self) -> bool:
        return self.delay_ticks[1] > 0.0

    @property
    def active(self) -> bool:
        """False: the env runs today's code exactly."""
        noisy = self.pose_noise > 0.0 or self.velocity_noise > 0.0
        return self.delayed or self.drop_vectors > 0.0 or noisy

    def record(self) -> dict[str, Any]:
        """As JSON holds it (a policy file's training record, an evaluation's spec)."""
        return {
            "delay_ticks": list(self.delay_ticks),
            "drop_vectors": self.drop_vectors,
            "pose_noise": self.pose_noise,
            "velocity_noise": self.velocity_noise,
        }

    @classmethod
    def from_record(cls, record: dict[str, Any] | None) -> LatencyConfig:
        """The options of a record; missing ones (files from before latency) mean none."""
        record = record or {}
        names = ("delay_ticks", "drop_vectors", "pose_noise", "velocity_noise")
        given = {k: v for k, v in record.items() if k in names}
        if "delay_ticks" in given:
            given["delay_ticks"] = tuple(given["delay_ticks"])
        return cls(**given)


def latency_seed(seed: int) -> int:
    """The latency generator's seed: a function of the env's seed, apart from its layouts'."""
    digest = hashlib.blake2b(f"{seed}/latency".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1  # manual_seed takes < 2**63


def drop_links(adjacency: Tensor, p: float, gen: torch.Generator, keep: Tensor) -> Tensor:
    """`adjacency` [..., receivers, senders] with each link dropped with probability p, except
    where `keep` (broadcastable: a robot's own slot) is True. p = 0 returns it as it is."""
    if p <= 0.0:
        return adjacency
    kept = torch.rand(adjacency.shape, generator=gen, device=adjacency.device) >= p
    return adjacency & (kept | keep)


def noisy_view(
    state: SwarmState, pose_std: float, velocity_std: float, gen: torch.Generator
) -> SwarmState:
    """A view of `state` whose present agents' positions and velocities carry Gaussian noise;
    `state` itself is not changed (the view has its own pos and vel tensors)."""
    pos, vel = state.pos, state.vel
    present = state.exists[..., None].to(pos.dtype)
    if pose_std > 0.0:
        noise = torch.randn(pos.shape, generator=gen, device=pos.device, dtype=pos.dtype)
        pos = pos + noise * pose_std * present
    if velocity_std > 0.0:
        noise = torch.randn(vel.shape, generator=gen, device=vel.device, dtype=vel.dtype)
        vel = vel + noise * velocity_std * present
    return replace(state, pos=pos, vel=vel, _distances=None)


class CommandQueue:
    """Every learner's last `depth` commands, newest first: [B, depth, n] action indices,
    NO_COMMAND where none was sent yet this episode. The delayed commands act from it, and the
    observations' command memory reads its newest c (`recent`)."""

    def __init__(self, num_envs: int, depth: int, num_learners: int, device) -> None:
        self.queue = torch.full(
            (num_envs, depth, num_learners), NO_COMMAND, dtype=torch.long, device=device
        )

    def reset(self, envs: Tensor) -> None:
        """New episodes in `envs`: no command sent."""
        self.queue[envs] = NO_COMMAND

    def push(self, actions: Tensor) -> None:
        """This tick's actions [B, n], now the newest."""
        self.queue = torch.cat([actions[:, None].long(), self.queue[:, :-1]], dim=1)

    def recent(self, count: int) -> Tensor:
        """[B, n, count] each learner's last `count` commands, newest first."""
        if count > self.queue.shape[1]:
            raise ValueError(f"{count} commands asked of a queue of {self.queue.shape[1]}")
        return self.queue[:, :count].transpose(1, 2)


class Latency:
    """One env's latency: its options, random stream, per-episode delays and command queue
    (at least `memory` deep: the command memory's commands come from it too)."""

    def __init__(
        self,
        config: LatencyConfig,
        num_envs: int,
        num_learners: int,
        seed: int,
        device,
        memory: int = 0,
    ) -> None:
        self.config = config
        self.generator = torch.Generator(device=device)
        self.generator.manual_seed(latency_seed(seed))
        self.depth = math.floor(config.delay_ticks[1]) + 2  # a_j back to a_{j-m-1}
        self.commands = CommandQueue(num_envs, max(self.depth, memory), num_learners, device)
        self.delay = torch.zeros(num_envs, dtype=torch.float64, device=device)
        self._before_observation = self.generator.get_state()
        self.reset(torch.arange(num_envs, device=device))

    @property
    def queue(self) -> Tensor:
        """[B, depth, n] the commands, newest first (`CommandQueue`)."""
        return self.commands.queue

    def reset(self, envs: Tensor) -> None:
        """New episodes in `envs`: no command pending, a fresh delay each."""
        self.commands.reset(envs)
        lo, hi = self.config.delay_ticks
        if hi > lo:
            draw = torch.rand(
                len(envs), generator=self.generator, dtype=torch.float64, device=self.delay.device
            )
            self.delay[envs] = lo + (hi - lo) * draw
        else:
            self.delay[envs] = lo

    def push(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Queue this tick's actions [B, n]; the commands that act in this step: the one that
        acts for the end of the step [B, n], the one before it [B, n] and the fraction of the
        step the one before still acts for [B] (0: a whole step of the newer)."""
        self.commands.push(actions)
        queue = self.queue
        whole = self.delay.floor()
        fraction = self.delay - whole
        index = whole.long()[:, None, None].expand(-1, 1, queue.shape[-1])
        newer = queue.gather(1, index).squeeze(1)
        older = queue.gather(1, index + 1).squeeze(1)
        return newer, older, fraction

    def forces(
        self, task: Task, state: SwarmState, actions: Tensor, stage: TaskStage = REAL_TASK
    ) -> Tensor:
        """[B, N, 2] the step's forces: the delayed commands' (time-weighted in a split step)
        and the scripted agents' (never delayed)."""
        task.check_actions(state, actions)
        newer, older, fraction = self.push(actions)
        learner = _command_forces(task, state, newer)
        split = fraction > 0.0
        if split.any():
            f = fraction.to(learner.dtype)[:, None, None]
            mixed = f * _command_forces(task, state, older) + (1.0 - f) * learner
            learner = torch.where(split[:, None, None], mixed, learner)
        forces = task.scripted_forces(state, stage)
        forces[:, : state.num_learners] = learner
        return forces

    def observe(
        self,
        state: SwarmState,
        neighbours_k: int = C.NEIGHBOURS_ALL,
        commands: Tensor | None = None,
    ) -> Observation:
        """The observations of `state` (K nearest per group, `neighbours_k`; `commands` the
        command memory's, as `build_observations` takes them) as the robots get them: from
        noisy poses, with links dropped. The generator's state before the draws is kept, so
        that a checkpoint's observation is drawn again alike on resume (`state_dict`)."""
        self._before_observation = self.generator.get_state()
        c = self.config
        seen = state
        if c.pose_noise > 0.0 or c.velocity_noise > 0.0:
            seen = noisy_view(state, c.pose_noise, c.velocity_noise, self.generator)
        obs = build_observations(seen, neighbours_k=neighbours_k, commands=commands)
        if c.drop_vectors > 0.0:
            # a robot's own slot among its interaction slots (the diagonal when dense)
            learners = torch.arange(obs.neighbours.shape[1], device=obs.neighbours.device)
            own = obs.neighbours == learners[None, :, None]
            obs = replace(
                obs, adjacency=drop_links(obs.adjacency, c.drop_vectors, self.generator, own)
            )
        return obs

    def state_dict(self) -> dict[str, Tensor]:
        """For a checkpoint: the generator as it was before the last observation's draws."""
        return {
            "generator": self._before_observation,
            "queue": self.queue.cpu(),
            "delay": self.delay.cpu(),
        }

    def load_state_dict(self, saved: dict[str, Tensor]) -> None:
        """Restore; the env's next `observe` then draws the checkpoint's observation again."""
        self.generator.set_state(saved["generator"].cpu())
        self.commands.queue = saved["queue"].to(self.queue.device)
        self.delay = saved["delay"].to(self.delay.device)


def _command_forces(task: Task, state: SwarmState, commands: Tensor) -> Tensor:
    """[B, n, 2] the learners' forces of queued commands; zero where none has arrived."""
    arrived = commands != NO_COMMAND
    force = task.learner_forces(state, commands.clamp_min(0))
    return torch.where(arrived[..., None], force, 0.0)
