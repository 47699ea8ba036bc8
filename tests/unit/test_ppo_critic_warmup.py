"""`--critic-warmup-updates` (issue 33): the first updates of a run step the critic's head alone,
so the policy a stage starts from acts exactly as it did while its values are fitted; after
them every parameter trains, and a resumed run keeps counting from its start."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
import training_runs

from spsp_policy.ppo import Trainer, parse_args, train

TINY = replace(training_runs.TINY, total_env_steps=3 * 8 * 16)


def changed(before: dict[str, torch.Tensor], net: torch.nn.Module) -> set[str]:
    """The names of `net`'s parameters that differ from `before`."""
    return {name for name, p in net.named_parameters() if not torch.equal(p, before[name])}


def initial(args) -> dict[str, torch.Tensor]:
    """The parameters a run of `args` starts from (its seed's initialisation)."""
    return {n: p.detach().clone() for n, p in Trainer(args).net.named_parameters()}


@pytest.mark.parametrize("method", ["transfer", "spsp"])
def test_the_warm_up_steps_the_critic_head_alone_and_then_everything(
    tmp_path: Path, method: str
) -> None:
    args = replace(TINY, method=method, critic_warmup_updates=2, run_dir=str(tmp_path))
    start = initial(args)
    head = {f"critic.{name}" for name, _ in Trainer(args).net.critic.named_parameters()}
    warm = train(replace(args, stop_after_updates=2))
    assert changed(start, warm.net) == head
    after_warm_up = {n: p.detach().clone() for n, p in warm.net.named_parameters()}
    resumed = train(args)  # the third update: the warm-up is over, counted from the run's start
    assert resumed.update == 3
    assert changed(after_warm_up, resumed.net) - head  # the trunk and the actor train now


def test_without_a_warm_up_the_first_update_steps_everything(tmp_path: Path) -> None:
    args = replace(TINY, run_dir=str(tmp_path), stop_after_updates=1)
    start = initial(args)
    assert changed(start, train(args).net) - {"critic.weight", "critic.bias"}


def test_the_flag_parses_and_refuses_a_negative_count() -> None:
    assert parse_args(["--critic-warmup-updates", "5"]).critic_warmup_updates == 5
    with pytest.raises(SystemExit):
        parse_args(["--critic-warmup-updates", "-1"])
