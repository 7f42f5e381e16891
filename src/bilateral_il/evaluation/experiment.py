"""`bil experiment`: one of the paper's four experiments end to end on the simulator. Collect demonstrations at the
trained conditions → train each method → evaluate it at the trained and held-out conditions → DIR/results.json,
DIR/report.md and figures. Each stage leaves its output in DIR and is skipped once that output is complete, so an
interrupted experiment continues where it stopped (a training run resumes from its last checkpoint).

DIR/experiment.json  what was asked (experiment, preset, seed); another request in the same DIR needs --force
DIR/data/            the demonstrations (a dataset of `bil collect`)
DIR/runs/<method>/   one run folder per method (`bil train`'s layout; `bil eval` accepts it)
DIR/eval/<method>/   `bil eval`'s output for the selected checkpoints at every condition
DIR/figures/         ink traces per method per condition, loss curves, the PE-divergence figure
"""

from __future__ import annotations

import gc
import hashlib
import json
import math
import multiprocessing
import os
import platform
import re
import shutil
import statistics
import threading
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

from tqdm import tqdm

from ..control import preset as gain_preset
from ..data import load_dataset
from ..data.preprocess import decimate
from ..io import atomic_path, write_json
from ..memory import keep_freed_memory, release_freed_memory
from ..operator import Task
from ..operator.collect import collect, default_repetitions
from ..tasks import JUDGE_VERSION, SIZE_RANGE
from ..training.runs import HIERARCHIES, layer_dirs, layer_names, train_run, write_hierarchy_manifest
from .dagger import dagger
from .evaluate import TRIAL_MARGIN_TEXTS, condition_key, demonstration_failure, evaluate, rejudge
from .recipes import FOUND_RECIPE, RECIPES, RUN_TIME_ROWS, ExperimentError, Recipe, recipe
from .select import select_upper

TRAINED = {"write": (70.0, 45.0, 20.0), "wipe": (0.0, 10.0, 20.0)}
HELD_OUT = {"write": (60.0, 35.0), "wipe": (5.0, 15.0)}


@dataclass(frozen=True)
class Method:
    """A row of the paper's tables: a core or hierarchy, its scheme and the training options of `bil train`."""

    model: str
    scheme: str
    settings: dict = field(default_factory=dict)
    key_suffix: str = ""

    @property
    def key(self) -> str:
        return f"{self.model}-{self.scheme}{self.key_suffix}"


@dataclass(frozen=True)
class Preset:
    episodes_per_condition: int
    letters: int | None
    """Letters per episode, in whole texts (2: two B's, or one ABC); None: the paper's (4 B's, 3 ABC's). Wiping
    episodes are the paper's (2 wipes)."""
    epochs: int
    """Of a flat model and of a hierarchy's lower layer."""
    upper_epochs: int
    """Of a hierarchy's upper layer: cheap (20× fewer steps), and the paper trains it far longer (40000 epochs)."""
    checkpoint_every: int
    trials: int
    """Perturbed trials per condition per selected checkpoint."""
    selection: int
    """Checkpoints tested: 1 (E_med) or 5 (E_med, E_med ± Δ, E_med ± 2Δ, the paper's)."""
    size_scale: float
    """Node sizes of the flat baselines relative to the paper's Optuna results (spec-models §6)."""
    methods: str
    """"core": Proposed I, LSTM at AR 1 and 20, CW-RNN; "study": the paper's main rows, one scheme each (Proposed I
    and II F2FL, LSTM, CW-RNN, FS-RNN, MTRNN F2L; write-b: Proposed I and the LSTM at AR 1, 5, 20); "all": every
    method of the paper's tables."""
    tune_trials: int = 8
    """Optuna trials per method with --tune (each trains for a quarter of `epochs`)."""
    train_budget_s: float | None = None
    """Training seconds per layer; a method still short of its epochs then stops there and is reported as such."""


PRESETS = {
    "quick": Preset(episodes_per_condition=4, letters=2, epochs=30, upper_epochs=400, checkpoint_every=10,
                    trials=3, selection=1, size_scale=0.5, methods="core", tune_trials=4, train_budget_s=300.0),
    "standard": Preset(episodes_per_condition=3, letters=None, epochs=150, upper_epochs=1500, checkpoint_every=10,
                       trials=10, selection=1, size_scale=0.5, methods="study", train_budget_s=300.0),
    "paper": Preset(episodes_per_condition=10, letters=None, epochs=300, upper_epochs=3000, checkpoint_every=10,
                    trials=1, selection=5, size_scale=1.0, methods="all", tune_trials=20, train_budget_s=200.0),
}

# The paper's Optuna results (spec-models §6), by experiment task: node sizes per method.
PAPER_SIZES = {
    "B": {"cwrnn": {"modules": 5, "hidden": 400}, "fsrnn": {"hidden": 650},
          "mtrnn": {"fast": 550, "slow": 150, "tau_fast": 10.0, "tau_slow": 350.0}, "lstm": {"hidden": 200, "layers": 2},
          "prop1": {"upper_hidden": 120, "hidden": 100}, "prop2": {"upper_hidden": 170, "hidden": 170}},
    "ABC": {"cwrnn": {"modules": 4, "hidden": 480}, "fsrnn": {"hidden": 550},
            "mtrnn": {"fast": 550, "slow": 250, "tau_fast": 10.0, "tau_slow": 150.0}, "lstm": {"hidden": 110, "layers": 1},
            "prop1": {"upper_hidden": 120, "hidden": 100}, "prop2": {"upper_hidden": 170, "hidden": 170}},
    "wipe": {"cwrnn": {"modules": 4, "hidden": 360}, "fsrnn": {"hidden": 850},
             "mtrnn": {"fast": 550, "slow": 50, "tau_fast": 10.0, "tau_slow": 300.0}, "lstm": {"hidden": 200, "layers": 2},
             "prop1": {"upper_hidden": 120, "hidden": 100}, "prop2": {"upper_hidden": 170, "hidden": 170}},
}

# The paper's reported results, set beside ours in the report (success per condition; training seconds on an
# RTX 2080 SUPER, upper + lower for the hierarchies). Experiment 1 reports success at all five heights as a mark.
PAPER_RESULTS = {
    "write-b": {"lstm-f2fl-ar1": "failure", "lstm-f2fl-ar5": "failure", "lstm-f2fl-ar20": "success at all heights",
                "cwrnn-f2fl": "success at all heights (AR 20)", "fsrnn-f2fl": "success at all heights (AR 20)",
                "mtrnn-f2l": "success at all heights"},
    "write-abc": {"success_rate": {"prop1-f2fl": {"70": 1.0, "60": 0.4, "45": 1.0, "35": 0.4, "20": 1.0},
                                   "prop2-f2fl": {"70": 1.0, "60": 1.0, "45": 1.0, "35": 1.0, "20": 1.0},
                                   "prop2-fl2fl": {"70": 1.0, "60": 0.0, "45": 1.0, "35": 1.0, "20": 1.0},
                                   "cwrnn-f2fl": {"70": 0.4, "60": 0.4, "45": 0.4, "35": 0.8, "20": 0.8},
                                   "fsrnn-f2fl": {"70": 0.8, "60": 0.4, "45": 0.6, "35": 0.2, "20": 0.2},
                                   "mtrnn-f2l": {"70": 0.4, "60": 0.4, "45": 0.6, "35": 0.8, "20": 0.8}},
                  "train_seconds": {"prop1-f2fl": 1300 + 898, "prop2-f2fl": 1815 + 183, "cwrnn-f2fl": 37816,
                                    "mtrnn-f2l": 71024},
                  "verdict": {"prop1-f2fl": "success", "prop1-fl2fl": "failure", "prop2-f2fl": "success",
                              "prop2-fl2fl": "partial success", "cwrnn-f2fl": "success", "fsrnn-f2fl": "partial success",
                              "mtrnn-f2l": "success", "mtrnn-fl2fl": "failure", "lstm-f2fl": "failure"}},
    "wipe": {"success_rate": {"prop1-f2fl": {"20": 1.0, "15": 1.0, "10": 0.8, "5": 0.8, "0": 1.0},
                              "prop2-f2fl": {"20": 1.0, "15": 1.0, "10": 0.8, "5": 0.8, "0": 0.6},
                              "prop2-fl2fl": {"20": 0.0, "15": 0.0, "10": 0.2, "5": 0.0, "0": 0.8},
                              "cwrnn-f2fl": {"20": 0.4, "15": 0.6, "10": 0.0, "5": 0.4, "0": 0.8},
                              "mtrnn-f2l": {"20": 1.0, "15": 0.8, "10": 1.0, "5": 0.8, "0": 1.0}},
             "train_seconds": {"prop1-f2fl": 1344 + 3380, "prop2-f2fl": 3616 + 544, "mtrnn-f2l": 75324},
             "verdict": {"prop1-f2fl": "success", "prop1-fl2fl": "failure", "prop2-f2fl": "success",
                         "prop2-fl2fl": "partial success", "cwrnn-f2fl": "partial success", "fsrnn-f2fl": "failure",
                         "mtrnn-f2l": "success", "mtrnn-fl2fl": "failure", "lstm-f2fl": "failure"}},
}


