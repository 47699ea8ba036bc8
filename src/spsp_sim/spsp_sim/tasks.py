"""The two tasks as scenarios: layout at reset, scripted agents' forces, rewards and success.

This is the task logic both backends share (the batched torch simulator and the pymunk world):
they differ only in how a step's physics is integrated. Every function is batched over
environments and reads counts from masks, so any n, m, l works, and counts may differ between
environments of one batch.

Both tasks in one file (over 400 lines), as VMAS keeps a scenario's reset, observation and
reward together: they share the layout and reward helpers.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.assignment import batched_assignment
from spsp_sim.escape import escape_forces
from spsp_sim.state import SwarmState

Count = int | tuple[int, int]  # a fixed count, or an inclusive range sampled per environment


def _count_range(count: Count) -> tuple[int, int]:
    lo, hi = (count, count) if isinstance(count, int) else count
    if not 0 <= lo <= hi:
        raise ValueError(f"invalid count {count!r}: need 0 <= low <= high")
    return lo, hi


def _sample_counts(count: Count, num_envs: int, gen: torch.Generator) -> Tensor:
    lo, hi = _count_range(count)
    return torch.randint(lo, hi + 1, (num_envs,), generator=gen, device=gen.device)


def _uniform(shape: tuple[int, ...], half_side: Tensor | float, gen: torch.Generator) -> Tensor:
    return (torch.rand(*shape, 2, generator=gen, device=gen.device) * 2.0 - 1.0) * half_side


@dataclass(frozen=True)
class TaskStage:
    """Where a training curriculum has brought the task: fractions of the real task's collision
    penalty and of the prey's escape acceleration. The default is the real task, which
    evaluation, the sim node and the bridge always use (`spsp_sim.curriculum` makes others)."""

    collision_penalty_scale: float = 1.0
    prey_accel_scale: float = 1.0


REAL_TASK = TaskStage()


@dataclass
class StepOutcome:
    """What the task logic says about one step (computed without changing the state)."""

    reward: Tensor  # [B, n] per learner slot (0 for empty slots)
    success: Tensor  # [B] bool
    captures: Tensor  # [B] long, sheep caught during this step
    caught: Tensor  # [B, N - n] bool, scripted agents caught during this step


def action_table(dtype: torch.dtype, device: torch.device | str) -> Tensor:
    """[A, 2] the unit force of each discrete action (zero for the no-op), as every task maps
    its actions to forces: the learner's acceleration times its row."""
    return torch.tensor(C.ACTION_DIRECTIONS, dtype=dtype, device=device)


def command_directions(commands: Tensor, dtype: torch.dtype = torch.float32) -> Tensor:
    """[..., 2] the direction of each command's force (`action_table`'s row over its length):
    what a robot's command memory holds of it. Zero for the no-op and for NO_COMMAND (no
    command sent yet)."""
    table = action_table(torch.float64, commands.device)
    length = table.norm(dim=-1, keepdim=True)
    unit = torch.where(length > 0, table / length.clamp_min(1e-12), 0.0).to(dtype)
    sent = commands != C.NO_COMMAND
    return torch.where(sent[..., None], unit[commands.long().clamp_min(0)], 0.0)


def mean_learner_reward(state: SwarmState, reward: Tensor) -> Tensor:
    """[B] the mean reward over the learners present (the paper's per-step reward): the one
    definition the batched env, the pymunk world, the sim node and the bridge report."""
    present = state.exists[:, : state.num_learners]
    return (reward * present).sum(-1) / present.sum(-1).clamp_min(1)


