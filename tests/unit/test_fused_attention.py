"""The fused C kernels (spsp_policy.fused) against plain PyTorch: forward and every gradient.

Random masked inputs with rows that see nothing, no entities, one entity and odd sizes (vector
tails); float64 for tight comparisons and gradcheck, float32 at the training shapes, with one
and two threads. Then both networks, fused against the reference path (SPSP_FUSED=0), and the
shipped policies, which must behave the same on either path.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from spsp_policy import fused
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.observations import Observation
from spsp_sim.tasks import FoodCollection, Task, WolvesPredation, make_task

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    fused.library() is None, reason="no working C compiler: the fused path is not in use"
)

# (rows, entities, features, hidden): one vector and more, tails, E = 0 and E = 1
SHAPES = [(7, 5, 5, 16), (6, 0, 5, 8), (5, 1, 5, 33), (9, 13, 3, 20), (4, 6, 5, 80)]
VARIANTS = ["gat", "transfer"]  # shared key vector + offset + LeakyReLU; per-row query


def attention_inputs(
    shape: tuple[int, int, int, int], variant: str, dtype: torch.dtype, seed: int = 0
) -> tuple[torch.Tensor | None, ...]:
    """features, mask (row 0 sees nothing, row 1 everything), weight, bias, query, offset."""
    rows, entities, feats, hidden = shape
    gen = torch.Generator().manual_seed(seed)

    def randn(*size: int, scale: float = 1.0) -> torch.Tensor:
        return (torch.randn(*size, generator=gen, dtype=dtype) * scale).requires_grad_()

    features = torch.randn(rows, entities, feats, generator=gen, dtype=dtype)
    mask = torch.rand(rows, entities, generator=gen) < 0.6
    mask[0], mask[1] = False, True
    weight, bias = randn(hidden, feats), randn(entities, hidden, scale=0.5)
    if variant == "gat":
        return features, mask, weight, bias, randn(hidden), randn(rows)
    return features, mask, weight, bias, randn(rows, hidden, scale=0.3), None


def slope(variant: str) -> float:
    return 0.2 if variant == "gat" else 1.0


def outputs_and_grads(fn: Callable, inputs: tuple, variant: str) -> tuple[torch.Tensor, list]:
    params = [p for p in inputs[2:] if p is not None]
    for p in params:
        p.grad = None
    out = fn(*inputs, slope=slope(variant))
    (out * torch.linspace(-1, 2, out.numel(), dtype=out.dtype).view_as(out)).sum().backward()
    return out.detach(), [p.grad.clone() for p in params]


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_embed_attend_matches_the_reference_in_float64(variant: str, shape: tuple) -> None:
    inputs = attention_inputs(shape, variant, torch.float64)
    got, got_grads = outputs_and_grads(fused.embed_attend, inputs, variant)
    want, want_grads = outputs_and_grads(fused.embed_attend_reference, inputs, variant)
    assert got.shape == (shape[0], shape[3])
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    assert not got[0].any()  # a row that sees nothing pools nothing
    for g, w in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("variant", VARIANTS)
def test_embed_attend_passes_gradcheck(variant: str) -> None:
    features, mask, *params = attention_inputs((5, 4, 3, 18), variant, torch.float64, seed=3)
    present = [p for p in params if p is not None]

    def fn(*ps: torch.Tensor) -> torch.Tensor:
        it = iter(ps)
        full = [next(it) if p is not None else None for p in params]
        return fused.embed_attend(features, mask, *full, slope=slope(variant))

    assert torch.autograd.gradcheck(fn, present)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("threads", [1, 2])
def test_embed_attend_float32_at_training_shapes(variant: str, threads: int) -> None:
    inputs = attention_inputs((3000, 24, 5, 128), variant, torch.float32, seed=1)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        got, got_grads = outputs_and_grads(fused.embed_attend, inputs, variant)
    finally:
        torch.set_num_threads(before)
    want, want_grads = outputs_and_grads(fused.embed_attend_reference, inputs, variant)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
    for g, w in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-3 * w.abs().max().item())


def test_embed_attend_keeps_leading_dims_and_a_shared_bias() -> None:
    features, mask, weight, bias, query, offset = attention_inputs(
        (12, 7, 5, 16), "gat", torch.float64
    )
    shared = bias[0].detach().clone().requires_grad_()  # one [H] bias for every entity slot
    args = (features.view(3, 4, 7, 5), mask.view(3, 4, 7), weight, shared, query)
    got = fused.embed_attend(*args, offset.view(3, 4), slope=0.2)
    want = fused.embed_attend_reference(*args, offset.view(3, 4), slope=0.2)
    assert got.shape == (3, 4, 16)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_embed_attend_under_bf16_autocast_computes_in_float32() -> None:
    inputs = attention_inputs((50, 9, 5, 32), "transfer", torch.float32)
    plain = fused.embed_attend(*inputs)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        cast = fused.embed_attend(*inputs)
    assert cast.dtype == torch.float32
    assert torch.equal(cast, plain)


def test_embed_attend_falls_back_to_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_kernel(*args: object) -> None:
        raise AssertionError("the C kernel ran")

    features, mask, *params = attention_inputs((6, 4, 5, 16), "transfer", torch.float64)
    monkeypatch.setattr(fused._EmbedAttend, "apply", no_kernel)
    # a gradient into the features: only the reference gives one
    wanted = features.clone().requires_grad_()
    fused.embed_attend(wanted, mask, *params).sum().backward()
    assert wanted.grad is not None and wanted.grad.abs().sum() > 0
    monkeypatch.setenv("SPSP_FUSED", "0")  # the escape hatch
    assert not fused.available(features)
    fused.embed_attend(features, mask, *params)


def test_no_compiler_warns_once_and_uses_the_reference(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("SPSP_CACHE_DIR", str(tmp_path))
    fused.library.cache_clear()
    try:
        with pytest.warns(UserWarning, match="could not compile"):
            assert not fused.available(torch.zeros(()))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert not fused.available(torch.zeros(()))  # cached: no second warning
        inputs = attention_inputs((4, 3, 5, 8), "gat", torch.float64)
        torch.testing.assert_close(
            fused.embed_attend(*inputs, slope=0.2),
            fused.embed_attend_reference(*inputs, slope=0.2),
        )
    finally:
        monkeypatch.undo()
        fused.library.cache_clear()
    assert fused.available(torch.zeros(()))


# ---- the beta-VAE decoder ------------------------------------------------------------------

# (agents, positions, factors, decoder hidden, features)
DECODER_SHAPES = [
    (5, 4, 3, 4, 5),
    (3, 7, 2, 20, 3),
    (6, 1, 8, 32, 5),
    (9, 5, 8, 48, 5),
    (0, 3, 2, 4, 5),
]


def decoder_inputs(
    shape: tuple[int, ...], dtype: torch.dtype, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.nn.LSTM, torch.nn.Linear]:
    agents, steps, factors, hidden, feats = shape
    torch.manual_seed(seed)
    lstm = torch.nn.LSTM(factors, hidden, batch_first=True, bidirectional=True).to(dtype)
    reconstruct = torch.nn.Linear(2 * hidden, feats).to(dtype)
    z = torch.randn(agents, factors, dtype=dtype, requires_grad=True)
    target = torch.randn(agents, steps, feats, dtype=dtype)
    mask = torch.rand(agents, steps) < 0.7
    if agents > 1:
        mask[0] = False  # an agent that sees nothing
    return z, target, mask, lstm, reconstruct


def decoder_loss_and_grads(fn: Callable, inputs: tuple) -> tuple[torch.Tensor, list]:
    z, target, mask, lstm, reconstruct = inputs
    params = [z, *lstm.parameters(), *reconstruct.parameters()]
    for p in params:
        p.grad = None
    loss = fn(z, target, mask, lstm, reconstruct)
    (1.7 * loss).backward()
    return loss.detach(), [torch.zeros_like(p) if p.grad is None else p.grad for p in params]


@pytest.mark.parametrize("shape", DECODER_SHAPES, ids=str)
def test_decoder_l1_matches_the_reference_in_float64(shape: tuple) -> None:
    inputs = decoder_inputs(shape, torch.float64)
    got, got_grads = decoder_loss_and_grads(fused.decoder_l1, inputs)
    want, want_grads = decoder_loss_and_grads(fused.decoder_l1_reference, inputs)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    for g, w in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)


def test_decoder_l1_passes_gradcheck() -> None:
    z, target, mask, lstm, reconstruct = decoder_inputs((3, 5, 2, 3, 2), torch.float64)
    names = [name for name, _ in lstm.named_parameters()]
    weights = [*lstm.parameters(), *reconstruct.parameters()]

    def fn(z: torch.Tensor, *ws: torch.Tensor) -> torch.Tensor:
        shim = SimpleNamespace(**dict(zip(names, ws, strict=False)))  # what decoder_l1 reads
        shim.num_layers, shim.bidirectional, shim.bias, shim.proj_size = 1, True, True, 0
        shim.parameters = lambda: ws[: len(names)]
        rec = SimpleNamespace(weight=ws[-2], bias=ws[-1])
        return fused.decoder_l1(z, target, mask, shim, rec)

    assert torch.autograd.gradcheck(fn, [z, *weights])


@pytest.mark.parametrize("threads", [1, 2])
def test_decoder_l1_float32_at_training_shapes(threads: int) -> None:
    inputs = decoder_inputs((700, 24, 8, 32, 5), torch.float32, seed=2)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        got, got_grads = decoder_loss_and_grads(fused.decoder_l1, inputs)
    finally:
        torch.set_num_threads(before)
    want, want_grads = decoder_loss_and_grads(fused.decoder_l1_reference, inputs)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=0)
    for g, w in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-4 * w.abs().max().item())


def test_decoder_l1_without_grad_mode_gives_the_same_loss() -> None:
    inputs = decoder_inputs((20, 6, 8, 32, 5), torch.float32)
    with torch.no_grad():
        quiet = fused.decoder_l1(*inputs)
    assert torch.equal(quiet, fused.decoder_l1(*inputs).detach())


# ---- the networks --------------------------------------------------------------------------


def network_outputs(
    net: torch.nn.Module, obs: Observation, monkeypatch: pytest.MonkeyPatch, flag: str
) -> tuple[list[torch.Tensor], dict[str, torch.Tensor]]:
    monkeypatch.setenv("SPSP_FUSED", flag)
    net.zero_grad()
    torch.manual_seed(5)  # the semantic loss samples z
    out = net(obs, with_semantic_loss=True)
    (out.logits.sin().sum() + out.value.sum() + out.semantic_loss).backward()
    grads = {name: p.grad.clone() for name, p in net.named_parameters() if p.grad is not None}
    return [out.logits.detach(), out.value.detach(), out.semantic_loss.detach()], grads


@pytest.mark.parametrize("method", ["spsp", "transfer", "spsp-k32", "spsp-skip", "spsp-nomix"])
@pytest.mark.parametrize(
    "task",
    [FoodCollection((2, 6)), WolvesPredation((2, 5), (1, 2), (0, 2))],
    ids=["food", "wolves"],
)
def test_networks_fused_equal_reference(
    method: str, task: Task, monkeypatch: pytest.MonkeyPatch
) -> None:
    torch.manual_seed(0)
    net = build_network(NetworkConfig.for_method(method, hidden=32)).double()
    obs = BatchedSwarmEnv(task, num_envs=16, seed=3).observe()
    obs = obs.map(lambda t: t.double() if t.is_floating_point() else t)
    got, got_grads = network_outputs(net, obs, monkeypatch, "1")
    want, want_grads = network_outputs(net, obs, monkeypatch, "0")
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)
    assert got_grads.keys() == want_grads.keys()
    for name, w in want_grads.items():
        torch.testing.assert_close(got_grads[name], w, rtol=1e-9, atol=1e-11, msg=name)


@pytest.mark.parametrize(
    "weights", sorted((ROOT / "weights").glob("*.safetensors")), ids=lambda p: p.stem
)
def test_shipped_policies_act_the_same_on_either_path(
    weights: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    net, record = load_policy(weights)
    task = make_task(record["task"]["name"], record["task"]["n_agents"])
    config = net.config  # spsp-rt's observations: its K slots and its command memory
    obs = BatchedSwarmEnv(
        task,
        num_envs=64,
        seed=11,
        neighbours_k=config.neighbours_k,
        command_memory=config.command_memory,
    ).observe()
    outputs = {}
    for flag in ("1", "0"):
        monkeypatch.setenv("SPSP_FUSED", flag)
        with torch.no_grad():
            out = net(obs)
        outputs[flag] = (out.logits, out.value)
    torch.testing.assert_close(outputs["1"], outputs["0"], rtol=1e-4, atol=1e-5)