@dataclass(frozen=True)
class Experiment:
    name: str
    kind: str
    """"write" or "wipe"."""
    text: str | None
    sizes: str
    """Which of PAPER_SIZES."""
    hierarchy_ar: tuple[int, int]
    """(upper, lower) autoregressive numbers of the hierarchies: experiment 2 used 5 and 1, experiment 4 5 and 5."""
    found_recipe: str | None = None
    """The departure from the paper run beside its recipe for the hierarchies when --recipes is not given."""
    quick_trials: int | None = None
    """Trials per condition at the quick preset in place of its 3 (None: 3): write-b's 12 s episodes afford the 10
    a condition that issue 6 asks of a success rate within the preset's 15 minutes; wiping's and ABC's do not."""
    standard_budget_s: float | None = None
    """Training seconds per layer at the standard preset in place of its 300 (None: 300): write-abc trains 20 layers
    and evaluates 10 methods there (~41 min of one process), so its layers get 180 s each (31 min on 2 processes)
    to keep the preset to its hour."""
    judged_texts: int | None = None
    """The texts at the start of a trial that it runs for and that decide its success (None: a whole demonstration
    file's). write-abc: 1, the paper's task (one ABC in about 20 s, §V-B), where a file holds three. Wiping keeps
    its whole file of two wipes: judged on its first wipe alone against the nominal template, 7 of 12 of its own
    demonstrations fail (direction 1 86-97 % erased; the whole file's two passes: 3 of 12), so the erasing
    thresholds, calibrated on two wipes, would first need calibrating for one (`bil eval --judged-texts 1`)."""

    def methods(self, which: str) -> list[Method]:
        up, low = self.hierarchy_ar
        # The upper layer sees 20x fewer steps per sequence: larger batches keep its epochs cheap.
        prop = lambda m, s: Method(m, s, {"ar": low, "upper_ar": up, "upper_batch_size": 64})  # noqa: E731
        ar20 = {"ar": 20, "batch_size": 64}  # AR 20 steps one by one: larger batches amortise that
        if self.name == "write-xyz":  # the reused lower layer of write-abc's Proposed II, nothing trained on XYZ
            return [prop("prop2", "f2fl")]
        core = [prop("prop1", "f2fl"), Method("lstm", "f2fl", {"ar": 1}, "-ar1"), Method("lstm", "f2fl", ar20, "-ar20"),
                Method("cwrnn", "f2fl", ar20)]
        if which == "core":
            return core
        baselines = [Method("fsrnn", "f2fl", ar20), Method("mtrnn", "f2l", {"ar": 1}),
                     Method("mtrnn", "fl2fl", {"ar": 1})]  # MTRNN FL2FL at 1: at 20 it did not finish in 24 h
        hierarchies = [prop("prop1", "fl2fl"), prop("prop2", "f2fl"), prop("prop2", "fl2fl")]
        if which == "study":  # one scheme per method: the paper's main rows
            hierarchies, baselines = hierarchies[1:2], baselines[:2]
        if self.name == "write-b":  # the autoregressive-number study of experiment 1
            return core[:1] + (hierarchies if which == "all" else []) + \
                [Method("lstm", "f2fl", {"ar": n, "batch_size": 16 if n == 1 else 64}, f"-ar{n}") for n in (1, 5, 20)] + \
                core[3:] + baselines
        return core[:1] + hierarchies + [Method("lstm", "f2fl", ar20), core[3]] + baselines

    def tasks(self, preset: Preset, conditions) -> list[Task]:
        text = "ABC" if self.name == "write-xyz" else self.text
        if self.kind == "write":
            reps = default_repetitions(self.kind, text) if preset.letters is None else \
                max(1, round(preset.letters / len(text)))
            return [Task("write", text, reps, paper_height_mm=c) for c in conditions]
        return [Task("wipe", repetitions=default_repetitions(self.kind, ""), tilt_deg=c) for c in conditions]


SELECTION_TRIALS = 3
"""Rollouts per trained condition that score each candidate upper layer of `upper-select`."""

EXPERIMENTS = {
    "write-b": Experiment("write-b", "write", "B", "B", (5, 1), FOUND_RECIPE, quick_trials=10),
    "write-abc": Experiment("write-abc", "write", "ABC", "ABC", (5, 1), FOUND_RECIPE, standard_budget_s=180.0,
                            judged_texts=1),
    "write-xyz": Experiment("write-xyz", "write", "XYZ", "ABC", (5, 1), FOUND_RECIPE),
    "wipe": Experiment("wipe", "wipe", None, "wipe", (5, 5)),
}


def method_settings(method: Method, experiment: Experiment, preset: Preset) -> dict:
    """The paper's sizes; a preset's size_scale shrinks the flat baselines (the hierarchies' layers are small)."""
    scale = 1.0 if method.model in HIERARCHIES else preset.size_scale
    sizes = {k: (max(4, int(round(v * scale))) if k in ("hidden", "upper_hidden", "fast", "slow") else v)
             for k, v in PAPER_SIZES[experiment.sizes][method.model].items()}
    if "modules" in sizes:  # CW-RNN modules split the hidden units evenly
        sizes["hidden"] = max(1, round(sizes["hidden"] / sizes["modules"])) * sizes["modules"]
    return {"epochs": preset.epochs, "upper_epochs": preset.upper_epochs, "checkpoint_every": preset.checkpoint_every,
            "max_train_seconds": preset.train_budget_s, **sizes, **method.settings}


def recipe_settings(method: Method, experiment: Experiment, preset: Preset, chosen: Recipe) -> dict:
    """What a method trains with under a recipe: method_settings, the recipe's training options, its upper epochs."""
    settings = method_settings(method, experiment, preset) | chosen.train
    if method.model in HIERARCHIES:
        for key, scale in (("upper_epochs", chosen.upper_epoch_scale), ("epochs", chosen.lower_epoch_scale)):
            settings[key] = max(1, round(settings[key] * scale))
    return settings


