"""`bil dagger`: DAgger for a hierarchy's upper layer (issue 6; a departure from the paper, which trains each
layer once, on the demonstrations only).

Each round rolls the whole policy out on the perturbed simulator at the trained conditions, records every follower
state its upper layer read, labels each with where the demonstration of that condition goes next from there, and
fine-tunes the upper layer on the demonstrations plus every round's labelled rollouts. "From there" is found by a
monotone alignment of the rollout to the demonstration on the joint angles (dynamic time warping): a policy that
lags, or stalls above the paper, is taught to go on from where it is, not from where the clock says it should be.
The expert is thus the scripted operator's own execution of its plan. The lower layer is not touched.

RUN/upper/dagger/round-K.npz holds round K's rollouts and labels (SI units); RUN/upper/dagger/rounds.json what
each round measured. A killed run resumes: finished rounds are kept, a round's fine-tuning resumes from the
upper layer's last checkpoint.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..control import Gains
from ..data import load_dataset
from ..data.preprocess import MODEL_PERIOD_S, decimate
from ..io import atomic_path, write_json
from ..models import ModelConfig, make_scheme
from ..runtime.policy import Policy
from ..training import TrainConfig
from ..training.runs import layer_dirs, train_layer
from .evaluate import condition_key, run_task, trial


class DaggerError(ValueError):
    """A run that DAgger cannot refine; the message says why."""


def align(visited: np.ndarray, demo: np.ndarray) -> tuple[np.ndarray, float]:
    """The non-decreasing indices p_k into demo (T, D) that minimise Σ_k |visited_k − demo_{p_k}|², and the mean
    of that cost over k. visited (K, D)."""
    cost = ((visited[:, None, :] - demo[None, :, :]) ** 2).sum(-1)  # (K, T)
    K, T = cost.shape
    acc = cost[0].copy()
    back = np.zeros((K, T), int)
    idx = np.arange(T)
    for k in range(1, K):
        prefix = np.minimum.accumulate(acc)
        back[k] = np.maximum.accumulate(np.where(acc == prefix, idx, 0))  # where each prefix minimum lies
        acc = cost[k] + prefix
    p = np.empty(K, int)
    p[-1] = int(np.argmin(acc))
    for k in range(K - 1, 0, -1):
        p[k - 1] = back[k, p[k]]
    return p, float(acc[p[-1]] / K)


LABELS = ("clock", "progress", "ahead")


def relabel(visited: np.ndarray, demos: list[np.ndarray], grid: int, horizons: int,
            label: str = "clock") -> tuple[np.ndarray, dict]:
    """visited (K, 3n): follower states read every `grid` model steps; demos: (T, 6n) step vectors at the model
    period. Aligned on the joint angles to the closest demonstration; the label of step k is that demonstration's
    step vector at i_k + h·grid for h = 1 … horizons (held at its end): (K, horizons, 6n). i_k: "clock" the
    demonstration's time k·grid (the operator's plan runs on time); "progress" the aligned index p_k (go on from
    where you are); "ahead" the later of the two."""
    if label not in LABELS:
        raise DaggerError(f"unknown label {label!r}: expected one of {', '.join(LABELS)}")
    angles = slice(0, visited.shape[1], 3)
    fits = [align(visited[:, angles], d[:, angles]) for d in demos]
    best = int(np.argmin([c for _, c in fits]))
    p, cost = fits[best]
    demo = demos[best]
    clock = grid * np.arange(len(p))
    base = {"clock": clock, "progress": p, "ahead": np.maximum(p, clock)}[label]
    at = np.minimum(base[:, None] + grid * np.arange(1, horizons + 1)[None, :], len(demo) - 1)
    lag_steps = p - clock  # > 0: ahead of the demonstration's clock; < 0: behind it
    return demo[at], {"demo": best, "mean_sq_angle_error_rad2": cost, "final_lag_s": float(lag_steps[-1] * MODEL_PERIOD_S)}


class _ReadsOfUpper:
    """A policy that also keeps the follower state at each of its upper layer's refreshes."""

    def __init__(self, policy: Policy):
        self.policy, self.model_period_s = policy, policy.model_period_s
        self.reads: list[np.ndarray] = []

    def reset(self) -> None:
        self.policy.reset()
        self.reads = []

    def step(self, follower_state: np.ndarray, t: int) -> np.ndarray:
        if t % self.policy.upper_period == 0:
            self.reads.append(np.array(follower_state, float))
        return self.policy.step(follower_state, t)


