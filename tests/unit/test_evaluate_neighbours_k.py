"""`evaluate --neighbours-k`: a policy played on another K than its file's (issue 33: K sets no
parameter, so a K = 8 policy can be asked how it does with 12 neighbours). It plays exactly as
the same weights saved with that K; without it, the file's K, and the records stay as they were."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from spsp_policy.evaluate import EvalSpec, evaluate, main
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import save_policy

TASK = {"task": {"name": "food", "n_agents": 6}}


def saved(tmp_path: Path, k: int) -> Path:
    torch.manual_seed(0)  # the same weights for every K
    net = build_network(NetworkConfig(method="transfer", hidden=16, neighbours_k=k))
    return save_policy(tmp_path / f"k{k}.safetensors", net, TASK)


def test_another_k_plays_as_the_weights_saved_with_it(tmp_path: Path) -> None:
    three, all_ = saved(tmp_path, 3), saved(tmp_path, 0)
    # greedy: an untrained policy's near-uniform logits sample the same actions whatever K
    spec = EvalSpec("food", 6, episodes=10, num_envs=10, seed=4, greedy=True)
    as_all = evaluate(three, replace(spec, neighbours_k=0))
    assert as_all["metrics"] == evaluate(all_, spec)["metrics"]
    assert as_all["fingerprint"] == evaluate(all_, spec)["fingerprint"]
    assert as_all["spec"]["neighbours_k"] == 0
    own = evaluate(three, spec)  # the file's K = 3: other episodes
    assert "neighbours_k" not in own["spec"]  # records without it stay as they were
    assert own["metrics"]["MER"] != as_all["metrics"]["MER"]
    with pytest.raises(ValueError, match="neighbours_k must be >= 0"):
        EvalSpec("food", 6, neighbours_k=-1)


def test_the_cli_takes_and_says_the_k(tmp_path: Path, capsys) -> None:
    out = tmp_path / "r.json"
    flags = ["--task", "food", "--n", "6", "--episodes", "5", "--num-envs", "5"]
    main(["--policy", str(saved(tmp_path, 3)), *flags, "--neighbours-k", "5", "--json", str(out)])
    assert ", K = 5, 5 episodes:" in capsys.readouterr().out
    assert json.loads(out.read_text())["spec"]["neighbours_k"] == 5
