"""The paper's basic LSTM (§III-A): stacked LSTM cells of equal size and one fully connected output layer."""

from __future__ import annotations

import torch
from torch import nn


class LSTMCore(nn.Module):
    """x (B, d_in) → ŷ (B, d_out). One nn.LSTM serves both the step-by-step path and the fused sequence path, so
    teacher-forced training and run time share their weights exactly."""

    def __init__(self, d_in: int, d_out: int, hidden: int = 100, layers: int = 1):
        super().__init__()
        if hidden < 1 or layers < 1:
            raise ValueError(f"LSTM hidden {hidden} and layers {layers} must be >= 1")
        self.d_in, self.d_out, self.hidden, self.layers = d_in, d_out, hidden, layers
        self.lstm = nn.LSTM(d_in, hidden, num_layers=layers, batch_first=True)
        self.out = nn.Linear(hidden, d_out)

    def init_state(self, batch: int) -> tuple[torch.Tensor, ...]:
        z = torch.zeros(self.layers, batch, self.hidden, device=self.out.weight.device)
        return (z, z.clone())

    def step(self, x: torch.Tensor, state, t: int):
        """One step through the same weights as nn.LSTM (torch.lstm_cell per layer: no sequence overhead)."""
        h0, c0 = state
        hs, cs = [], []
        inp = x
        for k in range(self.layers):
            w = [getattr(self.lstm, f"{n}_l{k}") for n in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
            h, c = torch.lstm_cell(inp, (h0[k], c0[k]), *w)
            hs.append(h)
            cs.append(c)
            inp = h
        return self.out(inp), (torch.stack(hs), torch.stack(cs))

    def sequence(self, x: torch.Tensor, state, t0: int):
        """Teacher-forced fast path: x (B, T, d_in) → (B, T, d_out) in one fused call."""
        h, state = self.lstm(x, state)
        return self.out(h), state
