"""Training cost to one stopping rule (paper §IV-B, Table "training time", experiment 2): Proposed I (upper and lower
layer) against MTRNN (F2L) and CW-RNN (F2FL, AR 20), at the sizes the paper's Optuna found (spec-models §6).

Stopping rules, the same for every layer: the validation loss at the layer's own autoregressive number falls below
f × the validation loss of repeating the last state, for each f in RULE_FACTORS (1: the model has learned
something; 0.5: it predicts twice as well as holding still). Training runs until the strictest rule is met. Validation is computed after every epoch; the time
counted is training time only (the epochs' wall time without their validation passes). A layer that has not met the rule when its budget runs out
is extrapolated: log(validation loss) against training time, fitted by least squares over the second half of its
epochs (all of them when fewer than 4), solved for the rule's loss and never earlier than the time already spent;
with no downward trend the time is reported as not reachable (None).
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from ..models import BilateralModel
from ..training.runs import layer_configs, layer_data
from ..training.trainer import TrainConfig, train

RULE_FACTORS = (1.0, 0.5)
COST_METHODS = {  # name: (model, scheme, sizes, upper sizes, {layer: AR}) at experiment 2's sizes and ARs
    "prop1-f2fl": ("prop1", "f2fl", {"hidden": 100}, {"hidden": 120}, {"upper": 5, "lower": 1}),
    "mtrnn-f2l": ("mtrnn", "f2l", {"fast": 550, "slow": 250, "tau_fast": 10.0, "tau_slow": 150.0}, {}, {"model": 1}),
    "cwrnn-f2fl": ("cwrnn", "f2fl", {"hidden": 480, "modules": 4}, {}, {"model": 20}),
}


class _Done(Exception):
    pass


def extrapolate(times: np.ndarray, losses: np.ndarray, target: float) -> float | None:
    """Training time at which the log-linear trend of the second half of the curve reaches target."""
    t, y = np.asarray(times, float), np.asarray(losses, float)
    ok = np.isfinite(t) & np.isfinite(y) & (y > 0)
    t, y = t[ok], np.log(y[ok])
    if len(t) >= 4:  # the second half: the trend once the first fast drop is over
        t, y = t[len(t) // 2:], y[len(y) // 2:]
    if len(t) < 2 or np.ptp(t) == 0 or not target > 0:
        return None
    slope, intercept = np.polyfit(t, y, 1)
    if not slope < 0:
        return None
    return float(max((np.log(target) - intercept) / slope, t[-1]))  # never before the time already spent


def time_to_rule(episodes, model: str, scheme: str, sizes: dict, upper_sizes: dict, layer: str, ar: int,
                 budget_s: float, seed: int = 0, batch_size: int = 16, progress: bool = True) -> dict:
    model_cfg, grid = layer_configs(model, scheme, episodes[0].n_joints, sizes, upper_sizes)[layer]
    # truncated BPTT in chunks of 100 steps (2 s), as the table in the README was measured
    cfg = TrainConfig(epochs=10**6, ar=ar, batch_size=batch_size, checkpoint_every=1, seed=seed, chunk=100)
    data = layer_data(episodes, model_cfg, cfg, grid)
    target = min(RULE_FACTORS) * data.hold
    torch.manual_seed(seed)
    net = BilateralModel(model_cfg)
    times, losses = [], []
    bar = tqdm(total=round(budget_s), desc=f"{model} {layer}", unit="s", disable=not progress)

    def on_epoch(epoch, train_loss, val_loss, wall, _opt, _share):
        times.append((times[-1] if times else 0.0) + wall)
        losses.append(val_loss)
        bar.update(min(round(times[-1]), round(budget_s)) - bar.n)
        bar.set_postfix(epoch=epoch, val=f"{val_loss:.2e}", target=f"{target:.2e}")
        if val_loss <= target or times[-1] >= budget_s:
            raise _Done()

    try:
        train(net, data.train, data.val, cfg, 0, None, on_epoch, progress=False)
    except _Done:
        pass
    finally:
        bar.close()
    rules = {}
    for f in RULE_FACTORS:
        hit = next((i for i, v in enumerate(losses) if v <= f * data.hold), None)
        rules[f"{f:g}"] = {"target_val_loss": f * data.hold, "reached": hit is not None,
                           "epochs": None if hit is None else hit + 1,
                           "time_s": times[hit] if hit is not None else
                           extrapolate(np.array(times), np.array(losses), f * data.hold)}
    return {"layer": layer, "ar": ar, "epochs": len(times), "train_s": times[-1] if times else 0.0,
            "s_per_epoch": float(np.mean(np.diff([0.0] + times))) if times else None,
            "hold_val_loss": data.hold, "final_val_loss": losses[-1] if losses else None,
            "best_val_loss": min(losses) if losses else None, "rules": rules, "val_curve": [times, losses]}


def training_cost(episodes, budget_s: float = 3600.0, seed: int = 0, methods=tuple(COST_METHODS),
                  progress: bool = True) -> dict:
    """Per method and layer: epochs and training seconds to the stopping rule; the ratio of Proposed I's total to
    each baseline's."""
    out = {}
    for name in methods:
        model, scheme, sizes, upper_sizes, ars = COST_METHODS[name]
        layers = {layer: time_to_rule(episodes, model, scheme, sizes, upper_sizes, layer, ar, budget_s, seed,
                                      progress=progress) for layer, ar in ars.items()}
        totals = {}
        for f in (f"{f:g}" for f in RULE_FACTORS):
            times = [r["rules"][f]["time_s"] for r in layers.values()]
            totals[f] = None if None in times else float(sum(times))
        out[name] = {"layers": layers, "time_to_rule_s": totals}
    ratios = {}
    for f in (f"{f:g}" for f in RULE_FACTORS):
        prop = out.get("prop1-f2fl", {}).get("time_to_rule_s", {}).get(f)
        ratios[f] = {name: (None if prop is None or r["time_to_rule_s"][f] is None else prop / r["time_to_rule_s"][f])
                     for name, r in out.items() if name != "prop1-f2fl"}
    return {"rules": "validation loss at the layer's AR <= f x hold-last-state loss, f in "
                     + ", ".join(f"{f:g}" for f in RULE_FACTORS),
            "budget_s_per_layer": budget_s, "threads": torch.get_num_threads(), "methods": out,
            "prop1_over_baseline": ratios}
