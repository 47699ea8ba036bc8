"""Fused CPU kernels for the networks' two hot spots: the entity attention and SPSP's decoder.

`embed_attend`: every observer embeds each entity it sees, z_j = ReLU(W x_j + b_j), scores it,
and pools:

    pooled = sum_j alpha_j z_j,  alpha = masked softmax_j act(c + q . z_j)

(HGAT's GATs: act = LeakyReLU(0.2), q the folded key vector a_key W, c the query's part;
TRANSFER: act = identity, q the folded query). In plain PyTorch that writes a [rows, E, H]
tensor, read and written again by the ReLU, the score matmul, the pooling and their backwards: at
~900 multiply-adds per observer-entity pair the work is all memory traffic. `_fused.c` computes it
per row with z_j in registers and recomputes z_j in the backward instead of storing it.

`decoder_l1`: the beta-VAE's BiLSTM decoder, reconstruction and masked L1 sum in one pass over
blocks of agents, the gradients in the same pass (see `_DecoderL1`).

The C file is compiled with the system compiler on first use and cached under $SPSP_CACHE_DIR
(default ~/.cache/spsp), as spsp_sim.assignment does: ctypes, no torch headers, about two
seconds. Without a working compiler (one warning), on other devices, when an input that the
kernels do not differentiate needs a gradient, or with SPSP_FUSED=0 in the environment, both run
their `*_reference`: the same function in plain PyTorch.
"""

from __future__ import annotations

import ctypes
import os
import platform
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from spsp_policy.attention import masked_softmax
from spsp_sim.native import NO_COMPILER, compile_library, cpu_flags

_SOURCE = Path(__file__).with_name("_fused.c")
_P = ctypes.c_void_p
_I = ctypes.c_int64


def _flag_sets() -> list[list[str]]:
    """Compiler flags to try, fastest first (OpenMP and 512-bit vectors are optional)."""
    fast = ["-O3", "-march=native"]
    if platform.machine() in ("x86_64", "AMD64"):
        fast.append("-mprefer-vector-width=512")
    return [[*fast, "-fopenmp"], fast, ["-O3", "-fopenmp"], ["-O3"]]


@cache
def library() -> ctypes.CDLL | None:
    """The compiled kernels, building them if needed; None (and one warning) when that fails."""
    # built for this CPU (-march=native): a library per set of flags
    lib, complaint = compile_library(_SOURCE, "fused", _flag_sets(), depends_on=cpu_flags())
    if lib is None:
        if complaint == NO_COMPILER:
            warnings.warn("no C compiler: the fused kernels run as plain PyTorch", stacklevel=3)
        else:
            warnings.warn(
                f"could not compile {_SOURCE.name} ({complaint}); the fused kernels run as "
                "plain PyTorch",
                stacklevel=3,
            )
        return None
    for suffix in ("f32", "f64"):
        forward = getattr(lib, f"spsp_embed_attend_forward_{suffix}")
        forward.restype = ctypes.c_int
        forward.argtypes = [_P] * 5 + [_I, _P, ctypes.c_double] + [_I] * 4 + [_P] * 2
        forward.argtypes += [ctypes.c_int]
        backward = getattr(lib, f"spsp_embed_attend_backward_{suffix}")
        backward.restype = ctypes.c_int
        backward.argtypes = [_P] * 5 + [_I, _P, ctypes.c_double] + [_I] * 4 + [_P] * 7
        backward.argtypes += [ctypes.c_int]
        vae = getattr(lib, f"spsp_vae_l1_{suffix}")
        vae.restype = ctypes.c_int
        vae.argtypes = [_P] * 9 + [_I] * 5 + [_P] * 5 + [ctypes.c_int]
    return lib


_plain = threading.local()  # `plain_ops` blocks open on this thread


@contextmanager
def plain_ops() -> Iterator[None]:
    """Run the ops as their `*_reference` inside this block (this thread only).

    For `torch.jit.trace` (`spsp_policy.inference`): a kernel is a ctypes call, which a trace
    cannot see, so it would record the kernel's output of the example input as a constant."""
    depth = getattr(_plain, "depth", 0)
    _plain.depth = depth + 1
    try:
        yield
    finally:
        _plain.depth = depth


