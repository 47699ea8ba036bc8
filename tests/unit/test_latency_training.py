"""Latency as a training option: the flags, an exact resume with it, the policy file's record of
it, and evaluation with a delay (seeded, and without one as before)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
from training_runs import TINY, straight_and_resumed

from spsp_policy.evaluate import EvalSpec, evaluate, run_episodes
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy, trained_latency
from spsp_policy.ppo import Args, parse_args, train
from spsp_sim.latency import LatencyConfig

LATENT = replace(
    TINY,
    delay_ticks=(0.0, 2.0),
    drop_vectors=0.2,
    pose_noise=0.005,
    velocity_noise=0.01,
    noop_action=True,
)
LATENCY_FIELDS = ("delay_ticks", "drop_vectors", "pose_noise", "velocity_noise")


def test_flags_parse_to_the_latency_fields() -> None:
    argv = ["--delay-ticks", "0", "2", "--drop-vectors", "0.1", "--pose-noise", "0.005"]
    args = parse_args([*argv, "--noop-action", "true"])
    assert args.delay_ticks == (0.0, 2.0) and args.drop_vectors == 0.1
    assert args.latency() == LatencyConfig((0.0, 2.0), 0.1, 0.005, 0.0)
    assert args.noop_action and not Args().noop_action
    assert not Args().latency().active
    with pytest.raises(ValueError, match="delay_ticks"):
        replace(TINY, delay_ticks=(1.0, 0.5))


@pytest.mark.parametrize("shards", [1, 2])
def test_training_with_latency_resumes_exactly(tmp_path: Path, shards: int) -> None:
    args = replace(LATENT, shards=shards)
    straight, resumed = straight_and_resumed(args, tmp_path)
    assert all(shard.env.latency is not None for shard in straight.shards)
    for a, b in zip(straight.shards, resumed.shards, strict=True):
        assert torch.equal(a.env.latency.queue, b.env.latency.queue)
        assert torch.equal(a.next_obs.adjacency, b.next_obs.adjacency)
        assert torch.equal(a.next_obs.self_state, b.next_obs.self_state)


def test_the_policy_file_records_what_it_was_trained_with(tmp_path: Path) -> None:
    trainer = train(replace(LATENT, total_env_steps=8 * 16, run_dir=str(tmp_path)))
    net, record = load_policy(tmp_path / "policy.safetensors")
    assert trained_latency(record) == LATENT.latency()
    assert net.config.num_actions == 5  # the zero-force action, trained beside the delay
    assert trainer.task.num_actions == 5
    result = evaluate(tmp_path / "policy.safetensors", EvalSpec("food", 2, episodes=4))
    assert result["trained_latency"] == LATENT.latency().record()


def test_a_file_without_latency_records_was_trained_without(tmp_path: Path) -> None:
    net = build_network(NetworkConfig(method="spsp", hidden=16))
    path = save_policy(tmp_path / "p.safetensors", net, {"task": {"name": "food", "n_agents": 3}})
    _, record = load_policy(path)
    assert trained_latency(record) == LatencyConfig() and not trained_latency(record).active
    old = {"training": {"args": {"method": "spsp", "n_agents": 3}}}  # trained before latency
    assert trained_latency(old) == LatencyConfig()
    result = evaluate(path, EvalSpec("food", 3, episodes=4))
    assert "trained_latency" not in result


def test_evaluation_with_a_delay_is_seeded_and_without_one_unchanged() -> None:
    net = build_network(NetworkConfig(method="transfer", hidden=16))
    plain = EvalSpec("food", 3, episodes=20, num_envs=10, seed=5)
    later = (*LATENCY_FIELDS, "max_steps", "neighbours_k")  # fields newer than the records
    without = {k: v for k, v in plain.__dict__.items() if k not in later}
    assert plain.record() == without  # as results recorded specs before these fields
    delayed = replace(plain, delay_ticks=(1.0, 1.0), pose_noise=0.005)
    assert EvalSpec(**delayed.record()) == delayed  # results' specs read back
    assert delayed.record()["delay_ticks"] == [1.0, 1.0]
    torch.manual_seed(0)
    first = run_episodes(net, delayed)
    assert run_episodes(net, delayed) == first
    assert run_episodes(net, replace(plain, delay_ticks=(0.0, 0.0))) == run_episodes(net, plain)
    assert run_episodes(net, plain) != first
    with pytest.raises(ValueError, match="mpe backend only"):
        replace(plain, backend="pymunk", delay_ticks=(1.0, 1.0))


def test_init_from_a_four_action_policy_adds_the_zero_force_action() -> None:
    """--noop-action --init-from a shipped (four-action) policy: the moves' logits are the
    loaded policy's, the new action starts near zero; any other difference is refused."""
    from spsp_policy.networks import NetworkConfig, build_network
    from spsp_policy.ppo.train import load_weights_into
    from spsp_sim import constants as C
    from spsp_sim.observations import build_observations
    from spsp_sim.tasks import make_task

    torch.manual_seed(0)
    loaded = build_network(NetworkConfig.for_method("spsp-skip", hidden=32))
    grown = build_network(
        NetworkConfig.for_method("spsp-skip", hidden=32, num_actions=C.NUM_ACTIONS_WITH_NOOP)
    )
    load_weights_into(grown, loaded, "four.safetensors")
    obs = build_observations(make_task("food", 4).sample(3, torch.Generator().manual_seed(1)))
    with torch.no_grad():
        before, after = loaded(obs).logits, grown(obs).logits
    assert after.shape[-1] == C.NUM_ACTIONS_WITH_NOOP
    torch.testing.assert_close(after[..., : C.NUM_ACTIONS], before, rtol=0, atol=0)
    assert after[..., C.NUM_ACTIONS].abs().max() < before.abs().max()
    other = build_network(NetworkConfig.for_method("spsp-skip", hidden=16))
    with pytest.raises(ValueError, match="differs from this run's"):
        load_weights_into(grown, other, "small.safetensors")


