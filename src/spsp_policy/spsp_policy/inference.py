"""A robot's batch-one encoder, traced: what a policy node runs once per tick.

One robot encodes one observation per tick. At a batch of one, eager PyTorch spends its time in
Python and the dispatcher (SPSP's encoder is about 75 modules and 300 ops), not in arithmetic:
1.3-1.6 ms on a 2-core AMD EPYC (AVX2). A TorchScript trace records those ops once and replays
them from C++: about 0.5 ms, and the same floats, bit for bit, as the eager plain-PyTorch ops.

The fused C kernels (`spsp_policy.fused`) are ctypes calls, which a trace cannot see (it would
record their output for the example input as a constant), so the trace runs their references
(`fused.plain_ops`); at a batch of one those are as fast anyway. A trace fixes the shapes it
saw: `TracedEncoder` (one per network, `traced_encoder`) keeps one per observation layout
(slots per group; one layout in all with topological neighbourhoods), made on first use and
checked then against the eager ops on that input, bit for bit. A network that does not trace,
or a trace that does not match, runs eager (one warning): slower, never wrong.

`torch.inference_mode` alone gave nothing measurable here (1.77 against 1.73 ms): the cost is
per op, not autograd's bookkeeping.
"""

from __future__ import annotations

import warnings
from dataclasses import fields
from weakref import WeakKeyDictionary

import torch
from torch import Tensor, nn

from spsp_policy import fused
from spsp_policy.networks import SwarmPolicy
from spsp_sim.observations import Observation

Layout = tuple[tuple[int, ...], ...]  # the shapes of an observation's fields


def parts(obs: Observation) -> tuple[Tensor, ...]:
    """The observation's fields in order (not `dataclasses.astuple`, which deep-copies them)."""
    return tuple(getattr(obs, f.name) for f in fields(obs))


def layout(obs: Observation) -> Layout:
    return tuple(tuple(x.shape) for x in parts(obs))


class _Encode(nn.Module):
    """`net.encode` on the observation's fields, its outputs as a tuple in `keys`' order (what a
    trace takes and returns)."""

    def __init__(self, net: SwarmPolicy, keys: tuple[str, ...]) -> None:
        super().__init__()
        self.net, self.keys = net, keys

    def forward(self, *parts: Tensor) -> tuple[Tensor, ...]:
        encoded = self.net.encode(Observation(*parts))
        return tuple(encoded[k] for k in self.keys)


class TracedEncoder:
    """`net.encode(obs)` for observations of a few robots, from traces of its plain ops."""

    def __init__(self, net: SwarmPolicy) -> None:
        self.net = net
        self.traces: dict[Layout, tuple[tuple[str, ...], torch.jit.ScriptModule] | None] = {}

    @torch.no_grad()
    def __call__(self, obs: Observation) -> dict[str, Tensor]:
        key = layout(obs)
        if key not in self.traces:
            return self._trace(key, obs)
        traced = self.traces[key]
        if traced is None:  # did not trace: eager
            return self.net.encode(obs)
        keys, module = traced
        return dict(zip(keys, module(*parts(obs)), strict=True))

    def _trace(self, key: Layout, obs: Observation) -> dict[str, Tensor]:
        """Trace for `obs`'s layout, checked against the eager plain ops on `obs`."""
        with fused.plain_ops():
            eager = self.net.encode(obs)  # also the network's own checks of the layout
            keys = tuple(eager)
            try:
                with warnings.catch_warnings():
                    # shape tests (a group without slots, the command width) warn that the
                    # trace fixes them: it does, and the trace is kept per layout
                    warnings.simplefilter("ignore", torch.jit.TracerWarning)
                    # torch 2.13 deprecates TorchScript for torch.compile / torch.export, both
                    # far heavier for a robot's computer; once it is gone, this runs eager
                    warnings.simplefilter("ignore", DeprecationWarning)
                    module = torch.jit.trace(
                        _Encode(self.net, keys), parts(obs), check_trace=False
                    )
                replayed = module(*parts(obs))
            except Exception as err:  # any failure leaves the eager path
                self._give_up(key, f"could not be traced ({type(err).__name__}: {err})")
                return eager
        if not all(torch.equal(a, eager[k]) for k, a in zip(keys, replayed, strict=True)):
            self._give_up(key, "traced does not match its eager ops")
            return eager
        self.traces[key] = (keys, module)
        return eager

    def _give_up(self, key: Layout, why: str) -> None:
        warnings.warn(f"the {self.net.config.method} encoder {why}: it runs eager", stacklevel=3)
        self.traces[key] = None

    @property
    def traced_layouts(self) -> int:
        return sum(t is not None for t in self.traces.values())


_ENCODERS: WeakKeyDictionary[SwarmPolicy, TracedEncoder] = WeakKeyDictionary()


def traced_encoder(net: SwarmPolicy) -> TracedEncoder:
    """`net`'s encoder, one per network: the robots of a process (and its warm-up) share it."""
    if net not in _ENCODERS:
        _ENCODERS[net] = TracedEncoder(net)
    return _ENCODERS[net]
