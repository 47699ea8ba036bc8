"""Sizes mixed within one rollout (`--mix-sizes`, issue 33's lever 3): each shard steps its own
learner count, the update takes them all, the history says each size's success, a mix of one
size is the plain run, and a mixed run resumes bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
import training_runs

from spsp_policy.ppo import parse_args, train
from spsp_policy.ppo.distributed import Dist
from spsp_policy.ppo.rollout import episode_stats

# 2 shards of spsp-rt (K-slot observations: a sample's shape is the same at every size)
TINY = replace(
    training_runs.TINY,
    method="spsp-rt",
    n_agents=3,
    num_envs=4,
    num_steps=8,
    total_env_steps=2 * 4 * 8,
    shards=2,
    bf16=False,
)


def same_state(a: dict, b: dict) -> None:
    """Two checkpoints hold the same network and simulator state, bit for bit."""
    assert a["update"] == b["update"]
    for name, value in a["net"].items():
        assert torch.equal(value, b["net"][name]), name
    for x, y in zip(a["shards"], b["shards"], strict=True):
        assert torch.equal(x["env_state"]["pos"], y["env_state"]["pos"])
        assert torch.equal(x["discounted"], y["discounted"])


def checkpoint(run_dir: Path) -> dict:
    return torch.load(run_dir / "checkpoint.pt", weights_only=True)


def test_each_shard_steps_its_own_size_and_the_history_says_each_ones_success(
    tmp_path: Path,
) -> None:
    trainer = train(replace(TINY, mix_sizes=(2, 3), shards=4, run_dir=str(tmp_path)))
    assert [s.env.state.num_learners for s in trainer.shards] == [2, 3, 2, 3]
    assert [s.next_obs.agent_mask.shape[-1] for s in trainer.shards] == [2, 3, 2, 3]
    for row in trainer.history:
        assert {"success_rate_n2", "success_rate_n3"} <= set(row), row
        assert row["loss_ds"] > 0  # the beta-VAE's noise sliced to each shard's learners
    record = checkpoint(tmp_path)["args"]
    assert tuple(record["mix_sizes"]) == (2, 3) and record["n_agents"] == 3


def test_a_mix_of_one_size_is_the_plain_run(tmp_path: Path) -> None:
    plain = train(replace(TINY, run_dir=str(tmp_path / "plain")))
    mixed = train(replace(TINY, mix_sizes=(3, 3), run_dir=str(tmp_path / "mixed")))
    same_state(checkpoint(tmp_path / "plain"), checkpoint(tmp_path / "mixed"))
    for a, b in zip(plain.history, mixed.history, strict=True):
        assert b.pop("success_rate_n3") == a["success_rate"] or math.isnan(a["success_rate"])
        timed = {"env_steps_per_s", "wall_seconds"}
        assert {k: v for k, v in a.items() if k not in timed} == {
            k: v for k, v in b.items() if k not in timed
        }


def test_a_mixed_run_resumes_bit_for_bit(tmp_path: Path) -> None:
    args = replace(TINY, mix_sizes=(2, 3), total_env_steps=3 * 4 * 8)
    _, resumed = training_runs.straight_and_resumed(args, tmp_path)
    assert [s.env.state.num_learners for s in resumed.shards] == [2, 3]


def test_each_sizes_success_is_its_own_episodes() -> None:
    def rollout(successes: list[float]) -> SimpleNamespace:
        done = torch.tensor(successes)
        return SimpleNamespace(finished={"reward": -done, "length": done + 10, "success": done})

    rollouts = [rollout([1, 0]), rollout([0, 0, 0]), rollout([1, 1])]
    stats = episode_stats(rollouts, Dist(), torch.device("cpu"), [18, 24, 18], (18, 24))
    assert stats["episodes"] == 7 and stats["success_rate"] == pytest.approx(3 / 7)
    assert stats["success_rate_n18"] == pytest.approx(3 / 4)
    assert stats["success_rate_n24"] == 0.0
    none = episode_stats([rollout([1])], Dist(), torch.device("cpu"), [18], (18, 24))
    assert none["success_rate_n18"] == 1.0 and math.isnan(none["success_rate_n24"])
    assert "success_rate_n18" not in episode_stats(rollouts[:1], Dist(), torch.device("cpu"))


def test_the_flag_and_its_checks() -> None:
    args = parse_args(["--n-agents", "24", "--mix-sizes", "18", "24", "--shards", "2"])
    assert args.mix_sizes == (18, 24) and args.shard_sizes() == [18, 24]
    assert replace(TINY, shards=1).shard_sizes() == [3]
    with pytest.raises(ValueError, match="2 shards cannot mix 3 sizes"):
        replace(TINY, mix_sizes=(2, 3, 4))
    with pytest.raises(ValueError, match="must be >= 1"):
        replace(TINY, mix_sizes=(0, 3))
    with pytest.raises(SystemExit):  # a size that is not a number: the parser's own error
        parse_args(["--mix-sizes", "18", "x"])
