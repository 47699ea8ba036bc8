"""SPSP and TRANSFER: shapes and masks for variable n, permutation invariance, the VAE loss."""

from __future__ import annotations

import pytest
import torch

from spsp_policy.networks import METHODS as ALL_METHODS
from spsp_policy.networks import NetworkConfig, SPSPNetwork, build_network, vae_loss
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import Observation
from spsp_sim.tasks import FoodCollection, WolvesPredation

METHODS = sorted(ALL_METHODS)  # the paper's two networks and the SPSP variants


def small(method: str) -> NetworkConfig:
    return NetworkConfig.for_method(method, hidden=32)


def observe(net, task, num_envs: int, seed: int) -> Observation:
    """The env's observations as `net` reads them: with its command memory, after two steps
    of random actions so that the commands are not all none (a net without memory: at reset)."""
    env = BatchedSwarmEnv(
        task, num_envs=num_envs, seed=seed, command_memory=net.config.command_memory
    )
    obs = env.observe()
    gen = torch.Generator().manual_seed(seed)
    for _ in range(2 if net.config.command_memory else 0):
        shape = obs.agent_mask.shape
        obs = env.step(torch.randint(0, task.num_actions, shape, generator=gen)).observation
    return obs


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    "task",
    [FoodCollection((2, 6)), WolvesPredation((2, 5), (1, 2), (0, 2))],
    ids=["food", "wolves"],
)
def test_shapes_for_variable_counts(method: str, task) -> None:
    torch.manual_seed(0)
    net = build_network(small(method))
    obs = observe(net, task, 16, 3)
    out = net(obs, with_semantic_loss=True)
    n = obs.agent_mask.shape[1]
    assert out.logits.shape == (16, n, 4) and out.value.shape == (16, n)
    assert out.message.shape == (16, n, 32)
    assert torch.isfinite(out.logits).all() and torch.isfinite(out.semantic_loss)


def _permute_entities(
    obs: Observation, perm: torch.Tensor, agent_perm: torch.Tensor
) -> Observation:
    """Relabel phi3 entities by `perm` and agents (phi1 slots, adjacency) by `agent_perm`."""
    fields = {
        "self_state": obs.self_state[:, agent_perm],
        "homogeneous": obs.homogeneous[:, agent_perm][:, :, agent_perm],
        "homogeneous_mask": obs.homogeneous_mask[:, agent_perm][:, :, agent_perm],
        "heterogeneous": obs.heterogeneous[:, agent_perm],
        "heterogeneous_mask": obs.heterogeneous_mask[:, agent_perm],
        "non_agent": obs.non_agent[:, agent_perm][:, :, perm],
        "non_agent_mask": obs.non_agent_mask[:, agent_perm][:, :, perm],
        "adjacency": obs.adjacency[:, agent_perm][:, :, agent_perm],
        "neighbours": obs.neighbours,  # all agents (dense): slot j stays agent j
        "agent_mask": obs.agent_mask[:, agent_perm],
        "commands": obs.commands[:, agent_perm],
    }
    return Observation(**fields)


@pytest.mark.parametrize("method", METHODS)
def test_policy_is_invariant_to_permuting_neighbours(method: str) -> None:
    torch.manual_seed(1)
    net = build_network(small(method)).eval()
    obs = observe(net, FoodCollection(5), 8, 0)
    perm, agent_perm = torch.tensor([3, 0, 4, 1, 2]), torch.tensor([2, 4, 0, 1, 3])
    base = net(obs)
    moved = net(_permute_entities(obs, perm, agent_perm))
    assert torch.allclose(moved.logits, base.logits[:, agent_perm], atol=1e-5)
    assert torch.allclose(moved.value, base.value[:, agent_perm], atol=1e-5)


@pytest.mark.parametrize("method", METHODS)
def test_agents_that_see_each_other_can_act_differently(method: str) -> None:
    """A GAT without the agent's own term ranks neighbours alike for every agent, so a fully
    connected swarm gets one h_c and identical actions (what sank SPSP's first training run)."""
    torch.manual_seed(2)
    net = build_network(small(method)).eval()
    obs = observe(net, FoodCollection(3), 8, 4)
    obs = Observation(**{**vars(obs), "adjacency": torch.ones_like(obs.adjacency)})
    with torch.no_grad():
        h = net.interact_batched(net.encode(obs)["message"], obs.adjacency)  # what heads read
    gap = (h[:, 0] - h[:, 1]).norm(dim=-1) / h[:, 0].norm(dim=-1)
    assert (gap > 0.05).all(), gap


