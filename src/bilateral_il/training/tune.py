"""Optuna search over a model's hyper-parameters (node sizes, cells, modules, time constants).

Objective: the validation loss of free-running prediction (ground truth at t = 0 only), with median pruning on the
checkpoints' validation losses. The study lives in any SQLAlchemy storage (a SQLite file in the run folder by
default); several `bil tune` processes on one study (PostgreSQL for many machines) share the work, and together
complete exactly `trials` trials: a trial started once the study is full is closed as pruned, with a note. A
worker killed mid-trial stops sending Optuna heartbeats; its trial is failed after GRACE_PERIOD_S and its place
given to a new one, so a resumed search finishes.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import optuna

from ..data import Episode
from .runs import FREE_RUNNING, layer_configs, train_layer
from .trainer import TrainConfig

HEARTBEAT_S = 10
GRACE_PERIOD_S = 60
"""A RUNNING trial without a heartbeat for this long belongs to a killed worker: Optuna marks it failed."""


def _storage(url: str) -> optuna.storages.RDBStorage:
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 4, and what failing stale trials needs
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_PERIOD_S)


def _counted(trial: optuna.trial.FrozenTrial) -> bool:
    """A trial that counts towards `trials`: complete, or pruned by the pruner (not skipped)."""
    ok = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return trial.state in ok and "skipped" not in trial.user_attrs


def _place(study: optuna.Study, number: int) -> int:
    """The trial's place in the search: its number, less the failed and skipped trials before it."""
    lost = sum(1 for t in study.get_trials(deepcopy=False) if t.number < number and
               (t.state == optuna.trial.TrialState.FAIL or "skipped" in t.user_attrs))
    return number - lost


def suggest_sizes(trial: optuna.Trial, model: str) -> tuple[dict, dict]:
    """(sizes, upper_sizes) for the model; the ranges bracket the paper's Optuna results (spec-models §6)."""
    if model == "lstm":
        return {"hidden": trial.suggest_int("hidden", 16, 256, log=True), "layers": trial.suggest_int("layers", 1, 3)}, {}
    if model == "mtrnn":
        return {"fast": trial.suggest_int("fast", 20, 600, log=True), "slow": trial.suggest_int("slow", 5, 300, log=True),
                "tau_fast": trial.suggest_float("tau_fast", 2.0, 20.0),
                "tau_slow": trial.suggest_float("tau_slow", 20.0, 400.0, log=True)}, {}
    if model == "cwrnn":
        modules = trial.suggest_int("modules", 2, 6)
        return {"modules": modules, "hidden": modules * trial.suggest_int("units_per_module", 8, 120, log=True)}, {}
    if model == "fsrnn":
        return {"hidden": trial.suggest_int("hidden", 16, 600, log=True)}, {}
    return ({"hidden": trial.suggest_int("hidden", 16, 256, log=True)},
            {"hidden": trial.suggest_int("upper_hidden", 16, 256, log=True)})


def _open_study(name: str, storage: str, sampler) -> optuna.Study:
    """Create or join the study. Workers starting together on an empty database race to create Optuna's tables
    and the study; the loser retries and joins."""
    for attempt in range(8):
        try:
            return optuna.create_study(study_name=name, storage=_storage(storage), direction="minimize",
                                       load_if_exists=True, sampler=sampler,
                                       pruner=optuna.pruners.MedianPruner(n_warmup_steps=1))
        except Exception:  # noqa: BLE001 (sqlalchemy integrity/programming errors of the race)
            if attempt == 7:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def tune(episodes: list[Episode], model: str, scheme: str, layer: str | None, cfg: TrainConfig, trials: int, run: Path,
         storage: str | None, study_name: str, progress: bool = False) -> dict:
    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    storage = storage or f"sqlite:///{(run / 'study.db').resolve()}"
    sampler = optuna.samplers.TPESampler(seed=cfg.seed)
    study = _open_study(study_name, storage, sampler)
    n_joints = episodes[0].n_joints
    name = "model" if model in ("lstm", "mtrnn", "cwrnn", "fsrnn") else (layer or "lower")
    mine = []

    def objective(trial: optuna.Trial) -> float:
        if _place(study, trial.number) >= trials:  # the study is full: another worker took the last trial
            trial.set_user_attr("skipped", "study already had its trials")
            raise optuna.TrialPruned()
        mine.append(trial.number)
        sizes, upper_sizes = suggest_sizes(trial, model)
        model_cfg, grid = layer_configs(model, scheme, n_joints, sizes, upper_sizes)[name]

        def report(epoch, val_loss):
            if val_loss is not None:
                trial.report(val_loss, epoch)
                if trial.should_prune():
                    raise optuna.TrialPruned()

        metrics = train_layer(run / "trials" / f"{study_name}-{trial.number:04d}", episodes, model_cfg, cfg, grid,
                              progress=progress, report=report)
        for k, v in metrics.items():
            trial.set_user_attr(k, v)
        return metrics["val_loss_free_running"]

    def full(study_, _trial):
        if sum(map(_counted, study_.get_trials(deepcopy=False))) >= trials:
            study_.stop()

    while True:
        now = study.get_trials(deepcopy=False)
        done = sum(map(_counted, now))
        if done >= trials:
            break
        running = sum(t.state == optuna.trial.TrialState.RUNNING for t in now)
        if running and done + running >= trials:
            time.sleep(HEARTBEAT_S)  # the rest is in other workers' hands (or a killed one's, until its grace ends)
            optuna.storages.fail_stale_trials(study)
            continue
        study.optimize(objective, n_trials=1, callbacks=[full])
    finished = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    best = min(finished, key=lambda t: t.value) if finished else None
    pruned = [t for t in study.get_trials(deepcopy=False)
              if t.state == optuna.trial.TrialState.PRUNED and "skipped" not in t.user_attrs]
    return {"study": study_name, "storage": storage.split("@")[-1], "trials_this_worker": mine,
            "complete_trials": len(finished), "pruned_trials": len(pruned), "best_value": None if best is None else best.value,
            "best_params": None if best is None else best.params, "objective": "val_loss_free_running",
            "free_running_ar": FREE_RUNNING}
