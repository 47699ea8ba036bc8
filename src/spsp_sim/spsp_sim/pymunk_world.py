"""One world of rigid discs in pymunk, with the task logic of the batched simulator.

This is what the ROS sim node wraps. Masses, damping, speed limits, walls, obstacles and dt are
those of the batched simulator; the difference is the contact model: pymunk resolves collisions
as rigid, inelastic, frictionless contacts (sub-stepped, so fast discs do not tunnel) instead of
MPE's soft spring. Everything else (layouts, the sheep's escape, catches, rewards, success and
observations) is the shared code of `spsp_sim.tasks` and `spsp_sim.observations`, applied to
the world's state as a batch of one.
"""

from __future__ import annotations

import math

import pymunk
import torch
from torch import Tensor

from spsp_sim import constants as C
from spsp_sim.latency import CommandQueue
from spsp_sim.observations import Observation, build_observations
from spsp_sim.physics import next_velocity
from spsp_sim.state import SwarmState
from spsp_sim.tasks import StepOutcome, Task, mean_learner_reward

SUBSTEPS = 10  # pymunk steps per environment step
_WALL_THICKNESS = 0.5  # m, static boxes outside the arena


class PymunkSwarmWorld:
    """A single environment of `task`, integrated by pymunk; `neighbours_k` and
    `command_memory` as in `BatchedSwarmEnv`."""

    def __init__(
        self,
        task: Task,
        seed: int = 0,
        neighbours_k: int = C.NEIGHBOURS_ALL,
        command_memory: int = 0,
    ) -> None:
        if command_memory < 0:
            raise ValueError(f"command_memory must be >= 0, got {command_memory}")
        self.task = task
        self.neighbours_k, self.command_memory = neighbours_k, command_memory
        self.generator = torch.Generator().manual_seed(seed)
        self.state: SwarmState
        self.commands: CommandQueue | None = None
        self.reset()

    # --- state <-> pymunk ------------------------------------------------------------------
    def _build_space(self) -> None:
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0  # damping is applied once per env step, as in MPE
        self.space.collision_slop = 1e-4  # m; the default 0.1 is the size of a robot here
        h, t = C.ARENA_HALF_SIDE, _WALL_THICKNESS
        walls = self.space.static_body
        for cx, cy, w, hh in (
            (h + t, 0, t, h + 2 * t),
            (-h - t, 0, t, h + 2 * t),
            (0, h + t, h + 2 * t, t),
            (0, -h - t, h + 2 * t, t),
        ):
            box = pymunk.Poly.create_box(walls, (2 * w, 2 * hh))
            box.body.position = (0, 0)
            verts = [(x + cx, y + cy) for x, y in box.get_vertices()]
            self.space.add(pymunk.Poly(walls, verts))
        if self.task.obstacles_collide:
            s = self.state
            for k in range(s.landmark_pos.shape[1]):
                if s.landmark_exists[0, k] and s.landmark_kind[0, k] == C.KIND_OBSTACLE:
                    x, y = s.landmark_pos[0, k].tolist()
                    self.space.add(pymunk.Circle(walls, float(s.landmark_radius[0, k]), (x, y)))
        for shape in self.space.shapes:
            shape.elasticity, shape.friction = 0.0, 0.0
        self.bodies: list[pymunk.Body | None] = []
        for i in range(self.state.pos.shape[1]):
            self.bodies.append(None)
            if self.state.moving[0, i]:
                self._add_body(i)

    def _add_body(self, i: int) -> None:
        body = pymunk.Body(C.MASS, math.inf)  # holonomic discs: no rotation
        body.position = tuple(self.state.pos[0, i].tolist())
        body.velocity = tuple(self.state.vel[0, i].tolist())
        shape = pymunk.Circle(body, float(self.state.radius[0, i]))
        shape.elasticity, shape.friction = 0.0, 0.0
        self.space.add(body, shape)
        self.bodies[i] = body

    def _remove_body(self, i: int) -> None:
        body = self.bodies[i]
        if body is not None:
            self.space.remove(body, *body.shapes)
            self.bodies[i] = None

    def _read_back(self) -> None:
        for i, body in enumerate(self.bodies):
            if body is not None:
                self.state.pos[0, i] = torch.tensor(tuple(body.position))
                self.state.vel[0, i] = torch.tensor(tuple(body.velocity))

    # --- public API ------------------------------------------------------------------------
    def reset(self, state: SwarmState | None = None) -> Observation:
        """A new episode: a sampled layout, or `state` (a batch of one) when given."""
        if state is not None and state.num_envs != 1:
            raise ValueError("PymunkSwarmWorld holds one environment: pass a batch of one")
        self.state = state.clone() if state is not None else self.task.sample(1, self.generator)
        self.episode_reward = 0.0
        self.episode_captures = 0
        self.success = self.done = False
        self.step_reward = 0.0
        self._build_space()
        if self.command_memory:  # the episode's learners have sent nothing yet
            n = self.state.num_learners
            self.commands = CommandQueue(1, self.command_memory, n, self.state.pos.device)
        return self.observe()

    def observe(self) -> Observation:
        commands = None
        if self.commands is not None:
            commands = self.commands.recent(self.command_memory)
        return build_observations(self.state, neighbours_k=self.neighbours_k, commands=commands)

    def remove_agent(self, i: int) -> None:
        """Agent slot `i` leaves the world (a robot that dropped out)."""
        self.state.exists[0, i] = False
        self._remove_body(i)

    def restore_agent(self, i: int) -> None:
        """Agent slot `i`, removed before, comes back where it left (a robot that rejoins),
        at rest; a caught sheep stays out of play."""
        if self.state.exists[0, i] or not self.state.alive[0, i]:
            return
        self.state.exists[0, i] = True
        self.state.vel[0, i] = 0.0
        if self.state.moving[0, i]:
            self._add_body(i)

    def step(self, actions: Tensor, forces: Tensor | None = None) -> StepOutcome:
        """Advance one environment step.

        actions: [n] discrete action indices of the learner slots; -1 marks a slot whose force
        comes from `forces` [n, 2] instead (a continuous command, or zero for a robot whose
        command did not arrive); the command memory holds NO_COMMAND for such a slot, which no
        discrete action commanded.
        """
        actions = actions.reshape(-1).long()
        n = self.state.num_learners
        forces_all = self.task.action_forces(self.state, actions.clamp_min(0).reshape(1, -1))[0]
        custom = actions < 0
        if self.commands is not None:
            self.commands.push(torch.where(custom, C.NO_COMMAND, actions).reshape(1, -1))
        if custom.any():
            given = forces if forces is not None else torch.zeros(n, 2)
            given = torch.where(self.state.moving[0, :n, None], given.reshape(n, 2), 0.0)
            forces_all[:n][custom] = given.to(forces_all.dtype)[custom]
        forces = forces_all
        live = [i for i, body in enumerate(self.bodies) if body is not None]
        if live:  # the double integrator of the batched simulator, in float64 like pymunk
            vel = torch.tensor([self.bodies[i].velocity for i in live], dtype=torch.float64)
            cap = self.state.max_speed[0, live].double()
            new = next_velocity(vel, forces[live].double(), cap).tolist()
            for i, v in zip(live, new, strict=True):
                self.bodies[i].velocity = tuple(v)
        for _ in range(SUBSTEPS):
            self.space.step(C.DT / SUBSTEPS)
        self._read_back()
        self.state.step += 1
        outcome = self.task.outcome(self.state)
        self.task.apply_outcome(self.state, outcome)
        for i, body in enumerate(self.bodies):
            if body is not None and not self.state.alive[0, i]:
                self._remove_body(i)  # caught sheep leave play
        self.step_reward = float(mean_learner_reward(self.state, outcome.reward)[0])
        self.episode_reward += self.step_reward
        self.episode_captures += int(outcome.captures[0])
        self.success = bool(outcome.success[0])
        self.done = bool(self.task.episode_done(self.state, outcome)[0])
        return outcome
