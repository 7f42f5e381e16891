"""Fast-Slow RNN (Mujika et al. 2017; spec-models §3), the seed paper's variant: two fast LSTM cells F1, F2 and one
slow LSTM cell S updated only every `slow_period` steps (20), all of one node size; two fully connected layers on
the slow cell's path to the output (paper Fig. 7).

    F1: (h, c)^F = F1(x_t, (h, c)^F_{t−1})                 the fast state chains F2(t−1) → F1(t)
    S:  (h, c)^S_t = S(h^{F1}_t, (h, c)^S_{t−1}) if t mod 20 == 0 else (h, c)^S_{t−1}
    F2: (h, c)^F = F2(h^S_t, (h, c)^F)
    ŷ_t = W_F h^{F2}_t + FC2(tanh(FC1(h^S_t)))
"""

from __future__ import annotations

import torch
from torch import nn


class FSRNNCore(nn.Module):
    def __init__(self, d_in: int, d_out: int, hidden: int = 100, slow_period: int = 20):
        super().__init__()
        if hidden < 1 or slow_period < 1:
            raise ValueError(f"hidden {hidden} and slow_period {slow_period} must be >= 1")
        self.d_in, self.d_out, self.hidden, self.slow_period = d_in, d_out, hidden, slow_period
        self.f1 = nn.LSTMCell(d_in, hidden)
        self.s = nn.LSTMCell(hidden, hidden)
        self.f2 = nn.LSTMCell(hidden, hidden)
        self.out_fast = nn.Linear(hidden, d_out)
        self.fc1 = nn.Linear(hidden, hidden)
        self.fc2 = nn.Linear(hidden, d_out)

    def init_state(self, batch: int):
        z = lambda: torch.zeros(batch, self.hidden, device=self.out_fast.weight.device)  # noqa: E731
        return (z(), z(), z(), z())  # fast (h, c), slow (h, c)

    def step(self, x: torch.Tensor, state, t: int):
        hf, cf, hs, cs = state
        hf, cf = self.f1(x, (hf, cf))
        if t % self.slow_period == 0:  # the same for the whole batch: a plain branch
            hs, cs = self.s(hf, (hs, cs))
        hf, cf = self.f2(hs, (hf, cf))
        y = self.out_fast(hf) + self.fc2(torch.tanh(self.fc1(hs)))
        return y, (hf, cf, hs, cs)
