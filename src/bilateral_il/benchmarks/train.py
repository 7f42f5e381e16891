"""Training throughput: sequence-steps per second of one training step (forward + backward, Adam) for each core,
batch 64, autoregressive number 20, the sizes Optuna found for the paper's experiment 2 (spec-models §6)."""

from __future__ import annotations

import time

import torch

from ..models import GOALS, BilateralModel, ModelConfig
from ..training.trainer import run_sequences

BATCH, STEPS, AR = 64, 100, 20
EXP2_SIZES = {  # spec-models §6, experiment 2 (ABC)
    "lstm": ("lstm", "f2fl", {"hidden": 110, "layers": 1}, None),
    "cwrnn": ("cwrnn", "f2fl", {"hidden": 480, "modules": 4}, None),
    "fsrnn": ("fsrnn", "f2fl", {"hidden": 550}, None),
    "mtrnn": ("mtrnn", "fl2fl", {"fast": 550, "slow": 250, "tau_fast": 10.0, "tau_slow": 150.0}, None),
    "prop1-lower": ("lstm", "f2fl", {"hidden": 100}, GOALS["prop1"]),
    "prop1-upper": ("lstm", "upper1", {"hidden": 120}, None),
    "prop2-lower": ("lstm", "f2fl", {"hidden": 170}, GOALS["prop2"]),
    "prop2-upper": ("lstm", "upper2", {"hidden": 170}, None),
}


def train_steps_per_s(seed: int = 0, repeats: int = 2) -> dict:
    torch.manual_seed(seed)
    out = {}
    for name, (core, scheme, sizes, goal) in EXP2_SIZES.items():
        model = BilateralModel(ModelConfig(core, scheme, 3, sizes, goal))
        d_in, d_out = model.scheme.d_in, model.scheme.d_out
        batch = {"inputs": torch.randn(BATCH, STEPS, d_in), "targets": torch.randn(BATCH, STEPS, d_out),
                 "valid": torch.ones(BATCH, STEPS, d_out, dtype=torch.bool)}
        if goal is not None:
            batch["goals"] = torch.randn(BATCH, STEPS, goal.dim(3))
        opt = torch.optim.Adam(model.parameters())
        run_sequences(model, batch, AR, None, opt)  # warm-up
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            run_sequences(model, batch, AR, None, opt)
            best = min(best, time.perf_counter() - t0)
        out[name] = round(BATCH * STEPS / best, 1)
    return out
