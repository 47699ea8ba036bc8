"""Training curricula: the task's stage as a function of the env steps trained so far.

PPO passes `Curriculum.stage(env_steps)` to every `BatchedSwarmEnv.step`; the task itself is
never changed, so evaluation, the sim node and the bridge always see the real task. A stage
is a function of the env-step count alone, so a resumed run sees what an uninterrupted one
would.
"""

from __future__ import annotations

from dataclasses import dataclass

from spsp_sim.tasks import REAL_TASK, TaskStage


@dataclass(frozen=True)
class Curriculum:
    """Linear ramps from fractions of the real task to all of it over `env_steps`."""

    collision_penalty_start: float = 1.0
    """fraction of the collision penalty at the start"""
    prey_accel_start: float = 1.0
    """fraction of the prey's escape acceleration (so of its speed) at the start"""
    env_steps: int = 0
    """env steps over which both ramp to 1; 0: the real task from the start"""

    def __post_init__(self) -> None:
        for name in ("collision_penalty_start", "prey_accel_start"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.env_steps < 0:
            raise ValueError(f"curriculum_env_steps must be >= 0, got {self.env_steps}")

    def progress(self, env_steps: int) -> float:
        """How far along the ramps are, from 0 to 1."""
        return 1.0 if self.env_steps <= 0 else min(1.0, env_steps / self.env_steps)

    def stage(self, env_steps: int) -> TaskStage:
        """The task's stage after `env_steps` env steps of training."""
        done = self.progress(env_steps)
        if self.env_steps <= 0:
            return REAL_TASK
        return TaskStage(
            collision_penalty_scale=_ramp(self.collision_penalty_start, done),
            prey_accel_scale=_ramp(self.prey_accel_start, done),
        )


def _ramp(start: float, done: float) -> float:
    return start + (1.0 - start) * done