@pytest.mark.parametrize("method", METHODS)
def test_masked_entities_do_not_matter(method: str) -> None:
    torch.manual_seed(2)
    net = build_network(small(method)).eval()
    obs = observe(net, FoodCollection(4), 4, 1)
    obs.non_agent_mask[:, :, -1] = False
    noisy = obs.map(torch.clone)
    noisy.non_agent[:, :, -1] = torch.randn_like(noisy.non_agent[:, :, -1]) * 100
    assert torch.allclose(net(obs).logits, net(noisy).logits, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_distributed_rounds_equal_the_batched_forward(method: str) -> None:
    """What a robot computes from its neighbours' messages equals the batched forward."""
    torch.manual_seed(3)
    net = build_network(small(method)).eval()
    obs = observe(net, FoodCollection(4), 2, 2)
    h = net.encode(obs)["message"]
    for round_ in range(net.interaction_rounds):
        nxt = torch.empty_like(h)
        for i in range(h.shape[1]):
            nxt[:, i] = net.interact(h[:, i], h, obs.adjacency[:, i], round_)
        h = nxt
    logits, value = net.heads(h)
    out = net(obs)
    assert torch.allclose(logits, out.logits, atol=1e-5) and torch.allclose(
        value, out.value, atol=1e-5
    )


def test_vae_loss_on_a_known_case() -> None:
    net = SPSPNetwork(NetworkConfig(method="spsp", hidden=16, factors=2, decoder_hidden=4))
    for p in net.decoder.parameters():
        torch.nn.init.zeros_(p)
    torch.nn.init.zeros_(net.reconstruct.weight)
    torch.nn.init.constant_(net.reconstruct.bias, 0.5)  # decoder outputs 0.5 everywhere
    mu = torch.tensor([[1.0, 0.0]])
    logvar = torch.tensor([[0.0, 2.0]])
    target = torch.tensor([[[1.5, 0.5, 0.5, 0.5, 0.5], [9.0, 9.0, 9.0, 9.0, 9.0]]])
    mask = torch.tensor([[True, False]])
    loss = vae_loss(net, mu, mu, logvar, target, mask)
    l1 = 1.0 / 5  # one feature off by 1, over the 5 features of the one entity present
    kl = -0.5 * ((1 + 0 - 1 - 1) + (1 + 2 - 0 - torch.e**2))
    assert loss.item() == pytest.approx(l1 + 4.0 * kl, rel=1e-6)


def test_variants_change_what_they_name_and_nothing_else() -> None:
    paper = build_network(small("spsp"))
    params = {name: p.shape for name, p in paper.named_parameters()}
    k32 = {name: p.shape for name, p in build_network(small("spsp-k32")).named_parameters()}
    assert k32["mu.weight"] == (32, 32) and k32["fuse.weight"] == (32, 64)
    assert params["mu.weight"] == (8, 32) and params["fuse.weight"] == (32, 16)
    nomix = {name for name, _ in build_network(small("spsp-nomix")).named_parameters()}
    assert not any(n.startswith(("hgat_mixture", "mixture")) for n in nomix)
    assert nomix | {n for n in params if n.startswith(("hgat_mixture", "mixture"))} == set(params)
    skip = {name: p.shape for name, p in build_network(small("spsp-skip")).named_parameters()}
    assert skip.keys() - params.keys() == {"skip.weight"} and skip["skip.weight"] == (32, 32)


def test_the_skip_carries_perception_past_the_factors() -> None:
    torch.manual_seed(0)
    obs = BatchedSwarmEnv(FoodCollection(3), num_envs=4, seed=0).observe()
    net = build_network(small("spsp-skip"))
    base = net.encode(obs)["message"]
    with torch.no_grad():
        net.skip.weight.zero_()
    assert not torch.allclose(base, net.encode(obs)["message"])
    # with the skip at zero, h_o is the paper's ReLU(FC([Z_d, Z_m]))
    paper = build_network(small("spsp"))
    paper.load_state_dict({k: v for k, v in net.state_dict().items() if k != "skip.weight"})
    torch.testing.assert_close(paper.encode(obs)["message"], net.encode(obs)["message"])


def test_a_config_that_contradicts_its_method_is_refused() -> None:
    with pytest.raises(ValueError, match="spsp-k32"):
        build_network(NetworkConfig(method="spsp-k32", hidden=32))  # factors left at 8
    with pytest.raises(ValueError, match="unknown method"):
        NetworkConfig.for_method("spsp-k64", hidden=32)