def dagger(run: Path, gains: Gains, rounds: int = 3, rollouts: int = 4, epochs: int = 100, seed: int = 0,
           data: Path | None = None, label: str = "clock", progress: bool = True) -> dict:
    """`rounds` rounds of `rollouts` perturbed rollouts per trained condition, each followed by `epochs` epochs
    of fine-tuning of RUN/upper. Returns rounds.json's content."""
    run = Path(run)
    if not (run / "config.json").exists():
        raise DaggerError(f"{run}: not a run folder of bil train (no config.json)")
    manifest = json.loads((run / "config.json").read_text())
    if manifest.get("kind") != "hierarchy":
        raise DaggerError(f"{run}: DAgger refines a hierarchy's upper layer; this is not a Proposed I or II run")
    if len(members := layer_dirs(manifest, "upper")) > 1:
        raise DaggerError(f"{run}: its upper layer is an ensemble of {len(members)}; DAgger refines one "
                          "upper layer (train without --upper-ensemble)")
    upper_dir = run / "upper"
    config = json.loads((upper_dir / "config.json").read_text())
    cfg = TrainConfig(**config["train"])
    if cfg.ar != 1:
        raise DaggerError(f"{upper_dir}: trained at autoregressive number {cfg.ar}; DAgger's labels are targets "
                          "for the measured state at every step, so the upper layer must train at --upper-ar 1")
    data = Path(data or config["data"])
    if not (data / "meta" / "info.json").exists():
        raise DaggerError(f"{data}: the run's demonstrations are not there (pass --data)")
    episodes = load_dataset(data)
    model_cfg = ModelConfig.from_dict(config["model"])
    scheme, grid = make_scheme(model_cfg.scheme, model_cfg.n_joints), config["grid"]
    demos: dict[str, list[np.ndarray]] = {}
    for i in config["train_episodes"]:  # the training episodes only: validation stays unseen
        demos.setdefault(condition_key(episodes[i].meta["condition"]), []).append(decimate(episodes[i])[0])
    everyone = [d for ds in demos.values() for d in ds]  # for a condition whose demonstrations all validate
    info = run_task(run)
    conditions = info["trained_conditions"]

    folder = upper_dir / "dagger"
    folder.mkdir(exist_ok=True)
    log_path = folder / "rounds.json"
    asked = {"label": label, "rollouts": rollouts, "epochs_per_round": epochs, "seed": seed}
    if log_path.exists():
        log = json.loads(log_path.read_text())
        if {k: log.get(k) for k in asked} != asked:
            raise DaggerError(f"{log_path}: holds rounds made with {({k: log.get(k) for k in asked})}; these "
                              f"settings ({asked}) would mix with them: use a copy of the run made before DAgger")
    else:  # the upper layer's epochs before DAgger (fewer than planned if a time budget stopped it)
        log = asked | {"base_epochs": json.loads((upper_dir / "metrics.json").read_text())["epochs_trained"],
                       "rounds": []}
    labelled: list[tuple[np.ndarray, np.ndarray]] = []
    for r in range(rounds):
        path = folder / f"round-{r}.npz"
        if r < len(log["rounds"]):  # finished: its data only
            labelled += _load_round(path)[0]
            continue
        t0 = time.perf_counter()
        if not path.exists():
            policy = _ReadsOfUpper(Policy(run))
            new, successes, lags = [], 0, []
            children = np.random.SeedSequence([seed, 7919, r]).spawn(len(conditions) * rollouts)
            bar = tqdm(total=len(children), desc=f"dagger round {r + 1}/{rounds}", unit="rollout", disable=not progress)
            for c, cond in enumerate(conditions):
                for k in range(rollouts):
                    verdict = trial(policy, info, cond, np.random.default_rng(children[c * rollouts + k]), gains)[4]
                    visited = np.stack(policy.reads)
                    future, fit = relabel(visited, demos.get(condition_key(cond), everyone), grid, scheme.max_horizon,
                                          label)
                    step = np.zeros((len(visited), future.shape[2]))
                    step[:, :visited.shape[1]] = visited
                    new.append((step, future))
                    successes += verdict["success"]
                    lags.append(fit["final_lag_s"])
                    bar.update()
                    bar.set_postfix(success=f"{successes}/{bar.n}")
            bar.close()
            _save_round(path, new, {"success": successes / len(children), "rollouts": len(children),
                                    "median_final_lag_s": float(np.median(lags)),
                                    "rollout_seconds": time.perf_counter() - t0})
        pairs, measured = _load_round(path)
        labelled += pairs
        t0 = time.perf_counter()
        target = log["base_epochs"] + (r + 1) * epochs
        metrics = train_layer(upper_dir, episodes, model_cfg, replace(cfg, epochs=target), grid, config["data"],
                              progress=progress, labelled=labelled)
        log["rounds"].append(measured | {"round": r + 1, "epochs": target, "labelled_sequences": len(labelled),
                                         "val_loss": metrics["val_loss"],
                                         "fine_tune_seconds": time.perf_counter() - t0})
        write_json(log_path, log)
    return log


def _save_round(path: Path, pairs: list[tuple[np.ndarray, np.ndarray]], measured: dict) -> None:
    arrays = {f"{kind}_{i}": a for i, pair in enumerate(pairs) for kind, a in zip(("visited", "future"), pair)}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, measured=json.dumps(measured), **arrays)


def _load_round(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict]:
    """A round's (visited, future) pairs and what it measured, read once."""
    with np.load(path) as z:
        n = sum(1 for k in z.files if k.startswith("visited_"))
        return [(z[f"visited_{i}"], z[f"future_{i}"]) for i in range(n)], json.loads(str(z["measured"]))
