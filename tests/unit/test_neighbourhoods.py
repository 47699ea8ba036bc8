"""Topological neighbourhoods (NetworkConfig.neighbours_k = K): K >= n is exactly K = all, the K
slots are the K nearest in every backend, the gathered interaction is the dense one on the K
nearest, and K travels in the policy file to evaluation and deployment."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import pytest
import torch
from sim_scenes import food_scene, wolves_scene

from spsp_policy import fused
from spsp_policy.deployment import RobotBrain, swarm_rollout_actions
from spsp_policy.evaluate import EvalSpec, run_episodes
from spsp_policy.networks import NetworkConfig, SwarmPolicy, build_network
from spsp_policy.policy_io import config_path, load_policy, save_policy
from spsp_policy.ppo import Trainer, parse_args, train
from spsp_policy.ppo.args import POLICY
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import Observation, build_observations
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.tasks import FoodCollection, make_task

ROOT = Path(__file__).resolve().parents[2]
METHODS = ["spsp", "transfer", "spsp-skip"]


def same_weights(method: str, num_actions: int, k: int, like: SwarmPolicy) -> SwarmPolicy:
    net = build_network(NetworkConfig.for_method(method, num_actions=num_actions, neighbours_k=k))
    net.load_state_dict(like.state_dict())
    return net.eval()


def outputs(net: SwarmPolicy, obs: Observation) -> tuple[torch.Tensor, ...]:
    torch.manual_seed(0)  # the semantic loss samples z
    with torch.no_grad():
        out = net(obs, with_semantic_loss=True)
    return out.logits, out.value, out.semantic_loss


def assert_same_observations(a: Observation, b: Observation) -> None:
    for f in fields(Observation):
        assert torch.equal(getattr(a, f.name), getattr(b, f.name)), f.name


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [3, 7, 12])
@pytest.mark.parametrize("task_name", ["food", "wolves"])
def test_k_at_least_n_is_bit_for_bit_all(method: str, n: int, task_name: str) -> None:
    """K = n and K > n give the observations and the outputs of K = 0, to the last bit."""
    task = make_task(task_name, n, max(1, n // 3), 2)
    torch.manual_seed(4)
    base = build_network(NetworkConfig.for_method(method, num_actions=task.num_actions)).eval()
    obs = BatchedSwarmEnv(task, num_envs=8, seed=n).observe()
    want = outputs(base, obs)
    for k in (n, n + 3):
        got_obs = BatchedSwarmEnv(task, num_envs=8, seed=n, neighbours_k=k).observe()
        assert_same_observations(got_obs, obs)
        got = outputs(same_weights(method, task.num_actions, k, base), got_obs)
        for g, w in zip(got, want, strict=True):
            assert torch.equal(g, w)


@pytest.mark.parametrize(
    "name", ["spsp-food-24", "transfer-food-12", "spsp-skip-wolves-9-3", "transfer-wolves-6-2"]
)
def test_shipped_policies_read_as_all_and_k_at_least_n_changes_nothing(name: str) -> None:
    net, record = load_policy(ROOT / "weights" / f"{name}.safetensors")
    assert "neighbours_k" not in json.loads(config_path(ROOT / "weights" / name).read_text())
    assert net.config.neighbours_k == 0
    t = record["task"]
    n = t["n_agents"]
    task = make_task(t["name"], n, t.get("n_sheep", 1), t.get("n_obstacles", 2))
    obs = BatchedSwarmEnv(task, num_envs=6, seed=2).observe()
    wide = BatchedSwarmEnv(task, num_envs=6, seed=2, neighbours_k=n + 1).observe()
    with torch.no_grad():
        want = net(obs)
        got = same_weights(net.config.method, task.num_actions, n + 1, net)(wide)
    assert torch.equal(got.logits, want.logits) and torch.equal(got.value, want.value)


def scattered(obs: Observation) -> torch.Tensor:
    """The K-slot interaction as the [B, n, n] adjacency of the dense form."""
    n = obs.agent_mask.shape[1]
    dense = torch.zeros(*obs.adjacency.shape[:2], n, dtype=torch.bool)
    return dense.scatter(-1, obs.neighbours, obs.adjacency)


@pytest.mark.parametrize("method", METHODS)
def test_gathered_interaction_is_the_dense_one_on_the_k_nearest(method: str) -> None:
    torch.manual_seed(1)
    net = build_network(NetworkConfig.for_method(method, hidden=32, neighbours_k=4)).double()
    obs = BatchedSwarmEnv(FoodCollection((6, 10)), num_envs=8, seed=5, neighbours_k=4).observe()
    obs = obs.map(lambda t: t.double() if t.is_floating_point() else t)
    assert obs.adjacency.shape[-1] == 4 and not obs.dense
    h = net.encode(obs)["message"]
    gathered = net.interact_batched(h, obs.adjacency, obs.neighbours)
    dense = net.interact_batched(h, scattered(obs))
    torch.testing.assert_close(gathered, dense, rtol=1e-12, atol=1e-12)
    # and against the per-agent rounds, with the base class's gathered keys
    generic = SwarmPolicy.interact_batched(net, h, obs.adjacency, obs.neighbours)
    torch.testing.assert_close(generic, dense, rtol=1e-12, atol=1e-12)
    gathered.sum().backward()  # the gather is differentiable


@pytest.mark.skipif(fused.library() is None, reason="no C compiler: no fused path")
@pytest.mark.parametrize("method", METHODS)
def test_fused_kernels_and_the_decoder_on_k_slots(
    method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The fused entity attention and decoder L1 read the K slots as any entity tensor: the same
    outputs, semantic loss and gradients as the plain PyTorch path."""
    torch.manual_seed(0)
    net = build_network(NetworkConfig.for_method(method, hidden=32, neighbours_k=3)).double()
    task = make_task("wolves", (4, 7), (1, 5), (0, 4))
    obs = BatchedSwarmEnv(task, num_envs=12, seed=3, neighbours_k=3).observe()
    assert max(e.shape[-2] for e, _ in obs.groups()) == 3
    obs = obs.map(lambda t: t.double() if t.is_floating_point() else t)
    results = []
    for flag in ("1", "0"):
        monkeypatch.setenv("SPSP_FUSED", flag)
        net.zero_grad()
        torch.manual_seed(5)
        out = net(obs, with_semantic_loss=True)
        (out.logits.sin().sum() + out.value.sum() + out.semantic_loss).backward()
        grads = [p.grad.clone() for p in net.parameters() if p.grad is not None]
        results.append([out.logits, out.value, out.semantic_loss, *grads])
    for got, want in zip(*results, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def test_k_nearest_slots_hand_checked_in_both_backends() -> None:
    # sheep on a line; 1 and 2 are equally far from 0 (the lower index wins the tie)
    sheep = [(0.0, 0.0), (0.3, 0.0), (-0.3, 0.0), (0.0, 0.5), (0.9, 0.9)]
    food = [(0.1, 0.0), (-0.95, -0.95), (0.0, -0.2), (0.9, -0.9), (-0.4, 0.4)]
    state = food_scene(sheep, food)
    obs = build_observations(state, neighbours_k=3)
    assert obs.homogeneous.shape == (1, 5, 3, 5) and obs.non_agent.shape == (1, 5, 3, 5)
    # sheep 0: itself, 1 (0.3), 2 (0.3, tie: 1 first, then 2; 3 at 0.5 left out); slot order
    assert obs.neighbours[0, 0].tolist() == [0, 1, 2] and obs.adjacency[0, 0].all()
    assert torch.allclose(
        obs.homogeneous[0, 0, :, :2], torch.tensor([[0, 0], [0.3, 0], [-0.3, 0]])
    )
    # its foods: 0 (0.1), 2 (0.2), 4 (0.57); 1 (1.34) and 3 (1.27) are in D_O but farther
    assert torch.allclose(
        obs.non_agent[0, 0, :, :2], torch.tensor([[0.1, 0.0], [0.0, -0.2], [-0.4, 0.4]])
    )
    # sheep 4 at (0.9, 0.9): itself, 3 (0.98) and 1 (1.08); 0 (1.27) is in D_O but farther
    assert obs.neighbours[0, 4].tolist() == [1, 3, 4] and obs.homogeneous_mask[0, 4].all()
    assert torch.allclose(
        obs.homogeneous[0, 4, :, :2], torch.tensor([[-0.6, -0.9], [-0.9, -0.4], [0.0, 0.0]])
    )
    # the tie at the edge: with K = 2, sheep 0 keeps itself and 1, the lower index of the tie
    assert build_observations(state, neighbours_k=2).neighbours[0, 0].tolist() == [0, 1]
    # a robot on top of another still has itself in its one slot (self is always linked)
    stacked = state.clone()
    stacked.pos[0, 1] = stacked.pos[0, 0]
    alone = build_observations(stacked, neighbours_k=1)
    assert alone.neighbours[0, :2, 0].tolist() == [0, 1]
    assert not alone.homogeneous[0, :2, 0, :4].any() and alone.homogeneous_mask[0, :2].all()
    env = BatchedSwarmEnv(FoodCollection(5), num_envs=1, neighbours_k=3)
    env.state = state.clone()
    assert_same_observations(env.observe(), obs)
    world = PymunkSwarmWorld(FoodCollection(5), neighbours_k=3)
    world.reset(state)
    assert_same_observations(world.observe(), obs)


def test_k_nearest_of_the_other_groups_and_masks_beyond_range() -> None:
    # wolf 0: prey 1 (0.2) and 0 (0.5), not 3 (1.27) or 2 (1.41); obstacles 2 (0.3) and 1 (0.5)
    wolves = [(0.0, 0.0), (-0.8, -0.8)]
    prey = [(0.5, 0.0), (0.0, 0.2), (1.0, -1.0), (-0.9, 0.9)]
    state = wolves_scene(wolves, prey, [(0.4, 0.4), (-0.5, 0.0), (0.0, -0.3)])
    obs = build_observations(state, neighbours_k=2)
    assert obs.heterogeneous.shape == (1, 2, 2, 5)
    assert torch.allclose(obs.heterogeneous[0, 0, :, :2], torch.tensor([[0.5, 0.0], [0.0, 0.2]]))
    assert torch.allclose(obs.non_agent[0, 0, :, :2], torch.tensor([[-0.5, 0.0], [0.0, -0.3]]))
    # wolf 1 at (-0.8, -0.8) sees prey 1 (1.28) alone: 0 (1.53), 2 (1.81), 3 (1.70) are beyond
    # D_O; its second slot is filled with the lowest index out of sight, masked and zeroed
    assert obs.heterogeneous_mask[0, 1].tolist() == [False, True]
    assert not obs.heterogeneous[0, 1, 0].any()


def test_deployment_perceives_the_batched_rows_and_talks_to_k_minus_1() -> None:
    torch.manual_seed(3)
    k, n = 4, 9
    task = FoodCollection(n)
    env = BatchedSwarmEnv(task, num_envs=1, seed=8, neighbours_k=k)
    obs = env.observe()
    for method in METHODS:
        net = build_network(NetworkConfig.for_method(method, hidden=32, neighbours_k=k)).eval()
        slot_ids = list(range(100, 100 + n))
        brains = {rid: RobotBrain(net, rid, 0) for rid in slot_ids}
        for slot, rid in enumerate(slot_ids):
            p = brains[rid].perceive(env.state, slot_ids)
            assert p is not None and p.slot == slot
            assert_same_observations(p.observation, obs)
            assert 1 <= len(p.neighbours) <= k - 1
            linked = obs.neighbours[0, slot][obs.adjacency[0, slot]].tolist()
            assert p.neighbours == sorted(slot_ids[j] for j in linked if j != slot)
        with torch.no_grad():
            batched = net(obs).logits[0].argmax(-1).tolist()
        actions = swarm_rollout_actions(brains, env.state, slot_ids)
        assert [actions[rid] for rid in slot_ids] == batched, method


def test_networks_refuse_observations_wider_than_their_k() -> None:
    net = build_network(NetworkConfig.for_method("transfer", hidden=16, neighbours_k=3))
    obs = BatchedSwarmEnv(FoodCollection(5), num_envs=2).observe()
    with pytest.raises(ValueError, match="neighbours_k=3"):
        net(obs)
    with pytest.raises(ValueError, match=">= 0"):
        NetworkConfig(method="spsp", neighbours_k=-1)


def test_the_policy_file_records_k_and_a_file_without_it_means_all(tmp_path: Path) -> None:
    net = build_network(NetworkConfig.for_method("spsp", hidden=16, neighbours_k=7))
    path = save_policy(tmp_path / "k.safetensors", net, {"task": {"name": "food", "n_agents": 3}})
    assert json.loads(config_path(path).read_text())["network"]["neighbours_k"] == 7
    loaded, _ = load_policy(path)
    assert loaded.config == net.config and loaded.config.neighbours_k == 7
    record = json.loads(config_path(path).read_text())
    del record["network"]["neighbours_k"]  # as every file written before K existed
    config_path(path).write_text(json.dumps(record))
    assert load_policy(path)[0].config.neighbours_k == 0


@pytest.mark.parametrize("backend", ["mpe", "pymunk"])
def test_evaluation_builds_observations_with_the_policys_k(backend: str) -> None:
    net = build_network(NetworkConfig.for_method("transfer", hidden=16, neighbours_k=3)).eval()
    spec = EvalSpec(task="food", n_agents=5, episodes=2, num_envs=2, backend=backend)
    records = run_episodes(net, spec)  # the network refuses wider observations
    assert len(records) == 2


def test_training_with_k_uses_it_in_the_simulator_and_saves_it(tmp_path: Path) -> None:
    args = parse_args(["--neighbours-k", "3", "--method", "spsp", "--task", "wolves"])
    args = replace(
        args,
        n_agents=6,
        n_sheep=2,
        hidden=16,
        num_envs=4,
        num_steps=8,
        num_minibatches=2,
        update_epochs=1,
        progress=False,
        tensorboard=False,
        total_env_steps=32,
        run_dir=str(tmp_path),
    )
    trainer = train(args)  # one update
    obs = trainer.shards[0].next_obs
    assert [e.shape[-2] for e, _ in obs.groups()] == [3, 2, 2] and obs.adjacency.shape[-1] == 3
    net, record = load_policy(tmp_path / POLICY)
    assert net.config.neighbours_k == 3 and record["training"]["args"]["neighbours_k"] == 3


def test_spsp_rt_runs_on_8_unless_a_run_gives_its_k(tmp_path: Path) -> None:
    """spsp-rt's K is a default (8), not fixed by the method: `--neighbours-k` sets it for a
    run's network and envs, its file records it, loads back with it, and a K = 8 file starts a
    run with another K (K sets no parameter); every other method's default stays all."""
    assert NetworkConfig.for_method("spsp-rt").neighbours_k == 8
    assert NetworkConfig.for_method("spsp-rt", neighbours_k=None).neighbours_k == 8
    assert NetworkConfig.for_method("spsp-skip", neighbours_k=None).neighbours_k == 0
    eight = build_network(NetworkConfig.for_method("spsp-rt", hidden=16))
    start = save_policy(tmp_path / "k8.safetensors", eight, {"task": {"name": "food"}})
    for flags, k in (([], 8), (["--neighbours-k", "12"], 12)):
        args = parse_args(["--method", "spsp-rt", "--hidden", "16", "--n-agents", "14", *flags])
        trainer = Trainer(
            replace(args, num_envs=2, progress=False, tensorboard=False, init_from=str(start))
        )
        assert trainer.net.config.neighbours_k == k
        obs = trainer.shards[0].next_obs
        assert obs.adjacency.shape[-1] == k, obs.adjacency.shape
        path = save_policy(tmp_path / f"k{k}-out.safetensors", trainer.net, {})
        assert load_policy(path)[0].config.neighbours_k == k
