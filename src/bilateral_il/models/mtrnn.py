"""Multiple Timescale RNN, the seed paper's variant (spec-models §1.2; Yamashita & Tani 2008).

Units are one population [IO | Cf | Cs] with leaky integration on the membrane potential u and sigmoid outputs:

    pre_t = [x̃_t, y_Cf(t−1), y_Cs(t−1)]
    u_t   = (1 − 1/τ) ⊙ u_{t−1} + (1/τ) ⊙ ((W ⊙ M) pre_t + b)
    y_t   = σ(u_t);   ŷ_t = y_IO(t)

The connection mask M is the paper's table: I/O ← Fast; Fast ← I/O, Fast, Slow; Slow ← Fast, Slow (slow units never
see the input). IO → IO is off, as in that table; `io_to_io=True` allows it.
"""

from __future__ import annotations

import torch
from torch import nn


class MTRNNCore(nn.Module):
    """d_in == d_out (the IO units are at once the input and the prediction). Data in [−1, 1] is mapped to the
    sigmoid's (0, 1) range and back inside the model: x ↦ (x + 1)/2, y ↦ 2y − 1 (an affine map, not a normaliser)."""

    def __init__(self, d_in: int, d_out: int, fast: int = 100, slow: int = 20, tau_io: float = 2.0,
                 tau_fast: float = 10.0, tau_slow: float = 150.0, io_to_io: bool = False):
        super().__init__()
        if d_in != d_out:
            raise ValueError(f"MTRNN needs equal input and output sizes (IO units), got {d_in} and {d_out}: "
                             "use the F2L or FL2FL scheme")
        if min(tau_io, tau_fast, tau_slow) < 1:
            raise ValueError(f"time constants must be >= 1, got {tau_io}, {tau_fast}, {tau_slow}")
        self.d_in = self.d_out = d_in
        self.io, self.fast, self.slow = d_in, fast, slow
        n = d_in + fast + slow
        self.W = nn.Parameter(torch.empty(n, n).uniform_(-0.1, 0.1))  # Deviation: Tps-F uses ±0.025; ±0.1 here, not tuned
        self.b = nn.Parameter(torch.zeros(n))
        io, cf, cs = slice(0, d_in), slice(d_in, d_in + fast), slice(d_in + fast, n)
        mask = torch.zeros(n, n)  # rows receive, columns send
        mask[io, cf] = 1
        mask[cf, io] = mask[cf, cf] = mask[cf, cs] = 1
        mask[cs, cf] = mask[cs, cs] = 1
        if io_to_io:
            mask[io, io] = 1
        self.register_buffer("mask", mask)
        self.register_buffer("tau", torch.cat([torch.full((d_in,), tau_io), torch.full((fast,), tau_fast),
                                               torch.full((slow,), tau_slow)]))

    def init_state(self, batch: int):
        """u = 0 for every unit (so y = 0.5)."""
        return (torch.zeros(batch, self.W.shape[0], device=self.W.device),)

    def step(self, x: torch.Tensor, state, t: int):
        (u,) = state
        y_prev = torch.sigmoid(u)
        pre = torch.cat([(x + 1) / 2, y_prev[:, self.io:]], dim=1)  # (B, N): IO slots take the external input
        u = (1 - 1 / self.tau) * u + (1 / self.tau) * (pre @ (self.W * self.mask).T + self.b)  # leak on u
        return 2 * torch.sigmoid(u[:, :self.io]) - 1, (u,)