def tuned_sizes(method: Method, preset: Preset, episodes, out: Path, seed: int, progress: bool) -> dict:
    """--tune: Optuna over the method's sizes (of its lower or only layer, and a hierarchy's upper node size) with
    `bil tune`'s objective, each trial a quarter of the preset's epochs; the study resumes in out."""
    from ..training import TrainConfig
    from ..training.tune import tune

    epochs = max(2, preset.epochs // 4)
    cfg = TrainConfig(epochs=epochs, ar=method.settings.get("ar", 1), checkpoint_every=max(1, epochs // 4), seed=seed)
    best = tune(episodes, method.model, method.scheme, None, cfg, preset.tune_trials, out, None, method.key,
                progress)["best_params"] or {}
    if "units_per_module" in best:
        best = best | {"hidden": best["modules"] * best.pop("units_per_module")}
    return best


def selected_checkpoints(history: list[dict], every: int, count: int) -> list[int]:
    """The paper's selection (§IV): E_med from the validation-loss curve (here: the checkpoint with the lowest
    validation loss that leaves room for the window), then E_med, E_med ± Δ, E_med ± 2Δ. The paper's Δ = 1000 of
    tens of thousands of epochs becomes a tenth of the run, a whole number of checkpoint intervals."""
    loss = {h["epoch"]: float(h["val_loss"]) for h in history if h["val_loss"] != ""}  # one per checkpoint on disk
    ckpts = sorted(loss)
    if not ckpts:
        raise ExperimentError("the run has no checkpoint with a validation loss to select from")
    epochs = ckpts[-1]  # the run's length, also when a time budget ended it early
    if count == 1:
        return [min(ckpts, key=loss.get)]
    delta = max(every, round(epochs / 10 / every) * every)
    fits = [c for c in ckpts if c - 2 * delta >= every and c + 2 * delta <= epochs] or ckpts
    e_med = min(fits, key=loss.get)
    return [c for c in (e_med + k * delta for k in (-2, -1, 0, 1, 2)) if c in loss]


def _layers(run: Path) -> dict[str, Path]:
    """A run folder's layer folders: a hierarchy's upper and lower, or the flat model's run itself."""
    return {"upper": run / "upper", "lower": run / "lower"} if (run / "lower").exists() else {"model": run}


def _members(run: Path, name: str) -> list[Path]:
    """A hierarchy's upper or lower layer folders: RUN/upper or RUN/lower, and the other members of an ensemble."""
    return [run / d for d in layer_dirs(json.loads((run / "config.json").read_text()), name)]


def _selected_layer(run: Path) -> Path:
    """The layer whose losses are reported: the lower one, or the model."""
    return list(_layers(run).values())[-1]


def _history(layer: Path) -> list[dict]:
    import torch

    return torch.load(layer / "last.pt", weights_only=False)["history"]


def _tested_checkpoints(run: Path, preset: Preset, on_upper: bool) -> tuple[str, list[int]]:
    """The layer whose checkpoints the evaluation tests ("upper" with on_upper, the paper's selection; else "lower"
    or "model") and those checkpoints."""
    layers = _layers(run)
    name = "upper" if on_upper else list(layers)[-1]
    if name != "model":  # an ensemble's members run at one epoch: one that each of them reached
        histories = [_history(d) for d in _members(run, name)]
        last = min(h[-1]["epoch"] for h in histories)
        checkpoints = [h for h in histories[0] if h["val_loss"] != ""]
        # Time budgets can end a member before the first one's first checkpoint: then that one (each other member
        # at its checkpoint nearest to it, Policy).
        history = [h for h in checkpoints if h["epoch"] <= last] or checkpoints[:1]
    else:
        history = _history(layers[name])
    return name, selected_checkpoints(history, preset.checkpoint_every, preset.selection)


def _train_seconds(run: Path) -> float:
    """Every layer's training time, DAgger's rollouts (its fine-tuning is in the upper layer's), and for a selected
    upper layer every candidate's training and rollouts instead of the kept one's training alone."""
    dagger_log = run / "upper" / "dagger" / "rounds.json"
    rollouts = sum(r["rollout_seconds"] for r in json.loads(dagger_log.read_text())["rounds"]) if dagger_log.exists() else 0
    layers = _layers(run)
    layers = _members(run, "upper") + _members(run, "lower") if "upper" in layers else list(layers.values())
    selection = run / "selection.json"
    if selection.exists():
        rollouts += json.loads(selection.read_text())["seconds"]
        layers = layers[-1:]
    return rollouts + float(sum(json.loads((d / "metrics.json").read_text())["train_seconds"] for d in layers))


def _epochs(run: Path) -> dict:
    """Per layer: epochs trained (with the share of a last epoch its budget cut, e.g. 0.25), planned, and whether
    the time budget ended the training."""
    def trained(m: dict) -> float:  # rounded down: a cut epoch never reads as whole
        # runs written before epochs_share: their last epoch's share (a8b50c4), or whole epochs (before it)
        epochs = m.get("epochs_share", m.get("epochs_trained", m["epochs"]) - 1 + m.get("last_epoch_share", 1.0))
        return round(epochs) if abs(epochs - round(epochs)) < 1e-9 else math.floor(epochs * 100 + 1e-6) / 100

    out = {}
    for name, d in _layers(run).items():
        ms = [json.loads((m / "metrics.json").read_text()) for m in (_members(run, name) if name != "model" else [d])]
        out[name] = {"trained": min(trained(m) for m in ms), "planned": ms[0]["epochs"],
                     "budget_stopped": any(m.get("budget_stopped", False) for m in ms)}  # an ensemble's least
    return out


def _done(layer: Path, epochs: int) -> bool:
    if not (layer / "metrics.json").exists():
        return False
    metrics = json.loads((layer / "metrics.json").read_text())
    return metrics["epochs"] >= epochs or metrics.get("budget_stopped", False)  # more: DAgger fine-tuned it


_EPOCHS_OF = {"upper": "upper_epochs", "lower": "epochs"}
"""The setting that holds a hierarchy layer's epochs."""


def _trained(run: Path, settings: dict, hierarchy: bool, seed: int) -> bool:
    if hierarchy and not (run / "config.json").exists():  # killed before the manifest was written
        return False
    layers = {run / name: settings[_EPOCHS_OF[layer]] for layer in _EPOCHS_OF
              for name in layer_names(settings, seed, layer)} if hierarchy else {run: settings["epochs"]}
    return all(_done(d, epochs) for d, epochs in layers.items())


def _upper_only(chosen: Recipe) -> bool:
    return all(k.startswith("upper_") for k in chosen.train) and \
        (chosen.dart_force_n, chosen.data_scale, chosen.lower_data_scale, chosen.upper_candidates) == (0.0, 1, 1, 1)


def _shared_lower(job: _TrainJob, settings: dict) -> dict:
    """A recipe that changes only a hierarchy's upper layer reuses the lower layer of the paper-recipe run of the
    same data (`bil train --lower-from`): train_run's keyword arguments, {} when it trains both layers."""
    if not job.shares_lower():
        return {}
    if (job.run / "lower" / "metrics.json").exists():  # copied before an interruption
        return {"layer": "upper"}
    base = job.base
    return {"lower_from": base} if (base / "config.json").exists() and _done(base / "lower", settings["epochs"]) else {}


def _direct_teaching(out: Path, heights, repetitions: int, seed: int, gains, progress: bool) -> dict:
    """Experiment 3: the XYZ trajectory taught by moving the follower by hand, one per paper height."""
    trajectories = {}
    for h in heights:
        path = out / f"xyz-{h:g}mm"
        if not (path / "meta" / "info.json").exists():
            collect([Task("write", "XYZ", repetitions, paper_height_mm=h)], 1, seed, gains, path, force=True,
                    progress=progress, direct_teaching=True)
        episode = load_dataset(path)[0]
        trajectories[h] = (decimate(episode)[0][:, :3 * episode.n_joints], episode.duration_s)
    return trajectories


@dataclass(frozen=True)
class _TrainJob:
    """One method under one recipe to train into `run`, on the demonstrations in `data` (its lower layer on
    `lower_data`); `base` is the run of the same method under the paper's recipe."""

    key: str
    recipe_name: str
    method: Method
    run: Path
    settings: dict
    data: Path
    lower_data: Path
    tune_dir: Path | None
    base: Path
    reused: bool = False
    judged_texts: int | None = None
    """The texts at the start of a trial that it runs for and that decide it (None: the whole file's)."""

    def shares_lower(self) -> bool:
        """Reuses the lower layer of `base` (so trains after it): a recipe that changes only the upper layer."""
        return self.method.model in HIERARCHIES and self.run != self.base and not self.reused and \
            _upper_only(recipe(self.recipe_name))

    def layers(self) -> int:
        """How many layers the job trains: the cost it is scheduled by."""
        if self.method.model not in HIERARCHIES:
            return 1
        return (self.settings.get("upper_ensemble") or 1) * recipe(self.recipe_name).upper_candidates + \
            (0 if self.shares_lower() else self.settings.get("lower_ensemble") or 1)

    def parts(self, seed: int) -> list[str | None]:
        """What trains on a process of its own: each lower and each upper layer of a hierarchy's ensembles apart
        (the layers learn independently, the paper's point), so that one run's layers use both cores; [None]: the
        whole job at once (a flat model, a reused or tuned run, one that selects, refines or shares layers)."""
        chosen = recipe(self.recipe_name)
        if self.method.model not in HIERARCHIES or self.reused or self.tune_dir is not None or self.shares_lower() \
                or chosen.upper_candidates > 1 or chosen.dagger_rounds:
            return [None]
        return [*layer_names(self.settings, seed, "lower"), *layer_names(self.settings, seed, "upper")]

    def summary(self, settings: dict) -> dict:
        return {"run_dir": str(self.run), "train_seconds": _train_seconds(self.run), "settings": settings,
                "recipe": self.recipe_name, "data": str(self.data), "epochs": _epochs(self.run)}


def train_as_a_worker() -> None:
    """How an experiment's worker processes train (and scripts that retrain their layers): one torch thread, and
    the memory training frees kept in the heap for its next step."""
    import torch

    torch.set_num_threads(1)
    keep_freed_memory()


def _worker_init() -> None:
    """Each worker process trains as a worker, and ends as soon as the experiment's process is gone (killed), so
    that no layer trains on unseen and a rerun resumes from what was saved."""
    train_as_a_worker()
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _released(task, *args, **kwargs):
    """task(*args, **kwargs) in a worker, then its freed memory handed back to the system: glibc keeps a big task's
    freed gigabytes in the process under whatever small allocation outlived them, and the next big task beside it
    then no longer fits (write-abc paper: a worker evaluating after MTRNN F2L still held 12 GB beside MTRNN FL2FL's
    12 GB, 23.9 of 24 GB in use)."""
    try:
        return task(*args, **kwargs)
    finally:
        gc.collect()
        release_freed_memory()


def _train(job: _TrainJob, preset: Preset, seed: int, gains, progress: bool = False,
           datasets: dict | None = None, part: str | None = None) -> dict:
    """Train (or resume) one job's run, or the one layer `part` of it (one of `job.parts`); returns its settings
    (with --tune, the tuned sizes in them). `datasets`: demonstrations loaded so far, by folder name (those
    this job loads are added)."""
    m, run, chosen, settings = job.method, job.run, recipe(job.recipe_name), dict(job.settings)
    if job.reused:
        return settings
    loaded = datasets if datasets is not None else {}

    def episodes(folder: Path) -> list:
        if folder.name not in loaded:
            loaded[folder.name] = load_dataset(folder)
        return loaded[folder.name]

    data = job.data
    if part is not None:  # the manifest is written once every part is done (_train_on_processes)
        layer = "lower" if part in layer_names(settings, seed, "lower") else "upper"
        if not _done(run / part, settings[_EPOCHS_OF[layer]]):
            folder = job.lower_data if layer == "lower" else data
            train_run(run, episodes(folder), m.model, m.scheme, settings, seed, str(folder), progress=progress,
                      layer=layer, member=layer_names(settings, seed, layer).index(part))
        return settings
    if job.tune_dir is not None:
        settings |= tuned_sizes(m, preset, episodes(data), job.tune_dir, seed, progress)
    if not _trained(run, settings, m.model in HIERARCHIES, seed):
        if m.model in HIERARCHIES and (chosen.lower_data_scale > 1 or chosen.upper_candidates > 1):
            train_run(run, episodes(job.lower_data), m.model, m.scheme, settings, seed, str(job.lower_data),
                      progress=progress, layer="lower")  # each layer on its own demonstrations
            # Candidates roll out with the lower checkpoint the evaluation runs, at their last upper epoch
            # (the paper preset then evaluates E_med ± 2Δ of the kept upper layer, the lower at its last).
            if chosen.upper_candidates > 1:
                lower_ckpt = None if preset.selection > 1 else _tested_checkpoints(run, preset, False)[1][0]
                select_upper(run, episodes(data), m.model, m.scheme, settings, chosen.upper_candidates, gains, seed,
                             SELECTION_TRIALS, str(data), lower_ckpt, progress, job.judged_texts)
            else:
                train_run(run, episodes(data), m.model, m.scheme, settings, seed, str(data), progress=progress,
                          layer="upper")
        else:
            train_run(run, episodes(data), m.model, m.scheme, settings, seed, str(data), progress=progress,
                      **_shared_lower(job, settings))
    if chosen.dagger_rounds and m.model in HIERARCHIES:  # resumes; finished rounds are skipped
        dagger(run, gains, chosen.dagger_rounds, seed=seed, data=data, progress=progress)
    if job.parts(seed) != [None]:  # a run that --jobs 2 may have split and left before listing its members
        _list_members(job, settings, seed)
    return settings


def _list_members(job: _TrainJob, settings: dict, seed: int) -> None:
    """The manifest of a hierarchy run trained in parts, once every part is done: its layers by name."""
    write_hierarchy_manifest(job.run, job.method.model, job.method.scheme,
                             uppers=layer_names(settings, seed, "upper"), lowers=layer_names(settings, seed, "lower"))


def _evaluate(job: _TrainJob, preset: Preset, conditions: list[dict], seed: int, gains, out: Path,
              trajectories: dict | None = None, progress: bool = False) -> dict:
    """Evaluate (or read back) one trained job at every condition into out/eval/<key>: what results.json keeps of
    it beside its training (an evaluation judged on other texts than the job's is run again). `trajectories`
    (write-xyz): a direct-teaching trajectory per height drives the lower layer."""
    run, eval_dir = job.run, out / "eval" / _path_name(job.key)
    run_time = recipe(job.recipe_name).run_time(job.method.model)
    # The paper selects E_med, E_med ± Δ, ± 2Δ on a hierarchy's upper layer (§IV-B), the lower at its last epoch.
    # With one checkpoint (quick, standard) the upper runs at its last epoch and the lower at its best validation
    # loss: the upper's validation loss at AR 5 is no guide to the closed loop (its best epoch wrote worse B's).
    on_upper = preset.selection > 1 and trajectories is None and "upper" in _layers(run)
    selected, ckpts = _tested_checkpoints(run, preset, on_upper)
    if trajectories is None:
        info = _evaluated(run, eval_dir, job.judged_texts) or \
            evaluate(run, conditions, preset.trials, seed, eval_dir, gains, ckpts, progress=progress,
                     checkpoints_of="upper" if on_upper else "lower", judged_texts=job.judged_texts, **run_time)
        per_condition = info["per_condition"]
    else:
        per_condition = {}
        for cond in conditions:
            trajectory, duration_s = trajectories[next(iter(cond.values()))]
            sub = eval_dir / condition_key(cond)
            xyz = {"text": "XYZ", "repetitions": 1, "duration_s": duration_s}
            info = _evaluated(run, sub, task=xyz) or evaluate(run, [cond], preset.trials, seed, sub, gains, ckpts,
                                                              drive_lower_with=trajectory, progress=progress,
                                                              task=xyz, **run_time)
            per_condition.update(info["per_condition"])
    metrics = json.loads((_selected_layer(run) / "metrics.json").read_text())
    return {"success_rate": {k: v["success_rate"] for k, v in per_condition.items()},
            "paper_verdict": paper_verdict(per_condition),
            **_letter_figures(eval_dir),
            "trials": {k: v["trials"] for k, v in per_condition.items()}, "checkpoints": ckpts,
            "checkpoints_of": selected, "eval_dir": str(eval_dir)} | \
        {k: metrics[k] for k in ("val_loss", "hold_baseline_val_loss", "val_loss_free_running")}


def paper_verdict(per_condition: dict) -> str:
    """The paper's row "Success or Failure" (§V-B): "success" when one tested model (a checkpoint) executes the task
    at every condition, "partial success" when one does at some, "failure" when none does."""
    rates = [v.get("per_checkpoint") or {"only": v["success_rate"]} for v in per_condition.values()]
    models = set().union(*rates)
    if any(all(r.get(m, 0.0) > 0 for r in rates) for m in models):
        return "success"
    return "partial success" if any(x > 0 for r in rates for x in r.values()) else "failure"


def _after(plans: list[_TrainJob]) -> dict:
    """The job each job waits for (None: none): the first one that trains its run, or the one whose lower layer it
    reuses."""
    first = {}
    for job in plans:
        first.setdefault(job.run, job.key)
    return {job.key: first[job.run] if first[job.run] != job.key else
            first.get(job.base) if job.shares_lower() else None for job in plans}


def _train_on_processes(plans: list[_TrainJob], workers: int, preset: Preset, seed: int, gains, progress: bool,
                        evaluation, on_task=None) -> tuple[dict, dict]:
    """Train the jobs on `workers` processes, a hierarchy's layers each on its own (`_TrainJob.parts`), each job
    once the job it waits for is done, and evaluate each (`evaluation(job)`) once it is trained (`_to_start` says
    what a free process takes). Returns each job's settings and its evaluation, by key; `on_task()` after each
    task."""
    after = _after(plans)
    # the big tasks first (they run one at a time, so their chain is the longest), then the jobs with the most
    # layers, a hierarchy's lower layer before its upper ones
    waiting = sorted([(job, part) for job in sorted(plans, key=lambda j: -j.layers()) for part in job.parts(seed)],
                     key=lambda w: not _big(*w, seed, preset))
    parts_left = Counter(job.key for job, _ in waiting)
    running, trained, evaluated = {}, {}, {}
    bar = tqdm(total=len(waiting) + len(plans), desc=f"train and eval on {workers} processes", unit="task",
               disable=not progress, position=1, leave=False)
    with bar, ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_worker_init) as pool:
        while waiting or running:
            for job, part in _to_start(waiting, list(running.values()), after, trained, workers, seed, preset):
                waiting.remove((job, part))
                if part == "eval":
                    future = pool.submit(_released, evaluation, job)
                else:
                    future = pool.submit(_released, _train, job, preset, seed, gains, part=part)
                running[future] = job, part
            finished, _ = wait(running, timeout=1.0, return_when=FIRST_COMPLETED)
            for future in finished:
                job, part = running.pop(future)  # a task's error propagates from result(), after the running ones
                bar.update()
                if on_task is not None:
                    on_task()
                if part == "eval":
                    evaluated[job.key] = future.result()
                    continue
                settings = future.result()
                parts_left[job.key] -= 1
                if not parts_left[job.key]:
                    if part is not None:
                        _list_members(job, settings, seed)
                    trained[job.key] = settings
                    waiting.append((job, "eval"))
            busy = [j.key.split("+")[0] + ("+…" if "+" in j.key else "") + (f" {p}" if p else "")
                    for f, (j, p) in running.items() if f.running()]
            bar.set_postfix_str(", ".join(busy[:workers]), refresh=True)
    return trained, evaluated


def _to_start(waiting: list[tuple[_TrainJob, str | None]], running: list[tuple[_TrainJob, str | None]], after: dict,
              trained: dict, workers: int, seed: int, preset: Preset) -> list[tuple[_TrainJob, str | None]]:
    """The waiting tasks (a job and its part, "eval" its evaluation) that the free processes take now, in order:
    the training tasks whose job's wait is over, a big one only while no other big one runs, and only then the
    evaluations. Training first makes the last tasks evaluations, which the processes share, and not one layer
    then its evaluation on one process while the other has nothing left (write-abc standard lost 4.8 min so)."""
    free = workers - len(running)
    big = any(_big(j, p, seed, preset) for j, p in running)
    chosen = []
    for job, part in [w for w in waiting if w[1] != "eval"] + [w for w in waiting if w[1] == "eval"]:
        if len(chosen) == free:
            break
        if part != "eval" and after[job.key] is not None and after[job.key] not in trained:
            continue
        if big and _big(job, part, seed, preset):
            continue  # a big one waits until no other big one runs
        chosen.append((job, part))
        big = big or _big(job, part, seed, preset)
    return chosen


def _big(job: _TrainJob, part: str | None, seed: int, preset: Preset) -> bool:
    """A task that may take 10 GB, so that two of them at once do not fit 24 GB (measured at write-abc's paper
    preset): a hierarchy's lower layer on more demonstrations than its upper layer (lower-x4: 120 episodes of 3
    ABC's, 10 GB), and a flat model at the paper's sizes (FS-RNN 10 GB, MTRNN 11.6 GB with whole-sequence BPTT)."""
    if part == "eval":  # an evaluation holds one episode at a time
        return False
    if job.method.model not in HIERARCHIES:
        return preset.size_scale >= 1.0
    more = recipe(job.recipe_name).lower_data_scale > 1 and not job.reused
    return more and (part is None or part in layer_names(job.settings, seed, "lower"))  # None: the whole job at once


def preset_of(experiment: Experiment, preset_name: str | Preset) -> tuple[Preset, str]:
    """The preset by name, with the experiment's own quick trials and standard budget (a Preset passed in: as it
    is, named "custom")."""
    if isinstance(preset_name, Preset):
        return preset_name, "custom"
    if preset_name not in PRESETS:
        raise ExperimentError(f"unknown preset {preset_name!r}: expected one of {', '.join(PRESETS)}")
    preset = PRESETS[preset_name]
    if preset_name == "quick" and experiment.quick_trials:
        preset = replace(preset, trials=experiment.quick_trials)
    if preset_name == "standard" and experiment.standard_budget_s:
        preset = replace(preset, train_budget_s=experiment.standard_budget_s)
    return preset, preset_name


def run_experiment(name: str, preset_name: str | Preset, out: Path, seed: int = 0, force: bool = False,
                   progress: bool = True, gains_name: str = "sim", lower_from: Path | None = None,
                   tune: bool = False, only: list[str] | None = None, recipes: list[str] | None = None,
                   trials: int | None = None, train_budget_s: float | None = None, epochs: int | None = None,
                   workers: int = 1, letters: int | None = None) -> dict:
    """preset_name: one of PRESETS, or a Preset (tests run the real pipeline on a tiny one). `only` restricts the
    methods by key; `recipes` runs each method under each of these recipes (the ablation of issue 6); None runs
    every method under the paper's recipe and the hierarchies also under the experiment's found recipe. `trials`,
    `train_budget_s`, `epochs` and `letters` override the preset's. `workers` > 1 trains that many runs at once on
    processes of their own (one torch thread each; the runs and numbers are the same)."""
    if name not in EXPERIMENTS:
        raise ExperimentError(f"unknown experiment {name!r}: expected one of {', '.join(EXPERIMENTS)}")
    experiment = EXPERIMENTS[name]
    preset, preset_name = preset_of(experiment, preset_name)
    if trials is not None:
        preset = replace(preset, trials=trials)
    if epochs is not None:
        preset = replace(preset, epochs=epochs)
    if train_budget_s is not None:  # 0: no budget
        preset = replace(preset, train_budget_s=train_budget_s or None)
    if letters is not None:
        if experiment.kind != "write":
            raise ExperimentError(f"--letters {letters}: {name} wipes; its demonstrations are the paper's (2 wipes)")
        preset = replace(preset, letters=letters)
    methods = experiment.methods(preset.methods)
    if only:
        unknown = sorted(set(only) - {m.key for m in methods})
        if unknown:
            raise ExperimentError(f"--methods {unknown[0]!r} is not a method of {name} --preset {preset_name}: "
                                  f"expected some of {', '.join(m.key for m in methods)}")
        methods = [m for m in methods if m.key in only]
    for r in recipes or ():
        if recipe(r).tangential_force_scale != 1.0 and experiment.kind != "write":
            raise ExperimentError(f"--recipes {r!r}: tangential-force is for writing on the level paper; {name} wipes")
    if lower_from is not None:  # a reused run: only what changes at run time can vary
        if not all(recipe(r).run_time_only for r in recipes or ()):
            raise ExperimentError("--lower-from reuses a trained run: only run-time recipes apply ("
                                  + ", ".join(k for k, v in RECIPES.items() if v.run_time_only) + ")")
        recipes = list(recipes or ["paper"])
    out = Path(out)
    request = {"experiment": name, "preset": preset_name, "seed": seed, "gains": gains_name, "tune": tune,
               "methods": sorted(only or []), "recipes": None if recipes is None else list(recipes),
               "lower_from": None if lower_from is None else str(lower_from), "preset_settings": asdict(preset)}
    if (out / "experiment.json").exists():
        old = json.loads((out / "experiment.json").read_text())
        if {k: old.get(k) for k in request} != request:
            if not force:
                raise ExperimentError(f"{out} holds another experiment ({old.get('experiment')} {old.get('preset')}, "
                                      f"seed {old.get('seed')}); pass --force to replace it, or choose another --out")
            shutil.rmtree(out)
    elif out.exists() and any(out.iterdir()) and not force:
        raise ExperimentError(f"{out} exists and is not an experiment folder; choose another --out or pass --force")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "experiment.json", request)
    gains = gain_preset(gains_name)
    trained, held_out = TRAINED[experiment.kind], HELD_OUT[experiment.kind]
    key = "paper_height_mm" if experiment.kind == "write" else "tilt_deg"
    conditions = [{key: c} for c in sorted(trained + held_out)]
    found = experiment.found_recipe
    # by default the hierarchies also run under the recipe found, and Proposed I under it with the goal floor and
    # the horizontal lag or the tangential force scale (run time only: the same run, evaluated again)
    pairs = [(r, m) for r in recipes for m in methods] if recipes is not None else \
        [("paper", m) for m in methods] + [(found, m) for m in methods if m.model in HIERARCHIES and found] + \
        [(f"{found}+{extra}", m) for extra in RUN_TIME_ROWS for m in methods if m.model == "prop1" and found]
    jobs = [(r, m, m.key + ("" if r == "paper" else f"+{r}")) for r, m in pairs]
    # Wall time per stage, kept across interrupted invocations (a skipped stage adds ~0 to what it took before).
    timings_path = out / "timings.json"
    timings = json.loads(timings_path.read_text()) if timings_path.exists() else {}
    current = {"label": None, "t0": time.perf_counter()}

    stages = ["collect"] + [f"{'tune and ' if tune else ''}train {k}" for *_, k in jobs] + \
        [f"eval {k}" for *_, k in jobs] + ["report"]
    bar = tqdm(stages, desc=name, unit="stage", disable=not progress, position=0)
    steps = iter(bar)

    def record() -> float:
        """Keep the current stage's time so far: an invocation killed within a long stage keeps what it ran."""
        now = time.perf_counter()
        if current["label"] is not None:
            timings[current["label"]] = timings.get(current["label"], 0.0) + now - current["t0"]
            current["t0"] = now
            write_json(timings_path, timings)
        return now

    def stage(label: str | None = None) -> None:
        now = record()
        step = next(steps)
        current.update(label=label or step, t0=now)
        bar.set_postfix_str(current["label"])

    stage()  # collect
    datasets: dict[str, list] = {}  # loaded when a task in this process first needs them (_train), by folder name
    collected: set[str] = set()

    def demonstrations(r: Recipe) -> Path:
        """The recipe's demonstrations folder, collected if it is not complete."""
        folder = "data" if (r.dart_force_n, r.data_scale, r.hand, r.passing_demos) == (0.0, 1, {}, False) else \
            f"data-dart{r.dart_force_n:g}-x{r.data_scale}" + ("" if r.rest_s is None else f"-rest{r.rest_s:g}") + \
            ("" if r.first_descent_mm_s is None else f"-first{r.first_descent_mm_s:g}") + \
            ("-passing" if r.passing_demos else "")
        data = out / folder
        if lower_from is None and folder not in collected:
            per_condition = preset.episodes_per_condition * r.data_scale
            tasks = experiment.tasks(preset, trained)
            info = data / "meta" / "info.json"
            if not (info.exists() and json.loads(info.read_text())["total_episodes"] == len(tasks) * per_condition):
                collect(tasks, per_condition, seed, gains, data, force=True, progress=progress,
                        dart_force_n=r.dart_force_n, hand=r.hand,
                        accept=demonstration_failure if r.passing_demos else None, workers=workers)
            collected.add(folder)
        return data

    def lower_demonstrations(r: Recipe) -> Path:
        return demonstrations(replace(r, data_scale=r.data_scale * r.lower_data_scale, lower_data_scale=1))

    for recipe_name, _, _ in jobs:  # every dataset now, so that the collect stage's time is the collecting
        demonstrations(recipe(recipe_name))
        lower_demonstrations(recipe(recipe_name))
    trajectories = None
    if name == "write-xyz":
        trajectories = _direct_teaching(out / "direct-teaching", trained + held_out, 1, seed, gains, progress)

    texts_per_file, judged_texts = _judged_texts(experiment, preset)
    plans = []
    for recipe_name, m, key_ in jobs:
        chosen = recipe(recipe_name)
        # Recipes that change only the run time share the run of the same data and training.
        trained_as = [r for r in recipe_name.split("+") if not RECIPES[r].run_time_only] or ["paper"]
        run = out / "runs" / _path_name(m.key + ("" if trained_as == ["paper"] else "+" + "+".join(trained_as)))
        settings = recipe_settings(m, experiment, preset, chosen)
        if name == "write-xyz" and lower_from is not None:
            run = Path(lower_from)  # write-abc's trained Proposed II, reused as it is
        plans.append(_TrainJob(key_, recipe_name, m, run, settings, demonstrations(chosen),
                               lower_demonstrations(chosen), out / "tune" / _path_name(key_) if tune else None,
                               out / "runs" / m.key, reused=name == "write-xyz" and lower_from is not None,
                               judged_texts=judged_texts))
    evaluated = None
    if workers > 1 and sum(len(job.parts(seed)) for job in plans) > 1:
        stage(f"train and eval on {workers} processes")
        evaluation = partial(_evaluate, preset=preset, conditions=conditions, seed=seed, gains=gains, out=out,
                             trajectories=trajectories)
        trained_settings, evaluated = _train_on_processes(plans, workers, preset, seed, gains, progress, evaluation,
                                                          on_task=record)
        for _ in plans[1:] + plans:  # the other training and evaluation stages ran in this one: no times of their own
            next(steps)
    else:  # in the order --jobs 2 trains them: a run that reuses another's lower layer after that run
        trained_settings, after = {}, _after(plans)
        for job in sorted(plans, key=lambda j: after[j.key] is not None):
            stage(f"{'tune and ' if tune else ''}train {job.key}")
            trained_settings[job.key] = _released(_train, job, preset, seed, gains, progress, datasets)
    results: dict = {job.key: job.summary(trained_settings[job.key]) for job in plans}

    if evaluated is None:  # one after another, in the main process
        evaluated = {}
        for job in plans:
            stage(f"eval {job.key}")
            evaluated[job.key] = _released(_evaluate, job, preset, conditions, seed, gains, out, trajectories,
                                           progress)
    for job in plans:
        results[job.key].update(evaluated[job.key])

    stage()  # report
    overrides = {"trials": trials, "train-budget-s": train_budget_s, "epochs": epochs, "letters": letters}
    summary = {"experiment": name, "preset": preset_name, "seed": seed, "gains": gains_name,
               "command": _command(request, overrides), "date": time.strftime("%Y-%m-%d"),
               "machine": _machine(),
               "conditions": {"trained": [f"{c:g}" for c in trained], "held_out": [f"{c:g}" for c in held_out],
                              "key": key},
               "preset_settings": asdict(preset), "methods": results, "judge_version": JUDGE_VERSION,
               "judged_texts": None if judged_texts is None else  # of the texts a file holds
               {"text": experiment.text or "wipe", "deciding": judged_texts, "written": texts_per_file},
               "stage_seconds": timings,
               "paper": PAPER_RESULTS.get(name, {})}
    if "data" in collected and "data" not in datasets:  # the PE figure's: the paper recipe's demonstrations
        datasets["data"] = load_dataset(out / "data")
    figures(out, summary, datasets.get("data"))
    timings["report"] = time.perf_counter() - current["t0"]  # redone in full by each invocation: its last time
    write_json(timings_path, timings)
    summary["wall_seconds"] = sum(timings.values())
    write_json(out / "results.json", summary)
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(report_markdown(summary))
    bar.close()
    return summary


def _command(request: dict, overrides: dict) -> str:
    """The `bil experiment` command line that asks for this request (the folder and --jobs aside)."""
    words = ["bil experiment", request["experiment"], "--preset", str(request["preset"]),
             "--seed", str(request["seed"])]
    words += ["--gains", request["gains"]] if request["gains"] != "sim" else []
    words += ["--tune"] if request["tune"] else []
    words += ["--methods", ",".join(request["methods"])] if request["methods"] else []
    words += ["--recipes", ",".join(request["recipes"])] if request["recipes"] is not None else []
    words += ["--lower-from", request["lower_from"]] if request["lower_from"] else []
    words += [w for flag, v in overrides.items() if v is not None for w in (f"--{flag}", f"{v:g}")]
    return " ".join(words)


def _machine() -> str:
    """The CPU and torch's kernels as well as the cores: the same seed gives the same weights on the same kind of
    CPU, but another CPU rounds differently, and a closed-loop rollout amplifies the difference."""
    import torch

    cpuinfo = Path("/proc/cpuinfo")
    lines = cpuinfo.read_text().splitlines() if cpuinfo.exists() else []
    cpu = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")),
               platform.processor() or "unknown CPU")
    return (f"{platform.machine()}, {cpu}, {_cpus()} CPU cores, torch {torch.__version__} "
            f"({torch.backends.cpu.get_cpu_capability()} kernels)")


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _letter_figures(eval_dir: Path) -> dict:
    """Per condition, over all trials: the share of letters (or wiping directions) the judge passed, a finer
    measure of progress than whole-trial success; and the deciding letters' median size against the template's,
    the scale error the judge bounds (spec-bilateral-sim §8.1 point 4)."""
    counts: dict[str, list[int]] = {}
    sizes: dict[str, list[float]] = {}
    for path in sorted(Path(eval_dir).rglob("eval_info.json")):
        for e in json.loads(path.read_text())["per_episode"]:
            key = condition_key(e["condition"])
            ok, total = e["judge"].get("letters_ok"), e["judge"].get("letters_total")
            if total:
                c = counts.setdefault(key, [0, 0])
                c[0] += ok
                c[1] += total
            sizes.setdefault(key, []).extend(letter["size"] for letter in e["judge"].get("letters", [])
                                             if letter["deciding"] and letter.get("size") is not None)
    return {"letter_success_rate": {k: ok / total for k, (ok, total) in counts.items()},
            "letter_size": {k: round(statistics.median(v), 3) for k, v in sizes.items() if v}}


