"""progress places a curriculum's runs one after another: each run from the env steps behind the
policy it started from, summed along the policies' --init-from records."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from spsp_policy.policy_io import FORMAT
from spsp_policy.reports import progress

ROOT = Path(__file__).resolve().parents[2]


def _record(path: Path, env_steps: int, init_from: str | None) -> None:
    """A policy file's config beside its (empty) weights file: all the chain reads."""
    training = {"env_steps": env_steps, "init_from": init_from}
    path.write_text(json.dumps({"format": FORMAT, "training": training}))
    path.with_suffix(".safetensors").touch()


def test_a_run_starts_where_its_init_chain_ends(tmp_path: Path) -> None:
    _record(tmp_path / "scratch.json", 1000, None)
    _record(tmp_path / "stage2.json", 250, "scratch.safetensors")
    run = tmp_path / "stage3"
    run.mkdir()
    _record(run / "policy.json", 40, "stage2.safetensors")
    assert progress.trained_before(None, tmp_path) == 0
    assert progress.trained_before("scratch.safetensors", tmp_path) == 1000
    assert progress.run_offset(run, tmp_path) == 1250  # its own 40 steps are its curve


def test_a_broken_chain_is_named(tmp_path: Path) -> None:
    _record(tmp_path / "a.json", 10, "b.safetensors")
    with pytest.raises(ValueError, match=r"b\.json: no training record"):
        progress.trained_before("a.safetensors", tmp_path)
    (tmp_path / "b.safetensors").touch()
    (tmp_path / "b.json").write_text("{not json")  # the weights are there, the record is not
    with pytest.raises(ValueError, match=r"b\.json: no training record"):
        progress.trained_before("a.safetensors", tmp_path)
    _record(tmp_path / "b.json", 10, "a.safetensors")
    with pytest.raises(ValueError, match="comes back to itself"):
        progress.trained_before("a.safetensors", tmp_path)


def test_curriculum_curves_of_the_shipped_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    # spsp-food-6 started from a snapshot of the n = 3 run at 1,290,240 env steps
    runs = [ROOT / "training" / "runs" / name for name in ("spsp-food-3-embed", "spsp-food-6")]
    monkeypatch.chdir(ROOT)  # the records name their files from the repository root
    plain = progress.plot_curves(runs, tmp_path / "plain.png")
    chained = progress.plot_curves(runs, tmp_path / "chained.png", curriculum=True)
    assert chained["spsp-food-3-embed"] == plain["spsp-food-3-embed"]
    shift = [c - p for c, p in zip(chained["spsp-food-6"], plain["spsp-food-6"], strict=True)]
    assert shift == pytest.approx([1.29024] * len(shift))
    assert (tmp_path / "chained.png").stat().st_size > 10_000