def test_spsp_rt_is_spsp_skip_on_k_nearest_and_starts_from_its_weights() -> None:
    """The deployment method: spsp-skip's network with K = 8 and a command memory of 2; an
    spsp-skip policy (all neighbours, no memory) starts an spsp-rt run with the same outputs
    wherever n <= K, whatever the remembered commands, and a network of another kind is
    refused."""
    from spsp_policy.networks import NetworkConfig, build_network
    from spsp_policy.ppo.train import load_weights_into
    from spsp_sim import constants as C
    from spsp_sim.observations import build_observations
    from spsp_sim.tasks import make_task

    torch.manual_seed(0)
    skip = build_network(NetworkConfig.for_method("spsp-skip", hidden=32))
    rt = build_network(NetworkConfig.for_method("spsp-rt", hidden=32))
    assert rt.config.neighbours_k == 8 and rt.config.semantic_skip
    assert rt.config.command_memory == 2
    load_weights_into(rt, skip, "skip.safetensors")
    state = make_task("food", 6).sample(4, torch.Generator().manual_seed(2))
    gen = torch.Generator().manual_seed(3)  # any commands, none sent included
    commands = torch.randint(C.NO_COMMAND, C.NUM_ACTIONS, (4, 6, 2), generator=gen)
    with torch.no_grad():
        dense = skip(build_observations(state))
        nearest = rt(build_observations(state, neighbours_k=8, commands=commands))
    assert nearest.logits.abs().sum() > 0 and (commands == C.NO_COMMAND).any()
    assert torch.equal(dense.logits, nearest.logits) and torch.equal(dense.value, nearest.value)
    with pytest.raises(ValueError, match="differs from this run's"):
        load_weights_into(rt, build_network(NetworkConfig.for_method("spsp", hidden=32)), "x")
