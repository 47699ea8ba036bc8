"""The shipped weights reproduce the shipped results: each results/<policy>.json re-evaluated.

RESULTS.md and the README quote these files. Evaluation runs in float32 with seeded sampling, so
on the machine that shipped them the figures come back exactly; the test allows each metric its
recorded 95% half-width, so a CPU whose float rounding flips a few sampled actions still passes
(an AMD EPYC without AVX-512 solved 416 of transfer-wolves-12-4's 500 episodes, against 403
where it shipped), while a damaged, swapped or retrained weights file, or a change to the
evaluation, does not. MEL averages over the solved episodes, so its count follows S%.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from spsp_policy.evaluate import EvalSpec, evaluate

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p for p in (ROOT / "results").glob("*.json") if p.name != "results.json")


def test_every_shipped_policy_has_its_result() -> None:
    policies = {p.stem for p in (ROOT / "weights").glob("*.safetensors")}
    assert policies and policies == {p.stem for p in SHIPPED}


@pytest.mark.parametrize("recorded", SHIPPED, ids=lambda p: p.stem)
def test_shipped_result_reproduces(recorded: Path) -> None:
    expected = json.loads(recorded.read_text())
    assert expected["policy"] == f"weights/{recorded.stem}.safetensors"
    result = evaluate(ROOT / expected["policy"], EvalSpec(**expected["spec"]))
    episodes = expected["spec"]["episodes"]
    for key, want in expected["metrics"].items():
        got = result["metrics"][key]
        if want["count"] == episodes:
            assert got["count"] == episodes, key
        else:  # MEL: over the solved episodes, as many as S% says (checked below)
            solved = round(result["metrics"]["S%"]["mean"] * episodes / 100)
            assert got["count"] == solved, key
        if want["mean"] is None:
            assert got["mean"] is None, key
            continue
        tolerance = max(want["ci95"] or 0.0, 1e-6)
        assert got["mean"] == pytest.approx(want["mean"], abs=tolerance), key