class Task(ABC):
    """A scenario: layout at reset, scripted agents' forces, rewards, success and time limit.

    Rewards and the time limit are constructor arguments with the paper's values as defaults.
    A step is `action_forces` -> physics -> `outcome` (pure) -> `apply_outcome` (catches) ->
    `episode_done`.
    """

    name: str
    learner_role: int
    obstacles_collide: bool
    num_actions: int

    def __init__(
        self,
        noop_action: bool = False,
        collision_penalty: float = C.COLLISION_PENALTY,
        max_steps: int = C.MAX_EPISODE_STEPS,
    ) -> None:
        if collision_penalty < 0:
            raise ValueError(f"collision_penalty must be >= 0, got {collision_penalty}")
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: no limit), got {max_steps}")
        self.num_actions = C.NUM_ACTIONS_WITH_NOOP if noop_action else C.NUM_ACTIONS
        self.collision_penalty = collision_penalty
        """per colliding partner per step"""
        self.max_steps = max_steps
        """episode time limit in steps; 0: none (a hardware run ends on success only)"""

    @abstractmethod
    def sample(self, num_envs: int, gen: torch.Generator) -> SwarmState:
        """Fresh episode layouts for `num_envs` environments, on the generator's device."""

    @abstractmethod
    def scripted_forces(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> Tensor:
        """[B, N, 2] forces of the non-learning agents (zero in learner slots)."""

    @abstractmethod
    def outcome(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> StepOutcome:
        """Rewards, success and catches after a physics step; `state` is not changed."""

    def apply_outcome(self, state: SwarmState, outcome: StepOutcome) -> None:
        """Caught agents stop where they are and leave play (alive = False)."""
        n = state.num_learners
        if outcome.caught.numel():
            state.alive[:, n:] &= ~outcome.caught
            state.vel[:, n:] = torch.where(outcome.caught[..., None], 0.0, state.vel[:, n:])

    def time_up(self, step: Tensor) -> Tensor:
        """[B] bool: the time limit is reached at these step counts."""
        if self.max_steps == 0:
            return torch.zeros_like(step, dtype=torch.bool)
        return step >= self.max_steps

    def episode_done(self, state: SwarmState, outcome: StepOutcome) -> Tensor:
        """[B] bool: the episode ends after this step (solved, or out of time)."""
        return outcome.success | self.time_up(state.step)

    def check_actions(self, state: SwarmState, actions: Tensor) -> None:
        """Refuse actions [B, n] of the wrong shape or outside the action set."""
        if actions.shape != (state.num_envs, state.num_learners):
            raise ValueError(
                f"actions must have shape {(state.num_envs, state.num_learners)}, "
                f"got {tuple(actions.shape)}"
            )
        if actions.numel() and (actions.min() < 0 or actions.max() >= self.num_actions):
            raise ValueError(f"actions must lie in [0, {self.num_actions}), got {actions}")

    def learner_forces(self, state: SwarmState, actions: Tensor) -> Tensor:
        """[B, n, 2] forces of the learners' discrete actions [B, n] (zero where not moving)."""
        self.check_actions(state, actions)
        table = action_table(state.pos.dtype, state.pos.device)
        n = state.num_learners
        learner = table[actions.long()] * state.accel[:, :n, None]
        return torch.where(state.moving[:, :n, None], learner, 0.0)

    def action_forces(
        self, state: SwarmState, actions: Tensor, stage: TaskStage = REAL_TASK
    ) -> Tensor:
        """[B, N, 2] forces of the learners' discrete actions [B, n], plus the scripted ones."""
        learner = self.learner_forces(state, actions)
        forces = self.scripted_forces(state, stage)
        forces[:, : state.num_learners] = learner
        return forces

    def _collision_counts(self, state: SwarmState) -> Tensor:
        """[B, n] how many other live learners each learner overlaps."""
        n = state.num_learners
        radius, moving = state.radius[:, :n], state.moving[:, :n]
        dist = state.distances().agent_agent[:, :n, :n]
        touch = dist < radius[:, :, None] + radius[:, None, :]
        touch &= moving[:, :, None] & moving[:, None, :]
        touch &= ~torch.eye(n, dtype=torch.bool, device=dist.device)
        return touch.sum(-1)


def _empty_state(num_envs: int, slots: int, landmarks: int, learners: int, device) -> SwarmState:
    zeros = torch.zeros(num_envs, slots, device=device)
    return SwarmState(
        pos=torch.zeros(num_envs, slots, 2, device=device),
        vel=torch.zeros(num_envs, slots, 2, device=device),
        role=torch.zeros(num_envs, slots, dtype=torch.long, device=device),
        radius=zeros.clone(),
        accel=zeros.clone(),
        max_speed=torch.full_like(zeros, torch.inf),
        exists=torch.zeros(num_envs, slots, dtype=torch.bool, device=device),
        alive=torch.zeros(num_envs, slots, dtype=torch.bool, device=device),
        landmark_pos=torch.zeros(num_envs, landmarks, 2, device=device),
        landmark_radius=torch.zeros(num_envs, landmarks, device=device),
        landmark_kind=torch.zeros(num_envs, landmarks, dtype=torch.long, device=device),
        landmark_exists=torch.zeros(num_envs, landmarks, dtype=torch.bool, device=device),
        step=torch.zeros(num_envs, dtype=torch.long, device=device),
        assignment_duals=torch.zeros(num_envs, learners, dtype=torch.float64, device=device),
        num_learners=learners,
    )


def _set_body(state: SwarmState, slots: slice, body: C.Body, role: int) -> None:
    state.role[:, slots] = role
    state.radius[:, slots] = body.radius
    state.accel[:, slots] = body.accel
    state.max_speed[:, slots] = body.max_speed if body.max_speed is not None else torch.inf


def matched_food_distances(state: SwarmState, own: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Mean [B] and max [B] sheep-to-food distance under the optimal (Hungarian) matching;
    `own` [B, n] float64 on the cpu, when given, receives each sheep's own matched distance.

    Only present sheep and food take part; with unequal counts the smaller set is matched fully
    (a sheep left unmatched gets the mean). An environment with nothing to match gets 0.
    """
    n = state.num_learners
    cost = state.distances().agent_landmark[:, :n]
    hint = state.assignment_duals
    work = hint.detach().to("cpu", torch.float64).contiguous()
    mean, worst = batched_assignment(
        cost.cpu().numpy(),
        state.exists[:, :n].cpu().numpy(),
        state.landmark_exists.cpu().numpy(),
        work.numpy(),
        rows_out=None if own is None else own.numpy(),
    )
    if work.data_ptr() != hint.data_ptr():
        hint.copy_(work)
    device, dtype = state.pos.device, state.pos.dtype
    return torch.from_numpy(mean).to(device, dtype), torch.from_numpy(worst).to(device, dtype)


FOOD_REWARDS = ("team", "own")


class FoodCollection(Task):
    """Sheep food collection: n sheep cover n food locations without colliding."""

    name = "food"
    learner_role = C.ROLE_SHEEP
    obstacles_collide = False

    def __init__(
        self,
        num_sheep: Count = 3,
        noop_action: bool = False,
        collision_penalty: float = C.COLLISION_PENALTY,
        max_steps: int = C.MAX_EPISODE_STEPS,
        success_distance: float = C.FOOD_SUCCESS_DISTANCE,
        reward: str = "team",
        success_bonus: float = 0.0,
    ) -> None:
        super().__init__(noop_action, collision_penalty, max_steps)
        self.success_distance = success_distance
        """m: every matched sheep-food distance below it is a success"""
        if reward not in FOOD_REWARDS:
            raise ValueError(f"food reward must be one of {FOOD_REWARDS}, not {reward!r}")
        self.reward = reward
        """team: the paper's, every sheep gets minus the mean matched distance; own: each sheep
        its own matched distance (the same mean over the swarm, but a straggler, whose distance
        decides success, is told so itself rather than through 1/n of a shared signal)"""
        if not math.isfinite(success_bonus) or success_bonus < 0:
            raise ValueError(f"success bonus must be finite and >= 0, got {success_bonus}")
        self.success_bonus = success_bonus
        """added to every sheep's reward at the step the episode succeeds (0: the paper's
        reward): the distance alone pays a sheep 0.12 m away nearly what it pays one inside
        0.1 m, though only the second counts towards success"""
        self.num_sheep = num_sheep
        self.slots = _count_range(num_sheep)[1]

    def sample(self, num_envs: int, gen: torch.Generator) -> SwarmState:
        s = _empty_state(num_envs, self.slots, self.slots, self.slots, gen.device)
        counts = _sample_counts(self.num_sheep, num_envs, gen)
        present = torch.arange(self.slots, device=gen.device)[None, :] < counts[:, None]
        _set_body(s, slice(None), C.FOOD_SHEEP, C.ROLE_SHEEP)
        s.pos = _uniform((num_envs, self.slots), C.ARENA_HALF_SIDE - C.FOOD_SHEEP.radius, gen)
        s.landmark_pos = _uniform((num_envs, self.slots), C.ARENA_HALF_SIDE - C.FOOD_RADIUS, gen)
        s.exists, s.alive, s.landmark_exists = present, present.clone(), present.clone()
        s.landmark_radius[:] = C.FOOD_RADIUS
        s.landmark_kind[:] = C.KIND_FOOD
        return s

    def scripted_forces(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> Tensor:
        return torch.zeros_like(state.pos)

    def outcome(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> StepOutcome:
        n = state.num_learners
        own = None
        if self.reward == "own":
            own = torch.zeros(state.num_envs, n, dtype=torch.float64)
        mean, worst = matched_food_distances(state, own)
        distance = mean[:, None] if own is None else own.to(state.pos.device, state.pos.dtype)
        penalty = self.collision_penalty * stage.collision_penalty_scale
        reward = -distance - penalty * self._collision_counts(state)
        reward = torch.where(state.exists[:, :n], reward, 0.0)
        matched_any = state.exists[:, :n].any(-1) & state.landmark_exists.any(-1)
        success = matched_any & (worst < self.success_distance)
        if self.success_bonus:
            bonus = torch.where(state.exists[:, :n] & success[:, None], self.success_bonus, 0.0)
            reward = reward + bonus
        caught = torch.zeros_like(state.exists[:, n:])
        return StepOutcome(reward, success, torch.zeros_like(state.step), caught)


class WolvesPredation(Task):
    """Wolves predation: n wolves catch m faster Voronoi-escaping sheep among l obstacles."""

    name = "wolves"
    learner_role = C.ROLE_WOLF
    obstacles_collide = True

    def __init__(
        self,
        num_wolves: Count = 3,
        num_sheep: Count = 1,
        num_obstacles: Count = 2,
        noop_action: bool = False,
        collision_penalty: float = C.COLLISION_PENALTY,
        max_steps: int = C.MAX_EPISODE_STEPS,
        catch_reward: float = C.CATCH_REWARD,
    ) -> None:
        super().__init__(noop_action, collision_penalty, max_steps)
        self.catch_reward = catch_reward
        """to every wolf, per sheep caught"""
        self.num_wolves, self.num_sheep, self.num_obstacles = num_wolves, num_sheep, num_obstacles
        self.wolf_slots = _count_range(num_wolves)[1]
        self.sheep_slots = _count_range(num_sheep)[1]
        self.obstacle_slots = _count_range(num_obstacles)[1]

    def _place_obstacles(self, s: SwarmState, counts: Tensor, gen: torch.Generator) -> None:
        tries = 64
        half = C.OBSTACLE_PLACEMENT_HALF_SIDE - C.OBSTACLE_RADIUS
        for k in range(self.obstacle_slots):
            candidates = _uniform((s.num_envs, tries), half, gen)  # [B, T, 2]
            clear = torch.ones(s.num_envs, tries, dtype=torch.bool, device=gen.device)
            for j in range(k):
                gap = (candidates - s.landmark_pos[:, None, j]).norm(dim=-1)
                clear &= ~s.landmark_exists[:, None, j] | (gap >= 2 * C.OBSTACLE_RADIUS)
            needed = k < counts
            if (needed & ~clear.any(-1)).any():
                raise ValueError(
                    f"cannot place {k + 1} obstacles of radius {C.OBSTACLE_RADIUS} m without "
                    f"overlap in [-{C.OBSTACLE_PLACEMENT_HALF_SIDE}, "
                    f"{C.OBSTACLE_PLACEMENT_HALF_SIDE}]^2"
                )
            first = clear.to(torch.int8).argmax(-1)
            s.landmark_pos[:, k] = candidates[torch.arange(s.num_envs, device=gen.device), first]
            s.landmark_exists[:, k] = needed

    def _place_agents(self, s: SwarmState, gen: torch.Generator) -> None:
        tries = 32
        half = (C.ARENA_HALF_SIDE - s.radius)[:, :, None, None]
        candidates = _uniform((s.num_envs, s.pos.shape[1], tries), 1.0, gen) * half
        gap = (candidates[:, :, :, None, :] - s.landmark_pos[:, None, None, :, :]).norm(dim=-1)
        blocked = s.landmark_exists[:, None, None, :] & (
            gap < s.radius[:, :, None, None] + s.landmark_radius[:, None, None, :]
        )
        clear = ~blocked.any(-1)  # [B, N, T]; with no clear try, the last one is used
        clear[..., -1] = True
        first = clear.to(torch.int8).argmax(-1)
        s.pos = candidates.gather(2, first[:, :, None, None].expand(-1, -1, 1, 2)).squeeze(2)

    def sample(self, num_envs: int, gen: torch.Generator) -> SwarmState:
        n, m = self.wolf_slots, self.sheep_slots
        s = _empty_state(num_envs, n + m, self.obstacle_slots, n, gen.device)
        _set_body(s, slice(0, n), C.WOLF, C.ROLE_WOLF)
        _set_body(s, slice(n, None), C.PREY_SHEEP, C.ROLE_SHEEP)
        wolves = _sample_counts(self.num_wolves, num_envs, gen)
        sheep = _sample_counts(self.num_sheep, num_envs, gen)
        obstacles = _sample_counts(self.num_obstacles, num_envs, gen)
        idx = torch.arange(n + m, device=gen.device)[None, :]
        s.exists = torch.where(idx < n, idx < wolves[:, None], idx - n < sheep[:, None])
        s.alive = s.exists.clone()
        s.landmark_radius[:] = C.OBSTACLE_RADIUS
        s.landmark_kind[:] = C.KIND_OBSTACLE
        self._place_obstacles(s, obstacles, gen)
        self._place_agents(s, gen)
        return s

    def scripted_forces(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> Tensor:
        n = state.num_learners
        forces = torch.zeros_like(state.pos)
        if state.pos.shape[1] == n:
            return forces
        sheep, wolves = state.pos[:, n:], state.pos[:, :n]
        seen = state.distances().agent_agent[:, n:, :n] <= C.OBSERVATION_RADIUS
        seen &= state.moving[:, None, :n]
        escape = escape_forces(sheep, wolves, seen, state.accel[:, n:] * stage.prey_accel_scale)
        forces[:, n:] = torch.where(state.moving[:, n:, None], escape, 0.0)
        return forces

    def outcome(self, state: SwarmState, stage: TaskStage = REAL_TASK) -> StepOutcome:
        n = state.num_learners
        dist = state.distances()
        reach = state.radius[:, :n, None] + state.radius[:, None, n:]
        touch = dist.agent_agent[:, :n, n:] < reach
        touch &= state.moving[:, :n, None] & state.moving[:, None, n:]
        caught = touch.any(dim=1)  # [B, m]
        captures = caught.sum(-1)

        obstacles = state.landmark_exists & (state.landmark_kind == C.KIND_OBSTACLE)
        gap = dist.agent_landmark[:, :n]
        hits = (gap < state.radius[:, :n, None] + state.landmark_radius[:, None, :]) & obstacles[
            :, None, :
        ]
        hits = hits.sum(-1) * state.moving[:, :n]
        collisions = self._collision_counts(state) + hits
        reward = self.catch_reward * captures[:, None].to(state.pos.dtype)
        reward = reward - self.collision_penalty * stage.collision_penalty_scale * collisions
        reward = torch.where(state.exists[:, :n], reward, 0.0)
        success = ~(state.moving[:, n:] & ~caught).any(-1)  # every sheep caught, now or before
        return StepOutcome(reward, success, captures, caught)


def make_task(
    name: str,
    n_agents: Count,
    n_sheep: Count = 1,
    n_obstacles: Count = 2,
    noop_action: bool = False,
    max_steps: int = C.MAX_EPISODE_STEPS,
    food_reward: str = "team",
    success_bonus: float = 0.0,
) -> Task:
    """A task by name, as training, evaluation, the sim node and the bridge all choose it."""
    if name == "food":
        return FoodCollection(
            n_agents,
            noop_action=noop_action,
            max_steps=max_steps,
            reward=food_reward,
            success_bonus=success_bonus,
        )
    if name == "wolves":
        return WolvesPredation(
            n_agents, n_sheep, n_obstacles, noop_action=noop_action, max_steps=max_steps
        )
    raise ValueError(f"unknown task {name!r}; choose food or wolves")