def available(tensor: Tensor) -> bool:
    """Whether the fused kernels run for tensors like `tensor` (else the ops run their
    `*_reference`)."""
    if os.environ.get("SPSP_FUSED", "1") == "0" or tensor.device.type != "cpu":
        return False
    if getattr(_plain, "depth", 0):
        return False
    return library() is not None


def _ptr(t: Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


class _EmbedAttend(torch.autograd.Function):
    """The C kernel as an autograd op; all tensors contiguous, one dtype (float32 or float64)."""

    @staticmethod
    def forward(
        ctx: Any,
        features: Tensor,
        mask: Tensor,
        weight: Tensor,
        bias: Tensor,
        query: Tensor,
        offset: Tensor | None,
        slope: float,
    ) -> tuple[Tensor, Tensor]:
        rows, entities, feats = features.shape
        hidden = weight.shape[0]
        wt = weight.t().contiguous()
        pooled = features.new_empty(rows, hidden)
        lse = features.new_empty(rows)
        threads = max(1, min(torch.get_num_threads(), rows))
        kernel = library().spsp_embed_attend_forward_f32
        if features.dtype == torch.float64:
            kernel = library().spsp_embed_attend_forward_f64
        q_stride = hidden if query.dim() == 2 else 0
        failed = kernel(
            _ptr(features),
            _ptr(mask),
            _ptr(wt),
            _ptr(bias),
            _ptr(query),
            q_stride,
            _ptr(offset),
            slope,
            rows,
            entities,
            feats,
            hidden,
            _ptr(pooled),
            _ptr(lse),
            threads,
        )
        if failed:
            raise MemoryError("fused attention: out of memory")
        ctx.save_for_backward(features, mask, wt, bias, query, offset, pooled, lse)
        ctx.slope = slope
        ctx.mark_non_differentiable(lse)
        return pooled, lse

    @staticmethod
    def backward(ctx: Any, grad: Tensor, _grad_lse: Tensor) -> tuple[Tensor | None, ...]:
        features, mask, wt, bias, query, offset, pooled, lse = ctx.saved_tensors
        rows, entities, feats = features.shape
        hidden = wt.shape[1]
        threads = max(1, min(torch.get_num_threads(), rows))
        grad = grad.contiguous()
        d_wt = features.new_zeros(threads, feats, hidden)
        d_bias = features.new_zeros(threads, entities, hidden)
        shared = query.dim() == 1
        d_query = (
            features.new_zeros(threads, hidden) if shared else features.new_empty(rows, hidden)
        )
        d_offset = features.new_empty(rows) if offset is not None else None
        kernel = library().spsp_embed_attend_backward_f32
        if features.dtype == torch.float64:
            kernel = library().spsp_embed_attend_backward_f64
        failed = kernel(
            _ptr(features),
            _ptr(mask),
            _ptr(wt),
            _ptr(bias),
            _ptr(query),
            0 if shared else hidden,
            _ptr(offset),
            ctx.slope,
            rows,
            entities,
            feats,
            hidden,
            _ptr(pooled),
            _ptr(lse),
            _ptr(grad),
            _ptr(d_wt),
            _ptr(d_bias),
            _ptr(d_query),
            _ptr(d_offset),
            threads,
        )
        if failed:
            raise MemoryError("fused attention: out of memory")
        d_weight = d_wt.sum(0).t() if threads > 1 else d_wt[0].t()
        d_bias = d_bias.sum(0) if threads > 1 else d_bias[0]
        if shared:
            d_query = d_query.sum(0) if threads > 1 else d_query[0]
        return None, None, d_weight, d_bias, d_query, d_offset, None


def embed_attend_reference(
    features: Tensor,
    mask: Tensor,
    weight: Tensor,
    bias: Tensor,
    query: Tensor,
    offset: Tensor | None = None,
    slope: float = 1.0,
) -> Tensor:
    """`embed_attend` in plain PyTorch: it stores the [*, E, H] embedding."""
    z = F.relu(F.linear(features, weight) + bias)  # [*, E, H]
    scores = z @ query if query.dim() == 1 else (z @ query.unsqueeze(-1)).squeeze(-1)
    if offset is not None:
        scores = scores + offset.unsqueeze(-1)
    scores = F.leaky_relu(scores, slope) if slope != 1.0 else scores
    alpha = masked_softmax(scores, mask)
    return (alpha.unsqueeze(-2) @ z).squeeze(-2)


def embed_attend(
    features: Tensor,
    mask: Tensor,
    weight: Tensor,
    bias: Tensor,
    query: Tensor,
    offset: Tensor | None = None,
    slope: float = 1.0,
) -> Tensor:
    """Attention-pool the embedded entities of every observer row; -> pooled [*, H].

    features [*, E, F] and mask [*, E] (bool) of E entities; z_j = ReLU(weight @ x_j + bias_j)
    with weight [H, F] and bias [E, H] (one per entity slot) or [H]; the score of entity j is
    act(offset + query . z_j) with query [*, H] per row or [H] shared, offset [*] or None,
    act = LeakyReLU(slope) (identity for slope 1); softmax over the masked-in entities; rows with
    none get zeros. Differentiable in weight, bias, query and offset, not in the features.

    The C kernel computes in float64 when every input is float64, else in float32 (inside a
    bfloat16 autocast region too); the result is in that dtype.
    """
    if features.requires_grad or not available(features):
        return embed_attend_reference(features, mask, weight, bias, query, offset, slope)
    lead = features.shape[:-2]
    entities, hidden = features.shape[-2], weight.shape[0]
    floats = [features, weight, bias, query] + ([offset] if offset is not None else [])
    dtype = torch.float64 if all(t.dtype == torch.float64 for t in floats) else torch.float32

    def prepare(t: Tensor, *shape: int) -> Tensor:
        return t.to(dtype).reshape(*shape).contiguous()

    rows = lead.numel()
    with torch.autocast("cpu", enabled=False):
        pooled, _ = _EmbedAttend.apply(
            prepare(features, rows, entities, features.shape[-1]),
            mask.to(torch.bool).reshape(rows, entities).contiguous(),  # the kernel reads bytes
            prepare(weight, hidden, weight.shape[-1]),
            prepare(bias.expand(entities, hidden), entities, hidden),
            prepare(query, hidden) if query.dim() == 1 else prepare(query, rows, hidden),
            None if offset is None else prepare(offset, rows),
            float(slope),
        )
    return pooled.reshape(*lead, hidden)


def _lstm_supported(lstm: nn.LSTM) -> bool:
    return (
        lstm.num_layers == 1 and lstm.bidirectional and lstm.bias and lstm.proj_size == 0
    )  # the one shape the kernel implements: SPSPNetwork's decoder


class _DecoderL1(torch.autograd.Function):
    """The C decoder kernel as an autograd op. The loss is one sum, so the kernel computes its
    gradients in the same pass as the loss, and the backward only scales them."""

    @staticmethod
    def forward(
        ctx: Any,
        z: Tensor,
        target: Tensor,
        mask: Tensor,
        w_ih: Tensor,
        w_hh: Tensor,
        b: Tensor,
        w_rec: Tensor,
        b_rec: Tensor,
        grads: bool,
    ) -> Tensor:
        ctx.grads = grads  # computed here or never: the backward only scales them
        rows, steps, feats = target.shape
        factors, hidden = z.shape[1], w_hh.shape[-1]
        gates = 4 * hidden
        threads = max(1, min(torch.get_num_threads(), rows))
        grads = ctx.grads
        loss = torch.zeros(threads, dtype=torch.float64)
        dxg = z.new_empty(rows, 2, gates) if grads else None
        d_whh = z.new_zeros(threads, 2, gates, hidden) if grads else None
        d_wrec = z.new_zeros(threads, feats, 2 * hidden) if grads else None
        d_brec = z.new_zeros(threads, feats) if grads else None
        suffix = "f64" if z.dtype == torch.float64 else "f32"
        w_hh_t = w_hh.transpose(1, 2).contiguous()  # held: the kernel reads it
        failed = getattr(library(), f"spsp_vae_l1_{suffix}")(
            _ptr(z),
            _ptr(target),
            _ptr(mask),
            _ptr(w_ih),
            _ptr(w_hh_t),
            _ptr(w_hh),
            _ptr(b),
            _ptr(w_rec),
            _ptr(b_rec),
            rows,
            steps,
            factors,
            hidden,
            feats,
            _ptr(loss),
            _ptr(dxg),
            _ptr(d_whh),
            _ptr(d_wrec),
            _ptr(d_brec),
            threads,
        )
        if failed:
            raise MemoryError("fused decoder: out of memory")
        if grads:
            ctx.save_for_backward(
                torch.einsum("pdg,dgk->pk", dxg, w_ih),  # z
                torch.einsum("pdg,pk->dgk", dxg, z),  # W_ih
                d_whh.sum(0),
                dxg.sum(0),  # b = b_ih + b_hh
                d_wrec.sum(0),
                d_brec.sum(0),
            )
        return loss.sum().to(z.dtype)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        if not ctx.grads:
            raise RuntimeError("decoder_l1 ran without gradients (grad mode was off)")
        d_z, d_wih, d_whh, d_b, d_wrec, d_brec = (g * grad for g in ctx.saved_tensors)
        return d_z, None, None, d_wih, d_whh, d_b, d_wrec, d_brec, None


def decoder_l1_reference(
    z: Tensor, target: Tensor, mask: Tensor, lstm: nn.LSTM, reconstruct: nn.Linear
) -> Tensor:
    """`decoder_l1` in plain PyTorch."""
    seq, _ = lstm(z.unsqueeze(1).expand(-1, target.shape[1], -1))
    recon = reconstruct(seq)
    return ((recon - target).abs() * mask.unsqueeze(-1).to(recon.dtype)).sum()


def decoder_l1(
    z: Tensor, target: Tensor, mask: Tensor, lstm: nn.LSTM, reconstruct: nn.Linear
) -> Tensor:
    """sum over agents, positions and features of mask * |reconstruct(BiLSTM(z...)) - target|.

    z [P, K] is the decoder's input at each of the T positions of target [P, T, F] (mask
    [P, T] bool): the beta-VAE reconstruction term of SPSP. Differentiable in z and in the
    weights of `lstm` (one layer, bidirectional, with biases) and `reconstruct`, not in target.
    The C kernel runs in float64 when z and the weights are float64, else in float32.
    """
    if target.requires_grad or not _lstm_supported(lstm) or not available(z):
        return decoder_l1_reference(z, target, mask, lstm, reconstruct)
    params = [
        lstm.weight_ih_l0,
        lstm.weight_ih_l0_reverse,
        lstm.weight_hh_l0,
        lstm.weight_hh_l0_reverse,
        reconstruct.weight,
    ]
    dtype = torch.float64 if all(t.dtype == torch.float64 for t in [z, *params]) else torch.float32

    def prepare(t: Tensor) -> Tensor:
        return t.to(dtype).contiguous()

    with torch.autocast("cpu", enabled=False):
        return _DecoderL1.apply(
            prepare(z),
            prepare(target),
            mask.to(torch.bool).contiguous(),
            prepare(torch.stack([lstm.weight_ih_l0, lstm.weight_ih_l0_reverse])),
            prepare(torch.stack([lstm.weight_hh_l0, lstm.weight_hh_l0_reverse])),
            prepare(
                torch.stack(
                    [
                        lstm.bias_ih_l0 + lstm.bias_hh_l0,
                        lstm.bias_ih_l0_reverse + lstm.bias_hh_l0_reverse,
                    ]
                )
            ),
            prepare(reconstruct.weight),
            prepare(reconstruct.bias),
            torch.is_grad_enabled() and any(t.requires_grad for t in [z, *lstm.parameters()]),
        )
