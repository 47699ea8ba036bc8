"""A policy's categorical actions: sampling them from the network's logits, and their
log-probabilities and entropies. Shared by the trainer and the evaluation, which loads no
trainer."""

from __future__ import annotations

import torch
from torch import Tensor


def sample_actions(logits: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Categorical sample [B, n] from logits [B, n, A]."""
    probs = torch.softmax(logits, dim=-1)
    flat = torch.multinomial(probs.reshape(-1, probs.shape[-1]), 1, generator=generator)
    return flat.reshape(probs.shape[:-1])


def log_prob_entropy(logits: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
    """Log-probability of the chosen actions and the entropy of each categorical, [B, n] each."""
    logp = torch.log_softmax(logits, dim=-1)
    chosen = logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(logp.exp() * logp).sum(-1)
    return chosen, entropy