def _judged_texts(experiment: Experiment, preset: Preset) -> tuple[int, int | None]:
    """The texts (or wipes) a demonstration file holds, and the experiment's judged texts at this preset: None where
    the file holds no more (its first texts are the whole file)."""
    per_file = experiment.tasks(preset, TRAINED[experiment.kind])[0].repetitions
    judged = experiment.judged_texts
    return per_file, judged if judged is not None and judged < per_file else None


def _evaluated(run: Path, eval_dir: Path, judged_texts: int | None = None, task: dict | None = None) -> dict | None:
    """The evaluation already in eval_dir, if it was judged on these texts (None: every text) and its trials ran as
    long as they run now (TRIAL_MARGIN_TEXTS; whole-file trials had no margin before session 38); one judged by
    another version of the judge (none written: version 1) is judged again from its saved traces."""
    path = eval_dir / "eval_info.json"
    info = json.loads(path.read_text()) if path.exists() else None
    if info is None or info.get("judged_texts") != judged_texts:
        return None
    if info.get("trial_margin_texts", 0.0 if judged_texts is None else TRIAL_MARGIN_TEXTS) != TRIAL_MARGIN_TEXTS:
        return None
    return info if info.get("judge_version", 1) == JUDGE_VERSION else rejudge(run, eval_dir, task)


