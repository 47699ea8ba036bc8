"""PPO's arithmetic against numbers worked out by hand, and the command line's --help.

The expected values are written out, not recomputed with the formula under test; the working is
in the comments.
"""

from __future__ import annotations

import dataclasses
import re

import pytest
import torch
from torch.testing import assert_close

from spsp_policy.ppo import Args, gae, log_prob_entropy, main, parse_args, ppo_loss


def test_gae_matches_hand_computed_values() -> None:
    # 3 steps, 2 environments, 1 agent each; gamma 0.5, lambda 0.8, so gamma * lambda = 0.4.
    # with m_t = 1 - done_{t+1} (done_3 = next_done, V_3 = next_value):
    #   delta_t = r_t + gamma m_t V_{t+1} - V_t,   A_t = delta_t + 0.4 m_t A_{t+1}
    # env 0, no episode end, bootstrapped by V = 8 after the last step:
    #   t=2: delta = 2 + 0.5*8 - 4 = 2                 A = 2
    #   t=1: delta = 0 + 0.5*4 - 2 = 0                 A = 0 + 0.4*2 = 0.8
    #   t=0: delta = 1 + 0.5*2 - 1 = 1                 A = 1 + 0.4*0.8 = 1.32
    # env 1, an episode ends after step 0 (dones[1]) and another after step 2 (next_done), so
    # neither its V_1 nor the bootstrap value 8 may leak back:
    #   t=2: delta = 2 + 0 - 4 = -2                    A = -2
    #   t=1: delta = 1 + 0.5*4 - 2 = 1                 A = 1 + 0.4*(-2) = 0.2
    #   t=0: delta = 3 + 0 - 2 = 1                     A = 1 + 0 = 1
    rewards = torch.tensor([[1.0, 3.0], [0.0, 1.0], [2.0, 2.0]])[..., None]
    values = torch.tensor([[1.0, 2.0], [2.0, 2.0], [4.0, 4.0]])[..., None]
    dones = torch.tensor([[False, False], [False, True], [False, False]])
    next_value = torch.tensor([[8.0], [8.0]])
    next_done = torch.tensor([False, True])
    advantages, returns = gae(rewards, values, dones, next_value, next_done, gamma=0.5, lam=0.8)
    assert_close(advantages, torch.tensor([[1.32, 1.0], [0.8, 0.2], [2.0, -2.0]])[..., None])
    # returns = advantages + values
    assert_close(returns, torch.tensor([[2.32, 3.0], [2.8, 2.2], [6.0, 2.0]])[..., None])


# One minibatch row of 5 agent slots, the last one padding (mask 0) with outlandish values that
# must count for nothing. clip_coef 0.2, so the ratio is clipped to [0.8, 1.2].
MASK = torch.tensor([[1.0, 1.0, 1.0, 1.0, 0.0]])
# raw advantages [-2, 2, 2, 2]: mean 1, deviations [-3, 1, 1, 1], unbiased variance 12/3 = 4,
# std 2, so normalized to [-1.5, 0.5, 0.5, 0.5]
ADVANTAGES = torch.tensor([[-2.0, 2.0, 2.0, 2.0, 100.0]])
RATIOS = torch.tensor([[0.5, 1.5, 1.1, 0.5, 20.0]])
ENTROPY = torch.tensor([[1.0, 2.0, 3.0, 2.0, 50.0]])  # mean over the real agents: 2
OLD_VALUES = torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.0]])
VALUES = torch.tensor([[1.5, 1.1, -1.0, 0.0, 10.0]])
RETURNS = torch.tensor([[2.0, 2.0, 0.0, 1.0, -10.0]])


def loss_of(**overrides):
    kwargs = dict(
        logp=RATIOS.log(),
        entropy=ENTROPY,
        old_logp=torch.zeros_like(RATIOS),
        advantages=ADVANTAGES,
        values=VALUES,
        old_values=OLD_VALUES,
        returns=RETURNS,
        mask=MASK,
        semantic_loss=torch.tensor(3.0),
        clip_coef=0.2,
        clip_value=True,
        vf_coef=0.5,
        pi_coef=2.0,
        ent_coef=0.1,
        ds_coef=0.3,
    )
    return ppo_loss(**{**kwargs, **overrides})


