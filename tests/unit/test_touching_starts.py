"""training/touching_starts.py tells the episodes that start with a wolf on a sheep apart."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "training"))
import touching_starts

from spsp_sim.tasks import make_task


def test_a_wolf_on_a_sheep_is_a_touching_start() -> None:
    task = make_task("wolves", 3, 1, 2, True)
    start = task.sample(1, torch.Generator().manual_seed(0))
    wolf, sheep = 0, start.num_learners
    start.pos[0, wolf] = torch.tensor([0.5, 0.5])
    start.pos[0, sheep] = torch.tensor([0.5 + 0.1, 0.5])  # radii 0.075 + 0.075: touching
    for other in range(1, sheep):
        start.pos[0, other] = torch.tensor([-0.8, -0.8 + 0.3 * other])
    assert touching_starts.touching(task, start)
    start.pos[0, sheep] = torch.tensor([0.5 + 0.2, 0.5])  # 0.05 apart
    assert not touching_starts.touching(task, start)