def figures(out: Path, summary: dict, episodes) -> None:
    """Copy each method's ink traces and loss curves under DIR/figures; the PE-divergence figure of the first
    method's first trial at the first trained condition against a training episode of that condition."""
    fig = out / "figures"
    fig.mkdir(exist_ok=True)
    for key, r in summary["methods"].items():
        for png in sorted(Path(r["eval_dir"]).rglob("ink-*.png")):
            shutil.copyfile(png, fig / _path_name(f"ink-{_label(key)}-{png.stem[4:]}", ".png"))
        run = Path(r["run_dir"])
        for layer in ("", "upper", "lower"):
            if (run / layer / "loss.png").exists():
                shutil.copyfile(run / layer / "loss.png",
                                fig / _path_name(f"loss-{_label(key)}{'-' + layer if layer else ''}", ".png"))
    if episodes:
        from .pe import pe_figure_for_trial

        first = next(iter(summary["methods"].values()))
        cond = summary["conditions"]["trained"][0]
        trial = sorted((Path(first["eval_dir"]) / "episodes").glob(f"{cond}-trial00*.parquet"))
        same = [i for i, e in enumerate(episodes) if condition_key(e.meta["condition"]) == cond]
        if trial and same:
            pe_figure_for_trial(episodes, same[0], trial[0], ["j1.pos", "j1.vel", "j1.torque"], fig / "pe-divergence.png")


