"""training/finish_run.py: a finished run keeps its history and policy, loses its checkpoint."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import training_runs

from spsp_policy.ppo import train

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "training"))
import finish_run  # noqa: E402


def test_a_finished_run_keeps_history_and_policy_and_drops_the_checkpoint(tmp_path) -> None:
    run = tmp_path / "run"
    trainer = train(replace(training_runs.TINY, total_env_steps=2 * 8 * 16, run_dir=str(run)))
    print(finish_run.finish(run))
    assert not (run / "checkpoint.pt").exists()
    rows = json.loads((run / "history.json").read_text())
    assert rows == json.loads(json.dumps(trainer.history))  # every update's row, as trained
    snapshot = run / "snapshots" / "policy-u00002.safetensors"
    assert snapshot.read_bytes() == (run / "policy.safetensors").read_bytes()
    assert json.loads(snapshot.with_suffix(".json").read_text())["training"]["updates"] == 2
    with pytest.raises(SystemExit, match="no checkpoint"):
        finish_run.finish(run)  # once only: nothing is lost by a second call


def test_a_policy_that_is_not_the_checkpoints_is_refused_and_nothing_changes(tmp_path) -> None:
    run = tmp_path / "run"
    train(replace(training_runs.TINY, total_env_steps=2 * 8 * 16, run_dir=str(run)))
    record = run / "policy.json"
    stale = json.loads(record.read_text())
    stale["training"]["updates"] = 1  # as if the policy had not been written with update 2
    record.write_text(json.dumps(stale))
    with pytest.raises(SystemExit, match="is not the checkpoint's update"):
        finish_run.finish(run)
    assert (run / "checkpoint.pt").is_file() and not (run / "history.json").exists()
