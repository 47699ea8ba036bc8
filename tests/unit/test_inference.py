"""The traced batch-one encoder a policy node runs (spsp_policy.inference): the eager plain ops'
floats bit for bit, on observations it was not traced on, for every network kind; eager where
a trace fails."""

from __future__ import annotations

import warnings

import pytest
import torch

from spsp_policy import fused
from spsp_policy.deployment import RobotBrain
from spsp_policy.inference import TracedEncoder, traced_encoder
from spsp_policy.networks import NetworkConfig, build_network
from spsp_sim.observations import Observation, build_observations
from spsp_sim.tasks import make_task

# (method, config fields, task, robots): both networks, the variants that change the encoder,
# topological neighbourhoods with command memory, and a task with a second group (wolves)
CASES = [
    ("spsp", {}, "food", 6),
    ("transfer", {}, "food", 6),
    ("spsp-skip", {}, "wolves", 6),
    ("spsp-nomix", {}, "food", 5),
    ("spsp-rt", {}, "food", 12),
    ("transfer", {"command_memory": 2, "neighbours_k": 4}, "wolves", 9),
]


def observations(task: str, robots: int, k: int, seed: int) -> Observation:
    """One robot's observations (batch one, one row) of a random start, with random commands."""
    layout = make_task(task, robots)
    state = layout.sample(1, torch.Generator().manual_seed(seed))
    return build_observations(state, neighbours_k=k)


def own_rows(obs: Observation, commands: int, seed: int) -> list[Observation]:
    """Every agent's own row, with commands drawn for those of a network with memory."""
    gen = torch.Generator().manual_seed(seed)
    rows = []
    for i in range(obs.self_state.shape[1]):
        row = obs.map(lambda x, i=i: x[:, i : i + 1])
        if commands:
            row.commands = torch.randn(1, 1, 2 * commands, generator=gen)
        rows.append(row)
    return rows


@pytest.mark.parametrize(("method", "fields", "task", "robots"), CASES)
def test_traced_encoder_gives_the_eager_plain_ops_bit_for_bit(method, fields, task, robots):
    torch.manual_seed(3)
    net = build_network(NetworkConfig.for_method(method, hidden=32, **fields)).eval()
    k, memory = net.config.neighbours_k, net.config.command_memory
    encoder = TracedEncoder(net)
    first = own_rows(observations(task, robots, k, seed=0), memory, seed=0)
    encoder(first[0])  # traced on this one
    assert encoder.traced_layouts == 1
    for seed in (1, 2):
        for row in own_rows(observations(task, robots, k, seed), memory, seed):
            got = encoder(row)
            with torch.no_grad(), fused.plain_ops():
                want = net.encode(row)
            assert got.keys() == want.keys()
            for key in want:
                assert torch.equal(got[key], want[key]), (method, key)
            with torch.no_grad():  # and the fused kernels', to their rounding
                fast = net.encode(row)
            for key in want:
                torch.testing.assert_close(got[key], fast[key], rtol=1e-5, atol=1e-5)
    assert encoder.traced_layouts == 1  # one layout, traced once


def test_a_new_layout_gets_its_own_trace():
    torch.manual_seed(0)
    net = build_network(NetworkConfig.for_method("spsp", hidden=16)).eval()
    encoder = TracedEncoder(net)
    for robots in (3, 4, 3):
        row = own_rows(observations("food", robots, 0, seed=robots), 0, seed=0)[0]
        with torch.no_grad(), fused.plain_ops():
            want = net.encode(row)["message"]
        assert torch.equal(encoder(row)["message"], want)
    assert encoder.traced_layouts == 2


def test_plain_ops_turn_the_kernels_off_on_this_thread_only():
    x = torch.zeros(2)
    before = fused.available(x)
    with fused.plain_ops():
        assert not fused.available(x)
        with fused.plain_ops():
            assert not fused.available(x)
        assert not fused.available(x)
    assert fused.available(x) == before


def test_an_encoder_that_does_not_trace_runs_eager_with_a_warning(monkeypatch):
    torch.manual_seed(0)
    net = build_network(NetworkConfig.for_method("transfer", hidden=16)).eval()
    rows = own_rows(observations("food", 3, 0, seed=0), 0, seed=0)

    def refuse(*args, **kwargs):
        raise RuntimeError("cannot trace this")

    monkeypatch.setattr(torch.jit, "trace", refuse)
    encoder = TracedEncoder(net)
    with pytest.warns(UserWarning, match="could not be traced.*cannot trace this.*eager"):
        encoder(rows[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning, not one per tick
        for row in rows:
            with torch.no_grad():
                want = net.encode(row)["message"]
            assert torch.equal(encoder(row)["message"], want)
    assert encoder.traced_layouts == 0


def test_the_robots_of_a_process_share_one_encoder():
    net = build_network(NetworkConfig.for_method("spsp", hidden=16))
    brains = [RobotBrain(net, i, 0) for i in range(3)]
    assert all(b.encoder is traced_encoder(net) for b in brains)
    other = build_network(NetworkConfig.for_method("spsp", hidden=16))
    assert traced_encoder(other) is not traced_encoder(net)