def _stage_minutes(s: dict) -> str:
    """Minutes collecting, training, evaluating ("training and evaluation" where they ran together: --jobs) and
    drawing the figures."""
    together = lambda k: k.startswith("train and eval")  # noqa: E731
    kinds = {"collect": lambda k: k == "collect", "training": lambda k: "train" in k.split()[:3] and not together(k),
             "training and evaluation": together, "evaluation": lambda k: k.startswith("eval "),
             "figures and report": lambda k: k == "report"}
    seconds = {kind: sum(v for k, v in s["stage_seconds"].items() if test(k)) for kind, test in kinds.items()}
    return ", ".join(f"{kind} {t / 60:.1f}" for kind, t in seconds.items()
                     if round(t / 60, 1) > 0 or kind == "collect") + " min"  # not the stages run inside another


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def _label(key: str) -> str:
    """A method's key as report.md writes it: the found recipe, 17 parts long, as R (results.json spells it out)."""
    return re.sub(re.escape("+" + FOUND_RECIPE) + r"(?=\+|$)", "+R", key)


NAME_MAX = 240
"""Characters of a file or folder name made from a method's key: file systems take 255 bytes, and recipes combined
with + run longer (the found recipe, `passing-demos` and both run-time rows: 259 in a figure's name)."""


def _path_name(name: str, suffix: str = "") -> str:
    """`name` + `suffix` as a file or folder name: a name too long keeps its start and a hash of the whole."""
    if len(name) + len(suffix) <= NAME_MAX:
        return name + suffix
    digest = hashlib.sha1(name.encode()).hexdigest()[:12]
    return name[:NAME_MAX - len(suffix) - len(digest) - 1] + "~" + digest + suffix


