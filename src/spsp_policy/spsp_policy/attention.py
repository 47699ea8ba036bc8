"""The attention primitives that the networks and the fused kernels' references share: a masked
softmax and a gather of neighbour rows. Plain tensor functions, no parameters."""

from __future__ import annotations

import torch
from torch import Tensor

NEG_INF = -1e9  # masked attention score: finite, so that fully masked rows stay NaN-free


def masked_softmax(scores: Tensor, mask: Tensor) -> Tensor:
    """Softmax over the last dim restricted to `mask`; all-masked rows give all-zero weights."""
    weights = torch.softmax(scores.masked_fill(~mask, NEG_INF), dim=-1)
    return weights * mask


def gather_rows(x: Tensor, index: Tensor) -> Tensor:
    """x [B, n, D] at index [B, n, S] (rows of the same batch entry) -> [B, n, S, D]."""
    batch, rows, slots = index.shape
    offset = torch.arange(batch, device=index.device)[:, None, None] * x.shape[1]
    flat = x.reshape(-1, x.shape[-1]).index_select(0, (index + offset).reshape(-1))
    return flat.view(batch, rows, slots, x.shape[-1])
