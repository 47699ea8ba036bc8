"""The paper's metrics (Table 1), from finished episodes, with 95% confidence intervals.

S%: percentage of episodes that succeeded. MER: mean over episodes of the episode reward (the sum
over steps of the learners' mean reward). MEL: mean length of the successful episodes. Score:
mean over episodes of the learners' mean per-step reward (episode reward / length), reported for
the wolves.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

Z_95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """A mean with the half-width of its 95% interval (normal approximation; Wilson for rates)."""

    mean: float
    ci95: float
    count: int


@dataclass(frozen=True)
class EpisodeRecord:
    reward: float  # sum over the episode of the learners' mean per-step reward
    length: int  # steps
    success: bool
    captures: int = 0


def _mean(values: np.ndarray) -> Estimate:
    if values.size == 0:
        return Estimate(math.nan, math.nan, 0)
    half = Z_95 * values.std(ddof=1) / math.sqrt(values.size) if values.size > 1 else math.nan
    return Estimate(float(values.mean()), float(half), int(values.size))


def _rate_percent(successes: int, total: int) -> Estimate:
    """Wilson score interval, in percent; its centre is reported as the half-width's anchor."""
    if total == 0:
        return Estimate(math.nan, math.nan, 0)
    p = successes / total
    denom = 1 + Z_95**2 / total
    half = Z_95 * math.sqrt(p * (1 - p) / total + Z_95**2 / (4 * total**2)) / denom
    return Estimate(100.0 * p, 100.0 * half, total)


def summarize(episodes: list[EpisodeRecord]) -> dict[str, dict[str, float]]:
    """S%, MER, MEL and Score of `episodes`, each as {mean, ci95, count}."""
    reward = np.array([e.reward for e in episodes], dtype=np.float64)
    length = np.array([e.length for e in episodes], dtype=np.float64)
    success = np.array([e.success for e in episodes], dtype=bool)
    return {
        "S%": asdict(_rate_percent(int(success.sum()), len(episodes))),
        "MER": asdict(_mean(reward)),
        "MEL": asdict(_mean(length[success])),
        "Score": asdict(_mean(reward / np.maximum(length, 1))),
    }