def _ar_study(s: dict) -> list[str]:
    """The autoregressive-number study in words: does AR 20 succeed where AR 1 fails, and if not, why."""
    runs = {int(k.rsplit("-ar", 1)[1]): r for k, r in s["methods"].items() if k.startswith("lstm-f2fl-ar") and "+" not in k}
    if not {1, 20} <= set(runs):
        return []
    trained = s["conditions"]["trained"]
    rate = {n: sum(r["success_rate"][c] for c in trained) / len(trained) for n, r in runs.items()}
    lines = ["", "## Autoregressive number (the paper's experiment 1: AR 20 succeeds where AR 1 fails)", ""]
    for n, r in sorted(runs.items()):
        e = r["epochs"]["model"]
        lines.append(f"- AR {n}: {_pct(rate[n])} of the trials at the trained heights; validation loss "
                     f"{r['val_loss'] / r['hold_baseline_val_loss']:.3g}x that of holding still; {e['trained']} of "
                     f"{e['planned']} epochs" + (" (time budget)" if e["budget_stopped"] else "") + ".")
    ar20 = runs[20]
    if rate[20] > 0 and rate[1] == 0:
        verdict = "AR 20 succeeds where AR 1 fails, as the paper found."
    elif ar20["val_loss"] > ar20["hold_baseline_val_loss"]:
        verdict = ("AR 20 does not succeed where AR 1 fails here: it has not learned to predict in this training "
                   "time (its validation loss is above that of holding still), so the comparison is not made.")
    else:
        verdict = f"AR 20 does not succeed where AR 1 fails here ({_pct(rate[20])} against {_pct(rate[1])})."
    return lines + ["", verdict]


