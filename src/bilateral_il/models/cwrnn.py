"""Clockwork RNN (Koutník et al. 2014; spec-models §2).

The hidden layer is g modules of k units; module i (fastest first) has period T_i = 2^i and is active when
t mod T_i == 0 (all at t = 0). Slower modules feed faster ones: with rows receiving and columns sending, the block
mask is M[i, j] = 1 iff T_j ≥ T_i (block-upper-triangular, full blocks on the diagonal). Inactive modules copy
their state:

    a_t = tanh(W_I x_t + (W_H ⊙ M) h_{t−1} + b);   h_t = m_t ⊙ a_t + (1 − m_t) ⊙ h_{t−1};   ŷ_t = W_O h_t + b_O
"""

from __future__ import annotations

import torch
from torch import nn


def block_mask(modules: int, k: int) -> torch.Tensor:
    """(g·k, g·k): 1 where the receiving row's module i ≤ the sending column's module j (slow → fast and within)."""
    index = torch.arange(modules).repeat_interleave(k)
    return (index[:, None] <= index[None, :]).float()


def active_units(t: int, modules: int, k: int) -> int:
    """Active modules form a prefix (periods are sorted powers of two): the number of units to update at t."""
    n = sum(1 for i in range(modules) if t % (2 ** i) == 0)
    return n * k


class CWRNNCore(nn.Module):
    def __init__(self, d_in: int, d_out: int, hidden: int = 120, modules: int = 4):
        super().__init__()
        if modules < 1 or hidden % modules:
            raise ValueError(f"hidden {hidden} must be a positive multiple of modules {modules}")
        self.d_in, self.d_out, self.hidden, self.modules_, self.k = d_in, d_out, hidden, modules, hidden // modules
        self.W_I = nn.Linear(d_in, hidden)
        self.W_H = nn.Parameter(torch.randn(hidden, hidden) * 0.1)
        self.W_O = nn.Linear(hidden, d_out)
        self.register_buffer("mask", block_mask(modules, self.k))

    def init_state(self, batch: int):
        return (torch.zeros(batch, self.hidden, device=self.W_H.device),)

    def step(self, x: torch.Tensor, state, t: int):
        (h,) = state
        n = active_units(t, self.modules_, self.k)
        W = self.W_H * self.mask
        a = torch.tanh(self.W_I(x)[:, :n] + h @ W[:n].T)  # only the active rows are computed
        h = torch.cat([a, h[:, n:]], dim=1)  # inactive modules copy their state
        return self.W_O(h), (h,)
