"""The shipped weights are the ones their results were evaluated from: each results/<policy>.json
records the outcomes of its first 50 episodes played in float64 (`evaluate.fingerprint`), and
each weights file must give them back exactly.

Evaluation is seeded, so this is an exact check, not a tolerance: a damaged, swapped or
retrained weights file, or a change to the networks, the simulator or the evaluation that moves
one episode's success, length or captures, fails it. float64 makes it exact on any CPU (in
float32 another CPU's rounding flips a few sampled actions; the fused kernels and plain PyTorch,
which sum in different orders, give the same float64 fingerprint). The 500-episode figures are
paper_tables' to reproduce: `python -m spsp_policy.reports.paper_tables --weights weights --out
results --episodes 500` (RESULTS.md, "How to reproduce").
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from spsp_policy.evaluate import EvalSpec, fingerprint
from spsp_policy.policy_io import load_policy

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p for p in (ROOT / "results").glob("*.json") if p.name != "results.json")


def test_every_shipped_policy_has_its_result() -> None:
    policies = {p.stem for p in (ROOT / "weights").glob("*.safetensors")}
    assert policies and policies == {p.stem for p in SHIPPED}


@pytest.mark.parametrize("recorded", SHIPPED, ids=lambda p: p.stem)
def test_shipped_weights_give_their_results_first_episodes_back(recorded: Path) -> None:
    expected = json.loads(recorded.read_text())
    assert expected["policy"] == f"weights/{recorded.stem}.safetensors"
    net, _ = load_policy(ROOT / expected["policy"])
    spec = EvalSpec(**expected["spec"])
    assert fingerprint(net, spec) == expected["fingerprint"]


def test_a_changed_weight_changes_the_fingerprint() -> None:
    """The check can fail: one row of a shipped policy's actor nudged by a tenth of its largest
    weight (a policy a few updates of training away)."""
    recorded = json.loads((ROOT / "results" / "spsp-food-6.json").read_text())
    net, _ = load_policy(ROOT / recorded["policy"])
    with torch.no_grad():
        weight = net.actor.weight
        weight[0] += 0.1 * weight.abs().max()
    assert fingerprint(net, EvalSpec(**recorded["spec"])) != recorded["fingerprint"]