def _hierarchy_claims(s: dict) -> list[str]:
    """The paper's experiment-2 claims in words: the hierarchies succeed at least as often as the baselines, and
    train in <= 1/20 of MTRNN's and CW-RNN's wall time; or by how much they miss, and whether the baselines
    converged at all (a budget-stopped baseline's time is a lower bound, not its training time)."""
    paper = {k: r for k, r in s["methods"].items() if "+" not in k}
    hierarchies = {k: r for k, r in paper.items() if k.split("-")[0] in HIERARCHIES}
    baselines = {k: r for k, r in paper.items() if k.split("-")[0] in ("mtrnn", "cwrnn")}
    if not hierarchies or not baselines:
        return []
    cols = s["conditions"]["trained"] + s["conditions"]["held_out"]
    mean = lambda r: sum(r["success_rate"][c] for c in cols) / len(cols)  # noqa: E731
    best_b = max(baselines, key=lambda k: mean(baselines[k]))

    def success(line: str, rows: dict) -> str:
        best_h = max(rows, key=lambda k: mean(rows[k]))
        h, b = mean(rows[best_h]), mean(baselines[best_b])
        return (f"- {line}: best hierarchy {_label(best_h)} {_pct(h)}, best of MTRNN and CW-RNN {best_b} {_pct(b)}: "
                + ("none succeeds, so there is nothing to compare." if h == b == 0
                   else "the hierarchies succeed at least as often." if h >= b else "the hierarchies succeed less often."))

    lines = ["", "## The hierarchies against MTRNN and CW-RNN (the paper's experiment 2)", "",
             success("Success over all conditions, the paper's recipe", hierarchies)]
    beyond = {k: r for k, r in s["methods"].items() if "+" in k and k.split("-")[0] in HIERARCHIES}
    if beyond:  # the baselines ran under the paper's recipe only
        lines.append(success("With the recipes beyond the paper's (the baselines under the paper's)", beyond))
    seconds = sorted(r["train_seconds"] for r in hierarchies.values())
    span = lambda lo, hi, fmt: f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"  # noqa: E731
    for b, br in baselines.items():
        stopped = any(e["budget_stopped"] for e in br["epochs"].values())
        e = next(iter(br["epochs"].values()))
        ratio = span(seconds[0] / br["train_seconds"], seconds[-1] / br["train_seconds"], ".2g")
        lines.append(f"- Training time against {b} ({br['train_seconds']:.0f} s): the "
                     f"{'hierarchy' if len(seconds) == 1 else 'hierarchies'} {span(seconds[0], seconds[-1], '.0f')} s, "
                     f"{ratio}x its time (the paper: <= 1/20 = 0.05x). " +
                     (f"{b} stopped at its time budget after {e['trained']} of {e['planned']} epochs (validation "
                      f"loss {br['val_loss'] / br['hold_baseline_val_loss']:.3g}x that of holding still), so its time "
                      "to converge is not measured here: `bil bench --train-cost` measures it."
                      if stopped else f"{b} ran its planned epochs."))
    return lines


def _judged_sentence(s: dict) -> str:
    texts = s.get("judged_texts")
    if not texts:
        return ""
    text, n, written = texts["text"], texts["deciding"], texts["written"]
    first = f"its first {text}" if n == 1 else f"its first {n} {text}'s"
    wipe = text == "wipe"
    letters = "" if wipe else f", and the letters table counts {'its' if n == 1 else 'their'} letters"
    return (f" A trial succeeds when {first} pass{'es' if n == 1 else ''} (the paper's task): it runs for "
            f"{'that' if n == 1 else 'their'} share of a demonstration file of {written} and half a "
            f"{'wipe' if wipe else 'text'} more{letters}.")


def report_markdown(s: dict) -> str:
    trained, held = s["conditions"]["trained"], s["conditions"]["held_out"]
    cols = sorted(trained + held, key=float, reverse=True)
    unit = "mm" if s["conditions"]["key"] == "paper_height_mm" else "deg"
    trials = s["preset_settings"]["trials"]
    lines = [f"# {s['experiment']} ({s['preset']} preset)", "",
             f"`{s['command']}` on {s['date']}, "
             f"{s['machine']}; {s['wall_seconds'] / 60:.1f} min of wall time in all ({_stage_minutes(s)}).", "",
             "## Success rate per condition", "",
             f"Held-out conditions are marked *. Each cell: the share of judged trials that succeed ({trials} perturbed "
             f"trial{'' if trials == 1 else 's'} per condition at each selected checkpoint, at most "
             f"{s['preset_settings']['selection']}: the epochs in the last column); judge version "
             f"{s.get('judge_version', 1)} (`tasks/`)." + _judged_sentence(s), "",
             "| method | " + " | ".join(f"{c} {unit}{'*' if c in held else ''}" for c in cols) +
             " | checkpoints | verdict (the paper's rule) |",
             "|---|" + "---|" * (len(cols) + 2)]
    for key, r in s["methods"].items():
        lines.append(f"| {_label(key)} | " + " | ".join(_pct(r["success_rate"].get(c)) for c in cols) +
                     f" | {', '.join(map(str, r['checkpoints']))} | {r.get('paper_verdict', '')} |")
    lines += ["", "Verdict, the paper's rule (its tables' last row): success when one checkpoint succeeds at every "
              "condition, partial success when one does at some, failure when none does; a checkpoint succeeds at a "
              "condition when one of its trials there does."]
    if any(_label(key) != key for key in s["methods"]):
        lines += ["", f"R: the recipe found in closed loop (docs/closed-loop.md), `{FOUND_RECIPE}`; "
                  "results.json's keys spell it out."]
    header = "| method | " + " | ".join(f"{c} {unit}{'*' if c in held else ''}" for c in cols) + " |"
    per_letter = (("letter_success_rate", "Share of letters the judge passed (each judged on its own), per condition:",
                   lambda rates, c: _pct(rates.get(c))),
                  ("letter_size", f"The letters' median size against the template's, per condition (the judge fits "
                   f"each letter's size and passes {SIZE_RANGE[0]}-{SIZE_RANGE[1]}x):",
                   lambda sizes, c: "-" if c not in sizes else f"{sizes[c]:.2f}x"))
    for field_name, title, cell in per_letter:
        if any(r.get(field_name) for r in s["methods"].values()):
            lines += ["", title, "", header, "|---|" + "---|" * len(cols)]
            lines += [f"| {_label(key)} | " + " | ".join(cell(r.get(field_name, {}), c) for c in cols) + " |"
                      for key, r in s["methods"].items()]
    lines += ["", "## Training time", "",
              "| method | train time (s, this machine) | epochs trained / planned | val loss | hold-last-state val loss |",
              "|---|---|---|---|---|"]
    for key, r in s["methods"].items():
        epochs = ", ".join(f"{n} {e['trained']}/{e['planned']}" + (" (time budget)" if e["budget_stopped"] else "")
                           for n, e in r["epochs"].items())
        lines.append(f"| {_label(key)} | {r['train_seconds']:.0f} | {epochs} | {r['val_loss']:.3g} | "
                     f"{r['hold_baseline_val_loss']:.3g} |")
    lines += _ar_study(s) + _hierarchy_claims(s)
    paper = s.get("paper") or {}
    if paper:
        lines += ["", "## The paper's numbers (real rig, RTX 2080 SUPER)", ""]
        if "success_rate" in paper:
            lines += ["| method | " + " | ".join(f"{c} {unit}" for c in cols) + " | train time (s) | verdict |",
                      "|---|" + "---|" * (len(cols) + 2)]
            for key in dict.fromkeys([*paper["success_rate"], *paper.get("verdict", {})]):
                rates, t = paper["success_rate"].get(key, {}), paper.get("train_seconds", {}).get(key)
                lines.append(f"| {key} | " + " | ".join(_pct(rates.get(c)) for c in cols) +
                             f" | {'' if t is None else t} | {paper.get('verdict', {}).get(key, '')} |")
        else:
            lines += ["| method | result |", "|---|---|"] + [f"| {k} | {v} |" for k, v in paper.items()]
    lines += ["", "## Figures", ""]
    lines.append("Ink traces per method and condition: `figures/ink-<method>-<condition>.png` (the found recipe "
                 "written R); loss curves: `figures/loss-<method>[-upper|-lower].png`; PE divergence: "
                 "`figures/pe-divergence.png`.")
    lines += ["", "Every number here is in results.json; every method's run folder is in `runs/` and can be "
              "evaluated again with `bil eval`.", ""]
    return "\n".join(lines)