def test_ppo_policy_loss_clips_only_where_the_clip_binds() -> None:
    # per agent max(-A r, -A clip(r, 0.8, 1.2)):
    #   A = -1.5, r = 0.5: max(0.75, 1.2)   = 1.2    clipped (r below 0.8, A < 0)
    #   A =  0.5, r = 1.5: max(-0.75, -0.6) = -0.6   clipped (r above 1.2, A > 0)
    #   A =  0.5, r = 1.1: max(-0.55, -0.55) = -0.55 inside the clip range
    #   A =  0.5, r = 0.5: max(-0.25, -0.4) = -0.25  outside it, but the clip does not bind
    # mean: (1.2 - 0.6 - 0.55 - 0.25) / 4 = -0.05
    loss = loss_of()
    assert_close(loss.policy, torch.tensor(-0.05))
    # |r - 1| > 0.2 for r = 0.5, 1.5, 0.5: 3 of 4
    assert_close(loss.clipfrac, torch.tensor(0.75))
    # mean of (r - 1) - ln r: (2 * 0.19314718 + 0.09453489 + 0.00468982) / 4
    assert_close(loss.approx_kl, torch.tensor(0.12137977))


def test_ppo_value_loss_clipped_and_unclipped() -> None:
    # clipped value: old + clamp(v - old, -0.2, 0.2) = [1.2, 1.1, -0.2, 0.0]
    # (v - R)^2 = [0.25, 0.81, 1, 1]; (v_clipped - R)^2 = [0.64, 0.81, 0.04, 1]
    # clipped: 0.5 * mean(max) = 0.5 * (0.64 + 0.81 + 1 + 1) / 4 = 0.43125
    assert_close(loss_of().value, torch.tensor(0.43125))
    # unclipped: 0.5 * (0.25 + 0.81 + 1 + 1) / 4 = 0.3825
    assert_close(loss_of(clip_value=False).value, torch.tensor(0.3825))


def test_ppo_total_loss_is_eq5() -> None:
    # vf 0.5 * 0.43125 + pi 2 * (-0.05) - ent 0.1 * 2 + ds 0.3 * 3
    #   = 0.215625 - 0.1 - 0.2 + 0.9 = 0.815625
    loss = loss_of()
    assert_close(loss.entropy, torch.tensor(2.0))
    assert_close(loss.total, torch.tensor(0.815625))
    # the semantic loss enters with its weight only: 0.815625 - 0.3 * 3 = -0.084375
    assert_close(loss_of(ds_coef=0.0).total, torch.tensor(-0.084375))


def test_log_prob_and_entropy_of_a_uniform_policy() -> None:
    # 4 equally likely actions: log p = -ln 4, entropy = ln 4 = 1.3862944
    logp, entropy = log_prob_entropy(torch.zeros(2, 3, 4), torch.tensor([[0, 1, 2], [3, 0, 1]]))
    assert_close(logp, torch.full((2, 3), -1.3862944))
    assert_close(entropy, torch.full((2, 3), 1.3862944))


def test_help_lists_every_flag(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping inside a help text
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--resume RUN_DIR continue the run in RUN_DIR" in text
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        entry = re.escape(f"{f.metadata['help']} (default: {f.default})")
        # MIN MAX: two; N [N ...]: one or more
        assert re.search(rf"{flag}( [A-Z_]+| \[[A-Z_]+ \.\.\.\])+ {entry}", text), flag


def test_flags_parse_to_args() -> None:
    argv = ["--n-agents", "6", "--anneal-lr", "false", "--init-from", "p.safetensors"]
    expected = dataclasses.replace(Args(), n_agents=6, anneal_lr=False, init_from="p.safetensors")
    assert parse_args(argv) == expected


def test_resume_refuses_other_flags(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        parse_args(["--resume", "runs/x", "--gamma", "0.9"])
    assert exit_.value.code == 2
    assert "drop --gamma" in capsys.readouterr().err
