"""`evaluate --max-steps`: episodes under a longer step limit than the paper's 50, to tell a
slow policy from a lost one (issue 33); the paper's limit keeps its records and output."""

from __future__ import annotations

import pytest
import torch

from spsp_policy.evaluate import EvalSpec, format_metrics, main, run_episodes
from spsp_policy.networks import NetworkConfig, build_network
from spsp_sim import constants as C


def untrained() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_network(NetworkConfig(method="transfer", hidden=16)).eval()


def test_a_longer_limit_lets_episodes_run_past_the_papers() -> None:
    net = untrained()  # an untrained policy rarely solves: most episodes run to the limit
    spec = EvalSpec("food", 3, episodes=10, num_envs=10, seed=3)
    paper = run_episodes(net, spec)
    longer = run_episodes(net, EvalSpec("food", 3, episodes=10, num_envs=10, seed=3, max_steps=80))
    assert max(r.length for r in paper) == C.MAX_EPISODE_STEPS
    assert max(r.length for r in longer) == 80


def test_the_papers_limit_keeps_the_records_and_another_is_said() -> None:
    plain = EvalSpec("food", 3)
    assert "max_steps" not in plain.record()  # paper_tables' reuse keys stay as they were
    longer = EvalSpec("food", 3, max_steps=200)
    assert longer.record()["max_steps"] == 200 and EvalSpec(**longer.record()) == longer
    metrics = {k: {"mean": 1.0, "ci95": 0.1, "count": 5} for k in ("S%", "MER", "MEL")}
    shown = format_metrics({"method": "spsp", "spec": longer.record(), "metrics": metrics})
    assert ", at most 200 steps," in shown, shown
    with pytest.raises(ValueError, match="max_steps must be >= 1"):
        EvalSpec("food", 3, max_steps=0)


def test_the_cli_takes_the_limit(tmp_path, capsys) -> None:
    from spsp_policy.policy_io import save_policy

    path = save_policy(tmp_path / "p.safetensors", untrained(), {"task": {"name": "food"}})
    flags = [
        "--task",
        "food",
        "--n",
        "3",
        "--episodes",
        "5",
        "--num-envs",
        "5",
        "--max-steps",
        "60",
    ]
    main(["--policy", str(path), *flags])
    assert ", at most 60 steps, 5 episodes:" in capsys.readouterr().out
